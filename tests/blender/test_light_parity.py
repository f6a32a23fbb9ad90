"""Every Blender light type through lightcuts vs Cycles in the same bpy (issue 4): area lights of
each shape, an emissive mesh, a constant world and an HDRI world, direct light only, Exact and
Lightcuts at 2%. (The Cornell box with full global illumination: test_cornell_gi.py.)"""

import math

import bpy
import OpenEXR
import pytest

from lightcuts_engine import scenes
from lightcuts_engine.core.scenes import sky_image
from lightcuts_engine.scenes import compare

pytestmark = pytest.mark.cycles


def _stage(floor_size=12.0):
    scene = scenes.empty_scene()
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    floor = scenes.diffuse_material("Floor", (0.8, 0.8, 0.8))
    box = scenes.diffuse_material("Box", (0.3, 0.5, 0.7))
    scenes.add_plane(size=floor_size, material=floor)
    scenes.add_cube(material=box, location=(0.4, 0.3, 0.5), rotation=(0, 0, 0.5))
    scenes.add_camera(location=(0, -5, 4), rotation=(math.radians(50), 0, 0))
    return scene


def _run(scene, tmp_path, samples=256, bounces=0, integrator="LIGHTCUTS"):
    scene.lightcuts.integrator = integrator
    scene.lightcuts.indirect = bounces > 0
    scene.lightcuts.max_bounces = max(bounces, 1)
    ours = scenes.render_exr(scene, tmp_path / f"lc_{integrator}.exr")["Combined"]
    if not (tmp_path / "cycles.exr").exists():
        scenes.configure_cycles_direct(scene, samples=samples)
        scene.cycles.max_bounces = bounces
        scene.cycles.diffuse_bounces = bounces
        scenes.render_exr(scene, tmp_path / "cycles.exr", engine="CYCLES")
    ref = scenes.read_exr(tmp_path / "cycles.exr")["Combined"]
    return ours, ref


def _area(shape):
    def build():
        extra = dict(shape=shape, size=1.2)
        if shape in ("RECTANGLE", "ELLIPSE"):
            extra["size_y"] = 0.6
        scenes.add_light(
            "AREA",
            energy=300.0,
            location=(-0.8, -1.0, 2.2),
            rotation=(math.radians(20), math.radians(-15), 0),
            **extra,
        )

    return build


def _emissive():
    mat = scenes.emission_material("Glow", (1.0, 0.8, 0.5), 12.0)
    # A 1 x 0.5 m panel tilted over the box, in view of the camera.
    scenes.add_plane(
        "Panel",
        size=1.0,
        material=mat,
        location=(-0.6, 0.2, 1.8),
        rotation=(math.radians(150), 0, 0),
        scale=(1.0, 0.5, 1.0),
    )


def _world_constant():
    bg = bpy.context.scene.world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.6, 0.7, 0.9, 1.0)
    bg.inputs["Strength"].default_value = 1.5


def write_hdri(path, w=128, h=64):
    """An equirectangular sky with a bright warm blob 40 degrees up towards -X +Y (asymmetric,
    so a wrong orientation cannot pass), written as an EXR."""
    img = sky_image(w, h)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGB": img}).write(str(path))
    return path


def _world_hdri(path):
    def build():
        world = bpy.context.scene.world
        tree = world.node_tree
        env = tree.nodes.new("ShaderNodeTexEnvironment")
        env.image = bpy.data.images.load(str(path))
        tree.links.new(env.outputs["Color"], tree.nodes["Background"].inputs["Color"])

    return build


CASES = [
    "area_square",
    "area_rectangle",
    "area_disk",
    "area_ellipse",
    "emissive_mesh",
    "world_constant",
    "world_hdri",
]


@pytest.mark.parametrize("case", CASES)
def test_direct_light_matches_cycles(addon, tmp_path, case):
    scene = _stage()
    if case.startswith("area_"):
        _area(case[5:].upper())()
    elif case == "emissive_mesh":
        _emissive()
    elif case == "world_constant":
        _world_constant()
    else:
        _world_hdri(write_hdri(tmp_path / "sky.exr"))()
    figures = {}
    for integrator in ("EXACT", "LIGHTCUTS"):
        ours, ref = _run(scene, tmp_path, integrator=integrator)
        figures[integrator] = compare(ours, ref)
    print(
        f"parity {case}: "
        + ", ".join(
            f"{k.lower()} {100 * v[0]:.2f}% per pixel / {100 * v[1]:.2f}% on 2x2 bins"
            for k, v in figures.items()
        )
    )
    for per_pixel, on_bins in figures.values():
        assert on_bins <= 0.03
