"""Mirrors and glass (core/specular.py) against Cycles in the same bpy: a chrome and a glass
sphere on a floor under one of the bpy wheel's HDRIs, plus a sun. Cycles traces glossy and
transmission bounces but no diffuse ones and no caustics -- what the specular paths model."""

import math
import os

import bpy
import pytest

from lightcuts_engine import scenes
from lightcuts_engine.scenes import render_run

from .test_object_visibility import _difference

pytestmark = pytest.mark.cycles

HDRI = os.path.join(bpy.utils.system_resource("DATAFILES"), "studiolights", "world", "forest.exr")


def _sphere(name, material, location):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.8, location=location)
    obj = bpy.context.active_object
    obj.name = name
    bpy.ops.object.shade_smooth()
    obj.data.materials.append(material)
    return obj


def _scene(make_material):
    scene = scenes.empty_scene()
    material = make_material()
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.lightcuts.indirect = False  # no diffuse bounces (Cycles: diffuse_bounces 0)
    scene.lightcuts.world_lights = 4096
    tree = scene.world.node_tree
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(HDRI)
    tree.links.new(env.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    scenes.add_plane(size=12.0, material=scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)))
    # Something for the sphere to reflect / refract besides the sky.
    scenes.add_cube(
        material=scenes.diffuse_material("Box", (0.2, 0.5, 0.8)), location=(-1.6, 1.2, 0.5)
    )
    ball = _sphere("Ball", material, (0.3, 0.0, 0.8))
    scenes.add_camera(location=(0, -5, 2.2), rotation=(math.radians(72), 0, 0))
    scenes.add_light("SUN", energy=2.0, rotation=(math.radians(40), 0, math.radians(30)))
    return scene, ball


def _cycles(scene, path):
    scenes.configure_cycles_direct(scene, samples=64)
    c = scene.cycles
    c.max_bounces, c.diffuse_bounces, c.glossy_bounces = 8, 0, 4
    c.transmission_bounces, c.transparent_max_bounces = 8, 8
    c.caustics_reflective = c.caustics_refractive = False
    scenes.render_exr(scene, path, engine="CYCLES")
    scene.render.engine = "LIGHTCUTS"
    return scenes.read_exr(path)["Combined"]


MATERIALS = {
    "chrome": lambda: scenes.principled_material(
        "Chrome", **{"Base Color": (0.9, 0.9, 0.9, 1.0), "Metallic": 1.0, "Roughness": 0.0}
    ),
    "gold": lambda: scenes.principled_material(
        "Gold", **{"Base Color": (1.0, 0.76, 0.33, 1.0), "Metallic": 1.0, "Roughness": 0.02}
    ),
    "glass": lambda: scenes.single_node_material(
        "Glass", "ShaderNodeBsdfGlass", "BSDF", Roughness=0.0, IOR=1.45
    ),
}


@pytest.mark.parametrize("kind", sorted(MATERIALS))
def test_sharp_specular_matches_cycles(addon, tmp_path, kind):
    scene, ball = _scene(MATERIALS[kind])
    images, run = render_run(scene, tmp_path / "lc.exr")
    ours = images["Combined"]
    ref = _cycles(scene, tmp_path / "cy.exr")
    diff = _difference(ours, ref)
    # What the renderer gave before sharp paths: the sphere as a lobe lit by the lights only.
    ball.data.materials[0] = scenes.principled_material("Lobe", Roughness=0.3, Metallic=1.0)
    dull = render_run(scene, tmp_path / "dull.exr")[0]["Combined"]
    without = _difference(dull, ref)
    print(f"specular {kind}: {100 * diff:.2f}% vs Cycles (as a rough lobe: {100 * without:.2f}%)")
    assert run.stats["nonfinite_values"] == 0
    assert diff <= 0.03 and without >= 3 * diff
