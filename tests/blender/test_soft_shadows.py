"""Soft shadows as Cycles renders them (issue 10, item 2): penumbra profiles across a straight
shadow edge, and parity of soft lights against Cycles in the same bpy.

Profile scene: a floor, an opaque plate 1 m above it covering x < 0, an orthographic camera
between the two looking down, a crop of a few pixel rows across the edge. Cycles renders the same
rows (direct light only, pixel-centre sampling); both profiles are averaged over the rows. With
too few light samples the penumbra is a staircase: copies of the hard edge, flat between them
(16 for a 15° sun at the old fixed count, the plate's edge once for a point light whose radius
was dropped)."""

import math

import bpy
import numpy as np
import pytest

from lightcuts_engine import scenes
from lightcuts_engine.scenes import compare, render_run

from .test_light_parity import _stage

pytestmark = pytest.mark.cycles

WIDTH, ROWS = 96, 4
CYCLES_SAMPLES = 4096


def _profile_scene(light, view_width):
    scene = scenes.empty_scene()
    scene.render.resolution_x, scene.render.resolution_y = WIDTH, ROWS
    floor = scenes.diffuse_material("Floor", (0.8, 0.8, 0.8))
    scenes.add_plane(size=12.0, material=floor)
    scenes.add_plane("Plate", size=4.0, material=floor, location=(-2.0, 0.0, 1.0))
    scenes.add_camera(
        location=(0.0, 0.0, 0.5), rotation=(0, 0, 0), type="ORTHO", ortho_scale=view_width
    )
    light()
    return scene


def _sun():
    # Default sun_samples (16): the old fixed count that drew 16 copies of each edge.
    scenes.add_light("SUN", energy=3.0, angle=math.radians(15.0))


def _area():
    # 1 m square: 64 samples at the old default density, on a lattice whose projections across
    # an edge at 30° to its axes bunch together (gaps up to 5x the mean: a staircase).
    scenes.add_light(
        "AREA", energy=300.0, location=(0, 0, 3.0), rotation=(0, 0, math.radians(30)), size=1.0
    )


def _point():
    scenes.add_light("POINT", energy=1000.0, location=(0, 0, 3.0), shadow_soft_size=0.4)


def _emissive():
    # The area light's 1 m square as an emissive mesh facing down, and a 4 m emitter below the
    # floor with 160x its power (Cycles samples only its front, facing away: it lights nothing
    # it sees). The old fixed budget, spread by power, gave the square 13 of its 2048 points.
    glow = scenes.emission_material("Glow", (1.0, 1.0, 1.0), 30.0)
    scenes.add_plane(
        "Glow",
        size=1.0,
        material=glow,
        location=(0, 0, 3.0),
        rotation=(math.pi, 0, math.radians(30)),
    )
    far = scenes.emission_material("Far", (1.0, 1.0, 1.0), 300.0)
    if hasattr(far, "emission_sampling"):
        far.emission_sampling = "FRONT"
    scenes.add_plane("Far", size=4.0, material=far, location=(0, 0, -5.0), rotation=(math.pi, 0, 0))


def _world():
    # A constant sky: the plate's shadow edge on the floor is a penumbra a few metres wide.
    bg = bpy.context.scene.world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)


PROFILES = {
    "sun_disc": (_sun, 0.5),
    "area_large": (_area, 1.4),
    "point_radius": (_point, 0.7),
    "emissive_large": (_emissive, 1.4),
    "world_constant": (_world, 3.0),
}


def profiles(scene, tmp_path):
    """{integrator: our profile} and Cycles' profile, each averaged over the rows."""
    ours = {}
    for integrator in ("EXACT", "LIGHTCUTS"):
        scene.lightcuts.integrator = integrator
        img = scenes.render_exr(scene, tmp_path / f"{integrator}.exr")["Combined"]
        ours[integrator] = img[..., :3].mean(axis=(0, 2))
    scenes.configure_cycles_direct(scene, samples=CYCLES_SAMPLES)
    ref = scenes.render_exr(scene, tmp_path / "cy.exr", engine="CYCLES")["Combined"]
    return ours, ref[..., :3].mean(axis=(0, 2))


def penumbra_figures(ours, ref):
    """(max deviation from Cycles along the profile, as a fraction of the lit level; share of flat
    steps inside the penumbra; largest decrease inside it, as a fraction of the lit level; steps).
    A step is flat when it rises less than a quarter of the mean rise; the penumbra is where
    Cycles is between 10% and 90% of the lit level (the profile's maximum)."""
    lit = ref.max()
    dev = float(np.abs(ours - ref).max() / lit)
    inside = np.nonzero((ref > 0.1 * lit) & (ref < 0.9 * lit))[0]
    steps = np.diff(ours[inside[0] : inside[-1] + 1])
    mean_rise = (ours[inside[-1]] - ours[inside[0]]) / len(steps)
    flat = float((steps < 0.25 * mean_rise).mean())
    drop = float(max(0.0, -steps.min()) / lit)
    return dev, flat, drop, len(steps)


# (max deviation, flat steps) allowed: Exact isolates the light sampling; Lightcuts adds the
# error of its cut (each cluster within epsilon = 2%, and in a penumbra several clusters are
# partly lit, so their errors add: allowed 3 epsilon). The old fixed counts gave 11-16% and
# 50-76% flat steps (see the module docstring and the README).
LIMITS = {"EXACT": (0.03, 0.1), "LIGHTCUTS": (0.06, 0.2)}
# The sky's penumbra is 3 m wide with slow tails, where a quarter of the mean rise is within the
# noise: Exact over the default 2048 world lights has 7% flat steps (0.52% off Cycles; 256
# lights: 44%, 512: 24%), Lightcuts 25% at 2048 and 24% at 8192 alike: plateaus of the cut
# (neighbouring pixels share a cluster's representative), not of the light count.
CASE_LIMITS = {("world_constant", "LIGHTCUTS"): (0.06, 0.3)}


@pytest.mark.parametrize("case", sorted(PROFILES))
def test_penumbra_profile_matches_cycles_without_staircase(addon, tmp_path, case):
    light, view_width = PROFILES[case]
    scene = _profile_scene(light, view_width)
    scene.lightcuts.indirect = False
    ours, ref = profiles(scene, tmp_path)
    for integrator, profile in ours.items():
        dev, flat, drop, n = penumbra_figures(profile, ref)
        print(
            f"penumbra {case} ({integrator.lower()}): max deviation {100 * dev:.2f}% of lit, "
            f"flat steps {100 * flat:.0f}% of {n}, largest drop {100 * drop:.2f}%"
        )
        max_dev, max_flat = CASE_LIMITS.get((case, integrator), LIMITS[integrator])
        assert n >= 20  # the penumbra spans enough pixels for the test to mean something
        assert dev <= max_dev and flat <= max_flat
        assert drop <= 0.005  # monotone (up to float noise)


PARITY = {
    "sun_disc": lambda: scenes.add_light(
        "SUN",
        energy=3.0,
        angle=math.radians(15.0),
        rotation=(math.radians(30), 0, math.radians(20)),
    ),
    "sphere_light": lambda: scenes.add_light(
        "POINT", energy=800.0, location=(-1.0, -1.0, 2.5), shadow_soft_size=0.3
    ),
    "spot_radius": lambda: scenes.add_light(
        "SPOT",
        energy=2000.0,
        location=(-1.5, -2.0, 3.0),
        rotation=(math.radians(35), 0, math.radians(-30)),
        spot_size=math.radians(60),
        spot_blend=0.4,
        shadow_soft_size=0.3,
    ),
}


@pytest.mark.parametrize("case", sorted(PARITY))
def test_soft_light_parity_with_cycles(addon, tmp_path, case):
    """<= 2% mean relative difference on 4x4 bins, Exact and Lightcuts at 2%."""
    scene = _stage()
    PARITY[case]()
    scene.lightcuts.indirect = False
    figures = {}
    for integrator in ("EXACT", "LIGHTCUTS"):
        scene.lightcuts.integrator = integrator
        figures[integrator] = compare(
            scenes.render_exr(scene, tmp_path / f"{integrator}.exr")["Combined"],
            _cycles(scene, tmp_path),
            k=4,
        )
    print(
        f"parity {case}: "
        + ", ".join(
            f"{k.lower()} {100 * v[0]:.2f}% per pixel / {100 * v[1]:.2f}% on 4x4 bins"
            for k, v in figures.items()
        )
    )
    for per_pixel, on_bins in figures.values():
        assert on_bins <= 0.02


def _cycles(scene, tmp_path, samples=256):
    path = tmp_path / "cycles.exr"
    if not path.exists():
        engine = scene.render.engine
        scenes.configure_cycles_direct(scene, samples=samples)
        scenes.render_exr(scene, path, engine="CYCLES")
        scene.render.engine = engine
    return scenes.read_exr(path)["Combined"]


def test_point_and_spot_radius_are_exported_without_a_warning(addon, tmp_path):

    scene = scenes.empty_scene()
    scenes.add_plane(size=6.0)
    scenes.add_camera()
    scenes.add_light("POINT", name="P", location=(0, 0, 3), shadow_soft_size=0.35)
    scenes.add_light("SPOT", name="S", location=(1, 0, 3), shadow_soft_size=0.2)
    scenes.add_light("SUN", name="Sun", energy=1.0, angle=math.radians(5.0))
    scene.lightcuts.indirect = False
    _, run = render_run(scene, tmp_path / "r.exr")
    core, stats = run.scene, run.stats
    radius = dict(zip(core.light_names, core.light_radius))
    assert radius == pytest.approx({"P": 0.35, "S": 0.2, "Sun": 0.0})
    assert not any("radius" in w for w in stats["warnings"])
    # Each light with a radius is many omni lights now, the sun many directional ones.
    assert stats["lights"]["omni"] > 2 and stats["lights"]["directional"] >= 16
