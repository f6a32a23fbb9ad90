"""What soft shadows cost: fixed sample counts (soft_spacing 0, the counts before issue 10) vs
counts from the solid angle (the default, 1 degree), one soft light per scene, Lightcuts at 2%.

    python -m benchmarks.soft_shadows [--resolution 160x120]

Scenes: a floor with two boxes lit by a 15° sun, a 1 m square area light 2.5 m up, a point light
with a 0.3 m radius, and a spot with a 0.2 m radius (direct light only). Prints, per scene and
setting, the lights the soft light became, wall time, shadow rays per pixel, mean and p99 cut,
and the mean error against Exact over the same lights. Writes benchmarks/results/soft_shadows.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import (
    box,
    mesh_scene,
    point,
    quad,
    spot,
    sun,
    top_camera,
    with_area,
)

RESULTS = Path(__file__).resolve().parent / "results"


def scene_of(kind, res):
    parts = [quad((0, 0, 0), 8.0), box((-0.6, 0.2, 0.4), 0.8), box((0.7, -0.4, 0.3), 0.6)]
    lights = {
        "sun_15deg": [sun((0.3, 0.2, -1.0), 3.0)],
        "point_r0.3": [point((0.4, 0.6, 2.5), 20.0)],
        "spot_r0.2": [spot((-0.5, -0.8, 2.5), (0.2, 0.3, -1.0), 40.0, 0.8, 0.1)],
        "area_1m": [],
    }[kind]
    cam = top_camera(height=4.0, half_width=0.6)
    s = mesh_scene(parts, lights, camera=cam, resolution=res)
    if kind == "sun_15deg":
        s.light_angle = np.array([np.radians(15.0)])
    elif kind == "point_r0.3":
        s.light_radius = np.array([0.3])
    elif kind == "spot_r0.2":
        s.light_radius = np.array([0.2])
    else:
        s = with_area(s, size=(1.0, 1.0))
        s.area_position = np.array([[0.3, 0.2, 2.5]])
        s.area_radiance = np.full((1, 3), 20.0)
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="160x120")
    args = ap.parse_args(argv)
    res = tuple(int(v) for v in args.resolution.split("x"))
    rows = []
    print("| scene | counts | lights | time (s) | rays/px | cut mean | cut p99 | err vs Exact |")
    print("|---|---|---|---|---|---|---|---|")
    for kind in ("sun_15deg", "area_1m", "point_r0.3", "spot_r0.2"):
        s = scene_of(kind, res)
        for spacing in (0.0, 1.0):
            kw = dict(indirect=False, soft_spacing=spacing, threads=2)
            t0 = time.perf_counter()
            lc = render(s, RenderSettings(**kw))
            secs = time.perf_counter() - t0
            ex = render(s, RenderSettings(integrator="exact", **kw)).passes["Combined"]
            la, lb = lc.passes["Combined"][..., :3] @ LUMINANCE, ex[..., :3] @ LUMINANCE
            lit = lb > 1e-3 * lb.max()
            err = float((np.abs(la - lb)[lit] / lb[lit]).mean())
            cut = lc.passes["Cut Size"][..., 0]
            row = dict(
                scene=kind,
                soft_spacing=spacing,
                lights=lc.stats["lights"],
                seconds=round(secs, 3),
                rays_per_pixel=lc.stats["shadow_rays"] / cut.size,
                cut_mean=float(cut.mean()),
                cut_p99=float(np.percentile(cut, 99)),
                error_vs_exact=err,
            )
            rows.append(row)
            counts = "fixed (before)" if spacing == 0 else "solid angle, 1°"
            print(
                f"| {kind} | {counts} | {sum(row['lights'].values()):,} | {secs:.2f} | "
                f"{row['rays_per_pixel']:.1f} | {row['cut_mean']:.1f} | {row['cut_p99']:.0f} | "
                f"{100 * err:.2f}% |"
            )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "soft_shadows.json").write_text(
        json.dumps(dict(resolution=res, rows=rows), indent=1)
    )


if __name__ == "__main__":
    main()
