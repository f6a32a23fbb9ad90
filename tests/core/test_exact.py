"""Exact direct lighting against analytic answers (no Blender)."""

import numpy as np
import pytest

from lightcuts_engine.core.camera import generate_rays, pixel_grid, project
from lightcuts_engine.core.render import BACKGROUND_DEPTH, render
from lightcuts_engine.core.scene import Scene
from lightcuts_engine.core.scenes import direct_only, mesh_scene, point, quad, spot, sun, top_camera

RHO = 0.8


def plane_points(scene, z=0.0):
    """World hit points of each pixel on the plane at height z (analytic ray-plane hit)."""
    o, d, _, _ = generate_rays(scene)
    t = (z - o[:, 2]) / d[:, 2]
    w, h = scene.crop_size
    return (o + t[:, None] * d).reshape(h, w, 3)


def test_point_light_over_plane_is_rho_over_pi_I_cos_over_d2():
    light = np.array([0.3, -0.2, 2.0])
    intensity = 1000.0 / (4 * np.pi)
    s = mesh_scene(
        [quad((0, 0, 0), 20.0)],
        [point(light, intensity)],
        camera=top_camera(half_width=0.8),
        resolution=(24, 24),
    )
    img = render(s, direct_only()).passes["Combined"][..., :3]
    x = plane_points(s)
    d = light - x
    dist2 = np.sum(d * d, axis=-1)
    cos = d[..., 2] / np.sqrt(dist2)
    expected = RHO / np.pi * intensity * cos / dist2
    np.testing.assert_allclose(img[..., 0], expected, rtol=2e-5)
    # The GUIDE's Cycles figure: 1000 W, 2 m, rho 0.8 straight below: 5.066.
    assert abs(RHO / np.pi * intensity / 4.0 - 5.066) < 1e-3


@pytest.mark.parametrize("where", ["outside", "blend", "inside"])
def test_spot_falloff_outside_inside_and_in_the_blend(where):
    # Spot at height 1 pointing down; the angle to the plane point sets the falloff.
    half = np.radians(30.0)
    cos_outer = np.cos(half)
    blend = 0.4
    width = blend * (1 - cos_outer)
    s = mesh_scene(
        [quad((0, 0, 0), 20.0)],
        [spot((0, 0, 1.0), (0, 0, -1.0), 50.0, cos_outer, width)],
        camera=top_camera(half_width=0.4),
        resolution=(33, 33),
    )
    img = render(s, direct_only()).passes["Combined"][..., 0]
    x = plane_points(s)
    r = np.hypot(x[..., 0], x[..., 1])
    cos = 1.0 / np.sqrt(1.0 + r * r)
    t = np.clip((cos - cos_outer) / width, 0, 1)
    smooth = t * t * (3 - 2 * t)
    expected = RHO / np.pi * 50.0 * smooth * cos / (1.0 + r * r)
    region = {"outside": cos < cos_outer, "blend": (cos > cos_outer) & (t < 1), "inside": t >= 1}[
        where
    ]
    assert region.sum() > 10
    np.testing.assert_allclose(img[region], expected[region], rtol=2e-5, atol=1e-7)
    if where == "outside":
        assert np.all(img[region] == 0.0)


def test_sun_gives_rho_over_pi_E_cos():
    theta = np.radians(35.0)
    direction = np.array([np.sin(theta), 0.0, -np.cos(theta)])  # travels down and along +x
    s = mesh_scene([quad((0, 0, 0), 20.0)], [sun(direction, 3.0)])
    img = render(s, direct_only()).passes["Combined"][..., :3]
    np.testing.assert_allclose(img, RHO / np.pi * 3.0 * np.cos(theta), rtol=1e-6)


def test_occluder_removes_exactly_the_occluded_light():
    # Light A straight above the origin with a small blocker under it; light B off to the side.
    a = point((0, 0, 2.0), 10.0)
    b = point((3.0, 0, 2.0), 7.0)
    blocker = quad((0, 0, 1.0), 0.5)
    floor = quad((0, 0, 0), 20.0)
    cam = top_camera(height=0.9, half_width=0.05)  # below the blocker, sees a patch of floor

    def image(parts, lights):
        return render(mesh_scene(parts, lights, camera=cam), direct_only()).passes["Combined"]

    both = image([floor, blocker], [a, b])
    only_b = image([floor], [b])
    both_free = image([floor], [a, b])
    np.testing.assert_allclose(both, only_b, rtol=1e-6)
    assert both_free[..., 0].min() > only_b[..., 0].max()


def test_no_false_occlusion_at_large_coordinates():
    # float32 at |P| ~ 1e4: shadow rays must leave the surface (offset scales with |P|).
    c = np.array([1.0e4, -2.0e4, 5.0e3])
    light = point(c + (0.2, 0.1, 3.0), 100.0)
    floor = quad(c, 50.0)
    cam = top_camera(height=c[2] + 5.0, half_width=0.5, center=c[:2])
    s = mesh_scene([floor], [light], camera=cam)
    img = render(s, direct_only()).passes["Combined"][..., 0]
    assert np.all(img > 0.0)
    x = plane_points(s, c[2])
    d = np.asarray(light["position"]) - x
    dist2 = np.sum(d * d, axis=-1)
    expected = RHO / np.pi * 100.0 * (d[..., 2] / np.sqrt(dist2)) / dist2
    np.testing.assert_allclose(img, expected, rtol=1e-3)


def test_light_on_the_surface_contributes_no_nan():
    s = mesh_scene([quad((0, 0, 0), 4.0)], [point((0, 0, 0), 5.0), point((0.1, 0, 0), 5.0)])
    out = render(s, direct_only())
    assert out.stats["nonfinite_values"] == 0
    assert np.isfinite(out.passes["Combined"]).all()


def test_passes_depth_normal_albedo_and_background():
    cam = top_camera(height=5.0, half_width=0.4)  # sees +-2 m of the z = 0 plane
    s = mesh_scene(
        [quad((0, 0, 0), 2.0)],
        [point((0, 0, 3), 1.0)],
        camera=cam,
        resolution=(16, 16),
        world_color=np.array([0.1, 0.2, 0.3]),
    )
    p = render(s, direct_only()).passes
    hit = p["Combined"][..., 3] == 1.0
    inside = np.zeros((16, 16), bool)
    inside[4:12, 4:12] = True  # the 2x2 quad covers the middle half of the 4x4 m view
    assert p["Depth"][..., 0][inside] == pytest.approx(5.0, rel=1e-5)
    assert np.all(p["Depth"][..., 0][~inside] == BACKGROUND_DEPTH)
    np.testing.assert_allclose(p["Normal"][inside], [[0, 0, 1]] * inside.sum(), atol=1e-6)
    np.testing.assert_allclose(p["Albedo"][inside], RHO)
    np.testing.assert_allclose(
        p["Combined"][~inside][:, :3], [[0.1, 0.2, 0.3]] * (~inside).sum(), rtol=1e-6
    )
    assert hit.all()
    np.testing.assert_array_equal(p["Direct"][~inside], 0.0)


def test_camera_rays_and_projection_agree_perspective_and_ortho():
    rng = np.random.default_rng(3)
    for ortho in (False, True):
        m = np.eye(4)
        ang = 0.4
        m[:3, :3] = [[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]]
        m[:3, 3] = (1.0, -4.0, 2.0)
        cam = dict(to_world=m, plane=(-0.7, 0.5, -0.3, 0.45), ortho=ortho)
        s = mesh_scene([], [], camera=cam, resolution=(40, 30))
        i, j = pixel_grid(s)
        o, d, _, _ = generate_rays(s)
        pts = o + rng.uniform(0.5, 20.0, len(o))[:, None] * d
        px, py, depth = project(s, pts)
        np.testing.assert_allclose(px, i + 0.5, atol=1e-6)
        np.testing.assert_allclose(py, j + 0.5, atol=1e-6)
        assert np.all(depth > 0)


def test_perspective_projection_by_hand():
    # Camera at origin looking down -Z, plane half-width 0.5 at distance 1 (36 mm sensor at a
    # 36 mm lens), 100x100: the world point (1, 0.5, -4) lands at x = 1/4 -> pixel 75,
    # y = 0.5/4 -> pixel 62.5.
    s = mesh_scene(
        [], [], camera=dict(to_world=np.eye(4), plane=(-0.5, 0.5, -0.5, 0.5)), resolution=(100, 100)
    )
    px, py, depth = project(s, np.array([[1.0, 0.5, -4.0]]))
    assert px[0] == pytest.approx(75.0) and py[0] == pytest.approx(62.5)
    assert depth[0] == pytest.approx(4.0)


def test_renders_are_deterministic_and_npz_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    lights = [point(rng.uniform(-2, 2, 3) + (0, 0, 3), 5.0) for _ in range(20)]
    s = mesh_scene([quad((0, 0, 0), 8.0), quad((0.3, 0.2, 1.0), 0.7)], lights)
    a = render(s, direct_only()).passes
    s.save(tmp_path / "s.npz")
    b = render(Scene.load(tmp_path / "s.npz"), direct_only()).passes
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_no_lights_and_no_geometry_render_background():
    s = mesh_scene([], [], world_color=np.array([0.5, 0.5, 0.5]))
    p = render(s, direct_only()).passes
    np.testing.assert_allclose(p["Combined"][..., :3], 0.5)
    s = mesh_scene([quad((0, 0, 0), 8.0)], [])
    assert np.all(render(s, direct_only()).passes["Combined"][..., :3] == 0.0)


def test_non_finite_input_names_the_object():
    v, f = quad((0, 0, 0), 1.0)
    v[2, 0] = np.nan
    with pytest.raises(ValueError, match="object 'part0'.*not finite"):
        mesh_scene([v, f] and [(v, f)], [])
    with pytest.raises(ValueError, match="light 'light0'.*not finite"):
        mesh_scene([quad((0, 0, 0), 1.0)], [point((0, np.inf, 1), 1.0)])
