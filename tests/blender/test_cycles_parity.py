"""Brightness parity with Cycles in the same bpy: one scene per light type over diffuse surfaces,
Cycles with direct light only, pixel-centre sampling and enough samples; mean relative difference
over the lit pixels <= 2%."""

import math

import bpy
import numpy as np
import pytest

from lightcuts_engine import scenes

pytestmark = pytest.mark.cycles


def _scene(light):
    scene = scenes.empty_scene()
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    floor = scenes.diffuse_material("Floor", (0.8, 0.8, 0.8))
    box = scenes.diffuse_material("Box", (0.3, 0.5, 0.7))
    scenes.add_plane(size=12.0, material=floor)
    scenes.add_cube(material=box, location=(0.4, 0.3, 0.5), rotation=(0, 0, 0.5))
    scenes.add_camera(location=(0, -5, 4), rotation=(math.radians(50), 0, 0))
    light()
    return scene


LIGHTS = {
    "point": lambda: scenes.add_light("POINT", energy=800.0, location=(-1.0, -1.0, 2.5)),
    "spot": lambda: scenes.add_light(
        "SPOT",
        energy=2000.0,
        location=(-1.5, -2.0, 3.0),
        rotation=(math.radians(35), 0, math.radians(-30)),
        spot_size=math.radians(60),
        spot_blend=0.4,
    ),
    "sun": lambda: scenes.add_light(
        "SUN", energy=3.0, rotation=(math.radians(40), 0, math.radians(25))
    ),
}


def mean_relative_difference(ours, ref):
    lum_ref = ref[..., :3].mean(axis=-1)
    lit = lum_ref > 1e-3 * lum_ref.max()
    rel = np.abs(ours[..., :3].mean(axis=-1)[lit] - lum_ref[lit]) / lum_ref[lit]
    return float(rel.mean()), int(lit.sum())


@pytest.mark.parametrize("integrator", ["EXACT", "LIGHTCUTS"])
@pytest.mark.parametrize("kind", sorted(LIGHTS))
def test_direct_light_matches_cycles(addon, tmp_path, kind, integrator):
    scene = _scene(LIGHTS[kind])
    scene.lightcuts.integrator = integrator
    scene.lightcuts.indirect = False  # Cycles renders direct light only here
    ours = scenes.render_exr(scene, tmp_path / "lc.exr")["Combined"]
    scenes.configure_cycles_direct(scene, samples=16)
    ref = scenes.render_exr(scene, tmp_path / "cycles.exr", engine="CYCLES")["Combined"]
    diff, lit = mean_relative_difference(ours, ref)
    print(
        f"parity {kind} ({integrator}): mean relative difference {100 * diff:.3f}% over "
        f"{lit} lit pixels"
    )
    assert lit > 0.3 * ours.shape[0] * ours.shape[1]
    assert diff <= 0.02


@pytest.mark.skipif(
    bpy.app.version < (4, 2, 0)
    or not hasattr(bpy.types.Light, "bl_rna")
    or "use_temperature" not in bpy.types.Light.bl_rna.properties,
    reason="this Blender has no light temperature",
)
def test_light_temperature_and_exposure_match_cycles(addon, tmp_path):
    def light():
        scenes.add_light(
            "POINT",
            energy=200.0,
            location=(-1.0, -1.0, 2.5),
            use_temperature=True,
            temperature=3200.0,
            exposure=1.5,
        )

    scene = _scene(light)
    scene.lightcuts.indirect = False
    ours = scenes.render_exr(scene, tmp_path / "lc.exr")["Combined"]
    scenes.configure_cycles_direct(scene, samples=16)
    ref = scenes.render_exr(scene, tmp_path / "cycles.exr", engine="CYCLES")["Combined"]
    lum = ref[..., :3].mean(axis=-1)
    lit = lum > 1e-3 * lum.max()
    for c in range(3):
        rel = np.abs(ours[..., c][lit] - ref[..., c][lit]) / np.maximum(ref[..., c][lit], 1e-6)
        print(f"temperature channel {c}: {100 * np.median(rel):.2f}%")
        assert np.median(rel) <= 0.03
