"""Peak memory of the demo render against the core's estimate (core/budget.py).

    python -m benchmarks.memory                          # 16x12 (baseline), 320x240, 640x480
    python -m benchmarks.memory --sizes 16x12 1920x1080  # one size per CLI run

Each size is one CLI run (`python -m lightcuts_engine render`, the demo scene at defaults) under
/usr/bin/time -v; its "Maximum resident set size" is the measured peak. The exported scene
(--save-scene) and the render report's settings give budget.estimate() for the same render.
The smallest size is the baseline (bpy, the add-on, the scene: everything but the render's
per-pixel and per-light memory), so

    predicted peak = baseline peak + estimate(size) - estimate(baseline size)
                     + Blender's own float32 render result (22 channels) per pixel

and the table shows it against the measurement. Writes benchmarks/results/memory.json.

    python -m benchmarks.memory --lights 1000000          # many lights, core only

renders benchmarks/scenes.py's bunny scene (111k triangles) with that many point + spot lights
at 640x480 (--resolution), default settings (100k VPLs), through core.render.render() in a child
process (one per kernel path, --paths), and reports the child's peak RSS (ru_maxrss, with the
stage it was reached in) next to budget.estimate() and the scene's own baseline (RSS after
building the scene, before the render). Writes benchmarks/results/memory_lights.json. Target:
<= 2 GB at 1M lights, 640x480.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from lightcuts_engine.core import budget  # noqa: E402
from lightcuts_engine.core.render import RenderSettings  # noqa: E402
from lightcuts_engine.core.scene import Scene  # noqa: E402

# Blender keeps the render result (every pass, float32) for the whole frame.
BLENDER_PIXEL_BYTES = budget.PASS_BYTES_PER_PIXEL


def run(size: str, tmp: str) -> dict:
    out = os.path.join(tmp, f"m{size}.exr")
    npz = os.path.join(tmp, f"m{size}.npz")
    cmd = [
        "/usr/bin/time",
        "-v",
        sys.executable,
        "-m",
        "lightcuts_engine",
        "render",
        "-o",
        out,
        "--resolution",
        size,
        "--overwrite",
        "--save-scene",
        npz,
    ]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    peak = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)[1]) * 1024
    wall = re.search(r"Elapsed \(wall clock\) time.*: (\S+)", proc.stderr)[1]
    report = json.load(open(os.path.splitext(out)[0] + ".json"))
    names = set(RenderSettings.names())
    used = {
        k: (v.lower() if isinstance(v, str) else v)
        for k, v in report.get("settings", {}).items()
        if k in names
    }
    settings = RenderSettings(**used)
    est = budget.estimate(Scene.load(npz), settings)
    w, h = (int(v) for v in size.split("x"))
    return dict(
        size=size,
        pixels=w * h,
        peak=peak,
        wall=wall,
        estimate=est.total,
        parts=est.parts,
        lights=report.get("stats", report).get("lights"),
    )


def _rss():
    """(current, peak) RSS of this process in bytes (Linux /proc)."""
    vals = {}
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(("VmRSS:", "VmHWM:")):
                vals[line[:5]] = int(line.split()[1]) * 1024
    return vals.get("VmRSS", 0), vals.get("VmHWM", 0)


def child(n_lights: int, resolution: str) -> dict:
    """Runs in the child: build the scene, render it, report RSS per stage (JSON on stdout)."""
    import time

    from lightcuts_engine.core import kernels, pipeline
    from lightcuts_engine.core import render as render_mod
    from lightcuts_engine.core.scenes import bunny_scene

    w, h = (int(v) for v in resolution.split("x"))
    scene = bunny_scene(n_lights, (w, h), kinds=("point", "spot"))
    base = _rss()[0]
    stages = [("scene", *_rss())]
    settings = RenderSettings()
    orig = pipeline.build_forest

    def build_forest(*a, **k):  # RSS before and after the light trees
        stages.append(("light sets", *_rss()))
        forest = orig(*a, **k)
        stages.append(("forest", *_rss()))
        return forest

    def on_tile(done, total, *a):
        if done in (1, total // 2, total):
            stages.append((f"tile {done}/{total}", *_rss()))

    pipeline.build_forest = build_forest
    t0 = time.perf_counter()
    out = render_mod.render(scene, settings, on_tile=on_tile)
    stages.append(("done", *_rss()))
    est = budget.estimate(scene, settings)
    return dict(
        lights=n_lights,
        resolution=resolution,
        kernels=out.stats.get("kernels"),
        wanted=kernels.KERNELS,
        seconds=time.perf_counter() - t0,
        stage_seconds=out.stats["seconds"],
        baseline=base,
        stages=stages,
        peak=_rss()[1],
        estimate=est.total,
        parts=est.parts,
    )


def many_lights(args):
    rows = []
    for path in args.paths:
        env = dict(os.environ, LIGHTCUTS_KERNELS=path)
        cmd = [
            sys.executable,
            "-m",
            "benchmarks.memory",
            "--child",
            str(args.lights),
            "--resolution",
            args.resolution,
        ]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(r)
        at = max(r["stages"], key=lambda st: st[2])
        print(
            f"{r['lights']:,} lights, {r['resolution']}, kernels {r['kernels']}: peak RSS "
            f"{r['peak'] / 2**30:.2f} GiB ({r['peak'] / 1e9:.2f} GB; reached by '{at[0]}'), "
            f"scene alone {r['baseline'] / 2**30:.2f} GiB, estimate {r['estimate'] / 2**30:.2f}"
            f" GiB on top, render {r['seconds']:.0f} s",
            flush=True,
        )
        for name, cur, peak in r["stages"]:
            print(
                f"    {name:12s} RSS {cur / 2**20:7.0f} MiB   peak so far {peak / 2**20:7.0f} MiB"
            )
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "memory_lights.json"), "w") as f:
        json.dump(rows, f, indent=1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", default=["16x12", "320x240", "640x480"])
    ap.add_argument("--lights", type=int, default=0, help="many-light mode (see the doc)")
    ap.add_argument("--resolution", default="640x480", help="many-light mode's resolution")
    ap.add_argument("--paths", nargs="+", default=["numba", "numpy"], choices=["numba", "numpy"])
    ap.add_argument("--child", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.resolution)))
        return
    if args.lights:
        many_lights(args)
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            rows.append(run(size, tmp))
            print(
                f"{size}: peak {rows[-1]['peak'] / 2**20:.0f} MiB, wall {rows[-1]['wall']}",
                flush=True,
            )
    base = rows[0]
    print("\n| size | measured peak RSS | predicted | predicted / measured | core estimate |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        pred = (
            base["peak"]
            + r["estimate"]
            - base["estimate"]
            + (r["pixels"] - base["pixels"]) * BLENDER_PIXEL_BYTES
        )
        r["predicted"] = pred
        print(
            f"| {r['size']} | {r['peak'] / 2**20:.0f} MiB | {pred / 2**20:.0f} MiB | "
            f"{pred / r['peak']:.2f} | {r['estimate'] / 2**20:.0f} MiB |"
        )
    for size in ("1920x1080", "7680x4320"):
        w, h = (int(v) for v in size.split("x"))
        r = rows[-1]
        px = r["parts"]
        res_key = next(k for k in px if k.startswith("resolution "))
        pred = (
            base["peak"]
            + r["estimate"]
            - base["estimate"]
            + (w * h - r["pixels"]) * (budget.PASS_BYTES_PER_PIXEL + BLENDER_PIXEL_BYTES)
            + (r["pixels"] - base["pixels"]) * BLENDER_PIXEL_BYTES
        )
        print(
            f"model for {size} at defaults: ~{pred / 2**30:.2f} GiB "
            f"(from {r['size']}: its {res_key} part grows with the pixels)"
        )
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "memory.json"), "w") as f:
        json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
