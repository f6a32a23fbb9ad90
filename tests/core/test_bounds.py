"""Property tests of core/bounds.py against the TRUE per-light contribution.

The truth is LightSet.incident (falloff, spot and emitter factors) and shading.bsdf_cos, evaluated
for every light of a random cluster; a bound must be >= it for every light (up to 1e-9 relative
and 1e-12 absolute slack). Hypothesis picks the configuration (which degenerate case) and a seed;
NumPy draws the vectors from the seed, so a failure reproduces from the printed example.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lightcuts_engine.core import bounds as B
from lightcuts_engine.core.lightset import NO_CONE, LightSet
from lightcuts_engine.core.lighttree import CONE_PAD, _cone_union
from lightcuts_engine.core.shading import MAX_EXPONENT, bsdf_cos, reflect

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)
REL, ABS = 1e-9, 1e-12
K = 8  # shading points per example
AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_unit(rng, n):
    return unit(rng.normal(size=(n, 3)))


def assert_leq(true, bound, what):
    """true <= bound with slack; bound may be +inf (documented: refine), never NaN."""
    true, bound = np.broadcast_arrays(np.asarray(true, float), np.asarray(bound, float))
    assert not np.isnan(bound).any(), f"{what}: NaN bound"
    assert not np.isnan(true).any(), f"{what}: NaN truth"
    ok = true <= bound + REL * np.abs(bound) + ABS
    if not ok.all():
        i = np.argmax(~ok.ravel())
        raise AssertionError(f"{what}: true {true.ravel()[i]!r} > bound {bound.ravel()[i]!r}")


def perpendicular(rng, a):
    """A random unit vector orthogonal to each row of a."""
    r = rng.normal(size=a.shape)
    r -= np.sum(r * a, axis=-1, keepdims=True) * a
    return unit(r)


def directions_about(rng, base, m, cone):
    """m unit directions around the unit vector base, spread according to cone."""
    base = np.broadcast_to(base, (m, 3))
    if cone == "same":
        return base.copy()
    if cone == "sphere":
        return random_unit(rng, m)
    if cone == "opposite":  # zero mean: the bounding cone must be the whole sphere
        d = np.concatenate([base[: (m + 1) // 2], -base[: m // 2]])
        return d
    max_angle = {"narrow": 0.2, "wide": 2.0, "hemi": np.pi / 2}[cone]
    ang = rng.uniform(0.0, max_angle, m)
    if cone == "hemi":
        ang[0] = np.pi / 2  # exactly 90 degrees off the base axis
    return unit(np.cos(ang)[:, None] * base + np.sin(ang)[:, None] * perpendicular(rng, base))


def light_positions(rng, m, box):
    c = rng.uniform(-2.0, 2.0, 3)
    if box == "zero":
        return c[None].copy()
    if box == "coincident":
        return np.repeat(c[None], m, axis=0)
    spread = {"tiny": 1e-7, "normal": 0.5, "large": 3.0, "far": 0.5}[box] if box != "flat" else 1.0
    if box == "far":
        c = c + 1e3 * random_unit(rng, 1)[0]
    pos = c + rng.uniform(-spread, spread, (m, 3))
    if box == "flat":  # a plane of lights: zero extent along one axis
        pos[:, rng.integers(3)] = c[rng.integers(3)]
    return pos


def shading_positions(rng, pos, where):
    bmin, bmax = pos.min(0), pos.max(0)
    ext = np.maximum(bmax - bmin, 1e-3)
    if where == "outside":
        return bmin + rng.uniform(-3.0, 4.0, (K, 3)) * ext
    if where == "near":  # just outside a face: d_min tiny but > 0 for most points
        p = rng.uniform(bmin, bmax, (K, 3))
        ax = rng.integers(3, size=K)
        side = rng.integers(2, size=K)
        p[np.arange(K), ax] = np.where(side, bmax[ax] + 1e-6 * ext[ax], bmin[ax] - 1e-6 * ext[ax])
        return p
    p = rng.uniform(bmin, bmax, (K, 3))  # inside
    if where == "face":
        ax = rng.integers(3, size=K)
        p[np.arange(K), ax] = np.where(rng.integers(2, size=K), bmax[ax], bmin[ax])
    elif where == "corner":
        p = np.where(rng.integers(2, size=(K, 3)).astype(bool), bmax, bmin)
    elif where == "at_light":
        p = pos[rng.integers(len(pos), size=K)]
    return p


def shading_frames(rng, to_light, normal_mode, refl_mode):
    """Normals and mirror directions; to_light (K, 3): a unit direction to some light."""
    if normal_mode == "random":
        n = random_unit(rng, K)
    elif normal_mode == "axis":
        n = AXES[rng.integers(6, size=K)]
    elif normal_mode == "facing":
        n = to_light.copy()
    else:  # grazing: the light direction (nearly) in the tangent plane, either side
        tilt = rng.choice([-1e-9, 0.0, 1e-9, 1e-5], size=K)[:, None]
        n = unit(perpendicular(rng, to_light) + tilt * to_light)
    if refl_mode == "random":
        wo = random_unit(rng, K)
        wo *= np.sign(np.sum(wo * n, axis=-1, keepdims=True) + 0.5)
        refl = unit(reflect(unit(wo), n))
    elif refl_mode == "axis":
        refl = AXES[rng.integers(6, size=K)]
    elif refl_mode == "peak":  # the glossy lobe's peak exactly on a light
        refl = to_light.copy()
    else:  # near the peak
        refl = unit(to_light + 1e-3 * rng.normal(size=(K, 3)))
    return n, refl


def materials(rng, exp_mode):
    kd = rng.uniform(0.0, 1.0, (K, 3)) * rng.integers(2, size=(K, 1))
    ks = rng.uniform(0.0, 1.0, (K, 3))
    e = {
        "zero": np.zeros(K),
        "rough": rng.uniform(0.0, 1.0, K),
        "mid": rng.uniform(1.0, 100.0, K),
        "glossy": rng.uniform(1e3, MAX_EXPONENT, K),
        "max": np.full(K, MAX_EXPONENT),
    }[exp_mode]
    return kd, ks, e


def pairs(m):
    """(light index, shading point index) of every pair, light-major inside each point."""
    return np.tile(np.arange(m), K), np.repeat(np.arange(K), m)


def check_material(lights, pts, kd, ks, e, n, refl, rel_lo, rel_hi):
    """bsdf_cos of every light <= material_bound of the cluster; returns (true, bound per pair)."""
    li, pi = pairs(len(lights))
    _, wi, _ = lights.incident(li, pts[pi])
    true = bsdf_cos(kd[pi], ks[pi], e[pi], n[pi], refl[pi], wi)
    mb = B.material_bound(kd, ks, e, n, refl, rel_lo, rel_hi)
    assert np.isfinite(mb).all() and (mb >= 0).all()
    assert_leq(true, mb[pi], "material")
    return true, mb


def check_total(lights, pts, geo_true, mat_true, gb, mb):
    """The full contribution I G M of each light, and the cluster sum, <= I_sum Gb Mb."""
    li, pi = pairs(len(lights))
    contrib = lights.intensity[li] * geo_true[:, None] * mat_true
    both = mb * gb[:, None]
    both = np.where(np.isinf(gb)[:, None] & (mb == 0), 0.0, both)  # inf * 0: true is 0 there
    assert_leq(contrib, lights.intensity[li] * both[pi], "light contribution")
    total = np.zeros((K, 3))
    np.add.at(total, pi, contrib)
    assert_leq(total, lights.intensity.sum(0) * both, "cluster total")


def falloff(lights, pts):
    li, pi = pairs(len(lights))
    ones = LightSet(
        lights.kind,
        lights.position,
        lights.direction,
        np.ones_like(lights.intensity),
        lights.cos_outer,
        lights.blend_width,
        lights.source,
    )
    radiant, wi, _ = ones.incident(li, pts[pi])
    assert np.allclose(radiant[:, 0], radiant[:, 2])
    return radiant[:, 0], wi


def rand_intensity(rng, m):
    return rng.uniform(0.0, 10.0, (m, 3))


def oriented_lights(rng, pos, normals):
    """Cosine emitters at pos with the given normals and random intensities."""
    m = len(pos)
    return LightSet(
        "oriented",
        pos,
        normals,
        rand_intensity(rng, m),
        np.full(m, NO_CONE),
        np.zeros(m),
        np.arange(m),
    )


BOX = st.sampled_from(["zero", "coincident", "tiny", "normal", "large", "flat", "far"])
WHERE = st.sampled_from(["outside", "near", "inside", "face", "corner", "at_light"])
CONE = st.sampled_from(["same", "narrow", "hemi", "wide", "sphere", "opposite"])
BASE = st.sampled_from(["random", "axis", "aim"])
NORMAL = st.sampled_from(["random", "axis", "facing", "grazing"])
REFL = st.sampled_from(["random", "axis", "peak", "near_peak"])
EXP = st.sampled_from(["zero", "rough", "mid", "glossy", "max"])
SEED = st.integers(0, 2**32 - 1)
M = st.integers(1, 20)


def base_axis(rng, mode, toward):
    if mode == "axis":
        return AXES[rng.integers(6)]
    if mode == "aim" and np.linalg.norm(toward) > 0:  # point the cone at a shading point
        return unit(toward)
    return random_unit(rng, 1)[0]


def frames_toward(rng, pos, pts, normal_mode, refl_mode):
    d = pos[rng.integers(len(pos), size=K)] - pts
    nd = np.linalg.norm(d, axis=-1, keepdims=True)
    to_light = np.where(nd > 0, d / np.where(nd > 0, nd, 1.0), random_unit(rng, K))
    return shading_frames(rng, to_light, normal_mode, refl_mode)


# ------------------------------------------------------------------------------ properties
@SETTINGS
@given(SEED, M, BOX, WHERE, NORMAL, REFL, EXP)
def test_point_light_cluster(seed, m, box, where, normal_mode, refl_mode, exp_mode):
    rng = np.random.default_rng(seed)
    pos = light_positions(rng, m, box)
    m = len(pos)
    lights = LightSet(
        "omni",
        pos,
        np.zeros((m, 3)),
        rand_intensity(rng, m),
        np.full(m, NO_CONE),
        np.zeros(m),
        np.arange(m),
    )
    pts = shading_positions(rng, pos, where)
    lo, hi = np.broadcast_to(pos.min(0), (K, 3)), np.broadcast_to(pos.max(0), (K, 3))
    n, refl = frames_toward(rng, pos, pts, normal_mode, refl_mode)
    kd, ks, e = materials(rng, exp_mode)

    gb = B.omni_bound(pts, lo, hi)
    assert not np.isnan(gb).any()
    inside = B.distance2_min(pts, lo, hi) == 0
    assert np.isfinite(gb[~inside]).all() and np.isinf(gb[inside]).all()
    geo, _ = falloff(lights, pts)
    assert_leq(geo, gb[pairs(m)[1]], "omni falloff")
    mat, mb = check_material(lights, pts, kd, ks, e, n, refl, lo - pts, hi - pts)
    check_total(lights, pts, geo, mat, gb, mb)


@SETTINGS
@given(
    SEED, M, BOX, WHERE, CONE, BASE, st.sampled_from(["spots", "hard", "narrow", "mixed", "closed"])
)
def test_spot_cluster(seed, m, box, where, cone, base_mode, spot_mode):
    rng = np.random.default_rng(seed)
    pos = light_positions(rng, m, box)
    m = len(pos)
    pts = shading_positions(rng, pos, where)
    c = pos.mean(0)
    base = base_axis(rng, base_mode, c - pts[0])  # "aim": the spots shine at a shading point
    axes = directions_about(rng, base, m, cone)
    cos_outer = rng.uniform(-0.2, 0.999, m)
    if spot_mode in ("narrow", "mixed"):  # narrow cones: often dark, the case the bound can cut
        cos_outer = rng.uniform(0.9, 0.999, m)
    if spot_mode == "closed":  # zero-angle cones: cos_outer 1, the spot factor is 0 everywhere
        cos_outer[:] = 1.0
    blend = np.where(spot_mode == "hard", 0.0, rng.uniform(0.0, 1.0, m) * (1.0 - cos_outer))
    is_spot = np.ones(m, bool)
    if spot_mode == "mixed" and m > 1:
        is_spot = rng.integers(2, size=m).astype(bool)
        is_spot[0] = False
    axes = np.where(is_spot[:, None], axes, 0.0)
    cos_outer = np.where(is_spot, cos_outer, NO_CONE)
    blend = np.where(is_spot, blend, 0.0)
    lights = LightSet("omni", pos, axes, rand_intensity(rng, m), cos_outer, blend, np.arange(m))
    if is_spot.any():
        axis, cos_beta = B.bounding_cone(axes[is_spot])
    else:
        axis, cos_beta = np.zeros(3), -1.0
    lo, hi = np.broadcast_to(pos.min(0), (K, 3)), np.broadcast_to(pos.max(0), (K, 3))
    gb = B.omni_bound(
        pts,
        lo,
        hi,
        np.broadcast_to(axis, (K, 3)),
        np.full(K, cos_beta),
        # the widest SPOT cone: the point lights of a mixed cluster are left to
        # has_spot (a cluster-wide min would be NO_CONE and hide a has_spot bug)
        np.full(K, cos_outer[is_spot].min() if is_spot.any() else NO_CONE),
        np.full(K, is_spot.all()),
    )
    assert not np.isnan(gb).any() and (gb >= 0).all()
    geo, _ = falloff(lights, pts)
    assert_leq(geo, gb[pairs(m)[1]], "spot falloff")
    if spot_mode == "closed":
        assert (gb == 0).all()  # the bound sees that every cone is closed, even inside the box


@SETTINGS
@given(SEED, M, BOX, WHERE, CONE, BASE, NORMAL, REFL, EXP)
def test_oriented_cluster(seed, m, box, where, cone, base_mode, normal_mode, refl_mode, exp_mode):
    rng = np.random.default_rng(seed)
    pos = light_positions(rng, m, box)
    m = len(pos)
    pts = shading_positions(rng, pos, where)
    base = base_axis(rng, base_mode, pts[0] - pos.mean(0))
    normals = directions_about(rng, base, m, cone)
    lights = oriented_lights(rng, pos, normals)
    axis, cos_beta = B.bounding_cone(normals)
    assert np.all(normals @ axis >= cos_beta) or cos_beta == -1.0
    if cone == "opposite" and m > 1:
        assert cos_beta == -1.0
    lo, hi = np.broadcast_to(pos.min(0), (K, 3)), np.broadcast_to(pos.max(0), (K, 3))
    gb = B.oriented_bound(pts, lo, hi, np.broadcast_to(axis, (K, 3)), np.full(K, cos_beta))
    assert not np.isnan(gb).any() and (gb >= 0).all()
    assert np.isfinite(gb[B.distance2_min(pts, lo, hi) > 0]).all()
    geo, _ = falloff(lights, pts)
    assert_leq(geo, gb[pairs(m)[1]], "oriented falloff")
    # with the cluster's back plane (what the forest gives every oriented node): still a
    # bound of every light, and never looser
    unit_axis, _ = B.unit_axes(axis[None])
    plane = B.back_planes(unit_axis, pos, [0], [m])
    gp = B.oriented_bound(
        pts, lo, hi, np.broadcast_to(axis, (K, 3)), np.full(K, cos_beta), plane=np.repeat(plane, K)
    )
    assert not np.isnan(gp).any() and (gp >= 0).all()
    assert_leq(gp, gb, "back plane vs box alone")  # never looser (up to rounding)
    assert_leq(geo, gp[pairs(m)[1]], "oriented falloff, back plane")
    n, refl = frames_toward(rng, pos, pts, normal_mode, refl_mode)
    kd, ks, e = materials(rng, exp_mode)
    mat, mb = check_material(lights, pts, kd, ks, e, n, refl, lo - pts, hi - pts)
    check_total(lights, pts, geo, mat, gb, mb)


@SETTINGS
@given(SEED, M, CONE, BASE, NORMAL, REFL, EXP)
def test_directional_cluster(seed, m, cone, base_mode, normal_mode, refl_mode, exp_mode):
    rng = np.random.default_rng(seed)
    base = base_axis(rng, "random" if base_mode == "aim" else base_mode, np.zeros(3))
    dirs = directions_about(rng, base, m, cone)  # directions the light travels along
    lights = LightSet(
        "directional",
        np.zeros((m, 3)),
        dirs,
        rand_intensity(rng, m),
        np.full(m, NO_CONE),
        np.zeros(m),
        np.arange(m),
    )
    pts = rng.normal(size=(K, 3))
    n, refl = shading_frames(rng, -dirs[rng.integers(m, size=K)], normal_mode, refl_mode)
    kd, ks, e = materials(rng, exp_mode)
    lo, hi = B.to_light_box(
        np.broadcast_to(dirs.min(0), (K, 3)), np.broadcast_to(dirs.max(0), (K, 3))
    )
    gb = B.directional_bound(pts)
    assert (gb == 1.0).all()
    geo, _ = falloff(lights, pts)
    assert_leq(geo, gb[pairs(m)[1]], "directional falloff")
    mat, mb = check_material(lights, pts, kd, ks, e, n, refl, lo, hi)
    check_total(lights, pts, geo, mat, gb, mb)


@SETTINGS
@given(
    SEED,
    st.sampled_from(["random", "axis", "grazing"]),
    st.sampled_from(["point", "small", "big", "flat", "around"]),
)
def test_cos_bound_vs_samples(seed, axis_mode, box):
    """cos_bound >= the cosine of many sampled box points (corners, faces, edges, interior)."""
    rng = np.random.default_rng(seed)
    k = 16
    axis = AXES[rng.integers(6, size=k)] if axis_mode == "axis" else random_unit(rng, k)
    c = rng.normal(size=(k, 3)) * 2.0
    if axis_mode == "grazing":  # the box centre in the plane orthogonal to the axis
        c -= np.sum(c * axis, axis=-1, keepdims=True) * axis
    ext = {"point": 0.0, "small": 1e-4, "big": 3.0, "flat": 1.0, "around": 5.0}[box]
    half = rng.uniform(0.0, 1.0, (k, 3)) * ext
    if box == "flat":
        half[np.arange(k), rng.integers(3, size=k)] = 0.0
    lo, hi = c - half, c + half
    if box == "around":  # boxes touching/containing the origin
        lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
    cb = B.cos_bound(axis, lo, hi)
    assert np.isfinite(cb).all() and (cb >= 0).all() and (cb <= 1).all()
    # samples: random interior points, points on faces, and the 8 corners
    t = rng.uniform(0.0, 1.0, (k, 400, 3))
    face = rng.integers(3, size=(k, 400))
    t[np.arange(k)[:, None], np.arange(400)[None], face] = rng.integers(2, size=(k, 400))
    corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1])).reshape(3, -1).T
    t = np.concatenate([t, np.broadcast_to(corners, (k, 8, 3))], axis=1)
    x = lo[:, None] + t * (hi - lo)[:, None]
    nx = np.linalg.norm(x, axis=-1)
    cos = np.where(nx > 0, np.sum(x * axis[:, None], -1) / np.where(nx > 0, nx, 1.0), 0.0)
    assert_leq(cos.max(axis=1), cb, "cos_bound vs samples")
    # Signed, with a slab: the samples' own largest axis . x (what a cluster's back plane gives)
    # and none (+inf). Those with x = 0 have no direction: left out, as the box's apex is.
    z = np.sum(x * axis[:, None], -1)
    cos_signed = np.where(nx > 0, cos, -np.inf).max(axis=1)
    for slab in (np.where(nx > 0, z, -np.inf).max(axis=1), np.full(k, np.inf)):
        cs = B.cos_bound(axis, lo, hi, slab)
        assert np.isfinite(cs).all() and (cs >= -1).all() and (cs <= 1).all()
        assert_leq(cos_signed, cs, "signed cos_bound vs samples")
        assert_leq(cs, cb, "signed vs clipped")  # never looser (up to rounding)
    # an axis pointing away from every sample: a negative bound, not 0
    behind = (cos_signed < -1e-3) & (cb == 0)
    assert (B.cos_bound(axis, lo, hi, np.full(k, np.inf))[behind] < 0).all()


@SETTINGS
@given(
    SEED,
    st.integers(2, 20),
    st.sampled_from(["same", "narrow"]),
    st.sampled_from(["behind", "front", "in_plane", "inside"]),
    st.sampled_from([1.0, 1e3, 1e-3]),
)
def test_a_tilted_flat_emitter_is_dark_behind_its_plane(seed, m, cone, where, scale):
    """Lights on a tilted plane (an area light's, or a flat emissive mesh's): their box is thick,
    so a box alone leaves points behind the plane, inside the box or beside it, with a bound
    above 0 (inside: +inf, refine). With the cluster's back plane the bound is 0 behind it, and
    still a bound of every light elsewhere (in the plane itself, where the truth is 0 up to
    rounding, and in front); at 1 km and 1 mm scales and off the origin."""
    rng = np.random.default_rng(seed)
    normal = random_unit(rng, 1)[0]
    a = perpendicular(rng, normal[None])[0]
    b = np.cross(normal, a)
    c = (rng.uniform(-2.0, 2.0, 3) + 10.0 * random_unit(rng, 1)[0]) * scale
    uv = rng.uniform(-1.0, 1.0, (m, 2)) * scale
    pos = c + uv[:, :1] * a + uv[:, 1:] * b
    normals = (
        directions_about(rng, normal, m, cone) if cone == "narrow" else np.tile(normal, (m, 1))
    )
    if cone == "narrow":  # 0.2 rad is too wide to be dark right behind the plane: 0.02
        normals = unit(normal + 0.1 * (normals - normal))
    lights = oriented_lights(rng, pos, normals)
    axis, cos_beta = B.bounding_cone(normals)
    lo, hi = np.broadcast_to(pos.min(0), (K, 3)), np.broadcast_to(pos.max(0), (K, 3))
    offset = {"behind": -1.0, "front": 1.0, "in_plane": 0.0, "inside": -0.05}[where]
    st_uv = rng.uniform(-1.5, 1.5, (K, 2)) * scale
    pts = c + st_uv[:, :1] * a + st_uv[:, 1:] * b + offset * scale * normal
    plane = np.repeat(B.back_planes(B.unit_axes(axis[None])[0], pos, [0], [m]), K)
    args = (pts, lo, hi, np.broadcast_to(axis, (K, 3)), np.full(K, cos_beta))
    gb, gp = B.oriented_bound(*args), B.oriented_bound(*args, plane=plane)
    geo, _ = falloff(lights, pts)
    assert_leq(geo, gp[pairs(m)[1]], "tilted emitter with its plane")
    assert not np.isnan(gp).any()
    assert_leq(gp, gb, "back plane vs box alone")
    # (just behind, a point beside the lights sees them within the narrow cone's 0.02 rad)
    if where == "behind" or (where == "inside" and cone == "same"):
        assert (gp == 0).all()
        assert (gb > 0).any()  # what the box alone says (the plane is what darkens them)


def test_back_planes_lie_below_every_light_and_close_to_it():
    """back_planes against the exact u . x (fractions) of each cluster's lights, at scales
    from 1e-6 to 1e6 and far off the origin: below every light, and within 16 eps |x|_1 of
    the lowest (it is a tight plane, not merely a safe one)."""
    from fractions import Fraction

    rng = np.random.default_rng(5)
    for scale in (1e-6, 1.0, 1e6):
        pos = (rng.normal(size=(60, 3)) + rng.normal(size=3) * 100.0) * scale
        first, last = np.array([0, 10, 10, 59]), np.array([10, 60, 11, 60])
        unit, _ = B.unit_axes(rng.normal(size=(4, 3)))
        planes = B.back_planes(unit, pos, first, last)
        for j in range(4):
            xs = pos[first[j] : last[j]]
            exact = [
                sum(Fraction(float(u)) * Fraction(float(x)) for u, x in zip(unit[j], r)) for r in xs
            ]
            assert Fraction(float(planes[j])) < min(exact)
            x1 = np.abs(xs).sum(axis=1).max()
            assert float(min(exact)) - planes[j] <= 16 * B.EPS * x1


def test_signed_cosine_darkens_a_narrow_cone_facing_away():
    """A cluster whose normals (15 degrees about the axis) face away from the point by 140
    degrees: a cosine bound clipped at 0 says only "90 degrees or more", which the cone widens
    to cos(75 deg) > 0; the signed bound keeps the 140 and the bound is 0, with or without a
    back plane."""
    axis = np.array([[0.0, 0.0, 1.0]])
    pos = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    lo, hi = pos.min(0)[None], pos.max(0)[None]
    t = np.radians(140.0)
    p = np.array([[np.sin(t), 0.0, np.cos(t)]]) * 2.0
    cone = np.array([np.cos(np.radians(15.0))])
    assert B.oriented_bound(p, lo, hi, axis, cone)[0] > 0
    assert B.oriented_bound(p, lo, hi, axis, cone, plane=np.array([-np.inf]))[0] == 0
    plane = B.back_planes(axis, pos, [0], [2])
    assert B.oriented_bound(p, lo, hi, axis, cone, plane=plane)[0] == 0


# ------------------------------------------------------------------------------ unit tests
@SETTINGS
@given(SEED, st.booleans())
def test_cos_bound_point_is_exact(seed, axis_parallel):
    rng = np.random.default_rng(seed)
    k = 32
    axis = AXES[rng.integers(6, size=k)] if axis_parallel else random_unit(rng, k)
    x = rng.normal(size=(k, 3)) * 10.0 ** rng.uniform(-3, 3, (k, 1))
    true = np.sum(axis * x, -1) / np.linalg.norm(x, axis=-1)
    cb = B.cos_bound(axis, x, x)
    assert np.all(cb >= np.maximum(true, 0.0))
    np.testing.assert_allclose(cb, np.maximum(true, 0.0), rtol=0, atol=1e-9)


def test_cos_bound_exact_for_axis_aligned_frames():
    """For axis +-Z the rotated box is the box: the bound is the max, attained at a box point."""
    rng = np.random.default_rng(1)
    lo = rng.uniform(-2, 2, (200, 3))
    hi = lo + rng.uniform(0, 2, (200, 3))
    for sign in (1.0, -1.0):
        axis = np.broadcast_to([0.0, 0.0, sign], (200, 3))
        cb = B.cos_bound(axis, lo, hi)
        # the maximiser: (closest-to-0 x, closest-to-0 y, farthest z along the axis)
        best = np.clip(0.0, lo, hi)
        best[:, 2] = hi[:, 2] if sign > 0 else lo[:, 2]
        nb = np.linalg.norm(best, axis=-1)
        true = np.where(nb > 0, sign * best[:, 2] / np.where(nb > 0, nb, 1), 1.0)
        contains = np.all((lo <= 0) & (hi >= 0), axis=-1)
        expect = np.where(contains, 1.0, np.maximum(true, 0.0))
        np.testing.assert_allclose(cb, expect, atol=1e-12)


def test_cos_bound_corner_max_is_not_a_bound():
    """The trap: the corners of [-1,1]^2 x [1,2] see +Z at 2/sqrt(6), but (0,0,2) is on axis."""
    cb = B.cos_bound(np.array([[0.0, 0, 1]]), np.array([[-1.0, -1, 1]]), np.array([[1.0, 1, 2]]))
    assert cb[0] == 1.0


@pytest.mark.parametrize("axis", list(AXES) + [np.zeros(3), np.array([0.0, 0.0, -0.0])])
def test_cos_bound_degenerate_no_nan(axis):
    boxes = [
        ([1.0, 2, 3], [1.0, 2, 3]),
        ([0.0, 0, 0], [0.0, 0, 0]),
        ([-1.0, -1, -1], [1.0, 1, 1]),
        ([0.0, 0, 0], [1.0, 1, 1]),
        ([-1.0, -1, -1], [0.0, 0, 0]),
        ([0.0, 1, -1], [0.0, 1, 1]),
        ([1e-300, 0, 0], [1e-300, 0, 0]),
        ([1e300, 1e300, 1e300], [1e300, 1e300, 1e300]),
    ]
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    cb = B.cos_bound(np.broadcast_to(axis, lo.shape), lo, hi)
    assert np.isfinite(cb).all() and (cb >= 0).all() and (cb <= 1).all()
    assert cb[1] == 1.0 and cb[2] == 1.0 and cb[3] == 1.0 and cb[4] == 1.0  # contain the origin
    t1, t2 = B.frame(np.broadcast_to(axis / max(np.linalg.norm(axis), 1), (1, 3)))
    assert np.isfinite(t1).all() and np.isfinite(t2).all()


def test_frame_orthonormal():
    a = np.concatenate(
        [
            AXES,
            random_unit(np.random.default_rng(0), 1000),
            [[0.0, 0.0, -0.0], [1e-20, 0, -1.0], [0, 1e-20, 1.0]],
        ]
    )
    a = unit(np.where(np.linalg.norm(a, axis=-1, keepdims=True) > 0, a, [0, 0, 1.0]))
    t1, t2 = B.frame(a)
    m = np.stack([t1, t2, a], axis=1)
    np.testing.assert_allclose(
        m @ m.transpose(0, 2, 1), np.broadcast_to(np.eye(3), m.shape), atol=1e-14
    )


def test_cos_bound_sign_cases():
    axis = np.array([[0.0, 0, 1]] * 3)
    lo = np.array([[1.0, 1, -3], [-1.0, -1, -3], [1.0, 0, 0]])
    hi = np.array([[2.0, 2, -1], [1.0, 1, -1], [2.0, 0, 0]])
    cb = B.cos_bound(axis, lo, hi)
    assert cb[0] == 0.0 and cb[1] == 0.0  # entirely below the tangent plane
    assert cb[2] < 1e-13  # in the tangent plane (a tiny margin is allowed)


def test_widen_edge_cases():
    ct = np.array([0.3, 0.9, 0.5, 0.0, -1.0, 1.0, 1.0000001, -1.5, 0.2, 0.0, np.cos(1.0)])
    cb = np.array([1.0, 0.5, 0.5, np.cos(np.pi / 6), 1.0, -1.0, 0.3, 2.0, -1.0, -0.0, np.cos(0.4)])
    w = B.widen(ct, cb)
    assert np.isfinite(w).all()
    np.testing.assert_allclose(w[0], 0.3, atol=1e-14)  # beta = 0: unchanged
    assert w[1] == 1.0 and w[2] == 1.0  # theta <= beta
    np.testing.assert_allclose(w[3], 0.5, atol=1e-14)  # 90 - 30 degrees
    np.testing.assert_allclose(w[4], -1.0, atol=1e-14)  # opposite, beta = 0
    assert w[5] == 1.0 and w[6] == 1.0 and w[8] == 1.0  # full sphere / clamped inputs
    assert w[9] == 1.0  # theta = beta = 90 degrees
    np.testing.assert_allclose(w[10], np.cos(0.6), atol=1e-14)
    assert (w >= np.clip(ct, -1, 1) - 1e-15).all()  # widening never lowers a bound


@SETTINGS
@given(SEED)
def test_widen_is_a_bound(seed):
    """cos(a, x) <= widen(cos(A, x), cos(A, a)) for random A, a, x (the triangle inequality)."""
    rng = np.random.default_rng(seed)
    A, x = random_unit(rng, 64), random_unit(rng, 64)
    ang = rng.uniform(0, np.pi, 64) * rng.integers(2, size=64)
    a = unit(np.cos(ang)[:, None] * A + np.sin(ang)[:, None] * perpendicular(rng, A))
    a = np.where((ang == 0)[:, None], A, a)
    w = B.widen(np.sum(A * x, -1), np.sum(A * a, -1))
    assert_leq(np.sum(a * x, -1), w, "widen")


def test_distance2_min_analytic():
    lo, hi = np.array([0.0, 0, 0]), np.array([1.0, 2, 3])
    p = np.array(
        [
            [0.5, 1, 1],
            [0, 0, 0],
            [1, 2, 3],
            [0.5, 0, 1.5],  # inside, corners, face
            [2, 1, 1],
            [-1, 1, 1],
            [0.5, 5, 1],
            [0.5, 1, -4],  # along one axis
            [2, 4, 5],
            [-1, -2, -2],
            [2, 3, 1.5],
        ]
    )  # diagonal
    expect = np.array([0, 0, 0, 0, 1, 1, 9, 16, 1 + 4 + 4, 1 + 4 + 4, 1 + 1])
    d2 = B.distance2_min(p, np.broadcast_to(lo, p.shape), np.broadcast_to(hi, p.shape))
    np.testing.assert_array_equal(d2, expect)
    # a point box is the squared distance
    rng = np.random.default_rng(2)
    x, q = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_allclose(B.distance2_min(q, x, x), np.sum((x - q) ** 2, -1), rtol=1e-15)


def test_single_light_bounds_are_tight():
    """For one light (a point box) and an exact cone, the bounds equal the truth (not just >=)."""
    rng = np.random.default_rng(3)
    m = 50
    pos, pts = rng.normal(size=(m, 3)) * 3, rng.normal(size=(m, 3))
    normals = random_unit(rng, m)
    idx = np.arange(m)
    for kind in ("omni", "oriented"):
        ls = LightSet(
            kind,
            pos,
            normals if kind == "oriented" else np.zeros((m, 3)),
            np.ones((m, 3)),
            np.full(m, NO_CONE),
            np.zeros(m),
            idx,
        )
        radiant, wi, _ = ls.incident(idx, pts)
        if kind == "omni":
            gb = B.omni_bound(pts, pos, pos)
        else:
            gb = B.oriented_bound(pts, pos, pos, normals, np.ones(m))
        np.testing.assert_allclose(gb, radiant[:, 0], rtol=1e-9, atol=1e-12)
    n, refl = random_unit(rng, m), random_unit(rng, m)
    kd, ks, e = rng.uniform(size=(m, 3)), rng.uniform(size=(m, 3)), rng.uniform(0, 200, m)
    true = bsdf_cos(kd, ks, e, n, refl, wi)
    mb = B.material_bound(kd, ks, e, n, refl, pos - pts, pos - pts)
    np.testing.assert_allclose(mb, true, rtol=1e-9, atol=1e-12)


def test_inside_box_is_inf_not_nan():
    lo, hi = np.array([[0.0, 0, 0]] * 4), np.array([[1.0, 1, 1], [1, 1, 1], [0, 0, 0], [0, 0, 0]])
    p = np.array([[0.5, 0.5, 0.5], [1.0, 1, 1], [0.0, 0, 0], [0.0, 0, 0]])
    z = np.array([[0.0, 0, 1]] * 4)
    assert np.isinf(B.omni_bound(p, lo, hi)).all()
    assert np.isinf(B.oriented_bound(p, lo, hi, z, np.full(4, 0.9))).all()
    # closed spot cones: the spot factor is 0 even at the lights, and 0 * inf must give 0
    s = B.omni_bound(p, lo, hi, z, np.ones(4), np.ones(4), np.ones(4, bool))
    assert (s == 0).all()
    # open cones, or a point light in the cluster: inf
    s = B.omni_bound(p, lo, hi, z, np.ones(4), np.full(4, 0.5), np.array([1, 0, 1, 0], bool))
    assert np.isinf(s).all()
    mb = B.material_bound(np.ones((4, 3)), np.ones((4, 3)), np.full(4, 1e4), z, z, lo - p, hi - p)
    assert np.isfinite(mb).all() and (mb > 0).all()


def test_spot_pointing_away_is_dark():
    """A spot cluster aimed away from p bounds to exactly 0; aimed at it, to 1/d_min^2."""
    lo, hi = np.array([[-0.1, -0.1, -0.1]] * 2), np.array([[0.1, 0.1, 0.1]] * 2)
    p = np.array([[0.0, 0, 5], [0.0, 0, 5]])
    axis = np.array([[0.0, 0, -1], [0.0, 0, 1]])  # away from p, toward p
    g = B.omni_bound(
        p, lo, hi, axis, np.full(2, np.cos(0.1)), np.full(2, np.cos(0.5)), np.ones(2, bool)
    )
    assert g[0] == 0.0
    np.testing.assert_allclose(g[1], 1 / 4.9**2, rtol=1e-12)


@SETTINGS
@given(SEED, st.integers(1, 20), CONE, BASE)
def test_bounding_and_merged_cones_contain_directions(seed, m, cone, base_mode):
    rng = np.random.default_rng(seed)
    base = base_axis(rng, "random" if base_mode == "aim" else base_mode, np.zeros(3))
    d1 = directions_about(rng, base, m, cone)
    d2 = directions_about(
        rng,
        base_axis(rng, base_mode, -base),
        rng.integers(1, 21),
        ["same", "narrow", "wide", "sphere"][rng.integers(4)],
    )
    a1, c1 = B.bounding_cone(d1)
    a2, c2 = B.bounding_cone(d2)
    assert np.isfinite(a1).all() and -1.0 <= c1 <= 1.0
    assert np.all(d1 @ a1 >= c1) | (c1 == -1) and np.all(d2 @ a2 >= c2) | (c2 == -1)
    if cone == "opposite" and m > 1:
        assert c1 == -1.0
    # merged as the light tree merges clusters (lighttree._cone_union: axes and half-angles)
    ax, th = _cone_union(a1[:, None], np.arccos([c1]), a2[:, None], np.arccos([c2]))
    axis, cos_o = ax[:, 0], np.cos(th[0])
    assert np.isfinite(axis).all() and 0.0 <= th[0] <= np.pi
    assert np.all(np.concatenate([d1, d2]) @ axis >= cos_o - 1e-12) or th[0] == np.pi
    # the cones' rims, not just the sampled directions, are inside the merged cone
    for a, c in ((a1, c1), (a2, c2)):
        s = np.sqrt(max(0.0, 1 - c * c))
        perp = perpendicular(rng, np.broadcast_to(a, (64, 3)))
        rim = c * a + s * perp
        assert np.all(rim @ axis >= cos_o - 1e-12) or th[0] == np.pi


def test_merged_cone_cases():
    z, x = np.array([0.0, 0, 1]), np.array([1.0, 0, 0])
    A = np.array([z, z, z, z, z]).T
    Bx = np.array([z, x, -z, -z, x]).T
    ta = np.array([0.5, 0.0, 0.0, 2.0, 0.1])
    tb = np.array([0.2, 0.0, 0.0, 1.2, np.pi])
    axis, th = _cone_union(A, ta, Bx, tb)
    axis = axis.T
    assert np.isfinite(axis).all() and np.isfinite(th).all()
    np.testing.assert_allclose(axis[0], z)  # a contains b: a, exactly
    assert th[0] == 0.5
    np.testing.assert_allclose(axis[1], unit(z + x), atol=1e-12)
    np.testing.assert_allclose(th[1], np.pi / 4 + CONE_PAD, atol=1e-14)
    np.testing.assert_allclose(np.abs(axis[2] @ z), 0.0, atol=1e-12)  # antiparallel: 90 deg
    np.testing.assert_allclose(th[2], np.pi / 2 + CONE_PAD, atol=1e-14)
    assert th[3] == np.pi and th[4] == np.pi  # theta_o >= pi, and a full-sphere input


def test_child_shares_bound_each_channel_of_a_childs_intensity():
    """child_shares: child intensity <= share x parent intensity in every channel, as the cut
    multiplies them (float64), on random colour trees and on the edge cases: a channel the
    parent lacks, a parent without intensity (share 0), a non-finite ratio and the roots (inf).
    Fails without the rounding-up factor or with the smallest channel ratio."""
    from lightcuts_engine.core.forest import build_forest

    rng = np.random.default_rng(4)
    for trial in range(20):
        m = int(rng.integers(2, 60))
        inten = rng.uniform(0, 1, (m, 3)) * 10.0 ** rng.uniform(-30, 30, (m, 1))
        inten[rng.random((m, 3)) < 0.3] = 0.0
        lights = LightSet(
            "omni", rng.normal(size=(m, 3)), np.zeros((m, 3)), inten, np.full(m, NO_CONE),
            np.zeros(m), np.arange(m),
        )  # fmt: skip
        f = build_forest({"omni": lights}, 4.0, trial)
        inner = np.nonzero(f.left >= 0)[0]
        for side in (f.left, f.right):
            c = side[inner]
            assert (f.intensity[c] <= f.child_share[c][:, None] * f.intensity[inner]).all()
        assert np.isinf(f.child_share[f.roots]).all()
    # by hand: node 2 = 0 + 1, node 5 = 3 + 4 (no intensity), node 8 = 6 + 7 (an inf channel)
    inten = np.array(
        [[1, 0, 0], [0, 2, 0], [1, 2, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [np.inf, 1, 0],
         [1, 1, 0], [np.inf, 2, 0]], float,
    )  # fmt: skip
    left = np.array([-1, -1, 0, -1, -1, 3, -1, -1, 6])
    right = np.array([-1, -1, 1, -1, -1, 4, -1, -1, 7])
    share = B.child_shares(inten, left, right)
    assert share[0] >= 1.0 and share[1] >= 1.0 and share[0] < 1.0 + 1e-15
    assert share[3] == share[4] == 0.0
    assert np.isinf(share[[2, 5, 8, 6]]).all()  # the roots; 6: inf / inf
    assert 0.5 <= share[7] < 0.5 + 1e-15  # 1 / inf = 0 and 1 / 2: the larger
