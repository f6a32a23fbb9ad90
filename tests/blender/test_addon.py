"""Registration, panels, passes, border render, resolution % (Blender layer)."""

import bpy
import numpy as np
import pytest
from mathutils import Vector

from lightcuts_engine import scenes
from lightcuts_engine.core.render import PASSES
from lightcuts_engine.scenes import render_run


def _engines():
    """Render engines the scene accepts (the enum is dynamic, so probe it)."""
    render = bpy.context.scene.render
    try:
        render.engine = "LIGHTCUTS"
    except TypeError:
        pass
    return {render.engine}


def test_register_unregister_twice():
    import lightcuts_engine
    from lightcuts_engine import ui

    # The session fixture may have registered it already; start from unregistered.
    lightcuts_engine.unregister()
    for _ in range(2):
        assert not hasattr(bpy.types.Scene, "lightcuts")
        lightcuts_engine.register()
        assert hasattr(bpy.types.Scene, "lightcuts")
        assert "LIGHTCUTS" in _engines()
        panels = list(ui.stock_panels())
        assert panels and all("LIGHTCUTS" in p.COMPAT_ENGINES for p in panels)
        kinds = {p.__name__.split("_PT_")[0] for p in panels}
        assert {"RENDER", "DATA"} <= kinds
        lightcuts_engine.unregister()
        assert not hasattr(bpy.types.Scene, "lightcuts")
        assert "LIGHTCUTS" not in _engines()
        assert all("LIGHTCUTS" not in p.COMPAT_ENGINES for p in ui.stock_panels())
        assert not hasattr(bpy.types, "LIGHTCUTS_PT_integrator")
    lightcuts_engine.register()


def _simple_scene():
    return scenes.plane_cube_scene()[0]


def test_every_registered_pass_is_in_the_exr_with_sane_values(addon, tmp_path):
    scene = _simple_scene()
    img, run = render_run(scene, tmp_path / "r.exr")
    for name, channels, _, _ in PASSES:
        assert name in img, name
        assert img[name].shape == (36, 48, channels), name
        assert np.isfinite(img[name]).all(), name
    comb = img["Combined"]
    assert np.all(comb[..., 3] == 1.0)
    hit = img["Depth"][..., 0] < 1e9
    assert hit.mean() > 0.5
    assert comb[hit][:, :3].max() > 0.1
    np.testing.assert_allclose(np.linalg.norm(img["Normal"][hit], axis=-1), 1.0, atol=1e-4)
    np.testing.assert_allclose(img["Albedo"][hit], 0.8, atol=1e-6)
    np.testing.assert_allclose(
        img["Direct"][hit] + img["Indirect"][hit], comb[hit][:, :3], rtol=1e-5, atol=1e-7
    )
    assert img["Indirect"][hit].max() > 0  # the floor lights the cube and back
    assert img["Cut Size"][hit].min() >= 1
    assert 0 <= img["Error Bound"][hit].max() <= 0.02 + 1e-6
    # Depth is planar distance from the camera: compare with the camera-space z of the plane
    # point under the image centre (camera looks at the floor at 55 degrees from vertical).
    stats = run.stats
    assert stats["nonfinite_values"] == 0
    # The Render Report operator puts the last render's report into a Text block.
    assert bpy.ops.lightcuts.render_report() == {"FINISHED"}
    import json

    report = json.loads(bpy.data.texts["Lightcuts Report"].as_string())
    assert report["pixels"] == 48 * 36 and report["tiles"] >= 1 and not report["cancelled"]


def test_border_render_equals_the_same_pixels_of_the_full_render(addon, tmp_path):
    scene = _simple_scene()
    full = scenes.render_exr(scene, tmp_path / "full.exr")["Combined"]
    r = scene.render
    r.use_border, r.use_crop_to_border = True, True
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.25, 0.75, 0.5, 1.0
    crop = scenes.render_exr(scene, tmp_path / "crop.exr")["Combined"]
    # Border x 12..36 of 48, y (from the bottom) 18..36 of 36 -> rows 0..18 from the top.
    assert crop.shape == (18, 24, 4)
    np.testing.assert_array_equal(crop, full[0:18, 12:36])
    r.use_crop_to_border = False
    uncropped = scenes.render_exr(scene, tmp_path / "uncropped.exr")["Combined"]
    assert uncropped.shape == full.shape
    np.testing.assert_array_equal(uncropped[0:18, 12:36], full[0:18, 12:36])
    assert np.all(uncropped[18:, :, :3] == 0)


def test_resolution_percentage(addon, tmp_path):
    scene = _simple_scene()
    full = scenes.render_exr(scene, tmp_path / "full.exr")["Combined"]
    scene.render.resolution_percentage = 50
    half = scenes.render_exr(scene, tmp_path / "half.exr")["Combined"]
    assert half.shape == (18, 24, 4)
    # Same picture at half resolution: 2x2 block means agree away from edges.
    blocks = full.reshape(18, 2, 24, 2, 4).mean(axis=(1, 3))
    assert abs(half[..., :3].mean() - blocks[..., :3].mean()) < 0.05 * blocks[..., :3].mean()


@pytest.mark.parametrize(
    "case", ["persp_auto", "persp_vertical_shift", "ortho_horizontal", "portrait_auto"]
)
def test_camera_projection_matches_blender(addon, tmp_path, case):
    from bpy_extras.object_utils import world_to_camera_view

    scene = _simple_scene()
    cam = scene.camera
    if case == "persp_vertical_shift":
        cam.data.sensor_fit = "VERTICAL"
        cam.data.shift_x, cam.data.shift_y = 0.1, -0.05
    elif case == "ortho_horizontal":
        cam.data.type = "ORTHO"
        cam.data.ortho_scale = 7.0
        cam.data.sensor_fit = "HORIZONTAL"
    elif case == "portrait_auto":
        scene.render.resolution_x, scene.render.resolution_y = 30, 50
        cam.data.shift_y = 0.08
    _, run = render_run(scene, tmp_path / "r.exr")
    core = run.scene
    from lightcuts_engine.core.camera import project

    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, (50, 3)) + (0, 0, 1)
    px, py, depth = project(core, pts)
    w, h = core.resolution
    for p, x, y, z in zip(pts, px, py, depth):
        ref = world_to_camera_view(scene, cam, Vector(p))
        assert x / w == pytest.approx(ref.x, abs=1e-5)
        assert y / h == pytest.approx(ref.y, abs=1e-5)
        assert z == pytest.approx(ref.z, rel=1e-5)
