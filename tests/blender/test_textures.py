"""Texture nodes against Cycles in the same bpy: one small scene per node family
(texture_scenes.py), direct light, pixel-centre sampling, mean difference on 4x4 bins <= 3%, and
the same scene with the texture links removed must be far off (so ignoring it fails)."""
import numpy as np
import pytest

from . import scenes, texture_scenes
from .runs import export_run, render_run

pytestmark = pytest.mark.cycles


def _bins(img, k=4):
    h, w = img.shape[:2]
    return img[:h - h % k, :w - w % k].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def difference(ours, ref):
    """Mean |difference| of 4x4-bin RGB over the reference's mean RGB."""
    a, b = _bins(ours[..., :3]), _bins(ref[..., :3])
    return float(np.abs(a - b).mean() / max(1e-6, b.mean()))


def render_case(case, tmp_path):
    """(ours, Cycles, ours with the texture ignored, run) for one case."""
    scene, mat = texture_scenes.build(case, tmp_path)
    ours, run = render_run(scene, tmp_path / f"{case}-lc.exr")
    scenes.configure_cycles_direct(scene, samples=4)
    ref = scenes.render_exr(scene, tmp_path / f"{case}-cy.exr", engine="CYCLES")["Combined"]
    texture_scenes.untextured(mat)
    flat, _ = render_run(scene, tmp_path / f"{case}-flat.exr")
    return ours["Combined"], ref, flat["Combined"], run


@pytest.mark.parametrize("case", texture_scenes.CASES)
def test_texture_matches_cycles(addon, tmp_path, case):
    import bpy

    if case == "voronoi" and bpy.app.version >= (5, 0, 0):
        # Not evaluated on 5.x (its cells differ from 4.x's): warned, the input's default.
        scene, _ = texture_scenes.build(case, tmp_path)
        _, run = export_run(scene)
        assert any("(TexVoronoi)" in w and "Blender 5" in w for w in run.warnings), run.warnings
        return
    ours, ref, flat, run = render_case(case, tmp_path)
    diff, ignored = difference(ours, ref), difference(flat, ref)
    print(f"texture {case}: {100 * diff:.2f}% vs Cycles (ignoring it: {100 * ignored:.2f}%)")
    assert diff <= 0.03
    assert ignored >= 0.05 and ignored >= 5 * diff
    assert run.stats["nonfinite_values"] == 0
    texture_warnings = [w for w in run.warnings if "node" in w or "linked" in w]
    assert not texture_warnings, texture_warnings


def test_unsupported_node_warns_and_falls_back(addon, tmp_path):
    """A node the evaluator lacks: one warning naming material, node and socket; the input's
    default value renders (here the Diffuse colour), no failure."""
    scene, mat = texture_scenes.build("checker", tmp_path)
    tree = mat.node_tree
    bsdf = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    magic = tree.nodes.new("ShaderNodeTexMagic")
    magic.name = "MyMagic"
    tree.links.new(magic.outputs["Color"], bsdf.inputs["Color"])
    core, run = export_run(scene)
    hits = [w for w in run.warnings if "MyMagic" in w]
    assert len(hits) == 1 and f"material '{mat.name}'" in hits[0] and "'Color'" in hits[0]
    from lightcuts_engine.core import textures

    prim = np.arange(2)
    kd, _, _, _ = textures.shade(core, core.tri_material[prim], prim, np.full(2, 0.3),
                              np.full(2, 0.3), core.vertices[core.triangles[prim, 0]],
                              np.tile([0.0, 0.0, 1.0], (2, 1)), core.mat_diffuse[
                                  core.tri_material[prim]], core.mat_specular[prim],
                              core.mat_exponent[prim])
    assert np.allclose(kd, (0.2, 0.4, 0.6))


def test_scene_without_textures_exports_no_texture_arrays(addon):
    scene, _ = scenes.plane_cube_scene()
    core, _ = export_run(scene)
    for key in ("tex_code", "tex_const", "tex_pixels", "tri_uv", "tri_color", "object_local"):
        assert getattr(core, key).size == 0, key
