"""Cut kernels: compiled (numba) vs NumPy, side by side in one run (issue #11 targets).

    python -m benchmarks.kernels            # both scenes, 1 and 2 threads
    python -m benchmarks.kernels --threads 1 2 4 --lights 10000 100000 1000000 \
        --scaling-res 160x120 --demo-res 640x480 --render demo

Scenes: the scaling benchmark's bunny scene (core/scenes.py, 10k point+spot lights) and the
built-in demo (lightcuts_engine/demo.py, needs bpy; exported as the engine would, with its
default settings: VPL indirect light included). For each scene the shading points are every
pixel centre's camera hit and the forest is built once; then, per path and thread count, the cut
stage `lightcuts_direct` is timed (the best of --repeat runs). Reported per path:
  cut seconds (wall), Embree seconds (the tracer's own timer over the same shadow rays: summed
  over threads, so with T threads wall / Embree is a per-thread-second ratio), wall / Embree,
  shadow rays per pixel, and whether cut sizes, ray counts and pixels (max relative difference)
  match the NumPy path. Plus the whole core render per path (render(), same settings) at 1 thread
  (--render: for which scenes), its stages, and the VPL stages measured on their own: VPL tracing
  and the clamp-loss estimate, the render's (vpl.clamp_loss, exact sums at 32 of 256 pixel
  centres: what pipeline.prepare calls today) and the frame-wide one meant to replace it
  (vpl.frame_clamp_loss):
  "render_with_frame_clamp" is the render's time with the one swapped for the other.
Targets (issue #11): cut wall / Embree <= 3; compiled >= 5x faster than NumPy on the demo.
Writes --out (JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from lightcuts_engine.core import kernels  # noqa: E402
from lightcuts_engine.core.lightcuts import lightcuts_direct  # noqa: E402
from lightcuts_engine.core.pipeline import prepare  # noqa: E402
from lightcuts_engine.core.render import RenderSettings, render  # noqa: E402
from lightcuts_engine.core.surface import camera_points  # noqa: E402

DEFAULT_OUT = os.path.join(HERE, "results", "kernels.json")
RATIO_TARGET = 3.0
DEMO_SPEEDUP_TARGET = 5.0


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def scaling_scene(res, n):
    from lightcuts_engine.core.scenes import bunny_scene

    return bunny_scene(n, res, kinds=("point", "spot"), seed=0), RenderSettings(indirect=False)


def demo_scene(res):
    import bpy  # noqa: F401  (the demo is built in Blender, then exported as a render would)

    from lightcuts_engine import demo, register
    from lightcuts_engine.export.scene import export_scene
    from lightcuts_engine.properties import render_settings

    register()
    scene = demo.build_demo_scene()
    scene.render.resolution_x, scene.render.resolution_y = res
    scene.render.resolution_percentage = 100
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core, _ = export_scene(depsgraph)
    return core, render_settings(scene.lightcuts)


def vpl_stages(scene, settings, tracer, sets, forest):
    """VPL tracing and the clamp-loss estimates on their own: seconds, Embree seconds, rays."""
    from lightcuts_engine.core import vpl
    from lightcuts_engine.core.conversion import direct_light_sets

    out = {}
    if "vpl" not in sets:
        return out

    def timed(name, fn):
        s0, r0, t0 = tracer.seconds, tracer.rays, time.perf_counter()
        value = fn()
        wall = time.perf_counter() - t0
        emb = tracer.seconds - s0
        out[name] = {
            "seconds": wall,
            "embree_seconds": emb,
            "wall_over_embree": wall / max(emb, 1e-12),
            "rays": tracer.rays - r0,
        }
        log(f"  {name}: {wall:.2f} s, Embree {emb:.2f} s, rays {tracer.rays - r0}")
        return value

    direct = direct_light_sets(scene, settings)
    timed(
        "vpl_tracing",
        lambda: vpl.trace_vpls(
            scene,
            direct,
            tracer,
            settings.vpl_count,
            settings.max_bounces,
            settings.vpl_clamp,
            settings.seed,
        ),
    )
    # The old estimate (exact sums at 32 of 256 stratified points), for comparison.
    pts = vpl.frame_points(scene, tracer, settings.seed, 256)
    out["clamp_loss_prepare_value"] = timed(
        "clamp_loss_prepare", lambda: vpl.clamp_loss(pts, sets["vpl"], tracer, settings.seed)
    )
    out["frame_clamp_loss_value"] = timed(
        "frame_clamp_loss",
        lambda: vpl.frame_clamp_loss(
            scene, sets["vpl"], forest, tracer, settings.seed, settings.epsilon, settings.max_cut
        ),
    )
    return out


def measure(name, scene, settings, threads, repeat, do_render=True):
    frame = prepare(scene, settings)
    tracer, forest, sets = frame.tracer(), frame.forest, frame.light_sets
    points = camera_points(scene, tracer)
    max_cut = settings.max_cut if settings.max_cut > 0 else np.iinfo(np.int64).max
    pixels = int(np.prod(scene.crop_size))
    row = {
        "scene": name,
        "pixels": pixels,
        "hits": len(points),
        "lights": {k: len(v) for k, v in sets.items()},
        "epsilon": settings.epsilon,
        "max_cut": settings.max_cut,
        "runs": [],
    }
    t0 = time.perf_counter()
    lightcuts_direct(
        points.take(np.arange(min(64, len(points)))),
        forest,
        tracer,
        settings.epsilon,
        max_cut,
        1,
        kernels="numba",
    )
    row["numba_load_seconds"] = time.perf_counter() - t0  # import + cache hit (or compile)
    ref = None
    for path in ("numpy", "numba"):
        for t in threads:
            # Buffers kept across the repeats, as a render keeps them across its image tiles
            # (pipeline.Frame.cut_pools); the first run pays their page faults.
            pools = {}
            best = None
            for _ in range(repeat):
                s0 = tracer.seconds
                t0 = time.perf_counter()
                rgb, cut, _, st = lightcuts_direct(
                    points, forest, tracer, settings.epsilon, max_cut, t, kernels=path, pools=pools
                )
                wall = time.perf_counter() - t0
                emb = tracer.seconds - s0
                if best is None or wall < best["cut_seconds"]:
                    best = {
                        "path": st["kernels"],
                        "threads": t,
                        "cut_seconds": wall,
                        "embree_seconds": emb,
                        "wall_over_embree": wall / max(emb, 1e-12),
                        "shadow_rays": st["shadow_rays"],
                        "rays_per_pixel": st["shadow_rays"] / pixels,
                        "cut_mean": float(cut.mean()) if len(cut) else 0.0,
                    }
            if ref is None:
                ref = (rgb, cut, st["shadow_rays"])
            scale = np.maximum(np.abs(ref[0]).max(axis=1, keepdims=True), 1e-300)
            best["same_cuts_as_numpy"] = bool(np.array_equal(cut, ref[1]))
            best["same_rays_as_numpy"] = st["shadow_rays"] == ref[2]
            best["max_rel_diff_vs_numpy"] = float((np.abs(rgb - ref[0]) / scale).max())
            row["runs"].append(best)
            log(
                f"[{name}] {best['path']:5s} T={t}: cut {wall:.2f} s "
                f"(best {best['cut_seconds']:.2f}),"
                f" Embree {best['embree_seconds']:.2f} s, wall/Embree "
                f"{best['wall_over_embree']:.2f}, rays/px {best['rays_per_pixel']:.1f}, "
                f"same cuts {best['same_cuts_as_numpy']}, rel {best['max_rel_diff_vs_numpy']:.1e}"
            )
    by = {(r["path"], r["threads"]): r for r in row["runs"]}
    row["cut_speedup"] = {
        str(t): by[("numpy", t)]["cut_seconds"] / by[("numba", t)]["cut_seconds"]
        for t in threads
        if ("numba", t) in by
    }
    row["thread_scaling"] = {
        p: by[(p, threads[0])]["cut_seconds"] / by[(p, threads[-1])]["cut_seconds"]
        for p in ("numpy", "numba")
        if (p, threads[-1]) in by
    }
    # The whole core render per path, 1 thread (includes camera rays, VPLs, trees, passes).
    row["vpl_stages"] = vpl_stages(scene, settings, tracer, sets, forest)
    if not do_render:
        return row
    row["render"] = {}
    for path in ("numpy", "numba"):
        old = kernels.KERNELS
        kernels.KERNELS = path
        try:
            s1 = RenderSettings(**{**settings.__dict__, "threads": 1})
            if path == "numba":
                # Untimed first: it loads (or, after a source change, compiles) every kernel
                # the render uses; the cut-stage warm-up above covers only the cut kernels, and
                # a cold reconstruction kernel once put ~12 s of compiling into this figure.
                t0 = time.perf_counter()
                render(scene, s1)
                row["render_warmup_seconds"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            out = render(scene, s1)
            secs = time.perf_counter() - t0
            row["render"][path] = {
                "seconds": secs,
                "cuts_seconds": out.stats["seconds"].get("cuts"),
                "stages": out.stats["seconds"],
                "kernels": out.stats.get("kernels"),
                "embree_seconds": out.stats["embree_seconds"],
            }
            fc = row["vpl_stages"].get("frame_clamp_loss")
            if fc is not None:
                row["render"][path]["render_with_frame_clamp"] = (
                    secs - out.stats["seconds"].get("clamp_estimate", 0.0) + fc["seconds"]
                )
            log(
                f"[{name}] render {path}: {secs:.2f} s, stages "
                f"{ {k: round(v, 2) for k, v in out.stats['seconds'].items()} }"
            )
        finally:
            kernels.KERNELS = old
    r = row["render"]
    row["render_speedup"] = r["numpy"]["seconds"] / r["numba"]["seconds"]
    log(
        f"[{name}] render 1 thread: numpy {r['numpy']['seconds']:.2f} s, numba "
        f"{r['numba']['seconds']:.2f} s ({row['render_speedup']:.2f}x)"
    )
    if "render_with_frame_clamp" in r["numba"]:
        row["render_speedup_frame_clamp"] = (
            r["numpy"]["render_with_frame_clamp"] / r["numba"]["render_with_frame_clamp"]
        )
        log(
            f"[{name}] with frame_clamp_loss in place of clamp_loss: numpy "
            f"{r['numpy']['render_with_frame_clamp']:.2f} s, numba "
            f"{r['numba']['render_with_frame_clamp']:.2f} s "
            f"({row['render_speedup_frame_clamp']:.2f}x)"
        )
    return row


def _res(text):
    w, h = text.lower().split("x")
    return int(w), int(h)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument(
        "--lights",
        "--scaling-lights",
        type=int,
        nargs="+",
        default=[10_000],
        help="light counts of the scaling scene (10000 100000 1000000)",
    )
    ap.add_argument(
        "--render",
        default="scaling,demo",
        help="scenes that also get the whole-render comparison (or 'none')",
    )
    ap.add_argument("--scaling-res", type=_res, default=(160, 120))
    ap.add_argument("--demo-res", type=_res, default=(320, 240))
    ap.add_argument("--scenes", default="scaling,demo")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    if kernels.compiled() is None:
        log(f"numba not available ({kernels.reason}): nothing to compare")
        return 1
    import numba

    res = {
        "machine": platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "cpus": os.cpu_count(),
        "threads": args.threads,
        "scenes": [],
    }
    names = args.scenes.split(",")
    renders = args.render.split(",")
    if "scaling" in names:
        for n_lights in args.lights:
            sc, st = scaling_scene(args.scaling_res, n_lights)
            row = measure(
                f"scaling {n_lights} lights",
                sc,
                st,
                args.threads,
                args.repeat,
                "scaling" in renders,
            )
            row["resolution"] = list(args.scaling_res)
            res["scenes"].append(row)
    if "demo" in names:
        sc, st = demo_scene(args.demo_res)
        row = measure("demo", sc, st, args.threads, args.repeat, "demo" in renders)
        row["resolution"] = list(args.demo_res)
        res["scenes"].append(row)
    print("| scene | path | threads | cut s | Embree s | wall/Embree | rays/px | same cuts+rays |")
    print("|---|---|---|---|---|---|---|---|")
    for row in res["scenes"]:
        for r in row["runs"]:
            print(
                f"| {row['scene']} {row['resolution'][0]}x{row['resolution'][1]} | {r['path']} "
                f"| {r['threads']} | {r['cut_seconds']:.2f} | {r['embree_seconds']:.2f} | "
                f"{r['wall_over_embree']:.2f} | {r['rays_per_pixel']:.1f} | "
                f"{r['same_cuts_as_numpy'] and r['same_rays_as_numpy']} |"
            )
    print("\n| scene | stage | s | Embree s | wall/Embree | rays |")
    print("|---|---|---|---|---|---|")
    for row in res["scenes"]:
        for stage, v in row["vpl_stages"].items():
            if isinstance(v, dict):
                print(
                    f"| {row['scene']} | {stage} | {v['seconds']:.2f} | "
                    f"{v['embree_seconds']:.2f} | {v['wall_over_embree']:.2f} | {v['rays']} |"
                )
        if row["vpl_stages"]:
            vs = row["vpl_stages"]
            print(
                f"  clamp loss: old exact-at-32-points {vs['clamp_loss_prepare_value']:.4f}, "
                f"frame {vs['frame_clamp_loss_value']:.4f}"
            )
    for row in res["scenes"]:
        rs = (
            f", core render 1 thread {row['render_speedup']:.2f}x"
            if "render_speedup" in row
            else ""
        )
        if "render_speedup_frame_clamp" in row:
            rs += f" ({row['render_speedup_frame_clamp']:.2f}x with frame_clamp_loss)"
        print(
            f"{row['scene']}: cut-stage speed-up numba/numpy {row['cut_speedup']}, "
            f"thread scaling {row['thread_scaling']}{rs}"
        )
        one = [
            r["wall_over_embree"] for r in row["runs"] if r["path"] == "numba" and r["threads"] == 1
        ]
        if one:  # judged at 1 thread: there Embree's timer is wall time of the same rays
            print(
                f"  {'PASS' if one[0] <= RATIO_TARGET else 'FAIL'} cut wall/Embree <= "
                f"{RATIO_TARGET} (numba, 1 thread: {one[0]:.2f})"
            )
        if row["scene"] == "demo" and "render_speedup" in row:
            for key, what in (
                ("render_speedup", "render"),
                ("render_speedup_frame_clamp", "render with frame_clamp_loss"),
            ):
                sp = row.get(key)
                if sp is None:
                    continue
                at = "" if tuple(row["resolution"]) == (640, 480) else ", not 640x480"
                print(
                    f"  {'PASS' if sp >= DEMO_SPEEDUP_TARGET else 'FAIL'} demo {what} >= "
                    f"{DEMO_SPEEDUP_TARGET}x faster ({sp:.2f}x at {row['resolution']}{at})"
                )
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    rc = main()
    if "bpy" in sys.modules:
        # bpy (the demo) with the add-on registered can crash at interpreter exit (seen here:
        # a segfault after the JSON was written); everything is written and flushed by now.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    sys.exit(rc)
