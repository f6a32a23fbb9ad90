"""The built-in demo scene, built from nothing with bpy.data and bmesh (no files, no operators),
so it is identical on every machine and Blender version."""
from __future__ import annotations

import math

import bmesh
import bpy


def _material(name, color, roughness=0.5, metallic=0.0, specular=0.5):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    node = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    node.inputs["Base Color"].default_value = (*color, 1.0)
    node.inputs["Roughness"].default_value = roughness
    node.inputs["Metallic"].default_value = metallic
    node.inputs["Specular IOR Level"].default_value = specular
    mat.diffuse_color = (*color, 1.0)
    return mat


def _mesh_object(name, build, material, location=(0, 0, 0), rotation=(0, 0, 0), smooth=False):
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    build(bm)
    for f in bm.faces:
        f.smooth = smooth
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    obj.location, obj.rotation_euler = location, rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _uv_sphere(bm, u_segments, v_segments, radius):
    """A UV sphere built vertex by vertex. bmesh.ops.create_uvsphere orders its faces
    differently from run to run (same faces, another order: measured on bpy 4.2), which made the
    demo's triangle order, and so a few pixels of its Normal pass, differ between runs."""
    top = bm.verts.new((0.0, 0.0, radius))
    rings = []
    for i in range(1, v_segments):
        theta = math.pi * i / v_segments
        z, r = radius * math.cos(theta), radius * math.sin(theta)
        rings.append([bm.verts.new((r * math.cos(2 * math.pi * k / u_segments),
                                    r * math.sin(2 * math.pi * k / u_segments), z))
                      for k in range(u_segments)])
    bottom = bm.verts.new((0.0, 0.0, -radius))
    for k in range(u_segments):
        k1 = (k + 1) % u_segments
        bm.faces.new((top, rings[0][k], rings[0][k1]))
        for a, b in zip(rings, rings[1:]):
            bm.faces.new((a[k], b[k], b[k1], a[k1]))
        bm.faces.new((rings[-1][k], bottom, rings[-1][k1]))


def _light(name, kind, energy, color, location, rotation=(0, 0, 0), **extra):
    data = bpy.data.lights.new(name, kind)
    data.energy, data.color = energy, color
    if hasattr(data, "shadow_soft_size"):
        data.shadow_soft_size = 0.0
    if kind == "SUN":
        data.angle = 0.0
    for key, value in extra.items():
        setattr(data, key, value)
    obj = bpy.data.objects.new(name, data)
    obj.location, obj.rotation_euler = location, rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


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

    _mesh_object("Floor", lambda bm: bmesh.ops.create_grid(bm, x_segments=1, y_segments=1,
                                                           size=6.0), floor)
    _mesh_object("Wall", lambda bm: bmesh.ops.create_grid(bm, x_segments=1, y_segments=1,
                                                          size=6.0), wall,
                 location=(0, 4, 3), rotation=(math.pi / 2, 0, 0))
    monkey = _mesh_object("Suzanne", lambda bm: bmesh.ops.create_monkey(bm), red,
                          location=(0, 0.5, 1.0), rotation=(0, 0, math.radians(-20)), smooth=True)
    sub = monkey.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = sub.render_levels = 1
    _mesh_object("Sphere", lambda bm: _uv_sphere(bm, 48, 24, 0.8), chrome,
                 location=(-2.0, -0.3, 0.8), smooth=True)
    _mesh_object("Box", lambda bm: bmesh.ops.create_cube(bm, size=1.2), blue,
                 location=(2.0, -0.2, 0.6), rotation=(0, 0, math.radians(30)))

    _light("Sun", "SUN", 1.0, (1.0, 0.95, 0.9), (0, 0, 10),
           rotation=(math.radians(50), 0, math.radians(30)))
    _light("Spot", "SPOT", 800.0, (1.0, 0.9, 0.7), (3.0, -3.0, 5.0),
           rotation=(math.radians(40), 0, math.radians(40)),
           spot_size=math.radians(50), spot_blend=0.3)
    _light("Key", "POINT", 300.0, (1.0, 1.0, 1.0), (-3.0, -3.0, 4.0))
    _light("Fill", "POINT", 80.0, (0.6, 0.7, 1.0), (4.0, -1.0, 2.0))
    _light("Rim", "POINT", 120.0, (1.0, 0.8, 0.6), (0.0, 3.0, 3.5))
    for k in range(ring_lights):
        a = 2 * math.pi * k / ring_lights
        hue = k / ring_lights
        color = tuple(0.5 + 0.5 * math.cos(2 * math.pi * (hue - o)) for o in (0, 1 / 3, 2 / 3))
        _light(f"Garland.{k:04d}", "POINT", 200.0 / ring_lights, color,
               (3.5 * math.cos(a), 3.5 * math.sin(a) - 0.5, 0.25 + 0.12 * math.sin(9 * a)))

    world = bpy.data.worlds.new("World")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bg = next(n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground")
    bg.inputs["Color"].default_value = (0.02, 0.025, 0.035, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    world.color = (0.02, 0.025, 0.035)
    scene.world = world

    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 32.0
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (0.0, -8.0, 3.2)
    cam.rotation_euler = (math.radians(75), 0, 0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene
