"""Glossy parity: this renderer's Phong lobe vs Cycles' GGX (Principled BSDF), direct light.

    .venv/blender-4.2/bin/python -m benchmarks.glossy_parity [--res 96x72] [--samples 64]

A smooth sphere on a grey floor, lit by a point light and a sun, seen by the camera so the
highlights are in view; Principled BSDF with base colour (0.8, 0.6, 0.3), roughness 0.2 / 0.5 /
0.8, metallic 0 and 1. Both renderers see the same scene in the same bpy (Cycles: direct light
only, pixel-centre filter). Per case: mean |difference| of luminance on 4x4 bins over the sphere's
bins, relative to the mean luminance there, and the ratio of the sphere's total luminance
(ours / Cycles). Writes --out (JSON). The gap is the reduced material model (README: Phong
instead of GGX, because the cut needs a closed-form bound over a box of light directions).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

DEFAULT_OUT = os.path.join(HERE, "results", "glossy_parity.json")


def _bins(img, k=4):
    h, w = img.shape[:2]
    return img[: h - h % k, : w - w % k].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", default="96x72")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.res.lower().split("x"))

    import bpy

    import lightcuts_engine
    from lightcuts_engine import scenes

    lightcuts_engine.register()
    tmp = Path(tempfile.mkdtemp())
    rows = []
    for metallic in (0.0, 1.0):
        for rough in (0.2, 0.5, 0.8):
            scene = scenes.empty_scene()
            scene.render.resolution_x, scene.render.resolution_y = w, h
            scene.lightcuts.indirect = False
            scenes.add_plane(size=12.0, material=scenes.diffuse_material("Floor", (0.5,) * 3))
            mat = scenes.principled_material(
                "Ball",
                **{"Base Color": (0.8, 0.6, 0.3, 1.0), "Roughness": rough, "Metallic": metallic},
            )
            bpy.ops.mesh.primitive_uv_sphere_add(
                segments=64, ring_count=32, radius=1.0, location=(0, 0, 1.0)
            )
            ball = bpy.context.active_object
            bpy.ops.object.shade_smooth()
            ball.data.materials.append(mat)
            scenes.add_camera(location=(0, -5, 2.5), rotation=(math.radians(72), 0, 0))
            scenes.add_light("POINT", energy=600.0, location=(2.0, -2.5, 3.5))
            scenes.add_light("SUN", energy=2.0, rotation=(math.radians(50), 0, math.radians(-40)))
            ours = scenes.render_exr(scene, tmp / "lc.exr")
            scenes.configure_cycles_direct(scene, samples=args.samples)
            ref = scenes.render_exr(scene, tmp / "cy.exr", engine="CYCLES")["Combined"]
            ball_px = np.zeros((h, w), bool)
            depth = ours["Depth"][..., 0]
            # the sphere: nearer than the floor behind it (the floor is >= 5 m away there)
            ball_px = depth < 5.2
            a = _bins(ours["Combined"][..., :3].mean(axis=-1, keepdims=True))[..., 0]
            b = _bins(ref[..., :3].mean(axis=-1, keepdims=True))[..., 0]
            m = _bins(ball_px[..., None].astype(float))[..., 0] > 0.99
            diff = float(np.abs(a[m] - b[m]).mean() / max(1e-9, b[m].mean()))
            ratio = float(a[m].sum() / max(1e-9, b[m].sum()))
            row = {
                "metallic": metallic,
                "roughness": rough,
                "bins": int(m.sum()),
                "mean_abs_diff": diff,
                "energy_ratio": ratio,
            }
            rows.append(row)
            print(
                f"metallic {metallic:.0f} roughness {rough}: mean |diff| {100 * diff:5.1f}% "
                f"of the sphere's level, total ours/Cycles {ratio:.3f} ({m.sum()} bins)",
                flush=True,
            )
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(
            {
                "blender": bpy.app.version_string,
                "res": [w, h],
                "cycles_samples": args.samples,
                "rows": rows,
            },
            f,
            indent=2,
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
