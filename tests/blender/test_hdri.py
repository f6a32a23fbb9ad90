"""Real HDRIs render (issue #9.6): the 8 studio-light EXRs inside the bpy wheel all hold a few
slightly negative pixels; with some seeds those reached the light tree as negative intensities and
the render failed. Each is rendered here with several seeds (tiny image, few world lights, direct
light only, so it stays fast)."""

from __future__ import annotations

import os

import bpy
import numpy as np
import pytest

from lightcuts_engine import scenes
from lightcuts_engine.scenes import render_run

HDRI_DIR = os.path.join(bpy.utils.system_resource("DATAFILES"), "studiolights", "world")
HDRIS = (
    sorted(f for f in os.listdir(HDRI_DIR) if f.endswith(".exr")) if os.path.isdir(HDRI_DIR) else []
)


def test_the_wheel_ships_the_eight_hdris():
    assert len(HDRIS) == 8, HDRIS


@pytest.mark.parametrize("name", HDRIS)
def test_real_hdri_renders_with_every_seed(empty_scene, tmp_path, name):
    scene = empty_scene
    scene.render.resolution_x, scene.render.resolution_y = 12, 9
    scene.lightcuts.indirect = False
    scene.lightcuts.world_lights = 64
    scenes.add_plane(material=scenes.diffuse_material())
    scenes.add_cube(material=scenes.diffuse_material("Box", (0.3, 0.5, 0.7)), location=(0, 0, 0.5))
    scenes.add_camera()
    tree = scene.world.node_tree
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(os.path.join(HDRI_DIR, name))
    tree.links.new(env.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    px = np.empty(len(env.image.pixels), np.float32)
    env.image.pixels.foreach_get(px)
    rgb = px.reshape(-1, env.image.channels)[:, :3]
    negative = int((rgb < 0).sum())  # the wheels of 4.2 and 5.3 ship different files
    for seed in range(4):
        scene.lightcuts.seed = seed
        images, run = render_run(scene, tmp_path / f"{seed}.exr")
        img, stats = images["Combined"], run.stats
        # The render ran to the end (a failure in the core left no stats and an empty image).
        assert stats is not None, (name, seed)
        assert np.isfinite(img).all(), (name, seed)
        assert img[..., :3].min() >= 0, (name, seed)
        assert img[..., :3].mean() > 0, (name, seed)
        # The sanitising is not silent: one warning names the image and counts what it zeroed.
        hits = [w for w in stats["warnings"] if f"image '{name}'" in w]
        if negative:
            assert len(hits) == 1 and f"{negative} negative" in hits[0], stats["warnings"]
        else:
            assert not hits, stats["warnings"]


def test_nan_and_inf_pixels_are_zeroed_and_counted(empty_scene, tmp_path):
    import OpenEXR

    img = np.full((16, 32, 3), 0.5, np.float32)
    img[3, 4, 0] = np.nan
    img[5, 6, 1] = np.inf
    img[7, 8, 2] = -np.inf
    img[9, 10] = -0.25
    path = tmp_path / "damaged.exr"
    OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"RGB": img}
    ).write(str(path))
    scene = empty_scene
    scene.render.resolution_x, scene.render.resolution_y = 12, 9
    scene.lightcuts.indirect = False
    scene.lightcuts.world_lights = 512
    scenes.add_plane(material=scenes.diffuse_material())
    scenes.add_camera(rotation=(1.2, 0, 0))  # the horizon in view: floor and sky
    tree = scene.world.node_tree
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(str(path))
    tree.links.new(env.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    images, run = render_run(scene, tmp_path / "out.exr")
    out = images["Combined"]
    assert np.isfinite(out).all() and out[..., :3].min() >= 0
    warn = [w for w in run.stats["warnings"] if "damaged.exr" in w]
    assert warn == [
        f"world '{scene.world.name}': image 'damaged.exr': 3 negative, 1 NaN, "
        f"2 infinite of {img.size} channel values set to 0"
    ], warn
