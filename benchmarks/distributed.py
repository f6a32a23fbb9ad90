"""Tiles on a Dask cluster vs local threads: time and byte equality (issue 11, item 5).

    python -m benchmarks.distributed                       # both parts, 2 workers
    python -m benchmarks.distributed --workers 4 --skip-cli --core-res 640x480

Core part (no Blender): the scaling benchmark's bunny scene (benchmarks/scenes.py, point + spot
lights, direct light), `render()` on local threads (settings.threads = --threads, default all
cores) vs `render(run_tiles=distributed.dask_tiles(client))` on a LocalCluster of --workers
processes (1 thread each), --repeat times interleaved (medians reported). The cluster's
start-up is timed apart; the render times include shipping the frame to every worker and each
worker's own Embree build and kernel load. Passes compared byte for byte.

CLI part (needs bpy): `python -m lightcuts_engine render -o ... --resolution --cli-res` of the
built-in demo (default settings: 100k VPLs), without and with `--workers N`; wall time of the
whole command (Blender start, export, prepare, tiles, writing; with --workers also the local
cluster's start and stop) and the report's core total; the EXR files compared byte for byte with
the stamp's Date and RenderTime values zeroed (outputs.exr_bytes_without).

Prints a table and writes --out (JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DEFAULT_OUT = HERE / "results" / "distributed.json"


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def _res(text):
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def _bunny(res, n):
    from lightcuts_engine.core.scenes import bunny_scene

    return bunny_scene(n, res, kinds=("point", "spot"), seed=0)


def core_part(args) -> dict:
    import distributed as dd

    from lightcuts_engine import distributed as D
    from lightcuts_engine.core import kernels
    from lightcuts_engine.core.render import RenderSettings, render

    scene = _bunny(_res(args.core_res), args.lights)
    settings = RenderSettings(indirect=False, threads=args.threads)
    kernels.load()
    render(scene, settings)  # warm: kernel cache, first-touch costs
    t = time.perf_counter()
    cluster = D.start_local_cluster(args.workers)
    client = dd.Client(cluster, set_as_default=False)
    t_start = time.perf_counter() - t
    # Interleaved repeats (local, cluster, local, ...): a shared machine's load drifts by more
    # than the difference; the medians of neighbouring runs compare.
    t_local, t_remote = [], []
    try:
        run = D.dask_tiles(client)
        t = time.perf_counter()
        first = render(scene, settings, run_tiles=run)  # each worker's first frame
        t_first = time.perf_counter() - t
        for _ in range(args.repeat):
            t = time.perf_counter()
            local = render(scene, settings)
            t_local.append(time.perf_counter() - t)
            t = time.perf_counter()
            remote = render(scene, settings, run_tiles=run)
            t_remote.append(time.perf_counter() - t)
    finally:
        client.close()
        cluster.close()
    same = all(
        local.passes[k].tobytes() == remote.passes[k].tobytes() == first.passes[k].tobytes()
        for k in local.passes
    )
    return {
        "scene": f"bunnies, {args.lights} point+spot lights, direct",
        "resolution": args.core_res,
        "tiles": local.stats["tiles"],
        "local_threads": settings.thread_count,
        "workers": args.workers,
        "repeats": args.repeat,
        "local_seconds": statistics.median(t_local),
        "local_runs": t_local,
        "cluster_start_seconds": t_start,
        "dask_first_frame_seconds": t_first,
        "dask_seconds": statistics.median(t_remote),
        "dask_runs": t_remote,
        "speedup": statistics.median(t_local) / statistics.median(t_remote),
        "byte_identical": same,
        "kernels": remote.stats.get("kernels"),
    }


def _cli(out, extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "lightcuts_engine", "render", "-o", str(out), *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"render failed ({proc.returncode}): {proc.stderr[-2000:]}")
    report = json.loads(out.with_suffix(".json").read_text())
    return wall, report["seconds"]["total"]


def cli_part(args) -> dict:
    from lightcuts_engine import outputs

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        res = ["--resolution", args.cli_res]
        _cli(tmp / "warm.exr", res)  # kernel cache, file cache
        wall_local, core_local = _cli(tmp / "local.exr", res)
        wall_dask, core_dask = _cli(tmp / "dask.exr", res + ["--workers", str(args.workers)])
        same = outputs.exr_bytes_without(tmp / "local.exr") == outputs.exr_bytes_without(
            tmp / "dask.exr"
        )
        diffs = outputs.exr_differences(tmp / "local.exr", tmp / "dask.exr")
    return {
        "scene": "built-in demo (default settings)",
        "resolution": args.cli_res,
        "workers": args.workers,
        "local_wall_seconds": wall_local,
        "local_core_seconds": core_local,
        "dask_wall_seconds": wall_dask,
        "dask_core_seconds": core_dask,
        "speedup_wall": wall_local / wall_dask,
        "exr_identical_but_clock_fields": same,
        "exr_differences": diffs,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--threads", type=int, default=0, help="local render threads (0: all)")
    p.add_argument("--core-res", default="320x240")
    p.add_argument("--lights", type=int, default=10000)
    p.add_argument("--repeat", type=int, default=3, help="interleaved core runs (median)")
    p.add_argument("--cli-res", default="640x480")
    p.add_argument("--skip-core", action="store_true")
    p.add_argument("--skip-cli", action="store_true")
    p.add_argument("--out", default=str(DEFAULT_OUT))
    args = p.parse_args(argv)
    result = {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_before": os.getloadavg()[0],
    }
    if not args.skip_core:
        log("core part ...")
        result["core"] = c = core_part(args)
        print(
            f"core, {c['scene']}, {c['resolution']} ({c['tiles']} tiles): local "
            f"{c['local_threads']} threads {c['local_seconds']:.2f} s | {c['workers']} Dask "
            f"workers {c['dask_seconds']:.2f} s (medians of {c['repeats']}; first frame "
            f"{c['dask_first_frame_seconds']:.2f} s, cluster start "
            f"{c['cluster_start_seconds']:.2f} s) | x{c['speedup']:.2f} | "
            f"byte-identical: {c['byte_identical']}"
        )
    if not args.skip_cli:
        log("CLI part ...")
        result["cli"] = c = cli_part(args)
        print(
            f"CLI, {c['scene']}, {c['resolution']}: local wall {c['local_wall_seconds']:.2f} s"
            f" (core {c['local_core_seconds']:.2f} s) | --workers {c['workers']} wall "
            f"{c['dask_wall_seconds']:.2f} s (core {c['dask_core_seconds']:.2f} s) | "
            f"x{c['speedup_wall']:.2f} | EXR identical but Date/RenderTime: "
            f"{c['exr_identical_but_clock_fields']}"
        )
    result["load_after"] = os.getloadavg()[0]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
