"""The built-in demo scene, built from nothing with bpy.data and bmesh (no files, no operators),
so it is identical on every machine and Blender version."""

from __future__ import annotations

import math

import bmesh
import bpy

from . import scenes


def _material(name, color, roughness=0.5, metallic=0.0, specular=0.5):
    mat = scenes.principled_material(
        name,
        **{
            "Base Color": (*color, 1.0),
            "Roughness": roughness,
            "Metallic": metallic,
            "Specular IOR Level": specular,
        },
    )
    mat.diffuse_color = (*color, 1.0)  # the viewport's solid colour
    return mat


def build_demo_scene(ring_lights: int = 1000):
    """Replace the current file with the demo: a floor and wall, Suzanne (subdivided), a glossy
    sphere and a box, lit by a sun, a spot, three key lights and a garland of `ring_lights`
    coloured point lights (about 1000: slow to sum exactly, quick for lightcuts)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 640, 480
    scene.render.resolution_percentage = 100

    floor = _material("Floor", (0.8, 0.8, 0.8), roughness=0.9, specular=0.0)
    wall = _material("Wall", (0.7, 0.75, 0.8), roughness=1.0, specular=0.0)
    red = _material("Suzanne", (0.8, 0.2, 0.15), roughness=0.4)
    chrome = _material("Chrome", (0.9, 0.9, 0.9), roughness=0.25, metallic=1.0)
    blue = _material("Box", (0.2, 0.35, 0.8), roughness=0.6)

    def grid(bm):
        bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=6.0)

    scenes.add_mesh("Floor", grid, floor)
    scenes.add_mesh("Wall", grid, wall, location=(0, 4, 3), rotation=(math.pi / 2, 0, 0))
    monkey = scenes.add_mesh(
        "Suzanne",
        lambda bm: bmesh.ops.create_monkey(bm),
        red,
        location=(0, 0.5, 1.0),
        rotation=(0, 0, math.radians(-20)),
        smooth=True,
    )
    sub = monkey.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = sub.render_levels = 1
    scenes.add_mesh(
        "Sphere",
        lambda bm: scenes.uv_sphere(bm, 48, 24, 0.8),
        chrome,
        location=(-2.0, -0.3, 0.8),
        smooth=True,
    )
    scenes.add_mesh(
        "Box",
        lambda bm: bmesh.ops.create_cube(bm, size=1.2),
        blue,
        location=(2.0, -0.2, 0.6),
        rotation=(0, 0, math.radians(30)),
    )

    light = scenes.add_light
    light(
        "SUN",
        "Sun",
        1.0,
        (0, 0, 10),
        (math.radians(50), 0, math.radians(30)),
        color=(1.0, 0.95, 0.9),
    )
    light(
        "SPOT",
        "Spot",
        800.0,
        (3.0, -3.0, 5.0),
        (math.radians(40), 0, math.radians(40)),
        color=(1.0, 0.9, 0.7),
        spot_size=math.radians(50),
        spot_blend=0.3,
    )
    light("POINT", "Key", 300.0, (-3.0, -3.0, 4.0), color=(1.0, 1.0, 1.0))
    light("POINT", "Fill", 80.0, (4.0, -1.0, 2.0), color=(0.6, 0.7, 1.0))
    light("POINT", "Rim", 120.0, (0.0, 3.0, 3.5), color=(1.0, 0.8, 0.6))
    for k in range(ring_lights):
        a = 2 * math.pi * k / ring_lights
        hue = k / ring_lights
        color = tuple(0.5 + 0.5 * math.cos(2 * math.pi * (hue - o)) for o in (0, 1 / 3, 2 / 3))
        light(
            "POINT",
            f"Garland.{k:04d}",
            200.0 / ring_lights,
            (3.5 * math.cos(a), 3.5 * math.sin(a) - 0.5, 0.25 + 0.12 * math.sin(9 * a)),
            color=color,
        )

    world = scenes.new_world(scene, (0.02, 0.025, 0.035), strength=1.0)
    world.color = (0.02, 0.025, 0.035)  # the viewport's background
    scenes.add_camera(location=(0.0, -8.0, 3.2), rotation=(math.radians(75), 0, 0), lens=32.0)
    return scene
