"""Oriented clusters' back planes (bounds.back_planes, forest.plane): what they save.

    python -m benchmarks.back_planes                    # tilted area light, 96x96, 4096 lights
    python -m benchmarks.back_planes --res 160x160 --lights 16384 --tilts 20 50 80

Scene: core/scenes.py's tilted_area_scene (a floor and a cube under one rectangular area light
tilted about y; the cube's top and the floor around it lie behind the light, partly inside the
box of its lights). For each tilt the forest is built once; then the direct light is cut with
the planes (the default) and without them (forest.plane set to -inf: the box alone, the signed
emitter cosine kept), per kernel path, 1 thread, best of --repeat. Reported: cut size (mean,
max, and the mean behind the light), shadow rays, cut seconds and Embree seconds, and the
error against the exact sum over the same lights (mean and the share of lit pixels within 2%).
Writes --out (JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.kernels import _res  # noqa: E402
from lightcuts_engine.core import exact, kernels  # noqa: E402
from lightcuts_engine.core.conversion import LUMINANCE  # noqa: E402
from lightcuts_engine.core.lightcuts import lightcuts_direct  # noqa: E402
from lightcuts_engine.core.pipeline import prepare  # noqa: E402
from lightcuts_engine.core.scenes import direct_only, tilted_area_scene  # noqa: E402
from lightcuts_engine.core.surface import camera_points  # noqa: E402

DEFAULT_OUT = os.path.join(HERE, "results", "back_planes.json")


def measure(res, lights, tilt, paths, repeat):
    scene = tilted_area_scene(res=res, samples=lights, tilt_degrees=tilt)
    settings = direct_only()
    frame = prepare(scene, settings)
    tracer, forest = frame.tracer(), frame.forest
    points = camera_points(scene, tracer)
    light = forest.light_sets["oriented"]
    offset = points.position @ light.direction[0] - (light.position @ light.direction[0]).min()
    behind = offset < -1e-6
    ref, _ = exact.exact_direct(points, {"oriented": light}, tracer)
    ref_lum = ref @ LUMINANCE
    lit = ref_lum > 1e-6 * ref_lum.max()
    planes = forest.plane.copy()
    rows = []
    for use in (True, False):
        forest.plane[:] = planes if use else -np.inf
        for path in paths:
            best = None
            for _ in range(repeat):
                s0, t0 = tracer.seconds, time.perf_counter()
                rgb, cut, _, st = lightcuts_direct(
                    points, forest, tracer, settings.epsilon, settings.max_cut, 1, kernels=path
                )
                wall, emb = time.perf_counter() - t0, tracer.seconds - s0
                if best is None or wall < best[0]:
                    best = (wall, emb)
            rel = np.abs(rgb @ LUMINANCE - ref_lum)[lit] / ref_lum[lit]
            row = {
                "tilt_degrees": tilt,
                "planes": use,
                "path": st["kernels"],
                "points": len(points),
                "behind": int(behind.sum()),
                "cut_mean": float(cut.mean()),
                "cut_max": int(cut.max()),
                "cut_mean_behind": float(cut[behind].mean()) if behind.any() else 0.0,
                "shadow_rays": int(st["shadow_rays"]),
                "cut_seconds": best[0],
                "embree_seconds": best[1],
                "mean_error": float(rel.mean()),
                "within_2_percent": float((rel <= 0.02).mean()),
            }
            rows.append(row)
            print(
                f"tilt {tilt:4.0f} planes {'on ' if use else 'off'} {row['path']:5s}: cut mean "
                f"{row['cut_mean']:6.1f} (behind {row['cut_mean_behind']:6.1f}, max "
                f"{row['cut_max']}), rays {row['shadow_rays']}, cut {best[0]:.3f} s, Embree "
                f"{best[1]:.3f} s, error mean {100 * row['mean_error']:.2f}%, within 2% "
                f"{100 * row['within_2_percent']:.1f}%",
                file=sys.stderr,
                flush=True,
            )
    forest.plane[:] = planes
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=_res, default=(96, 96))
    ap.add_argument("--lights", type=int, default=4096, help="the area light's sample count")
    ap.add_argument("--tilts", type=float, nargs="+", default=[50.0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    paths = ["numpy"] + (["numba"] if kernels.compiled() is not None else [])
    rows = []
    for tilt in args.tilts:
        rows += measure(args.res, args.lights, tilt, paths, args.repeat)
    print("| tilt | planes | path | cut mean | behind | max | rays | cut s | error | within 2% |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['tilt_degrees']:.0f}° | {'on' if r['planes'] else 'off'} | {r['path']} | "
            f"{r['cut_mean']:.1f} | {r['cut_mean_behind']:.1f} | {r['cut_max']} | "
            f"{r['shadow_rays']} | {r['cut_seconds']:.3f} | {100 * r['mean_error']:.2f}% | "
            f"{100 * r['within_2_percent']:.1f}% |"
        )
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"resolution": list(args.res), "lights": args.lights, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
