"""VPL tracing (no Blender): the particles' flux is shared between lights as their power says,
whatever the order of the lights and the number of deposits per particle (issue 10, item 1)."""

import numpy as np
import pytest

from lightcuts_engine.core import conversion, raytracer, vpl
from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.exact import exact_direct
from lightcuts_engine.core.render import RenderSettings
from lightcuts_engine.core.scenes import box, mesh_scene, point, quad
from lightcuts_engine.core.shading import bsdf_cos
from lightcuts_engine.core.surface import shading_points


def _two_rooms(albedo=0.8):
    """Two identical closed rooms 4 m apart along x, one equal point light in each (listed room 0
    first): by symmetry each room holds exactly half of the indirect light."""
    rooms = [box((-2.0, 0, 0), 2.0), box((2.0, 0, 0), 2.0)]
    lights = [point((-2.0 + 0.1, 0.2, -0.3), 10.0), point((2.0 + 0.1, 0.2, -0.3), 10.0)]
    return mesh_scene(rooms, lights, albedo=albedo)


def _vpls(s, count, bounces, seed=0, clamp=0.0):
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings(samples=1))
    return vpl.trace_vpls(s, sets, tr, count, bounces, clamp, seed)


@pytest.mark.parametrize("bounces", [1, 2, 3, 4])
def test_two_rooms_share_the_vpl_flux_equally(bounces):
    vp, st = _vpls(_two_rooms(), 20_000, bounces)
    assert len(vp) == 20_000 and st["vpls"] == 20_000
    flux = vp.intensity @ LUMINANCE
    share = flux[vp.position[:, 0] < 0].sum() / flux.sum()
    print(f"two rooms, {bounces} bounce(s): room 0 share {share:.4f}")
    assert share == pytest.approx(0.5, abs=0.01)
    # And the total is the furnace answer (rho + ... + rho^B of the power, RR noise aside).
    phi = 2 * 4 * np.pi * 10.0
    expected = sum(0.8**k for k in range(1, bounces + 1))
    assert (vp.intensity.mean(axis=1) * np.pi).sum() / phi == pytest.approx(expected, rel=0.02)


def test_vpls_are_exact_in_count_and_deterministic():
    s = _two_rooms()
    for count in (1, 7, 300, 4321):
        a, _ = _vpls(s, count, 3, seed=4)
        b, _ = _vpls(s, count, 3, seed=4)
        assert len(a) == count
        for f in ("position", "direction", "intensity"):
            assert getattr(a, f).tobytes() == getattr(b, f).tobytes()
    c, _ = _vpls(s, 4321, 3, seed=5)
    assert c.position.tobytes() != a.position.tobytes()
    assert np.isfinite(a.intensity).all() and (a.intensity >= 0).all()


def test_unequal_lights_share_as_their_power_whatever_their_order():
    """Room 1's light is 3x room 0's and listed second: room 1 holds 3/4 of the flux."""
    s = _two_rooms()
    s.light_color[1] *= 3.0
    vp, _ = _vpls(s, 20_000, 3)
    flux = vp.intensity @ LUMINANCE
    assert flux[vp.position[:, 0] > 0].sum() / flux.sum() == pytest.approx(0.75, abs=0.01)


@pytest.mark.parametrize("d, count", [(1000, 300), (300, 1000), (1, 5), (777, 777)])
def test_exactly_count_keeps_the_sum(d, count):
    """Selection (D > count) keeps the sum on average over the offset u; splitting (D < count)
    keeps it exactly; either way every deposit is chosen floor or ceil(count / D) times."""
    rng = np.random.default_rng(1)
    pos, nrm, inten = rng.random((d, 3)), rng.random((d, 3)), rng.random((d, 3))
    sums = []
    for u in (np.arange(64) + 0.5) / 64:
        p, n, i = vpl._exactly(count, pos, nrm, inten, u)
        assert len(p) == len(n) == len(i) == count
        sums.append(i.sum(axis=0))
        copies = np.unique(p, axis=0, return_counts=True)[1]
        assert set(copies) <= {count // d, -(-count // d)} and copies.sum() == count
        if d <= count:
            np.testing.assert_allclose(sums[-1], inten.sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose(np.mean(sums, axis=0), inten.sum(axis=0), rtol=2e-3)


class _CountingTracer:
    """The scene's tracer, counting the shadow rays it is asked for."""

    def __init__(self, tracer):
        self.tracer, self.rays = tracer, 0

    def __getattr__(self, name):
        return getattr(self.tracer, name)

    def occluded(self, origins, dirs, dists):
        self.rays += len(origins)
        return self.tracer.occluded(origins, dirs, dists)


def test_clamp_loss_is_the_two_exact_sums_with_the_near_pairs_traced_once_more():
    """Issue 11: the clamp-loss estimate traced every (point, VPL) pair twice. Same figure as the
    definition (both exact sums, traced in full), with one pass plus the near pairs."""
    # A block in the floor-wall corner hides near pairs from each other (visibility matters).
    room, block = box((0, 0, 0), 2.0), box((0, 0.75, -0.85), 0.3)
    s = mesh_scene([room, block], [point((0.1, 0.2, 0.5), 10.0)], albedo=0.7)
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings(samples=1))
    vp, _ = vpl.trace_vpls(s, sets, tr, 3000, 2, 0.25, 0)  # a wide clamp: 10% of the pairs
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.tile([[0.0, 0.2, -0.5]], (400, 1))
    prim, _, u, v = tr.intersect(origins, dirs)
    hit = np.nonzero(prim >= 0)[0]
    pts = shading_points(s, hit, prim[hit], u[hit], v[hit], origins[hit], dirs[hit])
    counting = _CountingTracer(tr)
    loss = vpl.clamp_loss(pts, vp, counting, seed=2, samples=40)
    # The definition: the same 40 points, every pair with and without the clamp.
    sub = pts.take(np.random.default_rng([2, 606]).choice(len(pts), 40, replace=False))
    clamped, st = exact_direct(sub, {"vpl": vp}, tr)
    free = vp.subset(np.arange(len(vp)))
    free.clamp2 = 0.0
    unclamped, _ = exact_direct(sub, {"vpl": free}, tr)
    a, b = (unclamped @ LUMINANCE).sum(), (clamped @ LUMINANCE).sum()
    assert 0.001 < loss == pytest.approx((a - b) / a, rel=1e-9)
    near = len(vpl._near_pairs(sub.position, vp)[0])
    assert 0 < near < 0.2 * st["shadow_rays"]
    assert counting.rays <= st["shadow_rays"] + near


def test_vpls_on_a_surface_seen_at_a_grazing_angle_are_not_shadowed_by_it():
    """A floor tile under a ceiling 5 cm above it (the Cornell box's light under its ceiling):
    nothing stands between the ceiling and the VPLs on top of the tile, so the shadowed sum is
    the unshadowed one (VPLs on their surface lost 99.98% of those pairs to the tile itself).
    (The tile's coordinates are of the ceiling's magnitude: a VPL is lifted by 4x its own ray
    offset, which must exceed the receiver's, see vpl.py.)"""
    tile, ceiling = quad((2.0, 0, 0), 1.0), quad((0, 0, 0.05), 6.0)
    s = mesh_scene([tile, ceiling], [point((2.0, 0.0, 0.045), 10.0)], albedo=0.7)
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings(samples=1))
    vp, _ = vpl.trace_vpls(s, sets, tr, 2000, 1, 0.0, 0)
    on_tile = vp.subset(np.nonzero(vp.position[:, 2] < 0.025)[0])
    assert len(on_tile) > 500
    k = 20  # ceiling points beyond the tile's edge, seeing its top at 1-9 degrees
    origins = np.stack([np.linspace(-1.0, 1.2, k), np.zeros(k), np.full(k, 0.03)], axis=1)
    up = np.tile([[0.0, 0.0, 1.0]], (k, 1))
    prim, _, u, v = tr.intersect(origins, up)
    pts = shading_points(s, np.arange(k), prim, u, v, origins, up)
    shadowed, _ = exact_direct(pts, {"vpl": on_tile}, tr)
    li, pi = np.repeat(np.arange(len(on_tile)), k), np.tile(np.arange(k), len(on_tile))
    rad, wi, _ = on_tile.incident(li, pts.position[pi])
    f = bsdf_cos(pts.kd[pi], pts.ks[pi], pts.exponent[pi], pts.normal[pi], pts.refl[pi], wi)
    free = np.stack([np.bincount(pi, (rad * f)[:, c], minlength=k) for c in range(3)], axis=1)
    assert free.min() > 0
    np.testing.assert_allclose(shadowed, free, rtol=1e-9)


def test_near_pairs_from_the_grid_are_the_brute_force_pairs():
    """The grid (cells r / 2 wide, only the neighbouring cells closer than r) finds exactly the
    pairs the all-pairs distance matrix finds: points inside, at the edge of and far outside
    the VPLs' box, clamp radii from a fraction of the VPL spacing to the whole box."""
    rng = np.random.default_rng(7)
    pos = rng.uniform(-1.0, 1.0, (1500, 3))
    pos[:300, 2] = 0.0  # a plane of VPLs: many exactly on cell boundaries
    vp = conversion.oriented_set(
        pos, np.tile([0, 0, 1.0], (1500, 1)), np.ones((1500, 3)), np.full(1500, -1)
    )
    pts = np.concatenate(
        [rng.uniform(-1.3, 1.3, (200, 3)), pos[:60] + 0.004, [[0, 0, 0], [5, 5, 5], [-1, -1, -1]]]
    )
    for r in (0.01, 0.07, 0.3, 4.0):
        vp.clamp2 = r * r
        li, pi = vpl._near_pairs(pts, vp)
        d = pos[:, None, :] - pts[None, :, :]
        bl, bp = np.nonzero(np.einsum("ijk,ijk->ij", d, d) < r * r)
        assert len(bl) > 0
        got = np.unique(li * len(pts) + pi)
        assert len(got) == len(li)  # no pair twice
        np.testing.assert_array_equal(got, np.sort(bl * len(pts) + bp))


def _vpl_frame(clamp=0.1):
    from lightcuts_engine.core.pipeline import prepare
    from lightcuts_engine.core.scenes import many_light_scene

    s = many_light_scene(100, kinds=("point",), res=(24, 18))
    frame = prepare(s, RenderSettings(samples=1, indirect=True, vpl_count=1500, vpl_clamp=clamp))
    return s, frame.tracer(), frame.light_sets["vpl"], frame.forest


def test_frame_clamp_loss_is_the_exact_fraction_at_frame_wide_points():
    """Issue 11: the render's clamp-loss figure came from the first tile's 32 points (0 in the
    demo). Now: 1024 points stratified over the whole frame, the clamped sum from the lightcut,
    the near pairs exact. Against the definition at the same points (both exact sums over
    every VPL, with visibility, traced in full)."""
    s, tr, vp, forest = _vpl_frame()
    # epsilon 0: the cut is every light, so the clamped sum is the exact one.
    loss = vpl.frame_clamp_loss(s, vp, forest, tr, seed=1, epsilon=0.0, max_cut=0)
    pts = vpl.frame_points(s, tr, seed=1)
    assert 900 < len(pts) <= 1024
    clamped, _ = exact_direct(pts, {"vpl": vp}, tr)
    free = vp.subset(np.arange(len(vp)))
    free.clamp2 = 0.0
    unclamped, _ = exact_direct(pts, {"vpl": free}, tr)
    a, b = (unclamped @ LUMINANCE).sum(), (clamped @ LUMINANCE).sum()
    assert 0.01 < (a - b) / a < 0.5
    assert loss == pytest.approx((a - b) / a, rel=1e-9)
    # The render's settings (epsilon 2%): the clamped sum within the cut's error (a few %).
    default = vpl.frame_clamp_loss(s, vp, forest, tr, seed=1)
    assert default == pytest.approx((a - b) / a, rel=0.05)
    # Deterministic, from the seed alone; another seed draws other points.
    assert vpl.frame_clamp_loss(s, vp, forest, tr, seed=1) == default
    assert not np.array_equal(vpl.frame_points(s, tr, seed=2).position, pts.position)


def test_frame_points_cover_the_frame():
    s = mesh_scene([quad((0, 0, 0), 50.0)], resolution=(40, 30))  # fills the view
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    pts = vpl.frame_points(s, tr, seed=0, samples=1024)
    assert len(pts) == 1036  # the 37 x 28 strata of a 4:3 frame, every one a hit
    from lightcuts_engine.core.camera import project

    px, py, _ = project(s, pts.position)
    x0, y0, x1, y1 = s.crop
    # One sample per stratum: every 1/8 x 1/8 block of the frame holds about 1/64 of them.
    hist, _, _ = np.histogram2d(px, py, bins=8, range=[[x0, x1], [y0, y1]])
    assert hist.min() >= 0.6 * len(pts) / 64 and hist.max() <= 1.4 * len(pts) / 64


def test_frame_clamp_loss_bounds_the_near_pair_rays(monkeypatch):
    """A clamp as wide as the scene makes every pair a near pair: the points are cut down to a
    seeded subset so that the near pairs stay within NEAR_PAIR_BUDGET (not 1024 x every VPL)."""
    s, tr, vp, forest = _vpl_frame(clamp=1.0)
    monkeypatch.setattr(vpl, "NEAR_PAIR_BUDGET", 20_000)
    counting = _CountingTracer(tr)
    loss = vpl.frame_clamp_loss(s, vp, forest, counting, seed=0)
    assert 0.0 < loss < 1.0
    # Near pairs within the budget, plus the cut (of the points kept: at most 1500 VPLs each).
    assert counting.rays <= 20_000 + (20_000 // 1500 + 1) * 1500
