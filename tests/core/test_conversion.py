"""Light conversion and VPLs (no Blender): counts are what the settings ask, power is conserved,
and nothing is built that the scene does not need."""

import numpy as np
import pytest

from lightcuts_engine.core import conversion, raytracer, vpl
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scene import ELLIPSE, RECTANGLE
from lightcuts_engine.core.scenes import box, mesh_scene, point, quad, sun, with_area


def _stats(s, **kw):
    return render(s, RenderSettings(**kw)).stats


def test_area_light_counts_and_power():
    # The density counts alone (soft_spacing 0: no solid-angle count; see test_soft_lights.py).
    s = with_area(mesh_scene([quad((0, 0, 0), 6.0)], []))
    assert _stats(s, indirect=False, area_density=64, area_min_samples=16, soft_spacing=0)[
        "lights"
    ] == {"oriented": 32}  # 0.5 m² x 64
    assert _stats(s, indirect=False, area_density=1, area_min_samples=16, soft_spacing=0)[
        "lights"
    ] == {"oriented": 16}
    s.area_samples[:] = 7  # the per-light override wins
    assert _stats(s, indirect=False)["lights"] == {"oriented": 7}
    for shape, area in ((RECTANGLE, 0.5), (ELLIPSE, 0.5 * np.pi / 4)):
        s = with_area(mesh_scene([], []), shape=shape, samples=100)
        ls = conversion.area_lights(s)
        # A cosine emitter of intensity I radiates pi I: the total is pi L A.
        np.testing.assert_allclose((ls.intensity * np.pi).sum(axis=0), np.pi * 2.0 * area)
        local = ls.position - s.area_position
        r = local[:, 0] ** 2 / 0.25 + local[:, 1] ** 2 / 0.0625
        assert np.all(r <= 1 + 1e-9) if shape == ELLIPSE else np.all(np.abs(local[:, 0]) <= 0.5)


def test_emissive_mesh_lights_count_power_and_two_sides():
    emitter = quad((0, 0, 2.0), 1.0)
    s = mesh_scene([quad((0, 0, 0), 6.0), emitter], [])
    s.mat_diffuse = np.array([[0.8] * 3, [0.0] * 3])
    s.mat_specular = np.zeros((2, 3))
    s.mat_exponent = np.zeros(2)
    s.mat_emission = np.array([[0, 0, 0], [3.0, 2.0, 1.0]])
    s.mat_names = np.array(["floor", "glow"])
    s.tri_material = np.array([0, 0, 1, 1], np.int32)
    ls = conversion.emissive_lights(s, budget=1000, seed=0)
    assert len(ls) == 1000
    np.testing.assert_allclose(ls.intensity.sum(axis=0), 2 * np.array([3.0, 2.0, 1.0]) * 1.0)
    front, back = ls.direction[:500], ls.direction[500:]
    np.testing.assert_allclose(front, -back)
    # (soft_spacing 0: the budget alone; test_soft_lights checks the solid-angle minimum.)
    out = render(
        s, RenderSettings(samples=1, indirect=False, emission_lights=1000, soft_spacing=0.0)
    )
    assert out.stats["lights"] == {"oriented": 1000}
    # The emitter is seen by the camera with its radiance (it hides the floor in the middle).
    np.testing.assert_allclose(out.passes["Combined"][16, 16, :3], [3.0, 2.0, 1.0], rtol=1e-6)


def test_world_lights_sum_to_the_sky():
    s = mesh_scene(
        [quad((0, 0, 0), 6.0)], [], world_color=np.array([0.5, 0.5, 0.5]), world_lighting=True
    )
    ls = conversion.world_lights(s, count=512)
    assert len(ls) == 512
    np.testing.assert_allclose(ls.intensity.sum(axis=0), 4 * np.pi * 0.5)
    # An open floor under a uniform sky of radiance L receives E = pi L: radiance rho L.
    img = render(s, RenderSettings(samples=1, indirect=False, world_lights=512, integrator="exact"))
    np.testing.assert_allclose(img.passes["Combined"][..., 0], 0.8 * 0.5, rtol=0.02)
    s.world_image = np.random.default_rng(0).uniform(0, 2, (16, 32, 3)).astype(np.float32)
    ls = conversion.world_lights(s, count=4096)
    theta = (np.arange(16) + 0.5) / 16 * np.pi
    omega = (2 * np.pi / 32) * (np.pi / 16) * np.sin(theta)
    expected = (s.world_image * omega[:, None, None]).sum(axis=(0, 1))
    np.testing.assert_allclose(ls.intensity.sum(axis=0), expected, rtol=0.03)
    s.world_lighting = False
    assert conversion.world_lights(s, 512) is None


def test_sun_with_angle_is_spread_over_its_disc():
    s = mesh_scene([quad((0, 0, 0), 6.0)], [sun((0, 0, -1.0), 3.0)])
    s.light_angle = np.array([np.radians(10.0)])
    ls = conversion.sun_disc_lights(s, samples=16)
    assert len(ls) == 16
    # Cycles' strength is the irradiance on a surface facing the sun, whole disc included.
    np.testing.assert_allclose((ls.intensity * -ls.direction[:, 2:]).sum(axis=0), 3.0, rtol=1e-3)
    cos = -ls.direction[:, 2]
    assert np.all(cos >= np.cos(np.radians(5.0)) - 1e-12) and cos.min() < 0.9999


def test_vpl_count_is_exact_and_nothing_runs_without_need():
    room = box((0, 0, 0), 4.0)
    s = mesh_scene(
        [room],
        [point((0.2, 0.1, 0.5), 5.0)],
        albedo=0.6,
        camera=dict(to_world=np.eye(4), plane=(-0.5, 0.5, -0.5, 0.5)),
    )
    st = _stats(s, vpl_count=1234, max_bounces=2)
    assert st["vpls"] == 1234 and st["lights"]["vpl"] == 1234
    assert 0.0 <= st["vpl_clamp_energy_removed"] < 1.0
    for kw in (dict(indirect=False), dict(max_bounces=0), dict(vpl_count=0)):
        st = _stats(s, **kw)
        assert "vpl" not in st["lights"] and "vpls" not in st, kw
    dark = mesh_scene([room], [], camera=dict(to_world=np.eye(4), plane=(-0.5, 0.5, -0.5, 0.5)))
    st = _stats(dark)
    assert st["lights"] == {} and "trees" not in st and st.get("vpls", 0) == 0


@pytest.mark.parametrize("rho", [0.5, 0.8])
def test_vpl_power_per_bounce_in_a_closed_room(rho):
    """Furnace: inside a closed room of albedo rho every bounce reflects exactly rho of the
    power, so the VPLs of B bounces carry Phi (rho + rho^2 + ... + rho^B) (up to Russian
    roulette noise)."""
    room = box((0, 0, 0), 2.0)
    s = mesh_scene([room], [point((0.1, 0.2, -0.3), 10.0)], albedo=rho)
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings(samples=1))
    phi = 4 * np.pi * 10.0
    for bounces in (1, 2, 3):
        vp, _ = vpl.trace_vpls(s, sets, tr, 100_000, bounces, 0.0, 0)
        total = (vp.intensity.mean(axis=1) * np.pi).sum() / phi
        expected = sum(rho**k for k in range(1, bounces + 1))
        assert total == pytest.approx(expected, rel=0.01), bounces


def test_conversion_is_deterministic():
    s = with_area(mesh_scene([quad((0, 0, 0), 6.0)], [point((1, 1, 1), 2.0)]))
    # 500 VPLs (was 2000): each render's clamp estimate (vpl.frame_clamp_loss) took 1.2-1.8 s
    # of its ~1.5 s at 2000, 0.14 s at 500. (On this flat floor the VPLs light nothing: the
    # pixels, and so this test, follow the area light's samples; the VPLs' own test is next.)
    a = render(s, RenderSettings(samples=1, seed=5, vpl_count=500)).passes["Combined"]
    b = render(s, RenderSettings(samples=1, seed=5, vpl_count=500)).passes["Combined"]
    c = render(s, RenderSettings(samples=1, seed=6, vpl_count=500)).passes["Combined"]
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()


def test_vpls_are_deterministic_per_seed():
    # No area light: the seed reaches the pixels through the VPLs (and the light trees'
    # representatives). A block on the floor so that they light something (the floor lights
    # the block's sides and they the floor). Fails with an unseeded VPL generator (a != b).
    s = mesh_scene([quad((0, 0, 0), 6.0), box((0, 0, 0.25), 0.5)], [point((1, 1, 1), 2.0)])
    a, b, c = (
        render(s, RenderSettings(samples=1, seed=seed, vpl_count=500)).passes["Combined"]
        for seed in (5, 5, 6)
    )
    direct = render(s, RenderSettings(samples=1, seed=5, indirect=False)).passes["Combined"]
    assert np.abs(a - direct).max() > 1e-3  # the VPLs light the frame
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
