"""The Cornell box (../shared/data/cornell_box) with global illumination: Lightcuts vs Cycles.

    .venv/blender-5.3/bin/python -m benchmarks.cornell_box [--quick]

1. Time per stage of a Lightcuts render at 640x480 with 100k VPLs, 2 bounces (conversion, VPL
   tracing, tree build, cuts).
2. Side by side at 320x240: Lightcuts | Cycles (same bounce count) | |difference| / Cycles,
   written to docs/cornell_box.png.
3. How the VPL clamp moves the result: image mean and mean relative difference (4x4 bins) vs a
   converged Cycles image, and the energy the clamp removes, for several clamp values.
Prints a table and writes benchmarks/results/cornell_box.json. Needs the bpy module.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.plotting import text, tonemap, write_png  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def build(bpy, scenes, w, h, vpls, bounces, clamp=0.02):
    scene = scenes.cornell_scene(vpls=vpls)
    scene.render.resolution_x, scene.render.resolution_y = w, h
    lc = scene.lightcuts
    lc.vpl_count, lc.max_bounces, lc.indirect, lc.vpl_clamp = vpls, bounces, True, clamp
    return scene


def cycles(scenes, scene, path, samples, bounces):
    scenes.configure_cycles_direct(scene, samples=samples)
    scene.cycles.max_bounces = scene.cycles.diffuse_bounces = bounces
    t0 = time.perf_counter()
    img = scenes.render_exr(scene, path, engine="CYCLES")["Combined"]
    return img, time.perf_counter() - t0


def lightcuts(scenes, scene, path):
    t0 = time.perf_counter()
    images, run = scenes.render_run(scene, path)
    return images["Combined"], time.perf_counter() - t0, run.stats


def main(argv=None):
    ap = argparse.ArgumentParser(description="Cornell box: Lightcuts vs Cycles")
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    ap.add_argument("--bounces", type=int, default=2)
    args = ap.parse_args(argv)
    import bpy

    import lightcuts_engine
    from lightcuts_engine import scenes
    from lightcuts_engine.core.conversion import LUMINANCE
    from lightcuts_engine.scenes import CORNELL, compare

    if not CORNELL.exists():
        sys.exit(f"cornell_box: {CORNELL} not found (shared/data must sit beside the repo)")
    lightcuts_engine.register()
    tmp = Path(tempfile.mkdtemp())
    out = {"bounces": args.bounces}
    try:
        # 1. stage times at 640x480, 100k VPLs
        w, h, n_vpl = (160, 120, 20000) if args.quick else (640, 480, 100_000)
        scene = build(bpy, scenes, w, h, n_vpl, args.bounces)
        _, wall, st = lightcuts(scenes, scene, tmp / "timing.exr")
        sec = st["seconds"]
        out["timing"] = dict(
            resolution=f"{w}x{h}",
            vpls=st.get("vpls"),
            wall_seconds=wall,
            stages=sec,
            cut_mean=st.get("cut_mean"),
            cut_p99=st.get("cut_p99"),
            lights=st["lights"],
            shadow_rays_per_pixel=st["shadow_rays_per_pixel"],
            clamp_energy_removed=st.get("vpl_clamp_energy_removed"),
        )
        print(
            f"Lightcuts {w}x{h}, {st.get('vpls')} VPLs, {args.bounces} bounces: "
            f"{wall:.1f} s wall; " + ", ".join(f"{k} {v:.2f} s" for k, v in sec.items())
        )
        print(
            f"  mean cut {st.get('cut_mean'):.0f} (p99 {st.get('cut_p99'):.0f}), "
            f"{st['shadow_rays_per_pixel']:.0f} shadow rays/pixel, lights {st['lights']}"
        )

        # 2. side by side
        w, h, spp = (80, 60, 256) if args.quick else (320, 240, 1024)
        scene = build(bpy, scenes, w, h, n_vpl, args.bounces)
        ours, t_ours, _ = lightcuts(scenes, scene, tmp / "lc.exr")
        ref, t_ref = cycles(scenes, scene, tmp / "cy.exr", spp, args.bounces)
        per_pixel, on_bins = compare(ours, ref, k=4)
        lum_o, lum_r = ours[..., :3] @ LUMINANCE, ref[..., :3] @ LUMINANCE
        rel = np.abs(lum_o - lum_r) / np.maximum(lum_r, 1e-3 * lum_r.max())
        heat = (np.clip(rel / 0.25, 0, 1)[..., None] * np.array([255, 255, 255])).astype(np.uint8)
        strip = np.concatenate([tonemap(ours[..., :3]), tonemap(ref[..., :3]), heat], axis=1)
        for k, label in enumerate(("LIGHTCUTS", "CYCLES", "DIFF 0-25%")):
            text(strip, k * w + 4, 4, label, (255, 255, 0), scale=1 if args.quick else 2)
        docs = ROOT / "docs"
        docs.mkdir(exist_ok=True)
        png = docs / ("cornell_box_quick.png" if args.quick else "cornell_box.png")
        write_png(png, strip)
        out["side_by_side"] = dict(
            resolution=f"{w}x{h}",
            cycles_samples=spp,
            lightcuts_seconds=t_ours,
            cycles_seconds=t_ref,
            image_mean=float(ours[..., :3].mean()),
            cycles_image_mean=float(ref[..., :3].mean()),
            mean_rel_diff_per_pixel=per_pixel,
            mean_rel_diff_4x4=on_bins,
            png=str(png.relative_to(ROOT)),
        )
        print(
            f"side by side {w}x{h}: image mean {ours[..., :3].mean():.4f} vs Cycles "
            f"{ref[..., :3].mean():.4f} "
            f"({100 * (ours[..., :3].mean() / ref[..., :3].mean() - 1):+.1f}%); "
            f"mean relative difference {100 * per_pixel:.1f}% per pixel, {100 * on_bins:.1f}% "
            f"on 4x4 bins; Lightcuts {t_ours:.1f} s, Cycles ({spp} spp) {t_ref:.1f} s -> {png}"
        )

        # 3. the clamp
        w = h = 32 if args.quick else 48
        spp = 1024 if args.quick else 4096
        scene = build(bpy, scenes, w, h, 30000, args.bounces)
        ref, _ = cycles(scenes, scene, tmp / "cy_small.exr", spp, args.bounces)
        rows = []
        print("| VPL clamp | image mean vs Cycles | mean rel. diff (4x4 bins) | energy removed |")
        print("|---|---|---|---|")
        for clamp in (0.0, 0.005, 0.02, 0.05, 0.1):
            scene.lightcuts.vpl_clamp = clamp
            ours, _, st = lightcuts(scenes, scene, tmp / f"clamp_{clamp}.exr")
            _, on_bins = compare(ours, ref, k=4)
            d = float(ours[..., :3].mean() / ref[..., :3].mean() - 1)
            removed = st.get("vpl_clamp_energy_removed", 0.0)
            rows.append(
                dict(
                    clamp=clamp,
                    image_mean_diff=d,
                    mean_rel_diff_4x4=on_bins,
                    energy_removed=removed,
                )
            )
            print(f"| {clamp:g} | {100 * d:+.1f}% | {100 * on_bins:.1f}% | {100 * removed:.2f}% |")
        out["clamp"] = dict(resolution=f"{w}x{h}", cycles_samples=spp, rows=rows)
    finally:
        lightcuts_engine.unregister()
    RESULTS.mkdir(parents=True, exist_ok=True)
    name = "cornell_box_quick.json" if args.quick else "cornell_box.json"
    (RESULTS / name).write_text(json.dumps(out, indent=2))
    print(f"wrote {RESULTS / name}")


if __name__ == "__main__":
    main()
