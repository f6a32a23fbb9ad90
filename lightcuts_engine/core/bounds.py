"""Conservative upper bounds of a light cluster's contribution (Walter et al. 2005, sec. 4.1).

A light's unshadowed contribution at a shading point is   I * G * M   with
    G = falloff of LightSet.incident (1/d^2, times the spot or emitter-cosine factor; 1 for suns),
    M = shading.bsdf_cos(...) for the direction wi to the light.
For a cluster C, sum_i I_i G_i M_i  <=  (sum_i I_i) * max_i G_i * max_i M_i, so a cut needs one
upper bound of G and one of M over all lights of C. The functions here give those bounds for
k (shading point, cluster) pairs at once: rows are pairs, all arrays float64, no Python loop.

Every bound is derived from the cluster's axis-aligned box of light positions (or, for suns, of
light directions) and, where it matters, a bounding cone of the lights' axes. The building block is
`cos_bound`: the largest cosine between a fixed axis and any vector of a box.

Floating point: each bound is made conservative against its own rounding AND against the rounding
of the reference computation (LightSet.incident + bsdf_cos) by margins of a few ulps, relative to
the size of the quantities involved. Those margins matter only at grazing angles (a cosine of 0
computed as 1e-17) and near-zero cone angles (where an error of eps in a cosine is sqrt(eps) in
angle); elsewhere they are invisible. They are needed: without the margin on the rotated
coordinates, the property tests find a grazing cosine emitter whose true contribution exceeds its
bound by 12%; without the cone margin, a direction falls outside its own bounding cone.

Distance bounds are 1/d_min^2 and are +inf when the shading point is on or inside the cluster box:
no finite bound exists there, the caller must refine the cluster (never clamp it away). Callers
that multiply a geometric bound by a material bound must treat inf * 0 (a black material, or a
zero intensity) themselves; the functions here never return NaN.
"""

from __future__ import annotations

import numpy as np

from . import spread as _spread

EPS = np.finfo(np.float64).eps
# Margins, in units of eps. They only need to dominate the few roundings of each formula.
_ABS_MARGIN = 32.0 * EPS  # times the box's magnitude, on rotated coordinates
_REL_MARGIN = 16.0 * EPS  # relative, on a ratio or a cosine
_CONE_MARGIN = 16.0 * EPS  # absolute, subtracted from a bounding cone's cosine


def _f64(x):
    return np.asarray(x, dtype=np.float64)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def frame(axis):
    """Two unit vectors (t1, t2) with (t1, t2, axis) orthonormal, for unit axes (..., 3).

    Duff et al. 2017 ("Building an orthonormal basis, revisited"): branch-free and without the
    cross-product-with-a-fixed-vector singularity, so it is exact for axes parallel to +-X, +-Y
    and +-Z alike (copysign picks the side of z, including -0.0, so 1/(sign + z) never divides
    by ~0).
    """
    t1, t2 = frame_components(axis[..., 0], axis[..., 1], axis[..., 2])
    return np.stack(t1, axis=-1), np.stack(t2, axis=-1)


def frame_components(x, y, z):
    """frame() per component: ((t1x, t1y, t1z), (t2x, t2y, t2z)) for unit axes (x, y, z), for
    the bounds' hot loop (columns, not (..., 3) stacks). The one Duff frame of the core: the
    compiled copy (cutkernels._cos_bound) is checked against it (tests/core/test_owners.py).
    (Sampling frames, whose orientation is arbitrary, are conversion.tangent_frame's.)"""
    sign = np.copysign(1.0, z)
    a = -1.0 / (sign + z)
    b = x * y * a
    return (1.0 + sign * x * x * a, sign * b, -sign * x), (b, sign + y * y * a, -y)


def _interval(row, bmin, bmax):
    """[min, max] of row . x over the box: per coordinate, the smaller/larger of the two faces.

    This is exactly the extent of the 8 rotated corners (a linear function on a box is extreme at
    a corner, and the coordinates separate), without forming the corners.
    """
    u, v = row * bmin, row * bmax
    return np.sum(np.minimum(u, v), axis=-1), np.sum(np.maximum(u, v), axis=-1)


def cos_bound(axis, bmin, bmax, slab=None):
    """Upper bound of cos(angle(axis, x)) over all x in the box [bmin, bmax], clipped to [0, 1].

    axis (k, 3), any length (a zero axis carries no information: 1); bmin, bmax (k, 3): the box
    relative to the apex (already translated by minus the shading point).

    Why it holds (the rotated-box trick): in a frame (t1, t2, axis), every x of the box has
    coordinates (x', y', z') inside the rotated AABB [x_lo, x_hi] x [y_lo, y_hi] x [z_lo, z_hi].
    For z' > 0, cos = z' / sqrt(x'^2 + y'^2 + z'^2) <= z' / sqrt(xm^2 + ym^2 + z'^2), where xm (ym)
    is the smallest |x'| (|y'|) over its interval, 0 if the interval straddles 0; the right side
    grows with z', so it is <= z_hi / sqrt(xm^2 + ym^2 + z_hi^2). For z' <= 0, cos <= 0. Hence 0 if
    z_hi <= 0. A box containing the apex has every direction: 1.

    A naive max over the 8 corners' cosines is NOT a bound: for axis +Z and the box
    [-1, 1] x [-1, 1] x [1, 2], the corners give 2/sqrt(6) ~ 0.82, but (0, 0, 2) is in the box
    (cos 1).

    For a point box the bound equals the true cosine up to the rounding margin (~1e-14 relative).

    slab (k,), optional: an upper bound of axis . x over the vectors x the bound is for (which
    may be far fewer than the box: emitter_slab), and the result is then SIGNED, in [-1, 1].
    Why: a cluster's box can reach in front of a shading point while every light of it lies
    behind (a tilted flat emitter's box is thick, the emitter is not); and a cosine clipped at
    0 says only "at least 90 degrees", which `widen` turns into sin(beta) > 0 for a cone of
    half-angle beta, where the true angle may be 140 degrees and the emitter dark. With
    z' <= zm = min(z_hi, slab) + delta <= 0, cos = z' / sqrt(x'^2 + y'^2 + z'^2) grows with z'
    and, z' being <= 0, with x'^2 + y'^2; so it is <= zm / sqrt(xw^2 + yw^2 + zm^2), xw (yw)
    the largest |x'| (|y'|) over its interval plus the margin; made larger by (1 - margin). A
    box containing the apex gives 1 only where zm > 0 (behind the slab every direction is).
    """
    axis, bmin, bmax = np.broadcast_arrays(_f64(axis), _f64(bmin), _f64(bmax))
    # Written per component (columns), not as reductions over a length-3 axis: NumPy's
    # reductions over tiny trailing axes dominate otherwise (this is the cut's hot loop).
    ax, ay, az = axis[..., 0], axis[..., 1], axis[..., 2]
    norm = np.sqrt(ax * ax + ay * ay + az * az)
    ok = norm > 0.0
    inv = 1.0 / np.where(ok, norm, 1.0)
    ax, ay, az = (
        np.where(ok, ax * inv, 0.0),
        np.where(ok, ay * inv, 0.0),
        np.where(ok, az * inv, 1.0),
    )
    t1, t2 = frame_components(ax, ay, az)
    lo = [bmin[..., k] for k in range(3)]
    hi = [bmax[..., k] for k in range(3)]
    contains = (
        (lo[0] <= 0.0)
        & (lo[1] <= 0.0)
        & (lo[2] <= 0.0)
        & (hi[0] >= 0.0)
        & (hi[1] >= 0.0)
        & (hi[2] >= 0.0)
    )
    mag = [np.maximum(np.abs(lo[k]), np.abs(hi[k])) for k in range(3)]
    # The cosine does not depend on the box's scale: rescale it by a power of two (exact) so its
    # largest coordinate is in [0.5, 1), and no square below can overflow or underflow.
    big = np.maximum(np.maximum(mag[0], mag[1]), mag[2])
    _, e = np.frexp(np.where(np.isfinite(big) & (big > 0.0), big, 1.0))
    s = np.ldexp(1.0, -e)
    lo = [v * s for v in lo]
    hi = [v * s for v in hi]
    mag = [v * s for v in mag]

    def interval(row):
        # [min, max] of row . x over the box (see _interval), per component
        u = [row[k] * lo[k] for k in range(3)]
        v = [row[k] * hi[k] for k in range(3)]
        return (
            np.minimum(u[0], v[0]) + np.minimum(u[1], v[1]) + np.minimum(u[2], v[2]),
            np.maximum(u[0], v[0]) + np.maximum(u[1], v[1]) + np.maximum(u[2], v[2]),
        )

    x_lo, x_hi = interval(t1)
    y_lo, y_hi = interval(t2)
    _, z_hi = interval((ax, ay, az))
    # Rounding: the rotated coordinates are off by a few eps times |x| (and the frame is
    # orthonormal only to a few eps); widen the rotated AABB by a margin that dominates that.
    delta = _ABS_MARGIN * np.sqrt(mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2])
    xm = np.maximum(np.maximum(x_lo, -x_hi) - delta, 0.0)
    ym = np.maximum(np.maximum(y_lo, -y_hi) - delta, 0.0)
    if slab is None:
        zm = z_hi + delta
    else:
        zm = np.minimum(z_hi, _f64(slab) * s) + delta  # (the box was scaled by s: so is slab)
    pos = zm > 0.0
    den = np.sqrt(xm * xm + ym * ym + zm * zm)  # >= zm > 0 wherever pos
    c = np.where(pos, zm / np.where(pos, den, 1.0), 0.0) * (1.0 + _REL_MARGIN)
    if slab is None:
        c = np.where(contains | ~ok, 1.0, c)
        return np.clip(c, 0.0, 1.0)
    xw = np.maximum(np.abs(x_lo), np.abs(x_hi)) + delta
    yw = np.maximum(np.abs(y_lo), np.abs(y_hi)) + delta
    dn = np.sqrt(xw * xw + yw * yw + zm * zm)
    # dn = 0 only for a box that is the apex itself (no margin), and q is NaN only for a slab of
    # -inf (or NaN): nothing known there, 1
    live = dn > 0.0
    q = zm / np.where(live, dn, 1.0) * (1.0 - _REL_MARGIN)
    neg = np.where(live & (q == q), np.clip(q, -1.0, 0.0), 1.0)
    c = np.where(pos, np.clip(c, 0.0, 1.0), neg)
    return np.where((contains & pos) | ~ok, 1.0, c)


def unit_axes(axis):
    """Axes (k, 3) divided by their norm exactly as cos_bound does it (same operations, same
    order), and whether the norm was > 0 (a zero axis bounds nothing: cosine bound 1). The
    compiled kernels take their node and point axes from here (cutkernels.pack_forest)."""
    ax, ay, az = axis[:, 0], axis[:, 1], axis[:, 2]
    norm = np.sqrt(ax * ax + ay * ay + az * az)
    ok = norm > 0.0
    inv = 1.0 / np.where(ok, norm, 1.0)
    return np.stack([ax * inv, ay * inv, az * inv], axis=1), ok


# Per-node planes are computed over at most this many (node, light) pairs at once (memory).
_PLANE_CHUNK = 1 << 22


def back_planes(unit, pos, first, last):
    """For k clusters, each the lights pos[first[j]:last[j]] (non-empty ranges) with the unit
    cone axis unit[j] (unit_axes): a number below unit[j] . x for every light x of the cluster,
    the cluster's "back plane" along its axis (emitter_slab turns it into the slab of a shading
    point). min_i fl(u . x_i), lowered by 8 eps max_i |x_i|_1: fl(u . x) is within ~3.3 eps
    |x|_1 of u . x (|u_k| <= 1 + eps), and the subtraction rounds by less than eps |x|_1.
    The compiled tree kernels (treekernels.back_planes) compute the same bits; this is the
    NumPy path's, chunked so the (node, light) pairs stay bounded in memory."""
    unit, pos = _f64(unit), _f64(pos)
    first, last = np.asarray(first, np.int64), np.asarray(last, np.int64)
    out = np.empty(len(first))
    start = 0
    while start < len(first):
        counts = last[start:] - first[start:]
        stop = start + max(1, int(np.searchsorted(np.cumsum(counts), _PLANE_CHUNK, "right")))
        n = last[start:stop] - first[start:stop]
        offs = np.concatenate([[0], np.cumsum(n)[:-1]])
        row = np.repeat(np.arange(start, stop), n)
        q = np.arange(int(n.sum())) - np.repeat(offs, n) + np.repeat(first[start:stop], n)
        x, y, z = pos[q, 0], pos[q, 1], pos[q, 2]
        d = unit[row, 0] * x + unit[row, 1] * y + unit[row, 2] * z
        mn = np.minimum.reduceat(d, offs)
        x1 = np.maximum.reduceat((np.abs(x) + np.abs(y)) + np.abs(z), offs)
        out[start:stop] = mn - 8.0 * EPS * x1
        start = stop
    return out


def emitter_slab(p, unit, plane):
    """An upper bound of unit . (p - x) for every light x above the back plane `plane`
    (back_planes) of a cluster with unit axis `unit`, at shading points p (k, 3): cos_bound's
    slab for the emitter cosine. Real arithmetic gives unit . p - plane; fl(unit . p) is within
    ~3.3 eps |p|_1 and the subtraction and addition round by less than eps (|p|_1 + |plane|),
    so 8 eps (|p|_1 + |plane|) covers them. A plane of -inf (no plane known) gives +inf."""
    p, unit, plane = _f64(p), _f64(unit), _f64(plane)
    p0, p1, p2 = p[..., 0], p[..., 1], p[..., 2]
    up = unit[..., 0] * p0 + unit[..., 1] * p1 + unit[..., 2] * p2
    return (up - plane) + 8.0 * EPS * ((np.abs(p0) + np.abs(p1) + np.abs(p2)) + np.abs(plane))


def widen(cos_theta, cos_beta):
    """cos(max(0, theta - beta)) for theta = acos(cos_theta), beta = acos(cos_beta).

    Why: if every direction x makes an angle >= theta with a fixed axis A, and the actual axis a
    is within beta of A, the spherical triangle inequality gives angle(a, x) >= theta - beta, and
    cos is decreasing on [0, pi]. So an upper bound of a cosine to A (a lower bound of the angle)
    widens into an upper bound of the cosine to any axis of the cone (A, beta).
    cos_beta = -1 (the full sphere) gives 1. Inputs are clamped to [-1, 1] (no NaN). The result
    may be negative (theta > beta + 90 degrees); callers using it as a factor clip it at 0.

    Computed as cos(t)cos(b) + sin(t)sin(b) with sin from (1 - c)(1 + c), which is accurate near
    c = +-1 where arccos is ill-conditioned; plus a few ulps so rounding never makes it smaller.
    """
    ct = np.clip(_f64(cos_theta), -1.0, 1.0)
    cb = np.clip(_f64(cos_beta), -1.0, 1.0)
    st = np.sqrt(np.maximum((1.0 - ct) * (1.0 + ct), 0.0))
    sb = np.sqrt(np.maximum((1.0 - cb) * (1.0 + cb), 0.0))
    w = ct * cb + st * sb + 4.0 * EPS
    return np.where(ct >= cb, 1.0, np.clip(w, -1.0, 1.0))


def distance2_min(p, bmin, bmax):
    """Squared distance from points p (k, 3) to boxes [bmin, bmax] (k, 3); 0 on or inside.

    Per coordinate the nearest box point is p clamped to the box. Computed as differences
    bmin - p and p - bmax: rounding is monotone, so for any light x of the box the reference's
    fl(x - p) is at least as long per coordinate, and this never exceeds its squared distance.
    """
    p, bmin, bmax = _f64(p), _f64(bmin), _f64(bmax)
    d = np.maximum(np.maximum(bmin - p, p - bmax), 0.0)
    return _dot(d, d)


def _inv_d2(d2):
    """1/d2 (with a few ulps for the reference's 1/sqrt then square), +inf where d2 == 0."""
    pos = d2 > 0.0
    with np.errstate(over="ignore"):  # a denormal d2 overflows to inf: still an upper bound
        return np.where(pos, (1.0 + _REL_MARGIN) / np.where(pos, d2, 1.0), np.inf)


def _times_inv_d2(factor, inv_d2):
    """factor * inv_d2 with 0 * inf = 0: an angular factor of 0 bounds the light out entirely."""
    pos = factor > 0.0
    return np.where(pos, factor * np.where(pos, inv_d2, 0.0), 0.0)


def _box_to_point(p, bmin, bmax):
    """The box of vectors p - x, x in [bmin, bmax]: the directions FROM the lights TO p."""
    return p - bmax, p - bmin


def omni_bound(
    p, bmin, bmax, spot_axis=None, spot_cos_beta=None, spot_cos_outer_min=None, has_spot=None
):
    """Bound of the omni falloff (1/d^2 times the spot factor) over a cluster of point/spot lights.

    p (k, 3) shading points; bmin, bmax (k, 3) the cluster's box of light positions.
    Spot part (all optional; omit for clusters of plain point lights):
      spot_axis (k, 3), spot_cos_beta (k,): a cone containing every spot axis of the cluster;
      spot_cos_outer_min (k,): the smallest cos_outer of the cluster (its widest cone);
      has_spot (k,) bool: True only if EVERY light of the cluster is a spot (a point light in
      the cluster has factor 1 in every direction; a NO_CONE cos_outer < -1 is treated alike).
    Give all four spot arguments or none.
    Why: 1/d^2 <= 1/d_min^2, and the spot factor is <= 1 always, and exactly 0 whenever
    cos(axis_i, p - x_i) <= cos_outer_i (spot_factor's smoothstep argument is <= 0, or the hard
    edge is not passed). The widened cosine bound over the cone of axes and the box p - [box] is
    >= every cos(axis_i, p - x_i); if it is <= the smallest cos_outer, every light is dark at p.
    Returns +inf where p is on or inside the box (unless the spot factor is 0 there).
    """
    p, bmin, bmax = _f64(p), _f64(bmin), _f64(bmax)
    inv = _inv_d2(distance2_min(p, bmin, bmax))
    if has_spot is None:
        return inv
    lo, hi = _box_to_point(p, bmin, bmax)
    c = widen(cos_bound(spot_axis, lo, hi), spot_cos_beta)
    cos_outer = _f64(spot_cos_outer_min)
    dark = np.asarray(has_spot, bool) & (cos_outer >= -1.0) & (c <= cos_outer)
    return np.where(dark, 0.0, inv)


def oriented_bound(p, bmin, bmax, axis, cos_beta, spread=None, plane=None):
    """Bound of the cosine-emitter falloff max(0, n_i . (p - x_i)/|p - x_i|) / |p - x_i|^2.

    axis (k, 3), cos_beta (k,): a cone containing every emitter normal n_i of the cluster.
    Why: the emitter cosine is the cosine between n_i and a vector of the box p - [box]; cos_bound
    bounds it for the fixed axis, widen for any normal of the cone; 1/d^2 <= 1/d_min^2, and the
    product of the two maxima bounds the max of the product (both factors are >= 0).
    spread: optional (lambert (k,), t_max (k,), n_max (k,)), the cluster's spread terms
    (spread.py): the falloff is then also times the spread attenuation, which decreases with the
    angle to the normal, so it is bounded at the smallest angle the cosine bound allows
    (spread.bound_factor); 0 where every light's cone misses p.
    plane (k,), optional: the clusters' back planes (back_planes; -inf: none): the cosine bound
    then also uses the slab (emitter_slab) and its sign (cos_bound): 0 wherever p lies far
    enough behind every light, even inside the box.
    Returns +inf where p is on or inside the box (the apex box then contains 0: cosine bound 1),
    unless the cosine bound is 0 there.
    """
    p, bmin, bmax = _f64(p), _f64(bmin), _f64(bmax)
    lo, hi = _box_to_point(p, bmin, bmax)
    slab = None if plane is None else emitter_slab(p, unit_axes(_f64(axis))[0], plane)
    c = np.clip(widen(cos_bound(axis, lo, hi, slab), cos_beta), 0.0, 1.0)
    factor = c
    if spread is not None:
        factor = c * _spread.bound_factor(c, *spread)
    return _times_inv_d2(factor, _inv_d2(distance2_min(p, bmin, bmax)))


def directional_bound(p):
    """Geometric factor of sun lights: exactly 1 (no distance falloff, no emitter cosine).

    For directional clusters the box is a box of DIRECTIONS (the unit vectors the light travels
    along), and the receiver cosine is bounded by material_bound on `to_light_box(...)`.
    """
    return np.ones(np.shape(p)[:-1])


def to_light_box(dir_bmin, dir_bmax):
    """Box of the directions TO the lights from a box of the directions the light travels along."""
    return -_f64(dir_bmax), -_f64(dir_bmin)


def material_bound(kd, ks, exponent, n, refl, rel_bmin, rel_bmax):
    """Bound (k, 3) of shading.bsdf_cos over all light directions wi of a box.

    rel_bmin, rel_bmax (k, 3): the box of vectors from the shading point to the lights (the
    position box minus p), or for suns `to_light_box(direction box)`.
    Why: bsdf_cos = (kd/pi + ks (e+2)/(2 pi) cos_r^e) cos_n with cos_n = max(0, n.wi), cos_r =
    max(0, refl.wi); both are cosines to a fixed axis, bounded by cos_bound; t -> t^e is
    non-decreasing on [0, 1] for e >= 0 (and 0**0 = 1 as in bsdf_cos); every term is >= 0, so the
    product of the bounds bounds the product. Finite everywhere (a box containing p gives the
    material's peak value).
    """
    exponent, ks = _f64(exponent), _f64(ks)
    cb_n = cos_bound(n, rel_bmin, rel_bmax)
    out = _f64(kd) / np.pi * cb_n[..., None]
    # The lobe's bound only where there is a lobe (most surfaces of most scenes are diffuse).
    glossy = np.nonzero(np.broadcast_to(ks, out.shape).max(axis=-1) > 0.0)[0]
    if len(glossy):
        ks, exponent, refl, rel_bmin, rel_bmax = np.broadcast_arrays(
            ks, exponent[..., None], _f64(refl), _f64(rel_bmin), _f64(rel_bmax)
        )
        e = exponent[glossy, 0]
        cb_r = cos_bound(refl[glossy], rel_bmin[glossy], rel_bmax[glossy])
        lobe = (e + 2.0) / (2.0 * np.pi) * cb_r**e
        out[glossy] += ks[glossy] * (lobe * cb_n[glossy])[..., None]
    return out


# ---------------------------------------------------------------------------- bounding cones
# (The union of two cones, as the light tree merges clusters, has one owner: lighttree.py,
# _cone_union.)
def bounding_cone(dirs):
    """A cone (axis (3,), cos_beta) containing the unit directions dirs (m, 3), m >= 1.

    Axis: the normalised mean direction; cos_beta: the smallest dot with it, minus a few ulps
    (near beta = 0 an error of eps in the cosine is sqrt(eps) ~ 1e-8 rad in angle, enough to put
    a grazing light outside an exactly fitted cone). A zero mean (e.g. opposite directions) gives
    the full sphere: axis +Z, cos_beta = -1.
    """
    dirs = _f64(dirs).reshape(-1, 3)
    mean = dirs.sum(axis=0)
    norm = np.sqrt(_dot(mean, mean))
    if not norm > 1e-12 * len(dirs):
        return np.array([0.0, 0.0, 1.0]), -1.0
    axis = mean / norm
    cos_beta = float(np.min(dirs @ axis)) - _CONE_MARGIN
    return axis, (-1.0 if cos_beta <= -1.0 else min(cos_beta, 1.0))


def child_shares(intensity, left, right):
    """Per node, a factor q with intensity[node, c] <= q x intensity[parent, c] in every channel
    (the largest ratio over the channels the parent has; 0 where it has none; inf for roots and
    where a ratio is not finite), rounded up.

    Why: a node's error bound is linear in its intensity per channel (lightcuts.node_bounds:
    geometric bound x the luminance of material bound x intensity), and a child's box, cone,
    spot and spread terms lie inside its parent's, so parent bound x q bounds the child's error
    too, for the price of a product. The cut takes it where it already says "do not refine"
    (lightcuts.cut_bounds), and computes the child's own bound only elsewhere.
    (1 + 4 eps): the division here and the product with the parent's bound round once each;
    the factor keeps the product above the exact one."""
    share = np.full(len(left), np.inf)
    inner = np.nonzero(left >= 0)[0]
    parent = intensity[inner]
    has = parent > 0.0
    safe = np.where(has, parent, 1.0)
    for side in (left, right):
        child = side[inner]
        with np.errstate(invalid="ignore", over="ignore"):
            q = np.where(has, intensity[child] / safe, 0.0).max(axis=1) * (1.0 + 4.0 * EPS)
        share[child] = np.where(np.isfinite(q), q, np.inf)
    return share
