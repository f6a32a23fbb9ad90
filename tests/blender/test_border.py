"""Border render: the exported crop is exactly the region Blender renders (its own rounding).

Blender decides the region itself (it hands the engine a result of that size and places it in the
full frame at its own offset); the exporter must compute the same rectangle or the engine refuses
to render. The reference here is Blender: a probe engine records the result size Blender gives it
and writes each pixel's own coordinates (as the exporter computed them) into the image, so an
uncropped border render shows where Blender put them.
"""

from __future__ import annotations

import random

import bpy
import numpy as np
import pytest

from lightcuts_engine import scenes
from lightcuts_engine.export.camera import CameraError, crop_region, render_size

_seen = {}


class _Probe(bpy.types.RenderEngine):
    bl_idname = "LIGHTCUTS_BORDER_PROBE"
    bl_label = "Border probe"

    def render(self, depsgraph):
        r = depsgraph.scene.render
        result = self.begin_result(0, 0, self.resolution_x, self.resolution_y)
        rw, rh = result.resolution_x, result.resolution_y
        _seen["region"] = (rw, rh)
        try:
            x0, y0, x1, y1 = crop_region(r, *render_size(r))
        except CameraError:
            x0 = y0 = x1 = y1 = 0
        _seen["crop"] = (x0, y0, x1, y1)
        if (x1 - x0, y1 - y0) == (rw, rh):
            # Pixel (x, y) of the frame (y from the bottom) holds (x + 1, y + 1, 1, 1).
            y, x = np.mgrid[y0:y1, x0:x1]
            rect = np.stack([x + 1, y + 1, np.ones_like(x), np.ones_like(x)], -1)
            result.layers[0].passes["Combined"].rect.foreach_set(
                rect.reshape(-1).astype(np.float32)
            )
        self.end_result(result)


@pytest.fixture
def probe(empty_scene):
    bpy.utils.register_class(_Probe)
    scenes.add_camera()
    empty_scene.render.engine = _Probe.bl_idname
    yield empty_scene
    bpy.utils.unregister_class(_Probe)


def _border(scene, res, pct, rect, crop):
    r = scene.render
    r.resolution_x, r.resolution_y = res
    r.resolution_percentage = pct
    r.use_border, r.use_crop_to_border = True, crop
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = rect


def _cases(count, seed=7):
    rnd = random.Random(seed)
    out = [
        ((160, 120), 100, (0.25, 0.7, 0.0, 1.0), True),  # the reported case (72 vs 71)
        ((160, 120), 100, (0.25, 0.7, 0.0, 1.0), False),
    ]
    for _ in range(count):
        res = (
            rnd.choice([160, 1920, 37, 641, 3, 1000, 333]),
            rnd.choice([120, 1080, 53, 7, 480, 999]),
        )
        pct = rnd.choice([100, 50, 33, 17, 1, 150, 73, 10])
        # Hand-dragged values (arbitrary floats) and "nice" decimals, which are not exact in
        # float32 (0.1, 0.3, 0.7, ...): those are where float64 and float32 products differ.
        pick = (lambda: rnd.random()) if rnd.random() < 0.5 else (lambda: rnd.randint(0, 20) / 20)
        a, b = sorted((pick(), pick()))
        c, d = sorted((pick(), pick()))
        out.append((res, pct, (a, b, c, d), rnd.random() < 0.5))
    return out


def test_crop_is_the_region_blender_renders(probe):
    """600 borders x resolutions x percentages, crop on and off: the exporter's crop has the size
    Blender hands the engine, and empty regions are refused as Blender refuses them."""
    sizes_differ = 0
    for res, pct, rect, crop in _cases(600):
        _border(probe, res, pct, rect, crop)
        _seen.clear()
        try:
            bpy.ops.render.render()
        except RuntimeError as e:  # Blender refuses an empty region itself
            assert "too small" in str(e)
        w, h = render_size(probe.render)
        try:
            x0, y0, x1, y1 = crop_region(probe.render, w, h)
        except CameraError:
            # Blender did not call the engine at all ("Image too small").
            assert "region" not in _seen, (res, pct, rect, _seen)
            continue
        assert _seen.get("region") == (x1 - x0, y1 - y0), (res, pct, rect, crop, _seen)
        f64 = (int(rect[1] * w) - int(rect[0] * w), int(rect[3] * h) - int(rect[2] * h))
        sizes_differ += f64 != (x1 - x0, y1 - y0)
    # The sweep exercises the rounding that float64 gets wrong (else it proves nothing).
    assert sizes_differ >= 5


def test_crop_sits_where_blender_puts_it(probe, tmp_path):
    """Uncropped border renders: every pixel Blender placed in the full frame holds its own
    coordinates, and nothing outside the exported crop was written."""
    for k, (res, pct, rect, _) in enumerate(_cases(24, seed=11)):
        _border(probe, res, pct, rect, False)
        w, h = render_size(probe.render)
        if w * h > 400_000:
            continue
        try:
            x0, y0, x1, y1 = crop_region(probe.render, w, h)
        except CameraError:
            continue
        img = scenes.render_exr(probe, tmp_path / f"b{k}.exr", engine=_Probe.bl_idname)["Combined"][
            ::-1
        ]  # rows bottom-up
        assert img.shape[:2] == (h, w)
        y, x = np.mgrid[0:h, 0:w]
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        np.testing.assert_array_equal(img[..., 0][inside], x[inside] + 1, err_msg=str(rect))
        np.testing.assert_array_equal(img[..., 1][inside], y[inside] + 1, err_msg=str(rect))
        assert not img[..., 3][~inside].any(), (res, pct, rect)


@pytest.mark.parametrize("crop", [True, False])
def test_reported_border_renders(empty_scene, tmp_path, crop):
    """Issue #9.7: border 0.25..0.7 on 160x120 rendered 'internal error, render region 72x72 is
    not the exported crop (71, 72)'; now it renders, the same pixels as the full frame."""
    scene = empty_scene
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.lightcuts.indirect = False
    scenes.add_plane(material=scenes.diffuse_material())
    scenes.add_light("POINT", energy=500)
    scenes.add_camera()
    full = scenes.render_exr(scene, tmp_path / "full.exr")["Combined"]
    r = scene.render
    r.use_border, r.use_crop_to_border = True, crop
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.25, 0.7, 0.2, 0.8
    img = scenes.render_exr(scene, tmp_path / "border.exr")["Combined"]
    # Blender's region: x 40..112 (0.7f * 160 = 112.0f), y 24..96 (0.8f * 120 = 96.0f).
    rows, cols = slice(120 - 96, 120 - 24), slice(40, 112)
    if crop:
        assert img.shape[:2] == (72, 72)
        np.testing.assert_array_equal(img, full[rows, cols])
    else:
        np.testing.assert_array_equal(img[rows, cols], full[rows, cols])
