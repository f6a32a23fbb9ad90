"""Mean cut size with the fast (Morton, mutual-nearest-neighbour) tree builder vs the exact greedy
builder, on the same 10k-light scene and the same pixels. Target: fast within 10% of greedy.

    python -m benchmarks.builder_quality [--lights 10000] [--resolution 96x72]
Prints a table and writes benchmarks/results/builder_quality.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from lightcuts_engine.core import exact, lightcuts, raytracer, surface
from lightcuts_engine.core import forest as forest_mod
from lightcuts_engine.core.conversion import LUMINANCE, direct_light_sets
from lightcuts_engine.core.render import RenderSettings
from lightcuts_engine.core.scenes import bunny_scene

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lights", type=int, default=10000)
    ap.add_argument("--resolution", default="96x72")
    ap.add_argument("--kinds", default="point,spot")
    ap.add_argument("--exact-points", type=int, default=600)
    ap.add_argument("--out", default=str(RESULTS / "builder_quality.json"))
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    scene = bunny_scene(args.lights, (w, h), kinds=tuple(args.kinds.split(",")))
    tracer = raytracer.RayTracer(scene.vertices, scene.triangles)
    points = surface.camera_points(scene, tracer)
    sets = direct_light_sets(scene, RenderSettings())
    lo, hi = scene.bounds
    diag = float(np.linalg.norm(hi - lo))
    sub = points.take(np.random.default_rng(0).choice(len(points), args.exact_points, False))
    ref, _ = exact.exact_direct(sub, sets, tracer)
    rows = {}
    for method in ("fast", "greedy"):
        t0 = time.perf_counter()
        forest = forest_mod.build_forest(sets, diag, seed=0, method=method)
        build = time.perf_counter() - t0
        _, cut, _, _ = lightcuts.lightcuts_direct(points, forest, tracer, 0.02, 1000)
        rgb, _, _, _ = lightcuts.lightcuts_direct(sub, forest, tracer, 0.02, 1000)
        lum_ref = ref @ LUMINANCE
        lit = lum_ref > 0
        err = np.abs((rgb - ref) @ LUMINANCE)[lit] / lum_ref[lit]
        rows[method] = dict(
            build_seconds=build,
            cut_mean=float(cut.mean()),
            cut_p99=float(np.percentile(cut, 99)),
            cost=float(sum(t.cost() for t in forest.trees.values())),
            error_mean=float(err.mean()),
            within_2pct=float((err <= 0.02).mean()),
        )
    ratio = rows["fast"]["cut_mean"] / rows["greedy"]["cut_mean"]
    print(f"{args.lights} lights ({args.kinds}), {w}x{h}, {len(points)} shading points")
    print("| builder | build s | mean cut | p99 cut | tree cost | mean error | within 2% |")
    print("|---|---|---|---|---|---|---|")
    for m, r in rows.items():
        print(
            f"| {m} | {r['build_seconds']:.2f} | {r['cut_mean']:.1f} | {r['cut_p99']:.0f} | "
            f"{r['cost']:.4g} | {100 * r['error_mean']:.2f}% | {100 * r['within_2pct']:.1f}% |"
        )
    verdict = "PASS" if ratio <= 1.10 else "FAIL"
    print(f"fast / greedy mean cut = {ratio:.3f} (target <= 1.10: {verdict})")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(dict(args=vars(args), rows=rows, ratio=ratio), indent=2))


if __name__ == "__main__":
    main()
