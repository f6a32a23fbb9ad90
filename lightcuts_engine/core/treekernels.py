"""Compiled (numba) loops of the fast light-tree builder (lighttree._build_fast_compiled).

Why: the NumPy builder spends its time on temporaries of the window search (8 offsets x every
cluster x every round) and on the 6-D Morton key's 60 passes; at 1M lights with spots that was
~4.4 s. These loops do the same arithmetic per element in registers.

Same tree bytes as the NumPy builder, by construction: the pair metric here is
lighttree._pair_metric operation for operation (+, -, *, sqrt, min, max only: IEEE-exact on
every machine, no FMA contraction without fastmath), the tie rules and the order of updates are
the NumPy loop's, and everything that takes a transcendental function (the cone unions, the cone
terms' cos/sin) or a random draw stays in NumPy, called by the caller between these kernels.

Arrays are passed whole; per-pair work is inlined in the loops (a numba helper taking arrays pays
~110 ns of reference counting per call, GUIDE section 7).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_JIT = dict(nogil=True, cache=True, error_model="numpy")


@njit(**_JIT)
def _mx(a, b):  # np.maximum's choice (a on ties and NaN)
    return a if (a >= b or a != a) else b


@njit(**_JIT)
def _mn(a, b):  # np.minimum's choice
    return a if (a <= b or a != a) else b


@njit(**_JIT)
def morton_key(points, normals, bits):
    """lighttree._morton_order's codes without its temporaries: the points (N, 3), or the 6-D
    key of points / their largest extent and the normals (N, 3; empty: 3-D). Same operations:
    the same grid coordinates and codes."""
    n = points.shape[0]
    six = normals.shape[0] > 0
    dims = 6 if six else 3
    div = 1.0
    if six:  # ext = max over axes of (max - min) of the points
        ext = 0.0
        for d in range(3):
            a = points[0, d]
            b = points[0, d]
            for i in range(1, n):
                a = _mn(a, points[i, d])
                b = _mx(b, points[i, d])
            ext = _mx(ext, b - a) if d else b - a
        div = ext if ext > 0 else 1.0
    lo = np.empty(dims)
    hi = np.empty(dims)
    for d in range(dims):
        for i in range(n):
            v = (
                points[i, d] / div
                if d < 3 and six
                else (points[i, d] if d < 3 else normals[i, d - 3])
            )
            if i == 0:
                lo[d] = v
                hi[d] = v
            else:
                lo[d] = _mn(lo[d], v)
                hi[d] = _mx(hi[d], v)
    span = hi[0] - lo[0]
    for d in range(1, dims):
        span = _mx(span, hi[d] - lo[d])
    scale = (2**bits - 1) / span if span > 0.0 else 0.0
    top = float(2**bits - 1)
    code = np.zeros(n, np.uint64)
    for i in range(n):
        c = np.uint64(0)
        for d in range(dims):
            v = (
                points[i, d] / div
                if d < 3 and six
                else (points[i, d] if d < 3 else normals[i, d - 3])
            )
            v = _mn(_mx((v - lo[d]) * scale, 0.0), top)
            q = np.uint64(v)
            for b in range(bits):
                c |= ((q >> np.uint64(b)) & np.uint64(1)) << np.uint64(dims * b + d)
        code[i] = c
    return code


@njit(**_JIT)
def leaf_clusters(order, points, weight, axis, theta, any_spot, omni, half_pi_cos, lo, hi, w, cone):
    """The first round's cluster arrays, leaves in Morton order: lighttree._build_fast's
    gathers and _cone_terms of leaves (whose half-angle is 0 or pi, _leaf_cones) in one pass."""
    with_cone = cone.shape[1] > 0
    for i in range(len(order)):
        k = order[i]
        for d in range(3):
            lo[d, i] = points[k, d]
            hi[d, i] = points[k, d]
        w[i] = weight[k]
        if with_cone:
            for d in range(3):
                cone[d, i] = axis[k, d]
            if theta[k] >= np.pi:
                cone[3, i], cone[4, i], cone[5, i] = half_pi_cos, 1.0, -1.0
            else:
                cone[3, i], cone[4, i], cone[5, i] = 1.0, 0.0, 1.0
            cone[6, i] = 1.0 if (omni and not any_spot[k]) else 0.0


@njit(**_JIT)
def argsort_codes(code):
    """np.argsort(code, kind="stable") for uint64 codes: an LSD radix sort, 16 bits a pass
    (a stable sort has one answer, so this is that permutation)."""
    n = len(code)
    idx = np.arange(n)
    key = code.copy()
    idx2 = np.empty(n, np.int64)
    key2 = np.empty(n, np.uint64)
    mask = np.uint64(0xFFFF)
    for p in range(4):
        shift = np.uint64(16 * p)
        count = np.zeros(65537, np.int64)
        for i in range(n):
            count[np.int64((key[i] >> shift) & mask) + 1] += 1
        if count.max() == n:  # every code has the same digit: this pass changes nothing
            continue
        for d in range(65536):
            count[d + 1] += count[d]
        for i in range(n):
            d = np.int64((key[i] >> shift) & mask)
            j = count[d]
            count[d] = j + 1
            idx2[j] = idx[i]
            key2[j] = key[i]
        idx, idx2 = idx2, idx
        key, key2 = key2, key
    return idx


@njit(**_JIT)
def best_partners(lo, hi, w, cone, c2, window, k, best_p):
    """best_p[:k]: each live cluster's cheapest partner among its `window` neighbours on each
    side, with lighttree._build_fast's tie rules and update order (offset by offset; per offset
    first every element as the upper of its pair, then as the lower)."""
    best_m = np.full(k, np.inf)
    best_p[:k] = -1
    buf = np.empty(k)
    for j in range(1, min(window, k - 1) + 1):
        for e in range(k - j):
            f = e + j
            s = 0.0
            for d in range(3):
                x = _mx(hi[d, e], hi[d, f]) - _mn(lo[d, e], lo[d, f])
                x = x * x
                s = x if d == 0 else s + x
            if c2 > 0.0:
                free_a = cone[6, e] > 0.5
                free_b = cone[6, f] > 0.5
                if free_a and free_b:
                    t = 0.0
                elif free_a or free_b:
                    t = 2.0
                else:  # lighttree._merged_cos
                    dot = cone[0, e] * cone[0, f] + cone[1, e] * cone[1, f]
                    dot = dot + cone[2, e] * cone[2, f]
                    dot = _mn(_mx(dot, -1.0), 1.0)
                    cd = np.sqrt((1.0 + dot) * 0.5)
                    sd = np.sqrt((1.0 - dot) * 0.5)
                    ch = cone[3, e] * cone[3, f] - cone[4, e] * cone[4, f]
                    sh = cone[4, e] * cone[3, f] + cone[3, e] * cone[4, f]
                    ct = ch * cd - sh * sd
                    st = sh * cd + ch * sd
                    if st < 0.0:
                        ct = -1.0
                    t = 1.0 - _mn(ct, _mn(cone[5, e], cone[5, f]))
                s = s + c2 * t * t
            m = (w[e] + w[f]) * s
            buf[e] = m
            if m < best_m[f]:  # element e + j, partner e: nearer candidates win ties
                best_m[f] = m
                best_p[f] = e
        odd = j % 2 == 1
        for e in range(k - j):
            m = buf[e]
            fm = best_m[e]
            upd = m < fm
            if odd and not upd and m == fm and best_p[e] == e - j and e % 2 == 0:
                upd = True
            if upd:
                best_m[e] = m
                best_p[e] = e + j


@njit(**_JIT)
def merge(
    first,
    second,
    u,
    node,
    lo,
    hi,
    w,
    new0,
    bmin,
    bmax,
    intensity,
    weight,
    rep,
    left,
    right,
    has_spot,
    any_spot,
    cos_outer_min,
    spread_lambert,
    spread_tan,
    spread_norm,
    theta,
    axis,
):
    """Nodes new0 + q merging clusters first[q] and second[q] (lighttree._Nodes.merge, field by
    field, with the representative drawn from u[q]); the cluster arrays at first[q] become the
    merged cluster. Returns the q whose children both have a bounded cone: their cone union is
    the caller's (NumPy, as the NumPy builder's)."""
    nm = len(first)
    bounded = np.empty(nm, np.int64)
    nb = 0
    for q in range(nm):
        a = first[q]
        b = second[q]
        nl = node[a]
        nr = node[b]
        nw = new0 + q
        left[nw] = nl
        right[nw] = nr
        for d in range(3):
            lo_d = _mn(lo[d, a], lo[d, b])
            hi_d = _mx(hi[d, a], hi[d, b])
            bmin[nw, d] = lo_d
            bmax[nw, d] = hi_d
            lo[d, a] = lo_d
            hi[d, a] = hi_d
            intensity[nw, d] = intensity[nl, d] + intensity[nr, d]
        spread_lambert[nw] = spread_lambert[nl] or spread_lambert[nr]
        spread_tan[nw] = _mx(spread_tan[nl], spread_tan[nr])
        spread_norm[nw] = _mx(spread_norm[nl], spread_norm[nr])
        wl = w[a]
        tot = wl + w[b]
        weight[nw] = tot
        w[a] = tot
        pick_left = (u[q] * tot < wl) if tot > 0.0 else True
        rep[nw] = rep[nl] if pick_left else rep[nr]
        has_spot[nw] = has_spot[nl] and has_spot[nr]
        any_spot[nw] = any_spot[nl] or any_spot[nr]
        cos_outer_min[nw] = _mn(cos_outer_min[nl], cos_outer_min[nr])
        theta[nw] = np.pi
        for d in range(3):
            axis[nw, d] = axis[nl, d]
        if theta[nl] < np.pi and theta[nr] < np.pi:
            bounded[nb] = q
            nb += 1
        node[a] = nw
    return bounded[:nb]


@njit(**_JIT)
def compact(second, node, lo, hi, w, cone, k):
    """Drop the clusters at positions `second` (merged into their partner), keeping the order;
    returns the new number of live clusters."""
    gone = np.zeros(k, np.bool_)
    for q in range(len(second)):
        gone[second[q]] = True
    rows = cone.shape[0] if cone.shape[1] else 0
    out = 0
    for i in range(k):
        if gone[i]:
            continue
        if out != i:
            node[out] = node[i]
            w[out] = w[i]
            for d in range(3):
                lo[d, out] = lo[d, i]
                hi[d, out] = hi[d, i]
            for r in range(rows):
                cone[r, out] = cone[r, i]
        out += 1
    return out


# ------------------------------------------------------------------ cone union, in stages
# lighttree._cone_union split where it takes a transcendental function: the caller runs
# np.arctan2 / np.cos / np.sin between the stages on the arrays these return, so the compiled
# builder gets the NumPy builder's bits (NumPy's SIMD arctan2 is not libm's).
@njit(**_JIT)
def union_stage1(new, left, right, axis, y, x):
    """|a x b| and a . b of the children's axes (_angle's atan2 arguments)."""
    for q in range(len(new)):
        i, j = left[new[q]], right[new[q]]
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        b0, b1, b2 = axis[j, 0], axis[j, 1], axis[j, 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        y[q] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        x[q] = a0 * b0 + a1 * b1 + a2 * b2


@njit(**_JIT)
def union_stage2(new, left, right, axis, theta, x, th_d, u, th_r):
    """The unit direction u from a towards b (or any perpendicular) and the rotation th_r."""
    for q in range(len(new)):
        i, j = left[new[q]], right[new[q]]
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        dot = x[q]
        u0 = axis[j, 0] - dot * a0
        u1 = axis[j, 1] - dot * a1
        u2 = axis[j, 2] - dot * a2
        un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if un > 1e-9:
            u[0, q], u[1, q], u[2, q] = u0 / un, u1 / un, u2 / un
        else:  # conversion.tangent_frame's first tangent (its owner), inlined
            if abs(a0) < 0.9:
                e0, e1, e2 = 1.0, 0.0, 0.0
            else:
                e0, e1, e2 = 0.0, 1.0, 0.0
            p0 = a1 * e2 - a2 * e1
            p1 = a2 * e0 - a0 * e2
            p2 = a0 * e1 - a1 * e0
            pn = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
            u[0, q], u[1, q], u[2, q] = p0 / pn, p1 / pn, p2 / pn
        th_o = (theta[i] + th_d[q] + theta[j]) * 0.5
        th_r[q] = th_o - theta[i]


@njit(**_JIT)
def union_stage3(new, left, right, axis, theta, th_d, u, c, s, w, full, y2, x2, y3, x3):
    """The new axis w, whether the union is the whole sphere, and the atan2 arguments of the
    angles from w to both children's axes."""
    for q in range(len(new)):
        i, j = left[new[q]], right[new[q]]
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        b0, b1, b2 = axis[j, 0], axis[j, 1], axis[j, 2]
        w0 = c[q] * a0 + s[q] * u[0, q]
        w1 = c[q] * a1 + s[q] * u[1, q]
        w2 = c[q] * a2 + s[q] * u[2, q]
        wn = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        th_o = (theta[i] + th_d[q] + theta[j]) * 0.5
        f = th_o >= np.pi or wn < 0.5
        full[q] = f
        if not f:
            w0, w1, w2 = w0 / wn, w1 / wn, w2 / wn
        w[0, q], w[1, q], w[2, q] = w0, w1, w2
        c0 = w1 * a2 - w2 * a1
        c1 = w2 * a0 - w0 * a2
        c2 = w0 * a1 - w1 * a0
        y2[q] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        x2[q] = w0 * a0 + w1 * a1 + w2 * a2
        c0 = w1 * b2 - w2 * b1
        c1 = w2 * b0 - w0 * b2
        c2 = w0 * b1 - w1 * b0
        y3[q] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        x3[q] = w0 * b0 + w1 * b1 + w2 * b2


@njit(**_JIT)
def union_stage4(new, left, right, axis, theta, th_d, w, full, t2, t3, pad):
    """The union's axis and half-angle into the merged nodes (_cone_union's selection)."""
    for q in range(len(new)):
        nw = new[q]
        i, j = left[nw], right[nw]
        th_a, th_b = theta[i], theta[j]
        a_holds = th_d[q] + th_b <= th_a
        b_holds = (not a_holds) and th_d[q] + th_a <= th_b
        th_w = _mn(_mx(t2[q] + th_a, t3[q] + th_b) + pad, np.pi)
        if a_holds:
            th, src = th_a, i
        elif b_holds:  # the whole sphere too keeps a's axis, as _cone_union does
            th, src = th_b, (i if full[q] else j)
        elif full[q]:
            th, src = np.pi, i
        else:
            th, src = th_w, -1
        theta[nw] = th
        for d in range(3):
            axis[nw, d] = axis[src, d] if src >= 0 else w[d, q]


@njit(**_JIT)
def back_planes(unit, pos, first, last, out):
    """bounds.back_planes (see there), one cluster at a time: min_i fl(u . x_i) and
    max_i |x_i|_1 over its lights, in the same operations (min and max are exact), then the
    same final subtraction: the same bits."""
    eps = np.finfo(np.float64).eps
    for j in range(len(first)):
        u0, u1, u2 = unit[j, 0], unit[j, 1], unit[j, 2]
        mn = np.inf
        x1 = 0.0
        for q in range(first[j], last[j]):
            x, y, z = pos[q, 0], pos[q, 1], pos[q, 2]
            mn = _mn(mn, u0 * x + u1 * y + u2 * z)
            x1 = _mx(x1, (abs(x) + abs(y)) + abs(z))
        out[j] = mn - 8.0 * eps * x1
