"""Soft lights (no Blender): sample counts follow the light's solid angle as seen from the scene,
point/spot radius becomes omni lights through the light's ball with the point light's power, and
the integrators agree over them."""

import dataclasses

import numpy as np
import pytest

from lightcuts_engine.core import conversion
from lightcuts_engine.core.lightset import NO_CONE
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scene import Scene
from lightcuts_engine.core.scenes import mesh_scene, point, quad, spot, sun, top_camera, with_area

SPACING = np.radians(1.0)


def test_soft_counts_follow_the_solid_angle():
    omega = conversion.cap_solid_angle(np.radians([0.25, 2.0, 7.5, 90.0]))
    k = conversion.soft_counts(omega, SPACING, minimum=1)
    np.testing.assert_array_equal(
        k, np.clip(np.ceil(omega / SPACING**2), 1, conversion.MAX_SOFT_SAMPLES)
    )
    assert k[0] == 1 and k[1] == 13 and k[-1] == conversion.MAX_SOFT_SAMPLES
    assert (conversion.soft_counts(omega, 0.0, minimum=16) == 16).all()  # spacing 0: fixed


def test_sun_disc_count_grows_with_its_angle_and_keeps_cycles_irradiance():
    s = mesh_scene([quad((0, 0, 0), 6.0)], [sun((0, 0, -1.0), 3.0)])
    counts = []
    for deg in (0.5, 3.0, 15.0):
        s.light_angle = np.array([np.radians(deg)])
        ls = conversion.sun_disc_lights(s, samples=16, spacing=SPACING)
        counts.append(len(ls))
        # Cycles' strength: irradiance on a surface facing the sun, the whole disc included.
        np.testing.assert_allclose(
            (ls.intensity * -ls.direction[:, 2:]).sum(axis=0), 3.0, rtol=2e-4
        )
        assert (-ls.direction[:, 2] >= np.cos(np.radians(deg / 2)) - 1e-12).all()
    half = np.radians(15.0) / 2
    assert counts[0] == 16 and counts[1] == 16  # the minimum (sun_samples) still holds
    assert counts[2] == int(np.ceil(2 * np.pi * (1 - np.cos(half)) / SPACING**2)) == 177


def test_area_light_count_follows_the_distance_to_the_geometry():
    """The same 1 x 0.5 m light, 2 m and 0.5 m above the floor: closer means a larger solid angle
    and more samples; a light facing away from all geometry keeps the density count."""
    counts = {}
    for height in (2.0, 0.5):
        s = with_area(mesh_scene([quad((0, 0, 0), 6.0)], []))
        s.area_position = np.array([[0.0, 0.0, height]])
        counts[height] = int(conversion.area_light_counts(s, 64.0, 16, SPACING)[0])
        r = np.sqrt(0.5 / np.pi)
        expected = np.ceil(conversion.cap_solid_angle(np.arctan(r / height)) / SPACING**2)
        assert counts[height] == min(expected, conversion.MAX_SOFT_SAMPLES)
    assert 32 < counts[2.0] < counts[0.5]
    s.area_normal = np.array([[0, 0, 1.0]])  # emitting up, away from the floor
    assert conversion.area_light_counts(s, 64.0, 16, SPACING)[0] == 32
    s.area_samples[:] = 7  # the per-light override still wins
    assert conversion.area_light_counts(s, 64.0, 16, SPACING)[0] == 7


def _radius_scene(lights, radius):
    s = mesh_scene([quad((0, 0, 0), 8.0)], lights)
    s.light_radius = np.asarray(radius, np.float64)
    return s


def test_radius_lights_keep_the_power_and_fill_the_ball():
    s = _radius_scene(
        [
            point((0.5, -0.2, 3.0), 2.0),
            spot((0, 0, 2.0), (0, 0.6, -0.8), 5.0, 0.8, 0.1),
            point((1, 1, 1), 1.0),
        ],
        [0.4, 0.25, 0.0],
    )
    ls = conversion.radius_lights(s, SPACING, seed=3)
    for i, radius in ((0, 0.4), (1, 0.25)):
        mine = ls.source == i
        # A point light of intensity I is I over its ball: the samples' intensities sum to I.
        np.testing.assert_allclose(ls.intensity[mine].sum(axis=0), s.light_color[i])
        d = np.linalg.norm(ls.position[mine] - s.light_position[i], axis=1)
        assert d.max() <= radius * (1 + 1e-12) and d.max() > 0.8 * radius
    assert (ls.source != 2).all()  # no radius: stays a single omni light
    spot_rows = ls.source == 1
    assert spot_rows.sum() >= conversion.SPOT_RADIUS_MIN_SAMPLES
    np.testing.assert_allclose(ls.direction[spot_rows], [[0, 0.6, -0.8]] * spot_rows.sum())
    assert (ls.cos_outer[spot_rows] == 0.8).all() and (ls.cos_outer[~spot_rows] == NO_CONE).all()
    sets = conversion.direct_light_sets(s, RenderSettings(samples=1))
    assert len(sets["omni"]) == len(ls) + 1


def test_ball_points_look_like_a_uniform_disc_from_every_side():
    """Projected along any axis, the ball's points are uniform on the unit disc: half of them
    within radius 1/sqrt(2), a quarter within 1/2 (what Cycles' facing disc has)."""
    pts = conversion.ball_points(np.random.default_rng(0).random((200_000, 3)))
    assert np.abs(np.linalg.norm(pts, axis=1)).max() <= 1.0
    for axis in np.eye(3).tolist() + [list(np.ones(3) / np.sqrt(3))]:
        a = np.asarray(axis)
        rho = np.linalg.norm(pts - (pts @ a)[:, None] * a, axis=1)
        assert (rho <= 1 / np.sqrt(2)).mean() == pytest.approx(0.5, abs=0.005)
        assert (rho <= 0.5).mean() == pytest.approx(0.25, abs=0.005)


def test_radius_light_irradiance_far_away_is_the_point_lights():
    """Far from its ball (d = 20 r) a radius light lights the floor as the point light does
    (Cycles' disc: I / (d² + r²), 0.25% off at this distance)."""
    s = _radius_scene([point((0, 0, 2.0), 4.0)], [0.1])
    lit = render(s, RenderSettings(samples=1, indirect=False, integrator="exact")).passes[
        "Combined"
    ]
    s.light_radius = np.zeros(1)
    hard = render(s, RenderSettings(samples=1, indirect=False, integrator="exact")).passes[
        "Combined"
    ]
    np.testing.assert_allclose(lit[..., :3], hard[..., :3], rtol=0.01)


def test_lightcuts_at_eps_0_is_exact_over_soft_lights_and_deterministic():
    parts = [quad((0, 0, 0), 6.0), quad((-1.5, 0, 1.0), 3.0)]  # a plate: shadows, penumbrae
    s = mesh_scene(
        parts,
        [
            point((0.3, 0.2, 2.5), 3.0),
            spot((-0.2, 0.1, 2.0), (0, 0, -1.0), 4.0, 0.7, 0.1),
            sun((0.1, 0, -1.0), 1.0),
        ],
        resolution=(24, 24),
    )
    s.light_radius = np.array([0.3, 0.2, 0.0])
    s.light_angle = np.array([0.0, 0.0, np.radians(10.0)])
    s = with_area(s, size=(1.0, 1.0))
    kw = dict(indirect=False, threads=1, samples=1)
    ex = render(s, RenderSettings(integrator="exact", **kw)).passes["Combined"]
    lc = render(s, RenderSettings(epsilon=0.0, max_cut=0, **kw)).passes["Combined"]
    np.testing.assert_allclose(lc, ex, rtol=1e-9, atol=1e-12)
    again = render(s, RenderSettings(epsilon=0.0, max_cut=0, **kw)).passes["Combined"]
    assert again.tobytes() == lc.tobytes()
    other = render(s, RenderSettings(epsilon=0.0, max_cut=0, seed=1, **kw)).passes["Combined"]
    assert other.tobytes() != lc.tobytes()


def test_radius_is_checked_and_survives_the_npz(tmp_path):
    s = _radius_scene([point((0, 0, 2.0), 1.0)], [0.25])
    path = tmp_path / "s.npz"
    s.save(path)
    np.testing.assert_array_equal(Scene.load(path).light_radius, [0.25])
    legacy = {k: v for k, v in np.load(path).items() if k != "light_radius"}
    np.savez(tmp_path / "old.npz", **legacy)  # saved before the radius existed: radius 0
    np.testing.assert_array_equal(Scene.load(tmp_path / "old.npz").light_radius, [0.0])
    for bad, message in ((-0.1, "negative radius"), (np.nan, "radius is not finite")):
        with pytest.raises(ValueError, match=f"^light 'light0': {message}"):
            dataclasses.replace(s, light_radius=np.array([bad]))


@pytest.mark.parametrize("radius", [0.0, 0.2])
def test_spot_axis_length_does_not_matter(radius):
    """A core scene's spot axis of length 1.06 (the exporter gives unit ones): the same image as
    the unit axis, and lightcuts within its bound (the cone bound normalised the axis, the spot
    factor did not: 11% mean error against Exact, 170% at the rim, before)."""
    s = mesh_scene(
        [quad((0, 0, 0), 8.0)],
        [spot((-0.5, -0.8, 2.5), (0.2, 0.3, -1.0), 40.0, 0.8, 0.1)],
        resolution=(24, 24),
        camera=top_camera(height=4.0, half_width=0.6),
    )
    s.light_radius = np.array([radius])
    kw = dict(indirect=False, soft_spacing=0.0, threads=1, samples=1)
    long_axis = render(s, RenderSettings(**kw)).passes["Combined"]
    exact = render(s, RenderSettings(integrator="exact", **kw)).passes["Combined"]
    s.light_direction = s.light_direction / np.linalg.norm(s.light_direction)
    unit = render(s, RenderSettings(integrator="exact", **kw)).passes["Combined"]
    np.testing.assert_allclose(exact, unit, rtol=1e-12, atol=1e-15)
    lit = exact[..., 0] > 1e-3 * exact[..., 0].max()
    rel = np.abs(long_axis[..., 0] - exact[..., 0])[lit] / exact[..., 0][lit]
    assert rel.max() <= 0.05 and rel.mean() <= 0.01


def test_grouped_geometry_distance_is_the_brute_force_one():
    """The grouped search (Morton runs, then the nearest groups' triangles) finds the same
    nearest triangle box as a pass over every triangle, with and without emitting normals."""
    rng = np.random.default_rng(1)
    t = 3000
    v = (rng.uniform(-4, 4, (t, 1, 3)) + 0.1 * rng.normal(size=(t, 3, 3))).reshape(-1, 3)
    s = mesh_scene([(v, np.arange(3 * t).reshape(t, 3))], [])
    centre = rng.uniform(-5, 5, (60, 3))
    normal = rng.normal(size=(60, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    for nrm in (None, normal):
        brute = conversion.geometry_distance(s, centre, nrm, groups=10**9)
        assert brute.min() < 0.2 and brute.max() > 0.0
        grouped = conversion.geometry_distance(s, centre, nrm, groups=256, near=16)
        np.testing.assert_allclose(grouped, brute, rtol=1e-12)
        # Too few near groups for this soup: never above the true distance (a lower bound).
        coarse = conversion.geometry_distance(s, centre, nrm, groups=64, near=2)
        assert (coarse <= brute * (1 + 1e-12)).all() and (coarse < brute).any()


def test_memory_estimate_counts_the_soft_lights_as_converted():
    """budget.light_counts (the memory estimate, counts only) sees the same soft-light samples
    the conversion makes: sun discs, area lights and lights with a radius by solid angle."""
    from lightcuts_engine.core import budget

    s = with_area(
        _radius_scene(
            [
                point((0.5, -0.2, 2.0), 2.0),
                sun((0, 0.1, -1.0), 1.0),
                spot((0, 0, 2.0), (0, 0, -1.0), 5.0, 0.8, 0.1),
            ],
            [0.4, 0.0, 0.2],
        )
    )
    s.light_angle = np.array([0.0, np.radians(15.0), 0.0])
    settings = RenderSettings(samples=1, indirect=False)
    converted = sum(len(v) for v in conversion.direct_light_sets(s, settings).values())
    assert converted > 177 + 512
    assert sum(budget.light_counts(s, settings).values()) == converted


def _two_emitters(height=2.0, far_power=160.0):
    """A floor, a 1 m emissive quad `height` above it and a 4 m quad 5 m below the floor that
    emits `far_power` times the small quad's power (it lights only the floor's underside)."""
    s = mesh_scene([quad((0, 0, 0), 6.0), quad((0, 0, height), 1.0), quad((0, 0, -5.0), 4.0)])
    s.mat_diffuse = np.array([[0.8] * 3, [0.0] * 3, [0.0] * 3])
    s.mat_specular = np.zeros((3, 3))
    s.mat_exponent = np.zeros(3)
    s.mat_emission = np.array([[0, 0, 0], [1.0] * 3, [far_power / 16.0] * 3])
    s.mat_names = np.array(["floor", "glow", "far"])
    s.tri_material = np.array([0, 0, 1, 1, 2, 2], np.int32)
    return s


def test_emissive_object_gets_its_solid_angle_count_on_top_of_the_budget():
    """The fixed budget (4096 lights) spread by power gave the 1 m quad 2048 / 161 = 13 points
    (each a copy of every shadow edge); now each emissive object gets at least its solid-angle
    count, the budget still spread by power, the total power unchanged and unbiased."""
    budget = 4096
    counts = {}
    for height in (4.0, 1.0):
        s = _two_emitters(height)
        ls = conversion.emissive_lights(s, budget, seed=3, spacing=SPACING)
        half = len(ls) // 2
        on_small = int((ls.source[:half] >= 2).sum() - (ls.source[:half] >= 4).sum())
        r = np.sqrt(1.0 / np.pi)
        want = min(
            np.ceil(conversion.cap_solid_angle(np.arctan(r / height)) / SPACING**2),
            conversion.MAX_SOFT_SAMPLES,
        )
        assert abs(on_small - want) <= 1  # stratified: the expected count, +- 1
        counts[height] = on_small
        # The far quad (5 m from the floor, 16 m²) also asks for its count, under its budget share.
        assert len(ls) == 2 * conversion.emission_point_count(s, budget, SPACING)
        assert half >= budget // 2 + want - 13 - 1
        # Each quad's power is radiance x area on both sides, up to the +-1 of its stratified
        # count (unbiased: expected count x weight per point is exact).
        small = (ls.source >= 2) & (ls.source < 4)
        np.testing.assert_allclose(
            ls.intensity[small].sum(axis=0), 2 * np.ones(3), rtol=1.0 / on_small
        )
        np.testing.assert_allclose(
            ls.intensity[ls.source >= 4].sum(axis=0), 2 * 160.0 * np.ones(3), rtol=1e-3
        )
    assert 160 < counts[4.0] < counts[1.0] == conversion.MAX_SOFT_SAMPLES  # nearer: more
    # spacing 0: the budget alone (the old behaviour), 13 points on the small quad.
    old = conversion.emissive_lights(s, budget, seed=3)
    assert len(old) == budget and ((old.source >= 2) & (old.source < 4)).sum() // 2 <= 14
    # The estimate counts what the conversion makes; same seed -> same lights.
    from lightcuts_engine.core.budget import light_counts

    assert light_counts(s, RenderSettings(samples=1))["emission_lights=4096"] == len(ls)
    again = conversion.emissive_lights(s, budget, seed=3, spacing=SPACING)
    np.testing.assert_array_equal(again.position, ls.position)


def test_exact_and_lightcuts_agree_over_emissive_lights_at_eps_0():
    s = _two_emitters(1.0, far_power=40.0)
    kw = dict(indirect=False, emission_lights=256, samples=1)
    out = {
        "exact": render(s, RenderSettings(integrator="exact", **kw)).passes["Combined"],
        "lightcuts": render(s, RenderSettings(epsilon=0.0, max_cut=0, **kw)).passes["Combined"],
    }
    assert (
        render(s, RenderSettings(samples=1, indirect=False, emission_lights=256)).stats["lights"][
            "oriented"
        ]
        > 256
    )  # the solid-angle minimum applies
    np.testing.assert_allclose(out["lightcuts"], out["exact"], rtol=1e-6, atol=1e-9)


def test_geometry_distance_is_computed_once_per_geometry_and_query(monkeypatch):
    """The memory estimate and the conversion ask for the same soft-light distances: the second
    ask is remembered, and any change of geometry or query is measured anew."""
    conv = conversion
    calls = []
    inner = conv._geometry_distance
    monkeypatch.setattr(conv, "_geometry_distance", lambda *a: calls.append(1) or inner(*a))
    monkeypatch.setattr(conv, "_DISTANCE_MEMO", {})
    s = mesh_scene([quad((0, 0, 0), 6.0)], [], resolution=(4, 4))
    c, n = np.array([[0.0, 0.0, 2.0]]), np.array([[0.0, 0.0, -1.0]])
    first = conv.geometry_distance(s, c, n)
    first[:] = -1.0  # the caller's copy: the remembered value must not change
    assert conv.geometry_distance(s, c, n)[0] == 2.0 and len(calls) == 1
    assert conv.geometry_distance(s, c)[0] == 2.0 and len(calls) == 2  # another query
    s.vertices = s.vertices + [0.0, 0.0, -1.0]  # another geometry
    assert conv.geometry_distance(s, c, n)[0] == 3.0 and len(calls) == 3
