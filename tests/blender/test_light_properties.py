"""Light properties Cycles renders (issue 10, item 3), against Cycles in the same bpy: a light node
tree (Emission + Blackbody), area-light spread 30 and 90 degrees, Cast Shadow off, and per-light
diffuse / glossy ray visibility. Direct light only, 48x36, mean relative difference of luminance
on 4x4 bins <= 2% (Exact and Lightcuts at the default 2%); where Cycles is dark we must be dark too
(what a property removes must be gone, not just averaged away)."""

import math

import bpy
import pytest

from lightcuts_engine import scenes
from lightcuts_engine.scenes import binned, compare

pytestmark = pytest.mark.cycles


def _stage(box_material=None):
    scene = scenes.empty_scene()
    scene.render.resolution_x, scene.render.resolution_y = 48, 36
    floor = scenes.diffuse_material("Floor", (0.8, 0.8, 0.8))
    box = box_material() if box_material else scenes.diffuse_material("Box", (0.3, 0.5, 0.7))
    scenes.add_plane(size=12.0, material=floor)
    scenes.add_cube(material=box, location=(0.4, 0.3, 0.5), rotation=(0, 0, 0.5))
    scenes.add_camera(location=(0, -5, 4), rotation=(math.radians(50), 0, 0))
    return scene


def _node_tree_light():
    obj = scenes.add_light("POINT", energy=150.0, location=(-1.0, -1.0, 2.5))
    light = obj.data
    if bpy.app.version < (5, 0, 0):
        light.use_nodes = True
    tree = light.node_tree
    em = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeEmission")
    em.inputs["Strength"].default_value = 3.0
    bb = tree.nodes.new("ShaderNodeBlackbody")
    bb.inputs["Temperature"].default_value = 2500.0
    tree.links.new(bb.outputs["Color"], em.inputs["Color"])


def _spread(deg):
    def build():
        # High and large, so the 30 degree spot covers much of the frame (its edge, where
        # Cycles' noise and our sample cones' edges live, is then a small share of the bins).
        scenes.add_light(
            "AREA",
            energy=300.0,
            location=(-0.3, -0.3, 3.2),
            size=1.6,
            rotation=(math.radians(12), math.radians(-10), 0),
            spread=math.radians(deg),
        )

    return build


def _no_shadow():
    obj = scenes.add_light("POINT", energy=400.0, location=(1.2, 1.5, 1.6))
    obj.data.use_shadow = False
    scenes.add_light("POINT", energy=150.0, location=(-1.5, -1.0, 2.5))  # an ordinary one


def _diffuse_off():
    """Only the key light lights diffuse surfaces; the other is seen by glossy rays only."""
    scenes.add_light("POINT", energy=300.0, location=(-1.0, -1.0, 2.5))
    obj = scenes.add_light("POINT", name="GlossyOnly", energy=600.0, location=(1.5, 0.5, 2.0))
    obj.visible_diffuse = False


def _glossy_off():
    """A light glossy rays do not see, over a metal box: the box gets nothing from it. (The
    light sits near the camera's mirror direction over the box top, where an ordinary light
    puts a highlight in both renderers.)"""
    obj = scenes.add_light("POINT", name="DiffuseOnly", energy=400.0, location=(0.5, 2.2, 2.4))
    obj.visible_glossy = False


CASES = {
    "light_nodes_blackbody": (_node_tree_light, 16, None),
    "spread_30": (_spread(30.0), 128, None),
    "spread_90": (_spread(90.0), 128, None),
    "cast_shadow_off": (_no_shadow, 16, None),
    # (Cycles' light tree still picks the invisible light: more samples for the same noise.)
    "diffuse_off": (_diffuse_off, 128, None),
    "glossy_off": (_glossy_off, 16, "metal"),
}


def _metal():
    return scenes.single_node_material(
        "Metal", "ShaderNodeBsdfGlossy", "BSDF", Color=(0.9, 0.8, 0.6, 1.0), Roughness=0.7
    )


@pytest.mark.parametrize("case", sorted(CASES))
def test_light_property_matches_cycles(addon, tmp_path, case):
    build, samples, box = CASES[case]
    scene = _stage(_metal if box == "metal" else None)
    build()
    scene.lightcuts.indirect = False
    figures = {}
    for integrator in ("EXACT", "LIGHTCUTS"):
        scene.lightcuts.integrator = integrator
        ours = scenes.render_exr(scene, tmp_path / f"lc_{integrator}.exr")["Combined"]
        if integrator == "EXACT":
            scenes.configure_cycles_direct(scene, samples=samples)
            ref = scenes.render_exr(scene, tmp_path / "cycles.exr", engine="CYCLES")["Combined"]
        per_pixel, on_bins = compare(ours, ref, k=4)
        # Dark where Cycles is dark: light in bins Cycles leaves (nearly) black.
        a, b = binned(ours, 4)[..., :3].mean(-1), binned(ref, 4)[..., :3].mean(-1)
        dark = b <= 1e-3 * b.max()
        stray = float(a[dark].sum() / b.sum()) if dark.any() else 0.0
        figures[integrator] = (on_bins, stray, ours[..., :3].mean() / ref[..., :3].mean())
    print(
        f"light property {case}: "
        + ", ".join(
            f"{k.lower()} {100 * v[0]:.2f}% on 4x4 bins, image mean ratio {v[2]:.4f}, "
            f"stray light {100 * v[1]:.2f}%"
            for k, v in figures.items()
        )
    )
    for on_bins, stray, _ in figures.values():
        assert on_bins <= 0.02
        assert stray <= 0.005


# --------------------------------------------------------------------- light node trees
def _emission(tree):
    return next(n for n in tree.nodes if n.bl_idname == "ShaderNodeEmission")


def _output(tree):
    return next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputLight")


def _math(tree):
    m = tree.nodes.new("ShaderNodeMath")
    m.operation = "MULTIPLY"
    m.inputs[0].default_value, m.inputs[1].default_value = 2.0, 1.5
    tree.links.new(m.outputs[0], _emission(tree).inputs["Strength"])


def _mix_blackbody(tree):
    m = tree.nodes.new("ShaderNodeMix")
    m.data_type, m.blend_type = "RGBA", "MULTIPLY"
    ins = {s.identifier: s for s in m.inputs}
    ins["Factor_Float"].default_value = 0.7
    ins["A_Color"].default_value = (1.0, 0.5, 0.2, 1.0)
    bb = tree.nodes.new("ShaderNodeBlackbody")
    bb.inputs[0].default_value = 4000.0
    tree.links.new(bb.outputs[0], ins["B_Color"])
    tree.links.new(
        m.outputs["Result"] if "Result" in m.outputs else m.outputs[2],
        _emission(tree).inputs["Color"],
    )


def _falloff(tree):
    f = tree.nodes.new("ShaderNodeLightFalloff")
    f.inputs["Strength"].default_value = 2.5
    tree.links.new(f.outputs["Quadratic"], _emission(tree).inputs["Strength"])


def _rgb_as_strength(tree):  # a colour into a float socket: its luminance
    r = tree.nodes.new("ShaderNodeRGB")
    r.outputs[0].default_value = (0.2, 0.6, 0.9, 1.0)
    tree.links.new(r.outputs[0], _emission(tree).inputs["Strength"])


def _add_shader(tree):
    e2 = tree.nodes.new("ShaderNodeEmission")
    e2.inputs["Strength"].default_value = 0.5
    e2.inputs["Color"].default_value = (1.0, 0.0, 0.0, 1.0)
    add = tree.nodes.new("ShaderNodeAddShader")
    tree.links.new(_emission(tree).outputs[0], add.inputs[0])
    tree.links.new(e2.outputs[0], add.inputs[1])
    tree.links.new(add.outputs[0], _output(tree).inputs["Surface"])


def _unplugged(tree):
    tree.links.remove(_output(tree).inputs["Surface"].links[0])


NODE_TREES = {
    "math": _math,
    "mix_blackbody": _mix_blackbody,
    "falloff": _falloff,
    "rgb_as_strength": _rgb_as_strength,
    "add_shader": _add_shader,
    "unplugged": _unplugged,
}


def _node_scene(edit):
    scene = scenes.empty_scene()
    scene.render.resolution_x = scene.render.resolution_y = 4
    scenes.add_plane(size=4.0, material=scenes.diffuse_material("F", (0.8, 0.8, 0.8)))
    scenes.add_camera(location=(0, 0, 5), rotation=(0, 0, 0), lens=200)
    obj = scenes.add_light("POINT", energy=100.0, location=(0, 0, 2))
    if edit is not None:
        if bpy.app.version < (5, 0, 0):
            obj.data.use_nodes = True
        edit(obj.data.node_tree)
    scene.lightcuts.indirect = False
    return scene


@pytest.mark.parametrize("name", sorted(NODE_TREES))
def test_light_node_tree_factor_matches_cycles(addon, tmp_path, name):
    """The constant a node tree multiplies the light by, per channel, vs Cycles (a light without
    nodes gives the unit)."""
    rgb = {}
    for key, edit in (("plain", None), (name, NODE_TREES[name])):
        scene = _node_scene(edit)
        ours = scenes.render_exr(scene, tmp_path / f"lc_{key}.exr")["Combined"]
        scenes.configure_cycles_direct(scene, samples=4)
        ref = scenes.render_exr(scene, tmp_path / f"cy_{key}.exr", engine="CYCLES")["Combined"]
        rgb[key] = ours[..., :3].mean((0, 1)), ref[..., :3].mean((0, 1))
    ours = rgb[name][0] / rgb["plain"][0]
    ref = rgb[name][1] / rgb["plain"][1]
    print(f"light nodes {name}: ours {ours.round(4)} Cycles {ref.round(4)}")
    assert abs(ours - ref).max() <= 0.01 * max(ref.max(), 0.1)  # blackbody fits differ ~0.5%


def test_light_node_tree_warns_naming_light_node_and_socket(addon, tmp_path):
    def texture(tree):
        noise = tree.nodes.new("ShaderNodeTexNoise")
        tree.links.new(noise.outputs["Color"], _emission(tree).inputs["Color"])

    scene = _node_scene(texture)
    scenes.set_exr_output(scene, tmp_path / "r.exr")
    from lightcuts_engine.export.scene import export_scene

    core, warnings = export_scene(bpy.context.evaluated_depsgraph_get())
    assert any(
        "light 'Point'" in w and "'Noise Texture'" in w and "'Color'" in w and "'Emission'" in w
        for w in warnings
    ), warnings
    # The socket falls back to its default (white): the light keeps its plain power.
    import numpy as np

    np.testing.assert_allclose(core.light_color[0], 100.0 / (4 * np.pi), rtol=1e-6)
