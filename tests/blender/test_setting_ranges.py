"""The UI's hard ranges are the core's (render.RANGES): the CLI's --set checks RNA's hard_min /
hard_max, so what the core would refuse is refused there, before any render starts."""

import pytest

from lightcuts_engine.core.conversion import MAX_AREA_SAMPLES
from lightcuts_engine.core.render import RANGES, RenderSettings


def test_ui_ranges_are_within_the_core_ranges(addon):
    import bpy

    rna = bpy.types.Scene.bl_rna.properties["lightcuts"].fixed_type.properties
    numeric = [p.identifier for p in rna if p.type in ("INT", "FLOAT")]
    core = set(RenderSettings.names())
    assert set(RANGES) - {"threads"} == {n for n in numeric if n in core}
    for name in numeric:
        lo, hi = RANGES[name]
        p = rna[name]
        tol = 1e-6 * max(abs(lo), abs(hi)) if p.type == "FLOAT" else 0  # (RNA floats: float32)
        assert lo - tol <= p.hard_min and p.hard_max <= hi + tol, (name, p.hard_min, p.hard_max)
        assert p.hard_max == pytest.approx(hi, rel=1e-6), name  # the same top: no gap
    light = bpy.types.Light.bl_rna.properties["lightcuts"].fixed_type.properties["samples"]
    assert light.hard_max == MAX_AREA_SAMPLES


@pytest.mark.parametrize(
    "item",
    [
        "vpl_count=2147483647",
        "world_lights=2e9",
        "samples=2000000000",
        "emission_lights=100000000",
        "max_bounces=1000",
    ],
)
def test_cli_set_refuses_values_past_the_hard_range(addon, item):
    import bpy

    from lightcuts_engine import cli

    scene = bpy.data.scenes.new("ranges")
    try:
        with pytest.raises(cli.CliError, match="expected between|not a valid"):
            cli.apply_settings(scene.lightcuts, [item])
    finally:
        bpy.data.scenes.remove(scene)


def test_area_light_samples_stored_past_the_ui_range_reach_the_core_check(
    addon, tmp_path, monkeypatch
):
    """A .blend can hold an area light's Samples of 2^31 - 1 (RNA reads it back; only a set
    clamps). It used to allocate 128 GiB and crash. The core caps it (MAX_AREA_SAMPLES, with a
    warning: tests/core/test_budget.py) and counts the capped value in its memory estimate;
    with less memory than even that needs, the render is refused by the light's name."""

    from lightcuts_engine import scenes
    from lightcuts_engine.core import budget
    from lightcuts_engine.core.conversion import MAX_AREA_SAMPLES
    from lightcuts_engine.scenes import render_run

    scene = scenes.empty_scene()
    scene.render.resolution_x, scene.render.resolution_y = 8, 6
    scene.lightcuts.indirect = False
    scenes.add_plane(material=scenes.diffuse_material())
    light = scenes.add_light("AREA", name="Panel", energy=50.0, size=0.5)
    light.data.lightcuts["samples"] = 2**31 - 1  # as a file can store it
    assert light.data.lightcuts.samples == 2**31 - 1
    scenes.add_camera(location=(0, 0, 5), rotation=(0, 0, 0))
    monkeypatch.setattr(budget, "available_memory", lambda: 256 << 20)
    # (Blender may raise the engine's error report)
    _, run = render_run(scene, tmp_path / "a.exr", expect_failure=True)
    assert run.error_kind == "input"
    assert run.error.startswith(
        "not enough memory: area light 'Panel' Samples=2147483647 needs "
        f"~{MAX_AREA_SAMPLES * budget.LIGHT_BYTES / 2**20:.1f} MiB"
    ), run.error
