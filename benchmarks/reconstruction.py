"""Reconstruction cuts vs full lightcuts at every anti-aliasing sample, NumPy and compiled paths
side by side in one run, and the 2-core speed-up.

    python -m benchmarks.reconstruction [--samples 16] [--lights 1500] [--threads 0] [--repeat 3]

On the same scene and pixels, for each cut path (NumPy, the reference; numba, the compiled
kernels: core/cutkernels.py for full cuts, core/reconkernels.py for reconstruction cuts): shadow
rays per sample, wall time of the core render, its cut stage, and error vs Exact at the same
samples (relative error of luminance over lit pixels, mean and p99) for full cuts at every sample
and for reconstruction cuts; wall times are the best of --repeat runs. Each path renders a small
image first, so kernel compilation or the cache load is not timed. Then the lightcut render of the
light-tree benchmark scene (bunnies,
10k lights, 1 sample) on 1 and 2 threads. Targets (issue #11): reconstruction >= 3x fewer shadow
rays per sample at 16 spp with error within 1.5x of full cuts; on the compiled path
reconstruction cuts >= 2x faster in wall time than full cuts; >= 1.7x on 2 cores.
Writes benchmarks/results/reconstruction.json (reconstruction-WxH.json at another --resolution).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from lightcuts_engine.core import kernels
from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import bunny_scene, many_light_scene

RESULTS = Path(__file__).resolve().parent / "results"
PATHS = ("numpy", "numba")


def _timed(scene, settings, path=None, repeat=1):
    """render() on the given cut path; the output and the best wall time of `repeat` runs (the
    machine is shared: the best run is the one least disturbed)."""
    old = kernels.KERNELS
    if path is not None:
        kernels.KERNELS = path
    try:
        best, best_out = np.inf, None
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = render(scene, settings)
            t = time.perf_counter() - t0
            if t < best:
                best, best_out = t, out
        return best_out, best
    finally:
        kernels.KERNELS = old


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--lights", type=int, default=1500)
    ap.add_argument("--resolution", default="48x36")
    ap.add_argument("--threads", type=int, default=0, help="0: every core")
    ap.add_argument("--repeat", type=int, default=3, help="timed renders: best of this many")
    ap.add_argument("--scaling-res", default="320x240", help="the thread-scaling render's size")
    ap.add_argument("--scaling-threads", type=int, default=2, help="threads vs 1 (at least 2)")
    ap.add_argument(
        "--demo",
        default="",
        metavar="WxH",
        help="also: the built-in demo (needs bpy) at its default settings with 1 and "
        "with 4 samples per pixel, default path: the cost of anti-aliasing",
    )
    ap.add_argument("--demo-only", action="store_true", help="only the --demo comparison")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    paths = [p for p in PATHS if p == "numpy" or kernels.load() == "numba"]
    if "numba" not in paths:
        print(f"numba not available ({kernels.reason}): NumPy path only")
    warm = many_light_scene(50, ("point", "spot"), res=(8, 6), suns=1)
    for path in paths:  # compile / load the kernels outside the timings
        _timed(warm, RenderSettings(indirect=False, samples=4, threads=args.threads), path)
    rows = {}
    if args.demo:
        rows["demo"] = demo_cost(args.demo, args.threads, args.repeat)
        if args.demo_only:
            _write(args, rows, "reconstruction-demo.json")
            return
    scenes = {
        "garland (points + spots + 2 suns)": many_light_scene(
            args.lights, ("point", "spot"), res=(w, h), suns=2
        ),
        "bunnies (point lights on a dome)": bunny_scene(args.lights, (w, h)),
    }
    print(
        f"{args.samples} samples per pixel, {w}x{h}, {args.lights} lights, "
        f"threads {args.threads or 'all'}"
    )
    print("| scene | path | method | rays/sample | wall s | cut stage s | error mean | error p99 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, scene in scenes.items():
        common = {"indirect": False, "samples": args.samples, "threads": args.threads}
        ex, t_ex = _timed(scene, RenderSettings(integrator="exact", **common))
        lum_ex = ex.passes["Combined"][..., :3] @ LUMINANCE
        lit = lum_ex > 1e-6 * lum_ex.max()
        rows[name] = {"exact_seconds": t_ex}
        for path in paths:
            res = rows[name][path] = {}
            for method, rec in (("full cuts", False), ("reconstruction", True)):
                out, t = _timed(
                    scene, RenderSettings(reconstruction=rec, **common), path, args.repeat
                )
                assert out.stats["kernels"] == path
                lum = out.passes["Combined"][..., :3] @ LUMINANCE
                err = np.abs(lum - lum_ex)[lit] / lum_ex[lit]
                r = res[method] = {
                    "rays_per_sample": out.stats["shadow_rays_per_sample"],
                    "seconds": t,
                    "cut_seconds": out.stats["seconds"]["cuts"],
                    "error_mean": float(err.mean()),
                    "error_p99": float(np.percentile(err, 99)),
                    "shadow_rays": out.stats["shadow_rays"],
                }
                print(
                    f"| {name} | {path} | {method} | {r['rays_per_sample']:.1f} | {t:.2f} | "
                    f"{r['cut_seconds']:.2f} | {100 * r['error_mean']:.3f}% | "
                    f"{100 * r['error_p99']:.2f}% |",
                    flush=True,
                )
            f, r = res["full cuts"], res["reconstruction"]
            res["fewer_rays"] = f["rays_per_sample"] / r["rays_per_sample"]
            res["error_ratio"] = r["error_mean"] / f["error_mean"]
            res["wall_speedup"] = f["seconds"] / r["seconds"]
            res["cut_speedup"] = f["cut_seconds"] / r["cut_seconds"]
            ok = res["fewer_rays"] >= 3 and res["error_ratio"] <= 1.5
            fast = res["wall_speedup"] >= 2
            print(
                f"  {path}: {res['fewer_rays']:.1f}x fewer shadow rays, error "
                f"x{res['error_ratio']:.2f} (p99 x{r['error_p99'] / f['error_p99']:.2f}): "
                f"{'PASS' if ok else 'FAIL'}; reconstruction {res['wall_speedup']:.2f}x "
                f"faster in wall time (cut stage {res['cut_speedup']:.2f}x)"
                + (f": {'PASS' if fast else 'FAIL'} >= 2x" if path == "numba" else "")
            )
        if len(paths) == 2:
            a, b = rows[name]["numpy"], rows[name]["numba"]
            same = all(
                a[m]["shadow_rays"] == b[m]["shadow_rays"] for m in ("full cuts", "reconstruction")
            )
            rows[name]["same_rays_both_paths"] = same
            gain = {m: a[m]["seconds"] / b[m]["seconds"] for m in ("reconstruction", "full cuts")}
            rows[name]["compiled_speedup"] = gain
            print(
                f"  compiled vs NumPy: reconstruction {gain['reconstruction']:.1f}x, full cuts "
                f"{gain['full cuts']:.1f}x faster; same shadow rays: {same}"
            )
    # Two cores (or --scaling-threads): the light-tree benchmark scene, default settings (4
    # samples: reconstruction cuts). At 320x240: 20 tiles of 64 px at 4 samples; at 160x120 there
    # were 6 of uneven sizes for 2 threads, and the figure measured the tiles' balance (1.4-1.7x
    # where 320x240 gives ~1.9x, same code).
    w, h = map(int, args.scaling_res.lower().split("x"))
    scene = bunny_scene(10_000, (w, h))
    n = max(2, args.scaling_threads)
    times = {}
    for threads in (1, n):
        _, times[threads] = _timed(
            scene, RenderSettings(indirect=False, threads=threads), repeat=args.repeat
        )
    speedup = times[1] / times[n]
    print(
        f"{n} cores vs 1 (bunnies, 10k lights, {w}x{h}, default path): {times[1]:.2f} s / "
        f"{times[n]:.2f} s = {speedup:.2f}x ({'PASS' if speedup >= 0.9 * n else 'FAIL'} >= "
        f"{0.9 * n:.1f}x)"
    )
    rows["threads"] = {"one": times[1], "threads": n, "many": times[n], "speedup": speedup}
    _write(
        args,
        rows,
        "reconstruction.json"
        if args.resolution == "48x36"
        else f"reconstruction-{args.resolution}.json",
    )


def _write(args, rows, name):
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / name).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))


def demo_cost(res, threads, repeat):
    """The demo (640x480 in the issue) at the engine's default settings, with samples 1 and 4
    (reconstruction cuts on), default cut path: core render seconds (best of `repeat`) and the
    ratio. The cost of making anti-aliasing the default (target: <= 2x)."""
    from .kernels import demo_scene

    w, h = (int(v) for v in res.split("x"))
    scene, settings = demo_scene((w, h))
    row = {"resolution": res}
    for spp in (1, 4):
        s = RenderSettings(**{**settings.__dict__, "samples": spp, "threads": threads})
        out, t = _timed(scene, s, repeat=repeat)
        row[f"samples_{spp}"] = {
            "seconds": t,
            "cuts_seconds": out.stats["seconds"]["cuts"],
            "shadow_rays": out.stats["shadow_rays"],
            "kernels": out.stats.get("kernels"),
        }
        print(
            f"demo {res}, samples {spp}: core {t:.2f} s (cuts "
            f"{out.stats['seconds']['cuts']:.2f} s), {out.stats['shadow_rays']} shadow rays, "
            f"kernels {out.stats.get('kernels')}",
            flush=True,
        )
    row["ratio"] = row["samples_4"]["seconds"] / row["samples_1"]["seconds"]
    print(
        f"demo: 4 samples cost {row['ratio']:.2f}x of 1 sample "
        f"({'PASS' if row['ratio'] <= 2 else 'FAIL'} <= 2x)",
        flush=True,
    )
    return row


if __name__ == "__main__":
    main()
    if "bpy" in sys.modules:
        # bpy 4.2 can crash at interpreter exit after the work (as benchmarks/kernels.py notes);
        # everything is written and flushed by now.
        sys.stdout.flush()
        os._exit(0)
