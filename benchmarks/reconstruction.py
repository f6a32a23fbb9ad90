"""Reconstruction cuts vs full lightcuts at every anti-aliasing sample, and the 2-core speed-up.

    python -m benchmarks.reconstruction [--samples 16] [--lights 1500]

On the same scene and pixels: shadow rays per sample, wall time and error vs Exact (mean relative
error of luminance over lit pixels) for full cuts at every sample and for reconstruction cuts;
then the lightcut render of the light-tree benchmark scene (bunnies, 10k lights, 1 sample) on 1
and 2 threads. Targets: >= 3x fewer shadow rays per sample at 16 spp with error within 1.5x of
full cuts; >= 1.7x on 2 cores. Writes benchmarks/results/reconstruction.json.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import bunny_scene, many_light_scene

RESULTS = Path(__file__).resolve().parent / "results"


def _timed(scene, settings):
    t0 = time.perf_counter()
    out = render(scene, settings)
    return out, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--lights", type=int, default=1500)
    ap.add_argument("--resolution", default="48x36")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    rows = {}
    scenes = {"garland (points + spots + 2 suns)":
              many_light_scene(args.lights, ("point", "spot"), res=(w, h), suns=2),
              "bunnies (point lights on a dome)": bunny_scene(args.lights, (w, h))}
    print(f"{args.samples} samples per pixel, {w}x{h}, {args.lights} lights")
    print("| scene | method | rays/sample | wall s | error mean | error p99 |")
    print("|---|---|---|---|---|---|")
    for name, scene in scenes.items():
        common = dict(indirect=False, samples=args.samples)
        ex, t_ex = _timed(scene, RenderSettings(integrator="exact", **common))
        lum_ex = ex.passes["Combined"][..., :3] @ LUMINANCE
        lit = lum_ex > 1e-6 * lum_ex.max()
        rows[name] = {"exact_seconds": t_ex}
        for method, rec in (("full cuts", False), ("reconstruction", True)):
            out, t = _timed(scene, RenderSettings(reconstruction=rec, **common))
            lum = out.passes["Combined"][..., :3] @ LUMINANCE
            err = np.abs(lum - lum_ex)[lit] / lum_ex[lit]
            rows[name][method] = dict(rays_per_sample=out.stats["shadow_rays_per_sample"],
                                      seconds=t, error_mean=float(err.mean()),
                                      error_p99=float(np.percentile(err, 99)))
            r = rows[name][method]
            print(f"| {name} | {method} | {r['rays_per_sample']:.1f} | {t:.2f} | "
                  f"{100 * r['error_mean']:.3f}% | {100 * r['error_p99']:.2f}% |")
        f, r = rows[name]["full cuts"], rows[name]["reconstruction"]
        ok = (f["rays_per_sample"] / r["rays_per_sample"] >= 3
              and r["error_mean"] <= 1.5 * f["error_mean"])
        print(f"  {f['rays_per_sample'] / r['rays_per_sample']:.1f}x fewer shadow rays, error "
              f"x{r['error_mean'] / f['error_mean']:.2f}, wall x{f['seconds'] / r['seconds']:.2f} "
              f"faster: {'PASS' if ok else 'FAIL'}")
    # Two cores: the light-tree benchmark scene, one sample.
    scene = bunny_scene(10_000, (160, 120))
    times = {}
    for threads in (1, 2):
        _, times[threads] = _timed(scene, RenderSettings(indirect=False, threads=threads))
    speedup = times[1] / times[2]
    print(f"2 cores vs 1 (bunnies, 10k lights, 160x120): {times[1]:.2f} s / {times[2]:.2f} s = "
          f"{speedup:.2f}x ({'PASS' if speedup >= 1.7 else 'FAIL'} >= 1.7x)")
    rows["threads"] = {"one": times[1], "two": times[2], "speedup": speedup}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "reconstruction.json").write_text(json.dumps(dict(args=vars(args), rows=rows),
                                                            indent=2))


if __name__ == "__main__":
    main()
