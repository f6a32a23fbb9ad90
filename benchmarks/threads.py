"""Thread scaling of the core render (issue #11 target: 2 threads >= 1.8x one thread).

    .venv/blender-4.2/bin/python -m benchmarks.threads                  # threads 1 2, both scenes
    .venv/blender-4.2/bin/python -m benchmarks.threads --threads 1 2 4 8 --demo-res 640x480
    python -m benchmarks.threads --scenes bunnies --sample-cuts multidimensional

Tiles run on threads (core/render.local_tiles); inside a tile everything that costs -- Embree,
the numba kernels, NumPy's large loops -- releases the GIL. For each scene (the built-in demo
exported as the engine would, VPL indirect light included; the bunny scaling scene with 10k
point+spot lights) the whole core render() is timed per thread count (best of --repeat), from
the same Frame-less start every time, and the passes are checked byte-identical across thread
counts. Prints wall time, speed-up vs 1 thread and efficiency, and the process's user and
system CPU time of the best run (system time: page faults of fresh buffers, see
core/cutkernels.Pool); writes --out (JSON). --sample-cuts renders both scenes with that method
(default: the scene's, reconstruction). A shared machine's other load shows up directly in
these figures: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.kernels import _res, demo_scene, scaling_scene  # noqa: E402
from lightcuts_engine.core import kernels  # noqa: E402
from lightcuts_engine.core.render import render  # noqa: E402
from lightcuts_engine.core.settings import SAMPLE_CUTS  # noqa: E402

DEFAULT_OUT = os.path.join(HERE, "results", "threads.json")
TARGET_2 = 1.8


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def measure(name, scene, settings, threads, repeat):
    rows, reference = [], None
    for t in threads:
        settings.threads = t
        best, out, cpu = None, None, None
        for _ in range(repeat):
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            t0 = time.perf_counter()
            out = render(scene, settings)
            dt = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            if best is None or dt < best:
                best, cpu = dt, (r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime)
        digest = {k: v.tobytes() for k, v in out.passes.items()}
        same = True if reference is None else digest == reference
        reference = reference or digest
        st = out.stats
        row = {
            "scene": name,
            "threads": t,
            "seconds": best,
            "tile_seconds": st["seconds"].get("cuts", 0.0)
            + st["seconds"].get("camera_rays", 0.0)
            + st["seconds"].get("passes", 0.0),
            "prepare_seconds": sum(
                st["seconds"].get(k, 0.0)
                for k in (
                    "embree_build",
                    "light_conversion",
                    "vpl_tracing",
                    "light_trees",
                    "clamp_estimate",
                )
            ),
            "user_seconds": cpu[0],
            "system_seconds": cpu[1],
            "tiles": st["tiles"],
            "kernels": st.get("kernels"),
            "sample_cuts": st.get("sample_cuts"),
            "samples": settings.samples,
            "identical_to_1_thread": same,
        }
        rows.append(row)
    base = rows[0]["seconds"]
    for row in rows:
        row["speedup"] = base / row["seconds"]
        row["efficiency"] = row["speedup"] / row["threads"] * rows[0]["threads"]
        log(
            f"{name:8s} threads {row['threads']:2d}: {row['seconds']:7.2f} s "
            f"(prepare {row['prepare_seconds']:.2f} s) speed-up {row['speedup']:.2f}x "
            f"efficiency {row['efficiency']:.0%} identical {row['identical_to_1_thread']} "
            f"user {row['user_seconds']:.2f} s system {row['system_seconds']:.2f} s "
            f"kernels {row['kernels']} {row['sample_cuts']} x{row['samples']}"
        )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--scenes", nargs="+", default=["demo", "bunnies"], choices=["demo", "bunnies"])
    ap.add_argument("--demo-res", type=_res, default=(320, 240))
    ap.add_argument("--scaling-res", type=_res, default=(320, 240))
    ap.add_argument("--lights", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--sample-cuts", choices=SAMPLE_CUTS, default=None)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    kernels.load()
    rows = []

    def method(settings):
        if args.sample_cuts is not None:
            settings.sample_cuts = args.sample_cuts
        return settings

    if "bunnies" in args.scenes:
        scene, settings = scaling_scene(args.scaling_res, args.lights)
        settings = method(settings)
        render(scene, settings)  # warm: compile/load kernels, page in
        rows += measure("bunnies", scene, settings, args.threads, args.repeat)
    if "demo" in args.scenes:
        scene, settings = demo_scene(args.demo_res)
        rows += measure("demo", scene, method(settings), args.threads, args.repeat)
    result = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "load": os.getloadavg(),
        },
        "target_speedup_2_threads": TARGET_2,
        "rows": rows,
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
