"""VPL tracing (no Blender): the particles' flux is shared between lights as their power says,
whatever the order of the lights and the number of deposits per particle (issue 10, item 1)."""
import numpy as np
import pytest

from lightcuts_engine.core import conversion, raytracer, vpl
from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.exact import exact_direct
from lightcuts_engine.core.render import RenderSettings
from lightcuts_engine.core.shading import bsdf_cos
from lightcuts_engine.core.surface import shading_points
from lightcuts_engine.core.scenes import box, mesh_scene, point, quad


def _two_rooms(albedo=0.8):
    """Two identical closed rooms 4 m apart along x, one equal point light in each (listed room 0
    first): by symmetry each room holds exactly half of the indirect light."""
    rooms = [box((-2.0, 0, 0), 2.0), box((2.0, 0, 0), 2.0)]
    lights = [point((-2.0 + 0.1, 0.2, -0.3), 10.0), point((2.0 + 0.1, 0.2, -0.3), 10.0)]
    return mesh_scene(rooms, lights, albedo=albedo)


def _vpls(s, count, bounces, seed=0, clamp=0.0):
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings())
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
    expected = sum(0.8 ** k for k in range(1, bounces + 1))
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
    sets = conversion.direct_light_sets(s, RenderSettings())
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
    sets = conversion.direct_light_sets(s, RenderSettings())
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
