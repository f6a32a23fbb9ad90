"""Compiled (numba) kernels of multidimensional lightcuts (Walter et al. 2006): gather trees and
the product-graph cut.

A pixel's gather points are its samples' camera hits (over the pixel filter, the lens and the
shutter); each weighs 1 / samples, so the pixel's light is sum_g sum_l w_g I_l M G V (g, l). A
binary *gather tree* per pixel clusters its gather points; a cut through the product graph of the
gather tree and the light forest stands for all (gather point, light) pairs: a pair of clusters
(G, L) is estimated from ONE representative pair (g_G, l_L) as W_G * I_L * (M G V)(g_G, l_L),
with W_G the gather weight and I_L the light intensity of the clusters. The light's
representative is the light tree's (drawn proportionally to intensity), the gather point is
drawn for that light proportionally to weight (gather_rep), so each pair's estimate is unbiased
over the draws; a child that keeps its parent's representatives keeps its value (one new
shadow ray per refinement, as in lightcuts).

Error bound of a pair: W_G * I_L * max over the two clusters of G * M (V <= 1); the maxima come
from the two clusters' bounds together: the box of vectors between the light box and the gather
box (a Minkowski difference) for the distance, the emitter and spot cosines, and the box of
directions to the lights for the receiver cosines, widened by the gather cluster's normal (and
mirror-direction) cones; the material by the cluster's largest kd and ks, and for the Phong
lobe (e + 2) <= (e_max + 2), cos^e <= cos^e_min (cos <= 1). The scalar helpers are the light
cuts' own (cutkernels.py: the same cosine and distance bounds, the same margins).

Refinement is the same wavefront as cutkernels: every round, each pixel refines all its pairs
whose bound is above epsilon x its running estimate (cutkernels._select: the same threshold,
the same max_cut quota, here per pixel), and the new representatives' shadow rays of all
pixels of the tile go to Embree in one call. Which side of a pair to split is the paper's
heuristic: the cluster with the larger spatial extent, a leaf never (here the gather side's
extent also counts its normal cone's spread times the distance to the lights: an edge pixel
whose gather points face two ways is not small).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .cutkernels import (
    _INLINE,
    _JIT,
    EPS,
    L0,
    L1,
    L2,
    _clip,
    _cos_bound,
    _inv_d2,
    _lobe_pow,
    _mn,
    _mx,
    _spread_bound,
    _widen,
)

_CONE_MARGIN = 16.0 * EPS  # bounds.bounding_cone's
_INV_TWO_PI = 1.0 / (2.0 * np.pi)

# Gather node columns. gf: bmin 0-2, bmax 3-5, unit normal-cone axis 6-8, its norm > 0 9,
# normal-cone cos 10, unit mirror-cone axis 11-13, norm > 0 14, mirror-cone cos 15,
# max kd / pi 16-18, max ks 19-21, min exponent 22, max exponent 23, weight 24, max ks over
# channels 25, box diagonal 26, chord of the normal cone 27.
# gi: representative point row 0, left 1, right 2 (-1: leaf), pixel 3, first member 4 (into
# the permutation), member count 5.
GF_COLUMNS = 28
GI_COLUMNS = 6


@njit(**_JIT)
def _splitmix(x):
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = x
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(**_JIT)
def _uniform(key, node, light):
    """A uniform [0, 1) number from (pixel key, pixel-local gather node, light): a counter-based
    hash (splitmix64), so the draw depends on nothing else (tiling, threads, order)."""
    h = _splitmix(np.uint64(key) ^ _splitmix(np.uint64(node) ^ _splitmix(np.uint64(light))))
    return float(h >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(**_JIT)
def gather_rep(g, light, keys, roots_g, gf, gi):
    """The representative gather point (pt_f row) of gather node g for representative light
    `light`: down from g, at each node the left child with probability w_left / w (a hash of
    the pixel, the node and the light), so a point is drawn with probability w_point / W_G --
    and the child a descent passes through has the same representative for that light, which
    is what lets a gather split keep one child's value. Why per light: one representative per
    gather cluster would make every light cluster of the pair's pixel err the same way (the
    light at one point of the pixel's footprint instead of its mean: measured 3.2% mean error
    on a plain floor at 8 samples, against 0.4% per sample); a draw per light decorrelates them."""
    p = gi[g, 3]
    root = roots_g[p]
    k = g
    while gi[k, 1] >= 0:
        left, right = gi[k, 1], gi[k, 2]
        wl = gf[left, 24]
        tot = wl + gf[right, 24]
        go_left = _uniform(keys[p], k - root, light) * tot < wl if tot > 0.0 else True
        k = left if go_left else right
    return gi[k, 0]


@njit(**_JIT)
def _cone(pt_f, perm, a, b, col):
    """(axis x, y, z, ok, cos) of a cone holding the unit vectors pt_f[perm[a:b], col:col+3]:
    bounds.bounding_cone's construction (normalised mean, smallest dot minus a margin; a ~zero
    mean: the whole sphere)."""
    sx = sy = sz = 0.0
    for t in range(a, b):
        r = perm[t]
        sx += pt_f[r, col]
        sy += pt_f[r, col + 1]
        sz += pt_f[r, col + 2]
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    if not norm > 1e-12 * (b - a):
        return 0.0, 0.0, 1.0, 1.0, -1.0
    sx, sy, sz = sx / norm, sy / norm, sz / norm
    c = 1.0
    for t in range(a, b):
        r = perm[t]
        c = _mn(c, pt_f[r, col] * sx + pt_f[r, col + 1] * sy + pt_f[r, col + 2] * sz)
    c -= _CONE_MARGIN
    return sx, sy, sz, 1.0, (-1.0 if c <= -1.0 else _mn(c, 1.0))


@njit(**_JIT)
def _partition(perm, lo, hi, kth, pt_f, axis):
    """Reorder perm[lo:hi] in place so that the kth holds the member that a sort by coordinate
    `axis` would put there, the smaller ones before it and the larger after (quickselect with a
    median-of-three pivot: no allocation, deterministic). Why not a sort: a median split needs
    only the partition, and a per-node argsort allocates (measured: most of the build)."""
    while hi - lo > 1:
        mid = (lo + hi - 1) // 2
        a, b, c = pt_f[perm[lo], axis], pt_f[perm[mid], axis], pt_f[perm[hi - 1], axis]
        pivot = _mx(_mn(a, b), _mn(_mx(a, b), c))  # the median of the three
        i, j = lo, hi - 1
        while i <= j:  # Hoare: [lo, j] <= pivot <= [i, hi)
            while pt_f[perm[i], axis] < pivot:
                i += 1
            while pt_f[perm[j], axis] > pivot:
                j -= 1
            if i <= j:
                perm[i], perm[j] = perm[j], perm[i]
                i += 1
                j -= 1
        if kth <= j:
            hi = j + 1
        elif kth >= i:
            lo = i
        else:
            return


@njit(**_JIT)
def build_gather_trees(start, keys, weight, pt_f, gf, gi, perm, roots):
    """Gather trees of the pixels whose gather points (rows of pt_f, pixel-major) are
    start[p]:start[p + 1] (keys: unused here; gather_rep's draws). Top-down median splits
    along the longest axis of the members' box (_partition; nodes are created parents first);
    then bottom-up: boxes, material extremes and weights from the children, the normal and
    mirror cones from the members (a cone fitted to them is tighter than a union of cones).
    Returns the node count; roots[p] = pixel p's root (-1: no gather point)."""
    n_px = len(start) - 1
    nn = 0
    for p in range(n_px):
        a, b = start[p], start[p + 1]
        if b <= a:
            roots[p] = -1
            continue
        roots[p] = nn
        first = nn
        gi[nn, 3], gi[nn, 4], gi[nn, 5] = p, a, b - a
        nn += 1
        k = first
        while k < nn:  # breadth first: this pixel's nodes are first..nn
            lo, cnt = gi[k, 4], gi[k, 5]
            if cnt == 1:
                gi[k, 1], gi[k, 2] = -1, -1
                k += 1
                continue
            best, axis = -1.0, 0
            for ax in range(3):
                vmin, vmax = np.inf, -np.inf
                for t in range(lo, lo + cnt):
                    v = pt_f[perm[t], ax]
                    vmin, vmax = _mn(vmin, v), _mx(vmax, v)
                if vmax - vmin > best:
                    best, axis = vmax - vmin, ax
            half = cnt // 2
            _partition(perm, lo, lo + cnt, lo + half, pt_f, axis)
            for side in range(2):
                c = nn
                gi[c, 3] = p
                gi[c, 4] = lo if side == 0 else lo + half
                gi[c, 5] = half if side == 0 else cnt - half
                gi[k, 1 + side] = c
                nn += 1
            k += 1
        for k in range(nn - 1, first - 1, -1):  # children before parents
            lo, cnt = gi[k, 4], gi[k, 5]
            hi = lo + cnt
            if gi[k, 1] < 0:  # a leaf: its point
                r = perm[lo]
                for q in range(3):
                    gf[k, q] = gf[k, 3 + q] = pt_f[r, q]
                    gf[k, 16 + q], gf[k, 19 + q] = pt_f[r, 28 + q], pt_f[r, 15 + q]
                gf[k, 22] = gf[k, 23] = pt_f[r, 18]
                gf[k, 24], gf[k, 25] = weight[r], pt_f[r, 44]
            else:  # box, material extremes and weight from the two children
                c0, c1 = gi[k, 1], gi[k, 2]
                for q in range(3):
                    gf[k, q] = _mn(gf[c0, q], gf[c1, q])
                    gf[k, 3 + q] = _mx(gf[c0, 3 + q], gf[c1, 3 + q])
                    gf[k, 16 + q] = _mx(gf[c0, 16 + q], gf[c1, 16 + q])
                    gf[k, 19 + q] = _mx(gf[c0, 19 + q], gf[c1, 19 + q])
                gf[k, 22] = _mn(gf[c0, 22], gf[c1, 22])
                gf[k, 23] = _mx(gf[c0, 23], gf[c1, 23])
                gf[k, 24] = gf[c0, 24] + gf[c1, 24]
                gf[k, 25] = _mx(gf[c0, 25], gf[c1, 25])
            d0, d1, d2 = gf[k, 3] - gf[k, 0], gf[k, 4] - gf[k, 1], gf[k, 5] - gf[k, 2]
            gf[k, 26] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            gf[k, 6], gf[k, 7], gf[k, 8], gf[k, 9], gf[k, 10] = _cone(pt_f, perm, lo, hi, 20)
            gf[k, 11], gf[k, 12], gf[k, 13], gf[k, 14], gf[k, 15] = _cone(pt_f, perm, lo, hi, 24)
            gf[k, 27] = math.sqrt(_mx(2.0 * (1.0 - gf[k, 10]), 0.0))
            gi[k, 0] = perm[lo] if gi[k, 1] < 0 else -1  # (internal: gather_rep, per light)
    return nn


@njit(**_INLINE)
def _cone_cos(gf, g, col, l0, l1, l2, h0, h1, h2):
    """Upper bound of the cosine between any axis of gather cluster g's cone and any vector of
    the box [l, h]: the cone is gf[g, col : col + 5] (unit axis, its norm > 0, cos of its half
    angle): the normals' at col 6, the mirror directions' at col 11."""
    return _widen(
        _cos_bound(
            gf[g, col + 3] != 0.0,
            gf[g, col],
            gf[g, col + 1],
            gf[g, col + 2],
            l0,
            l1,
            l2,
            h0,
            h1,
            h2,
        ),
        gf[g, col + 4],
    )


@njit(**_JIT)
def pair_bounds(eg, el, out, gf, gi, node_f, node_i, set_f):
    """out[k] = error bound (luminance) of the pair (gather node eg[k], light node el[k]):
    W_G x max over both clusters of G x (M . I_L). 0 for a pair of leaves (its estimate is
    exact); +inf where the boxes touch (no finite distance bound: refine)."""
    for k in range(len(eg)):
        g = eg[k]
        nd = el[k]
        if gi[g, 1] < 0 and node_i[nd, 4] < 0:
            out[k] = 0.0
            continue
        s = node_i[nd, 0]
        kind = set_f[s, 0]
        glo0, glo1, glo2 = gf[g, 0], gf[g, 1], gf[g, 2]
        ghi0, ghi1, ghi2 = gf[g, 3], gf[g, 4], gf[g, 5]
        lo0, lo1, lo2 = node_f[nd, 0], node_f[nd, 1], node_f[nd, 2]
        hi0, hi1, hi2 = node_f[nd, 3], node_f[nd, 4], node_f[nd, 5]
        if kind == 2.0:  # suns: the box is of directions; to the lights: its negative
            geo = 1.0
            rl0, rl1, rl2, rh0, rh1, rh2 = -hi0, -hi1, -hi2, -lo0, -lo1, -lo2
        else:
            # Nearest distance between the boxes (per axis: the gap, 0 where they overlap).
            d0 = _mx(_mx(lo0 - ghi0, glo0 - hi0), 0.0)
            d1 = _mx(_mx(lo1 - ghi1, glo1 - hi1), 0.0)
            d2 = _mx(_mx(lo2 - ghi2, glo2 - hi2), 0.0)
            inv = _inv_d2(d0 * d0 + d1 * d1 + d2 * d2)
            # Vectors from a light to a gather point: the box [glo - hi, ghi - lo].
            al0, al1, al2 = glo0 - hi0, glo1 - hi1, glo2 - hi2
            ah0, ah1, ah2 = ghi0 - lo0, ghi1 - lo1, ghi2 - lo2
            # (the emitters' or spots' cone: node_f's axis 16-19 and cos 9, not contiguous)
            c = 1.0
            if kind == 1.0 or node_i[nd, 1] != 0:
                slab = np.inf
                if kind == 1.0:
                    # The emitters' slab (bounds.emitter_slab) for the whole gather box: the
                    # largest u . p over it, each coordinate's larger product, and its |p|_1
                    # from the larger magnitudes: the same rounding argument.
                    pl = node_f[nd, 21]
                    u0, u1, u2 = node_f[nd, 16], node_f[nd, 17], node_f[nd, 18]
                    up = _mx(u0 * glo0, u0 * ghi0) + _mx(u1 * glo1, u1 * ghi1)
                    up = up + _mx(u2 * glo2, u2 * ghi2)
                    pa = _mx(abs(glo0), abs(ghi0)) + _mx(abs(glo1), abs(ghi1))
                    pa = pa + _mx(abs(glo2), abs(ghi2))
                    slab = (up - pl) + 8.0 * EPS * (pa + abs(pl))
                c = _widen(
                    _cos_bound(
                        node_f[nd, 19] != 0.0,
                        node_f[nd, 16],
                        node_f[nd, 17],
                        node_f[nd, 18],
                        al0,
                        al1,
                        al2,
                        ah0,
                        ah1,
                        ah2,
                        slab,
                        kind == 1.0,
                    ),
                    node_f[nd, 9],
                )
            if kind == 0.0:
                geo = inv
                co = node_f[nd, 10]
                if node_i[nd, 1] != 0 and co >= -1.0 and c <= co:
                    geo = 0.0
            else:
                c = _clip(c, 0.0, 1.0)
                factor = c
                if set_f[s, 5] != 0.0:
                    factor = c * _spread_bound(
                        c, node_i[nd, 2] != 0, node_f[nd, 14], node_f[nd, 15]
                    )
                geo = factor * inv if factor > 0.0 else 0.0
                if set_f[s, 1] > 0.0:
                    geo = _mn(geo, 1.0 / set_f[s, 1])
            rl0, rl1, rl2, rh0, rh1, rh2 = -ah0, -ah1, -ah2, -al0, -al1, -al2
        if geo == 0.0:
            out[k] = 0.0
            continue
        cb_n = _clip(_cone_cos(gf, g, 6, rl0, rl1, rl2, rh0, rh1, rh2), 0.0, 1.0)
        dif = set_f[s, 3] != 0.0
        m0 = (gf[g, 16] if dif else 0.0) * cb_n
        m1 = (gf[g, 17] if dif else 0.0) * cb_n
        m2 = (gf[g, 18] if dif else 0.0) * cb_n
        if set_f[s, 4] != 0.0 and gf[g, 25] > 0.0:
            cb_r = _clip(_cone_cos(gf, g, 11, rl0, rl1, rl2, rh0, rh1, rh2), 0.0, 1.0)
            lc = (gf[g, 23] + 2.0) * _INV_TWO_PI * _lobe_pow(cb_r, gf[g, 22]) * cb_n
            lc *= 1.0 + 64.0 * EPS  # the pow and the products' rounding
            m0 += gf[g, 19] * lc
            m1 += gf[g, 20] * lc
            m2 += gf[g, 21] * lc
        mi = (m0 * node_f[nd, 11]) * L0 + (m1 * node_f[nd, 12]) * L1 + (m2 * node_f[nd, 13]) * L2
        out[k] = gf[g, 24] * geo * mi * (1.0 + 8.0 * EPS) if mi > 0.0 else 0.0


@njit(**_JIT)
def _split_light(g, nd, gf, gi, node_f, node_i):
    """The paper's choice of which cluster of a pair to split: the larger one, never a leaf.
    Size of a light cluster: its box diagonal (for suns, a box of directions: times the unit
    distance); of a gather cluster: its box diagonal plus its normal cone's chord times the
    distance between the clusters (its spread of orientations seen as a spread of positions)."""
    if gi[g, 1] < 0:
        return True
    if node_i[nd, 4] < 0:
        return False
    d0 = node_f[nd, 3] - node_f[nd, 0]
    d1 = node_f[nd, 4] - node_f[nd, 1]
    d2 = node_f[nd, 5] - node_f[nd, 2]
    size_l = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    c0 = 0.5 * (node_f[nd, 3] + node_f[nd, 0] - gf[g, 3] - gf[g, 0])
    c1 = 0.5 * (node_f[nd, 4] + node_f[nd, 1] - gf[g, 4] - gf[g, 1])
    c2 = 0.5 * (node_f[nd, 5] + node_f[nd, 2] - gf[g, 5] - gf[g, 2])
    dist = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    size_g = gf[g, 26] + gf[g, 27] * dist
    return size_l >= size_g


@njit(**_JIT)
def _split_light_dir(g, nd, gf, gi, node_f, node_i):
    """_split_light for sun clusters (a box of directions): compare angular spreads."""
    if gi[g, 1] < 0:
        return True
    if node_i[nd, 4] < 0:
        return False
    d0 = node_f[nd, 3] - node_f[nd, 0]
    d1 = node_f[nd, 4] - node_f[nd, 1]
    d2 = node_f[nd, 5] - node_f[nd, 2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= gf[g, 27]


@njit(**_JIT)
def expand(
    cand,
    ent_p,
    ent_g,
    ent_l,
    ent_r,
    ent_u,
    ent_v,
    child_g,
    child_l,
    child_r,
    child_p,
    child_u,
    child_v,
    child_b,
    fresh_l,
    fresh_p,
    fresh_r,
    keys,
    roots_g,
    gf,
    gi,
    node_f,
    node_i,
    set_f,
):
    """Children of the candidate pairs (left at 2j, right at 2j + 1); children that keep their
    parent's representative pair keep its value; the others are listed as fresh (light, point
    row, child row) for cutkernels._contrib. Returns the fresh count; bounds are done after."""
    nf = 0
    for j in range(len(cand)):
        e = cand[j]
        g, nd = ent_g[e], ent_l[e]
        rep_g, rep_l = ent_r[e], node_i[nd, 3]
        if set_f[node_i[nd, 0], 0] == 2.0:
            split_l = _split_light_dir(g, nd, gf, gi, node_f, node_i)
        else:
            split_l = _split_light(g, nd, gf, gi, node_f, node_i)
        for side in range(2):
            jj = 2 * j + side
            child_p[jj] = ent_p[e]
            if split_l:
                cg, cl = g, node_i[nd, 4 + side]
            else:
                cg, cl = gi[g, 1 + side], nd
            child_g[jj], child_l[jj] = cg, cl
            lc = node_i[cl, 3]
            # (a light split keeps the gather point for the light it keeps)
            rg = rep_g if (cg == g and lc == rep_l) else gather_rep(cg, lc, keys, roots_g, gf, gi)
            child_r[jj] = rg
            if rg == rep_g and lc == rep_l:
                child_u[jj, 0], child_u[jj, 1], child_u[jj, 2] = (
                    ent_u[e, 0],
                    ent_u[e, 1],
                    ent_u[e, 2],
                )
                child_v[jj] = ent_v[e]
            else:
                fresh_l[nf], fresh_p[nf], fresh_r[nf] = lc, rg, jj
                nf += 1
    return nf


@njit(**_JIT)
def init_entries(
    roots_g, roots_l, keys, ent_p, ent_g, ent_l, ent_r, fresh_l, fresh_p, gf, gi, node_i
):
    """The initial cut: (pixel root, light root) for every pixel with gather points and every
    tree. Returns the entry count (fresh_l / fresh_p: their representative pairs)."""
    k = 0
    for p in range(len(roots_g)):
        g = roots_g[p]
        if g < 0:
            continue
        for r in range(len(roots_l)):
            ent_p[k], ent_g[k], ent_l[k] = p, g, roots_l[r]
            lr = node_i[roots_l[r], 3]
            ent_r[k] = gather_rep(g, lr, keys, roots_g, gf, gi)
            fresh_l[k], fresh_p[k] = lr, ent_r[k]
            k += 1
    return k


@njit(**_JIT)
def add_totals(k, ent_p, ent_g, ent_l, ent_u, gf, node_f, total):
    for e in range(k):
        p, g, nd = ent_p[e], ent_g[e], ent_l[e]
        w = gf[g, 24]
        for c in range(3):
            total[p, c] += w * (ent_u[e, c] * node_f[nd, 11 + c])


@njit(**_JIT)
def apply(
    cand,
    cand_t,
    n_ent,
    n_live,
    live,
    live_b,
    live_p,
    child_g,
    child_l,
    child_r,
    child_p,
    child_u,
    child_v,
    child_b,
    ent_p,
    ent_g,
    ent_l,
    ent_r,
    ent_u,
    ent_b,
    ent_v,
    gf,
    node_f,
    total,
    size,
    acc,
):
    """Running estimates (this round's deltas summed per pixel, then added), cut sizes, and the
    entries: the left child over its parent, the right one appended (and made live); the live
    copies of bounds and pixels follow (cutkernels._select's layout: cand_t, the candidates'
    positions in `live`)."""
    acc[:] = 0.0
    for j in range(len(cand)):
        e = cand[j]
        p = ent_p[e]
        wp = gf[ent_g[e], 24]
        for side in range(2):
            jj = 2 * j + side
            w = gf[child_g[jj], 24]
            for q in range(3):
                acc[p, q] += w * (child_u[jj, q] * node_f[child_l[jj], 11 + q])
        for q in range(3):
            acc[p, q] -= wp * (ent_u[e, q] * node_f[ent_l[e], 11 + q])
    for i in range(len(size)):
        for q in range(3):
            total[i, q] += acc[i, q]
    for j in range(len(cand)):
        jl, jr = 2 * j, 2 * j + 1
        e = cand[j]
        size[ent_p[e]] += 1
        ent_g[e], ent_l[e], ent_b[e], ent_v[e] = child_g[jl], child_l[jl], child_b[jl], child_v[jl]
        ent_r[e] = child_r[jl]
        ent_u[e, 0], ent_u[e, 1], ent_u[e, 2] = child_u[jl, 0], child_u[jl, 1], child_u[jl, 2]
        a = n_ent + j
        ent_p[a], ent_g[a], ent_l[a], ent_r[a] = child_p[jr], child_g[jr], child_l[jr], child_r[jr]
        ent_b[a], ent_v[a] = child_b[jr], child_v[jr]
        ent_u[a, 0], ent_u[a, 1], ent_u[a, 2] = child_u[jr, 0], child_u[jr, 1], child_u[jr, 2]
        live[n_live + j] = a
        live_b[cand_t[j]] = child_b[jl]
        live_b[n_live + j], live_p[n_live + j] = child_b[jr], child_p[jr]
    return n_ent + len(cand)


@njit(**_JIT)
def finish(
    n_ent, n_nodes, ent_p, ent_g, ent_l, ent_u, ent_b, gf, gi, node_f, node_i, set_f, out, ratio
):
    """Per gather point (row of out: direct + indirect 0-2, indirect 3-5) from the final cut: a
    pair's I_L x (M G V)(rep) belongs to every gather point of its cluster, so it is added at the
    gather node and pushed down to the leaves (parents are created before children). A
    point's value x its weight summed over the pixel is the pixel's estimate. ratio[p]: the
    largest final bound / the pixel's estimate (luminance)."""
    n_px = len(ratio)
    node_acc = np.zeros((n_nodes, 6))
    total = np.zeros((n_px, 3))
    worst = np.zeros(n_px)
    for e in range(n_ent):
        g, nd, p = ent_g[e], ent_l[e], ent_p[e]
        ind = set_f[node_i[nd, 0], 6] != 0.0
        w = gf[g, 24]
        for q in range(3):
            v = ent_u[e, q] * node_f[nd, 11 + q]
            node_acc[g, q] += v
            if ind:
                node_acc[g, 3 + q] += v
            total[p, q] += w * v
        worst[p] = _mx(worst[p], ent_b[e])
    for k in range(n_nodes):
        if gi[k, 1] >= 0:
            for side in range(2):
                c = gi[k, 1 + side]
                for q in range(6):
                    node_acc[c, q] += node_acc[k, q]
        else:
            r = gi[k, 0]
            for q in range(6):
                out[r, q] = node_acc[k, q]
    for i in range(n_px):
        lum = total[i, 0] * L0 + total[i, 1] * L1 + total[i, 2] * L2
        if lum > 0.0:
            ratio[i] = worst[i] / lum
        else:
            ratio[i] = np.inf if worst[i] > 0.0 else 0.0
