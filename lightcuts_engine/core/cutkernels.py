"""Compiled (numba) lightcut kernels: the same cut as lightcuts._cut_tile, per entry in a loop.

Why: the NumPy path pays per element for temporaries, gathers and tiny reductions (~585 ns per
bounded entry, issue #11); a loop over entries does the same arithmetic in registers. The rounds
are the NumPy path's, unchanged: every round selects the entries whose bound is above
epsilon x the point's running total (the 1/8 quota where the size cap binds, largest bound first,
ties in entry order), splits them (left child in place, right child appended, a child inherits
its parent's representative), and traces the new representatives' shadow rays in ONE Embree call
from Python (embreex releases the GIL; the kernels are `nogil` too, so tiles run on threads).
Each round is two kernel calls around that Embree call: `_expand` (children, their bounds, their
unshadowed contributions and shadow rays) and `_apply` (visibility, running totals, entries).

Formulas mirror bounds.py, lightset.py (falloff), spread.py and shading.py term by term, in the
same order of operations; they differ from NumPy only where NumPy itself does not round as plain
C does (einsum and `@` use FMA / BLAS kernels, np.power uses SIMD pow): at most an ulp or two, so
pixels agree to ~1e-15 and cut decisions are identical unless a bound ties its threshold to the
last bit. The bounds stay conservative either way (their margins are many ulps).

Inner-loop helpers take scalars only: a numba helper taking arrays pays ~110 ns of reference
counting per call (GUIDE section 7). error_model="numpy": IEEE division (x / 0 = inf) as NumPy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bounds import unit_axes

_JIT = dict(nogil=True, cache=True, error_model="numpy")
# Scalar helpers are inlined in Numba's IR. Left to LLVM, some calls stayed calls: perf of a
# cut stage found _mx, _pmx, _job and others running as functions of their own (~8% of its
# samples), and a loop with a call in it is not vectorised (_cos_bound_jobs). Inlining keeps
# the same operations, so the same bits.
_INLINE = dict(_JIT, inline="always")
# Indices read from arrays are cast to unsigned before they index (_U(x)): numba wraps a signed
# index (x < 0: x + len) with a compare and a select at every access, and LLVM cannot drop it
# for a value loaded from memory. No index here is negative (leaf children, -1, are tested
# before they are used). Measured in one run (best of 3-4): the cut stage ~5% faster on the
# bunnies 100k scene, ~10% on the demo, within noise at 10k. An unsigned value only indexes or
# is stored: uint64 with int64 arithmetic gives float64 in numba.
_U = np.uint64

EPS = np.finfo(np.float64).eps
_ABS_MARGIN = 32.0 * EPS
_REL_MARGIN = 16.0 * EPS
_PI = np.pi
_TWO_PI = 2.0 * np.pi
# color.LUMINANCE, copied: numba freezes globals when it compiles, and its cache only
# watches this file. tests/core/test_owners.py checks the copy against the owner.
L0, L1, L2 = 0.2126729, 0.7151522, 0.0721750

# Column layout of the packed arrays (pack_forest / pack_points).
# node_f: bmin 0-2, bmax 3-5, cone axis 6-8, cone cos 9, cos_outer_min 10, intensity 11-13,
#         spread tan 14, spread norm 15, unit cone axis 16-18, its norm > 0 19, child share 20
#         (bounds.child_shares), back plane 21 (bounds.back_planes; -inf: none);
# node_i: set 0, has_spot 1, spread lambert 2, rep 3, left 4, right 5
# light_f: position 0-2, direction 3-5, cos_outer 6, blend 7, spread tan 8, spread norm 9
# set_f: kind 0 (0 omni, 1 oriented, 2 directional), clamp2 1, shadow 2, diffuse 3, glossy 4,
#        has spread 5, indirect 6, 1 / clamp2 7 (0 without a clamp)
# pt_f: position 0-2, normal 3-5, geo normal 6-8, refl 9-11, kd 12-14, ks 15-17, exponent 18,
#       ray offset 19, unit normal 20-22 (norm > 0: 23), unit refl 24-26 (norm > 0: 27),
#       kd / pi 28-30, (exponent + 2) / 2 pi 31, normal frame t1 32-34, t2 35-37,
#       refl frame t1 38-40, t2 41-43, max(ks) 44, finite exponent >= 0 and finite ks 45
KIND_CODE = {"omni": 0, "oriented": 1, "directional": 2}
PT_COLUMNS = 46
PT_FINITE_LOBE = 45
# Entries reserved per shading point (cut_tile): covers the default max_cut (1000).
MAX_RESERVED_CUT = 1024


# ----------------------------------------------------------------------- scalar helpers
@njit(**_INLINE)
def _mx(a, b):  # np.maximum's choice (a on ties and NaN)
    return a if (a >= b or a != a) else b


@njit(**_INLINE)
def _mn(a, b):  # np.minimum's choice
    return a if (a <= b or a != a) else b


# _cos_bound_jobs' max, min and clip: plain comparisons. They differ from _mx / _mn only where
# an argument is NaN, and in that loop none is (see there); a NaN check per operation cost ~10%
# of the loop (~30 of them per job).
@njit(**_INLINE)
def _pmx(a, b):
    return a if a >= b else b


@njit(**_INLINE)
def _pmn(a, b):
    return a if a <= b else b


@njit(**_INLINE)
def _pclip(a, lo, hi):
    return _pmn(_pmx(a, lo), hi)


@njit(**_INLINE)
def _clip(a, lo, hi):
    return _mn(_mx(a, lo), hi)


@njit(**_INLINE)
def _cos_bound(ok, ax, ay, az, l0, l1, l2, h0, h1, h2, slab=np.inf, signed=False):
    """bounds.cos_bound for one row (see there for why it holds), for an axis already divided by
    its norm as bounds.cos_bound does it (`unit_axes`; ok: the norm was > 0). Why hoisted: the
    axes are per node or per point, not per entry; the arithmetic is the same. signed: the
    slab was given (bounds.cos_bound(..., slab)); slab +inf then means no slab, signed all
    the same."""
    sign = math.copysign(1.0, az)
    fa = -1.0 / (sign + az)
    fb = ax * ay * fa
    return _cos_bound_f(
        ok,
        ax,
        ay,
        az,
        1.0 + sign * ax * ax * fa,
        sign * fb,
        -sign * ax,
        fb,
        sign + ay * ay * fa,
        -ay,
        l0,
        l1,
        l2,
        h0,
        h1,
        h2,
        slab,
        signed,
    )


@njit(**_INLINE)
def _cos_bound_f(
    ok, ax, ay, az, t10, t11, t12, t20, t21, t22, l0, l1, l2, h0, h1, h2, slab=np.inf, signed=False
):
    """_cos_bound with the axis' frame rows t1, t2 given (`frames`: per shading point they are
    computed once, not per entry; the same operations, so the same bits)."""
    if not ok:
        return 1.0
    inside = l0 <= 0.0 and l1 <= 0.0 and l2 <= 0.0 and h0 >= 0.0 and h1 >= 0.0 and h2 >= 0.0
    if inside and not signed:
        return 1.0
    m0 = _mx(abs(l0), abs(h0))
    m1 = _mx(abs(l1), abs(h1))
    m2 = _mx(abs(l2), abs(h2))
    big = _mx(_mx(m0, m1), m2)
    # bounds.cos_bound rescales the box by a power of two so no square over- or underflows.
    # Scaling by a power of two is exact and commutes with every operation below, so inside
    # [2^-100, 2^100] (no square can leave the normal range) it changes no bit: skip the libm
    # calls there.
    if not (big >= 7.888609052210118e-31 and big <= 1.2676506002282294e30):
        if not (math.isfinite(big) and big > 0.0):
            big = 1.0
        e = math.frexp(big)[1]
        s = math.ldexp(1.0, -e)
        l0, l1, l2, h0, h1, h2 = l0 * s, l1 * s, l2 * s, h0 * s, h1 * s, h2 * s
        m0, m1, m2 = m0 * s, m1 * s, m2 * s
        slab = slab * s
    u0, u1, u2 = t10 * l0, t11 * l1, t12 * l2
    v0, v1, v2 = t10 * h0, t11 * h1, t12 * h2
    x_lo = _mn(u0, v0) + _mn(u1, v1) + _mn(u2, v2)
    x_hi = _mx(u0, v0) + _mx(u1, v1) + _mx(u2, v2)
    u0, u1, u2 = t20 * l0, t21 * l1, t22 * l2
    v0, v1, v2 = t20 * h0, t21 * h1, t22 * h2
    y_lo = _mn(u0, v0) + _mn(u1, v1) + _mn(u2, v2)
    y_hi = _mx(u0, v0) + _mx(u1, v1) + _mx(u2, v2)
    z_hi = _mx(ax * l0, ax * h0) + _mx(ay * l1, ay * h1) + _mx(az * l2, az * h2)
    delta = _ABS_MARGIN * math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    xm = _mx(_mx(x_lo, -x_hi) - delta, 0.0)
    ym = _mx(_mx(y_lo, -y_hi) - delta, 0.0)
    zm = _mn(z_hi, slab) + delta if signed else z_hi + delta
    if not zm > 0.0:
        if not signed:
            return 0.0
        xw = _mx(abs(x_lo), abs(x_hi)) + delta
        yw = _mx(abs(y_lo), abs(y_hi)) + delta
        dn = math.sqrt(xw * xw + yw * yw + zm * zm)
        q = zm / dn * (1.0 - _REL_MARGIN)
        if not (dn > 0.0 and q == q):  # the apex box, or no slab below -inf: nothing known
            return 1.0
        return _clip(q, -1.0, 0.0)
    if inside:
        return 1.0
    c = zm / math.sqrt(xm * xm + ym * ym + zm * zm) * (1.0 + _REL_MARGIN)
    return _clip(c, 0.0, 1.0)


@njit(**_INLINE)
def _lobe_pow(c, e):
    """c ** e (the glossy lobe's power of a cosine, c >= 0), bit for bit, without libm's pow
    where its answer is known: pow(1, e) is 1 for every e (NaN too: C99 F.9.4.4) and pow(+0, e)
    is +0 for e > 0. Why: pow (~20 ns) is the dearest operation of a bound, and on the demo's
    glossy pairs the lobe's cosine bound is exactly 1 (the box holds the mirror direction) or 0
    in a third of them: 5% a bound there (measured on its cut's pairs). -0 goes to pow (its sign
    depends on whether e is an odd integer)."""
    if c == 1.0:
        return 1.0
    if c == 0.0 and e > 0.0 and math.copysign(1.0, c) > 0.0:
        return 0.0
    return c**e


@njit(**_INLINE)
def _widen(ct, cb):
    ct = _clip(ct, -1.0, 1.0)
    cb = _clip(cb, -1.0, 1.0)
    if ct >= cb:
        return 1.0
    st = math.sqrt(_mx((1.0 - ct) * (1.0 + ct), 0.0))
    sb = math.sqrt(_mx((1.0 - cb) * (1.0 + cb), 0.0))
    return _clip(ct * cb + st * sb + 4.0 * EPS, -1.0, 1.0)


@njit(**_INLINE)
def _inv_d2(d2):
    return (1.0 + _REL_MARGIN) / d2 if d2 > 0.0 else np.inf


@njit(**_INLINE)
def _spread_bound(c, lambert, t_max, n_max):
    """spread.bound_factor for one row."""
    c = _clip(c, 0.0, 1.0)
    if not c > 0.0:
        return 0.0
    tan_lo = math.sqrt(_mx(1.0 - c * c, 0.0)) / c
    spread = _mx((t_max - tan_lo) * n_max, 0.0) * (1.0 + 64.0 * EPS)
    return _mx(spread, 1.0 if lambert else 0.0)


@njit(**_INLINE)
def _spot_factor(cos_e, cos_outer, blend):
    if blend > 0.0:
        t = _clip((cos_e - cos_outer) / blend, 0.0, 1.0)
    else:
        t = 1.0 if cos_e > cos_outer else 0.0
    return t * t * (3.0 - 2.0 * t)


@njit(**_INLINE)
def _attenuation(c, tan_half, norm):
    if not math.isfinite(tan_half):
        return 1.0
    if not c > 0.0:
        return 0.0
    tan_e = math.sqrt(_mx(1.0 - c * c, 0.0)) / c
    return _mx((tan_half - tan_e) * norm, 0.0)


# ------------------------------------------------------------------------- array kernels
# Pairs per _bounds pass, and its cosine-bound jobs (at most three per pair: the emitter's
# cone, the normal, the mirror lobe). Work arrays: bound_work. Why 256: the jobs of a pass
# (JOB_COLUMNS x 3 x 256 doubles, 61 KB) stay near L1; 512 (123 KB) spilled to L2 and was ~5%
# slower per bound on the demo's and the 10k scene's pairs (128: the same as 256).
BOUND_CHUNK = 256
_SMALL_BOX = 7.888609052210118e-31  # 2^-100
_BIG_BOX = 1.2676506002282294e30  # 2^100
JOB_COLUMNS = 11  # ok (2: and signed), unit axis 1-3, box lo 4-6, hi 7-9, slab 10


@njit(**_JIT)
def _cos_bound_jobs(n, jobs, res):
    """res[j] = _cos_bound(*jobs[:, j]) for the first n jobs: the same operations, so the same
    bits, written without early returns (selects instead), the axis' frame computed here as
    _cos_bound does (the same bits as pack_points' precomputed frames).

    Why: in the one loop per pair that did everything, a cosine bound cost ~30 ns on the demo's
    pairs (its early returns and the pair's branches in between: which of three bounds, leaf,
    culled, glossy); a loop of jobs that all take the same path, over one column per field,
    LLVM vectorises (4 lanes, inspect_asm): ~9 ns per cosine bound, and ~17 with one row per
    job instead of columns (measured on the same jobs).
    The rescaling of a box outside [2^-100, 2^100] (_cos_bound_f) is done afterwards for the
    few jobs that need it: a branch in this loop would stop the vectorisation. Every job the
    loop's result is kept for has finite coordinates below 2^100 in magnitude (a NaN or inf one
    is redone there too) and a unit axis, so no product, sum or square here is NaN or inf; the
    only NaN is 0 / 0 where zm = 0, whose result is not selected. So plain comparisons (_pmx)
    choose what _mx would."""
    for j in range(n):
        ok = jobs[0, j] != 0.0
        sgn = jobs[0, j] > 1.5  # an emitter's job: slab and signed result (bounds.cos_bound)
        ax, ay, az = jobs[1, j], jobs[2, j], jobs[3, j]
        l0, l1, l2 = jobs[4, j], jobs[5, j], jobs[6, j]
        h0, h1, h2 = jobs[7, j], jobs[8, j], jobs[9, j]
        sign = math.copysign(1.0, az)
        fa = -1.0 / (sign + az)
        fb = ax * ay * fa
        t10, t11, t12 = 1.0 + sign * ax * ax * fa, sign * fb, -sign * ax
        t20, t21, t22 = fb, sign + ay * ay * fa, -ay
        inside = (l0 <= 0.0) & (l1 <= 0.0) & (l2 <= 0.0) & (h0 >= 0.0) & (h1 >= 0.0) & (h2 >= 0.0)
        m0 = _pmx(abs(l0), abs(h0))
        m1 = _pmx(abs(l1), abs(h1))
        m2 = _pmx(abs(l2), abs(h2))
        u0, u1, u2 = t10 * l0, t11 * l1, t12 * l2
        v0, v1, v2 = t10 * h0, t11 * h1, t12 * h2
        x_lo = _pmn(u0, v0) + _pmn(u1, v1) + _pmn(u2, v2)
        x_hi = _pmx(u0, v0) + _pmx(u1, v1) + _pmx(u2, v2)
        u0, u1, u2 = t20 * l0, t21 * l1, t22 * l2
        v0, v1, v2 = t20 * h0, t21 * h1, t22 * h2
        y_lo = _pmn(u0, v0) + _pmn(u1, v1) + _pmn(u2, v2)
        y_hi = _pmx(u0, v0) + _pmx(u1, v1) + _pmx(u2, v2)
        z_hi = _pmx(ax * l0, ax * h0) + _pmx(ay * l1, ay * h1) + _pmx(az * l2, az * h2)
        delta = _ABS_MARGIN * math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        xm = _pmx(_pmx(x_lo, -x_hi) - delta, 0.0)
        ym = _pmx(_pmx(y_lo, -y_hi) - delta, 0.0)
        # (slab +inf for the other jobs: the same zm as z_hi + delta, bit for bit)
        zm = _pmn(z_hi, jobs[10, j]) + delta
        pos = zm > 0.0
        c = _pclip(zm / math.sqrt(xm * xm + ym * ym + zm * zm) * (1.0 + _REL_MARGIN), 0.0, 1.0)
        xw = _pmx(abs(x_lo), abs(x_hi)) + delta
        yw = _pmx(abs(y_lo), abs(y_hi)) + delta
        dn = math.sqrt(xw * xw + yw * yw + zm * zm)
        q = zm / dn * (1.0 - _REL_MARGIN)
        neg = _pclip(q, -1.0, 0.0) if (dn > 0.0 and q == q) else 1.0
        c = c if pos else (neg if sgn else 0.0)
        inside = inside & (pos | (not sgn))
        # A box _cos_bound_f rescales (its largest |coordinate| outside [2^-100, 2^100], or a
        # NaN: every comparison with it is false) is marked -1 and redone below. (Testing the
        # box again in that loop, from its 6 columns, cost ~13% of a bound: 38.6 -> 33.6 ns on
        # the demo's pairs; the same bits, tests/core/test_kernels.py.)
        fine = (
            (abs(l0) <= _BIG_BOX)
            & (abs(l1) <= _BIG_BOX)
            & (abs(l2) <= _BIG_BOX)
            & (abs(h0) <= _BIG_BOX)
            & (abs(h1) <= _BIG_BOX)
            & (abs(h2) <= _BIG_BOX)
            & (_pmx(_pmx(m0, m1), m2) >= _SMALL_BOX)
            & ((abs(jobs[10, j]) <= _BIG_BOX) | (jobs[10, j] == np.inf))  # (and the slab)
        )
        res[j] = (1.0 if (inside | (not ok)) else c) if fine else -2.0
    for j in range(n):  # the marked boxes (see _cos_bound_f), one by one
        if res[j] < -1.5:  # (-2: a signed result is >= -1)
            res[j] = _cos_bound(
                jobs[0, j] != 0.0,
                jobs[1, j],
                jobs[2, j],
                jobs[3, j],
                jobs[4, j],
                jobs[5, j],
                jobs[6, j],
                jobs[7, j],
                jobs[8, j],
                jobs[9, j],
                jobs[10, j],
                jobs[0, j] > 1.5,
            )


@njit(**_INLINE)
def _job(jobs, j, axes, row, col, l0, l1, l2, h0, h1, h2, slab=np.inf, signed=1.0):
    """Job j: the unit axis axes[row, col : col + 3] (and its norm > 0 flag at col + 3: node_f
    col 16, pt_f cols 20 and 24) against the box [l, h]; an emitter's job also with its slab,
    and signed = 2 (its result signed: bounds.cos_bound with a slab)."""
    jobs[0, j] = axes[row, col + 3] * signed
    jobs[1, j], jobs[2, j], jobs[3, j] = axes[row, col], axes[row, col + 1], axes[row, col + 2]
    jobs[4, j], jobs[5, j], jobs[6, j] = l0, l1, l2
    jobs[7, j], jobs[8, j], jobs[9, j] = h0, h1, h2
    jobs[10, j] = slab


@njit(**_JIT)
def _bounds(nodes, pts, tgt, out, node_f, node_i, set_f, pt_f, jobs, res, jix, dd2):
    """out[tgt[k]] = lightcuts.node_bounds for node nodes[k] at point row pts[k].

    In passes of BOUND_CHUNK pairs: (1) per pair, its boxes and distance, and a job for each
    cosine bound it needs; (2) all the jobs' cosine bounds (_cos_bound_jobs); (3) per pair, the
    bound from them. Work arrays (bound_work): jobs (JOB_COLUMNS, 3 BOUND_CHUNK), res
    (3 BOUND_CHUNK,), jix (BOUND_CHUNK, 3) the pair's jobs (emitter, normal, lobe; -1: none),
    dd2 (BOUND_CHUNK,) the squared distance. Passes 1 and 3 keep their branches per pair:
    written with selects instead (every job stored, then kept or overwritten; both sides of
    each choice computed) they were 10-15% slower on the demo's and the 10k scene's pairs.
    Demo 320x240, the pairs of its cut in cut order: 67 -> ~50 ns per bound; 10k scene ~40 ->
    ~34 (the same bits: tests/core/test_kernels.py)."""
    n = len(nodes)
    for c0 in range(0, n, BOUND_CHUNK):
        c1 = min(n, c0 + BOUND_CHUNK)
        nj = 0
        for k in range(c0, c1):
            q = _U(k - c0)
            nd = _U(nodes[k])
            jix[q, 0], jix[q, 1], jix[q, 2] = -1, -1, -1
            if node_i[nd, 4] < 0:
                continue
            s = _U(node_i[nd, 0])
            kind = set_f[s, 0]
            pi = _U(pts[k])
            p0, p1, p2 = pt_f[pi, 0], pt_f[pi, 1], pt_f[pi, 2]
            lo0, lo1, lo2 = node_f[nd, 0], node_f[nd, 1], node_f[nd, 2]
            hi0, hi1, hi2 = node_f[nd, 3], node_f[nd, 4], node_f[nd, 5]
            if kind == 2.0:
                rl0, rl1, rl2, rh0, rh1, rh2 = -hi0, -hi1, -hi2, -lo0, -lo1, -lo2
            else:
                d0 = _mx(_mx(lo0 - p0, p0 - hi0), 0.0)
                d1 = _mx(_mx(lo1 - p1, p1 - hi1), 0.0)
                d2 = _mx(_mx(lo2 - p2, p2 - hi2), 0.0)
                dd2[q] = d0 * d0 + d1 * d1 + d2 * d2
                if kind == 1.0 or node_i[nd, 1] != 0:  # the emitters' (or spots') cone
                    slab, signed = np.inf, 1.0
                    if kind == 1.0:  # bounds.emitter_slab, the same operations
                        pl = node_f[nd, 21]
                        up = node_f[nd, 16] * p0 + node_f[nd, 17] * p1 + node_f[nd, 18] * p2
                        slab = (up - pl) + 8.0 * EPS * ((abs(p0) + abs(p1) + abs(p2)) + abs(pl))
                        signed = 2.0
                    _job(
                        jobs,
                        nj,
                        node_f,
                        nd,
                        16,
                        p0 - hi0,
                        p1 - hi1,
                        p2 - hi2,
                        p0 - lo0,
                        p1 - lo1,
                        p2 - lo2,
                        slab,
                        signed,
                    )
                    jix[q, 0] = nj
                    nj += 1
                rl0, rl1, rl2 = lo0 - p0, lo1 - p1, lo2 - p2
                rh0, rh1, rh2 = hi0 - p0, hi1 - p1, hi2 - p2
            _job(jobs, nj, pt_f, pi, 20, rl0, rl1, rl2, rh0, rh1, rh2)  # the normal
            jix[q, 1] = nj
            nj += 1
            if set_f[s, 4] != 0.0 and pt_f[pi, 44] > 0.0:
                _job(jobs, nj, pt_f, pi, 24, rl0, rl1, rl2, rh0, rh1, rh2)  # the mirror lobe
                jix[q, 2] = nj
                nj += 1
        _cos_bound_jobs(nj, jobs, res)
        for k in range(c0, c1):
            q = _U(k - c0)
            t = _U(tgt[k])
            if jix[q, 1] < 0:  # a leaf
                out[t] = 0.0
                continue
            nd = _U(nodes[k])
            s = _U(node_i[nd, 0])
            kind = set_f[s, 0]
            pi = _U(pts[k])
            if kind == 2.0:
                g = 1.0
            elif kind == 0.0:
                g = 1.0
                if jix[q, 0] >= 0:
                    c = _widen(res[_U(jix[q, 0])], node_f[nd, 9])
                    co = node_f[nd, 10]
                    if co >= -1.0 and c <= co:
                        g = 0.0
                if g != 0.0:
                    g = _inv_d2(dd2[q])
            else:
                c = _clip(_widen(res[_U(jix[q, 0])], node_f[nd, 9]), 0.0, 1.0)
                factor = c
                if set_f[s, 5] != 0.0:
                    factor = c * _spread_bound(
                        c, node_i[nd, 2] != 0, node_f[nd, 14], node_f[nd, 15]
                    )
                g = factor * _inv_d2(dd2[q]) if factor > 0.0 else 0.0
                if set_f[s, 1] > 0.0:
                    g = _mn(g, set_f[s, 7])  # 1 / clamp2
            if g == 0.0:  # g * (material bound) is 0 whatever the material
                out[t] = 0.0
                continue
            cb_n = res[_U(jix[q, 1])]
            dif = set_f[s, 3] != 0.0
            # kd / pi per point (pack_points): the same division, done once.
            m0 = (pt_f[pi, 28] if dif else 0.0) * cb_n
            m1 = (pt_f[pi, 29] if dif else 0.0) * cb_n
            m2 = (pt_f[pi, 30] if dif else 0.0) * cb_n
            # Glossy set, ks > 0 at the point (a lobe job). Where the normal's cosine bound is 0
            # (the box below the horizon: ~1 in 5 glossy pairs of the demo), the lobe term is
            # ks x (finite) x 0 = exactly 0 for a finite exponent >= 0 and finite ks
            # (PT_FINITE_LOBE: both hold): skip its pow, the dearest operation of a bound.
            if jix[q, 2] >= 0 and (cb_n != 0.0 or pt_f[pi, PT_FINITE_LOBE] == 0.0):
                # (e + 2) / 2 pi x (the lobe's cosine bound) ** e
                lc = pt_f[pi, 31] * _lobe_pow(res[_U(jix[q, 2])], pt_f[pi, 18]) * cb_n
                m0 += pt_f[pi, 15] * lc
                m1 += pt_f[pi, 16] * lc
                m2 += pt_f[pi, 17] * lc
            mi = (
                (m0 * node_f[nd, 11]) * L0 + (m1 * node_f[nd, 12]) * L1 + (m2 * node_f[nd, 13]) * L2
            )
            out[t] = g * mi if mi > 0.0 else 0.0


@njit(**_INLINE)
def _incident(kind, clamp2, spread, l0, l1, l2, l3, l4, l5, l6, l7, l8, l9, p0, p1, p2):
    """The light (its light_f row l0-l9, its set's kind, clamp2 and spread flag) at point p:
    the unit direction toward it, the falloff (distance, clamp, spot cone or emitter cosine
    and spread) and the distance (inf for a directional light). _contrib's and the
    reconstruction kernel's (reconkernels._reconstruct) one formula."""
    if kind == 2.0:
        return -l3, -l4, -l5, 1.0, np.inf
    d0, d1, d2 = l0 - p0, l1 - p1, l2 - p2
    dist2 = d0 * d0 + d1 * d1 + d2 * d2
    ok = dist2 > 0.0
    dist = math.sqrt(dist2)
    inv = 1.0 / dist if ok else 0.0
    w0, w1, w2 = d0 * inv, d1 * inv, d2 * inv
    fall = inv * inv
    if clamp2 > 0.0:
        fall = 1.0 / _mx(dist2, clamp2) if ok else 0.0
    cos_e = -(w0 * l3 + w1 * l4 + w2 * l5)
    if kind == 0.0:
        fall = fall * _spot_factor(cos_e, l6, l7)
    else:
        fall = fall * _mx(cos_e, 0.0)
        if spread:
            fall = fall * _attenuation(cos_e, l8, l9)
    return w0, w1, w2, fall, dist


@njit(**_JIT)
def _contrib(
    lights, pts, rows, u, vis, ray_o, ray_d, ray_t, ray_row, n_rays, light_f, light_set, set_f, pt_f
):
    """lightcuts.rep_contributions before Embree: for pair j (light lights[j], point pts[j]) write
    the unshadowed unit contribution to u[rows[j]], vis[rows[j]] (-1 dark, 1 visible without a
    shadow ray, else left for the ray) and append a shadow ray (float32, as RayTracer wants).
    Returns the new ray count."""
    for j in range(len(lights)):
        li = _U(lights[j])
        pi = _U(pts[j])
        r = _U(rows[j])
        s = _U(light_set[li])
        kind = set_f[s, 0]
        p0, p1, p2 = pt_f[pi, 0], pt_f[pi, 1], pt_f[pi, 2]
        w0, w1, w2, fall, dist = _incident(
            kind,
            set_f[s, 1],
            set_f[s, 5] != 0.0,
            light_f[li, 0],
            light_f[li, 1],
            light_f[li, 2],
            light_f[li, 3],
            light_f[li, 4],
            light_f[li, 5],
            light_f[li, 6],
            light_f[li, 7],
            light_f[li, 8],
            light_f[li, 9],
            p0,
            p1,
            p2,
        )
        dif = set_f[s, 3] != 0.0
        glo = set_f[s, 4] != 0.0
        cos_n = _mx(pt_f[pi, 3] * w0 + pt_f[pi, 4] * w1 + pt_f[pi, 5] * w2, 0.0)
        lobe = 0.0  # ks x (finite lobe) is exactly 0 where ks is: skip the pow there
        if glo and pt_f[pi, 44] > 0.0:
            cos_r = _mx(pt_f[pi, 9] * w0 + pt_f[pi, 10] * w1 + pt_f[pi, 11] * w2, 0.0)
            lobe = pt_f[pi, 31] * _lobe_pow(cos_r, pt_f[pi, 18])
        v0 = fall * (
            ((pt_f[pi, 28] if dif else 0.0) + (pt_f[pi, 15] if glo else 0.0) * lobe) * cos_n
        )
        v1 = fall * (
            ((pt_f[pi, 29] if dif else 0.0) + (pt_f[pi, 16] if glo else 0.0) * lobe) * cos_n
        )
        v2 = fall * (
            ((pt_f[pi, 30] if dif else 0.0) + (pt_f[pi, 17] if glo else 0.0) * lobe) * cos_n
        )
        if not _mx(_mx(v0, v1), v2) > 0.0:
            u[r, 0] = 0.0
            u[r, 1] = 0.0
            u[r, 2] = 0.0
            vis[r] = -1
            continue
        u[r, 0], u[r, 1], u[r, 2] = v0, v1, v2
        if set_f[s, 2] == 0.0:  # Cast Shadow off: visible, no ray
            vis[r] = 1
            continue
        vis[r] = -1
        off = pt_f[pi, 19]
        g0, g1, g2 = pt_f[pi, 6], pt_f[pi, 7], pt_f[pi, 8]
        side = -off if (g0 * w0 + g1 * w1 + g2 * w2) < 0.0 else off
        ray_o[n_rays, 0] = p0 + side * g0
        ray_o[n_rays, 1] = p1 + side * g1
        ray_o[n_rays, 2] = p2 + side * g2
        ray_d[n_rays, 0], ray_d[n_rays, 1], ray_d[n_rays, 2] = w0, w1, w2
        ray_t[n_rays] = _mx(dist - off, 0.0) * (1.0 - 1e-4)
        ray_row[n_rays] = r
        n_rays += 1
    return n_rays


@njit(**_JIT)
def _set_vis(blocked, ray_row, n_rays, u, vis):
    for j in range(n_rays):
        r = _U(ray_row[j])
        if blocked[j]:
            vis[r] = 0
            u[r, 0] = 0.0
            u[r, 1] = 0.0
            u[r, 2] = 0.0
        else:
            vis[r] = 1


@njit(**_JIT)
def _set_trans(trans, ray_row, n_rays, u, vis):
    """_set_vis for a transmittance T in [0, 1] (transparent surfaces, transparency.py): u x T,
    vis 1 / 0 where T is 1 / 0, -1 (not known: reconstruction traces its own ray) between."""
    for j in range(n_rays):
        r = _U(ray_row[j])
        t = trans[j]
        if not t > 0.0:
            vis[r] = 0
            u[r, 0] = 0.0
            u[r, 1] = 0.0
            u[r, 2] = 0.0
        else:
            vis[r] = 1 if t >= 1.0 else -1
            u[r, 0] = u[r, 0] * t
            u[r, 1] = u[r, 1] * t
            u[r, 2] = u[r, 2] * t


def _shadow(tracer, ray_o, ray_d, ray_t, ray_row, nr, u, vis, toward_vpl=None):
    """Visibility of a round's shadow rays: occlusion, or a transmittance where the scene has
    transparent surfaces (the tracer then has `transmittance`). toward_vpl: the rays that go to
    the VPL rays' Embree scene (_toward_vpl), or None."""
    trans = getattr(tracer, "transmittance", None)
    if trans is None:
        blocked = (
            tracer.occluded(ray_o, ray_d, ray_t)
            if toward_vpl is None
            else tracer.occluded_split(ray_o, ray_d, ray_t, toward_vpl)
        )
        _set_vis(blocked, ray_row, nr, u, vis)
    else:
        _set_trans(trans(ray_o, ray_d, ray_t), ray_row, nr, u, vis)


@njit(**_JIT)
def _init(
    roots,
    n,
    pidx,
    ent_p,
    ent_node,
    ent_u,
    ent_b,
    ent_v,
    ray_o,
    ray_d,
    ray_t,
    ray_row,
    node_f,
    node_i,
    light_f,
    light_set,
    set_f,
    pt_f,
    jobs,
    res,
    jix,
    dd2,
):
    """The initial cut (every root at every point): entries, bounds, rays. Returns the rays."""
    nr = len(roots)
    k = n * nr
    lights = np.empty(k, np.int64)
    pts = np.empty(k, np.int64)
    rows = np.arange(k)
    for i in range(n):
        for j in range(nr):
            e = i * nr + j
            ent_p[e] = i
            ent_node[e] = roots[j]
            lights[e] = node_i[roots[j], 3]
            pts[e] = pidx[i]
    _bounds(ent_node[:k], pts, rows, ent_b, node_f, node_i, set_f, pt_f, jobs, res, jix, dd2)
    return _contrib(
        lights,
        pts,
        rows,
        ent_u,
        ent_v,
        ray_o,
        ray_d,
        ray_t,
        ray_row,
        0,
        light_f,
        light_set,
        set_f,
        pt_f,
    )


@njit(**_JIT)
def _init_total(k, ent_p, ent_node, ent_u, node_f, total):
    for e in range(k):
        p, nd = ent_p[e], ent_node[e]
        for c in range(3):
            total[p, c] += ent_u[e, c] * node_f[nd, 11 + c]


@njit(**_JIT)
def _select(
    n_live, live, live_b, live_p, total, active, size, epsilon, max_cut, cand, cand_t, pending, thr
):
    """Candidates of this round (entry indices, entry order, a view of the work buffer `cand`;
    cand_t: their positions in `live`), as the NumPy path picks them; updates `active`. Empty
    when the cut is final.

    Only the `live` entries (ascending entry indices: those of points still active) are
    scanned: a point without a candidate in a round is done for good (its threshold becomes inf
    in the NumPy path), so its entries are dropped from `live` in the next round's scan, once.
    `live` carries each entry's bound and point (live_b, live_p, kept up to date by _expand):
    the scan streams through three arrays instead of gathering from the entries (it is memory
    bound: ~20M entry visits per cut stage). Returns the candidates, their live positions and
    the new live count (_expand appends the round's new entries).

    The dropping (compacting `live` in place) is done only once the entries of finished points
    are a quarter of `live` or more (pending[0] counts them): the scan that also writes streams
    twice the bytes of one that only reads, and a finished point's entries are never
    candidates (its threshold is inf), so they may stay a few rounds."""
    n = len(size)
    for i in range(n):  # (thr: this round's thresholds, kept for _expand; never below 0)
        thr[i] = (
            _mx(epsilon * (total[i, 0] * L0 + total[i, 1] * L1 + total[i, 2] * L2), 0.0)
            if active[i]
            else np.inf
        )
    # One pass, branch-free (a candidate is a coin flip the CPU cannot predict): candidates,
    # and `live` compacted in place to the points active after the previous round (a
    # candidate's point is active: it is kept, at position n_kept) when enough are finished.
    k = 0
    n_kept = 0
    if 4 * pending[0] >= n_live:
        for t in range(n_live):
            e = live[t]
            b = live_b[t]
            p = live_p[t]
            live[n_kept] = e
            live_b[n_kept] = b
            live_p[n_kept] = p
            cand[k] = e
            cand_t[k] = n_kept
            k += b > thr[_U(p)]
            n_kept += active[_U(p)]
        pending[0] = 0
    else:
        for t in range(n_live):
            cand[k] = live[t]
            cand_t[k] = t
            k += live_b[t] > thr[_U(live_p[t])]
        n_kept = n_live
    cand = cand[:k]
    cand_t = cand_t[:k]
    n_cand = np.zeros(n, np.int64)
    for j in range(k):
        n_cand[live_p[cand_t[j]]] += 1
    if k == 0:
        return cand, cand_t, 0
    binding = False
    for i in range(n):
        if n_cand[i] > 0 and max_cut - size[i] < n_cand[i]:
            binding = True
            break
    if binding:
        # Quota: per point whose cap binds, only its min(room, max(1, room // 8)) largest bounds
        # (stable: equal bounds in entry order, as np.lexsort).
        start = np.zeros(n + 1, np.int64)
        for i in range(n):
            start[i + 1] = start[i] + n_cand[i]
        fill = start[:n].copy()
        grouped = np.empty(k, np.int64)
        for j in range(k):
            p = live_p[cand_t[j]]
            grouped[fill[p]] = j
            fill[p] += 1
        keep = np.ones(k, np.bool_)
        for i in range(n):
            room = max_cut - size[i]
            if n_cand[i] == 0 or room >= n_cand[i]:
                continue
            quota = min(room, max(1, room // 8))
            g = grouped[start[i] : start[i + 1]]
            key = np.empty(len(g))
            for j in range(len(g)):
                key[j] = -live_b[cand_t[g[j]]]
            order = np.argsort(key, kind="mergesort")
            for r in range(len(g)):
                if r >= quota:
                    keep[g[order[r]]] = False
        kept = 0
        for j in range(k):
            if keep[j]:
                cand[kept] = cand[j]
                cand_t[kept] = cand_t[j]
                kept += 1
        cand = cand[:kept]
        cand_t = cand_t[:kept]
    was = active.copy()
    active[:] = False
    for j in range(len(cand)):
        active[live_p[cand_t[j]]] = True
    for i in range(n):  # the points finished now: their entries are dropped later
        if was[i] and not active[i]:
            pending[0] += size[i]
    return cand, cand_t, n_kept


@njit(**_JIT)
def _expand(
    cand,
    cand_t,
    n_ent,
    n_live,
    live,
    live_b,
    live_p,
    pidx,
    ent_p,
    ent_node,
    ent_u,
    ent_b,
    ent_v,
    size,
    par_est,
    int_l,
    int_r,
    ray_o,
    ray_d,
    ray_t,
    ray_row,
    nodes,
    pts,
    tgt,
    fresh_l,
    fresh_p,
    fresh_r,
    via,
    thr,
    node_f,
    node_i,
    light_f,
    light_set,
    set_f,
    pt_f,
    jobs,
    res,
    jix,
    dd2,
):
    """Split the candidates, writing the children straight into the entries (the left child
    over its parent, the right one appended at n_ent + j and to `live`): nodes, bounds, cut
    sizes, and for a child with a new representative the unshadowed contribution and shadow
    ray (ray_row: its entry; _set_vis then zeroes it there if blocked). Returns the rays.

    What _totals needs after Embree is kept per candidate: the parent's estimate (par_est) and
    the children's intensities (int_l, int_r), read here while the node rows are in cache.
    Candidates are done a chunk at a time: gathering, bounds and contributions of one chunk
    touch the same node, light and point rows while they are still in cache (a whole round's
    rows are tens of MB at 100k lights).

    A child's bound is lightcuts.cut_bounds': 0 for a leaf; U = the parent's bound x the
    child's share (bounds.child_shares) where U is at most the point's threshold of this round
    (thr), without computing the child's own bound (a quarter of the demo's children); else the
    smaller of U and its own bound (via: the pairs' U)."""
    k = len(cand)
    nf = 0
    n_rays = 0
    chunk = 256
    for c0 in range(0, k, chunk):
        c1 = min(k, c0 + chunk)
        f0 = nf
        m = 0
        for j in range(c0, c1):
            e = _U(cand[j])
            parent = _U(ent_node[e])
            p = _U(ent_p[e])
            pt = pidx[p]
            bp = ent_b[e]
            tp = thr[p]
            rp = node_i[parent, 3]
            for q in range(3):
                par_est[j, q] = ent_u[e, q] * node_f[parent, 11 + q]
            a = _U(n_ent + j)
            size[p] += 1
            live[n_live + j] = a
            live_p[n_live + j] = p
            ent_p[a] = p
            cl = node_i[parent, 4]
            cr = node_i[parent, 5]
            ent_node[e] = cl
            ent_node[a] = cr
            ucl = _U(cl)
            ucr = _U(cr)
            for q in range(3):
                int_l[j, q] = node_f[ucl, 11 + q]
                int_r[j, q] = node_f[ucr, 11 + q]
            # (A loop, not a helper: a helper taking the arrays paid reference counting per
            # call, 40% of the cut stage.)
            for side in range(2):
                c, t = (ucl, e) if side == 0 else (ucr, a)
                if node_i[c, 4] < 0:
                    ent_b[t] = 0.0
                    continue
                u = bp * node_f[c, 20]
                if u <= tp:
                    ent_b[t] = u
                else:
                    nodes[m], pts[m], tgt[m], via[m] = c, pt, t, u
                    m += 1
            lr = node_i[ucl, 3]
            rr = node_i[ucr, 3]
            if lr != rp:
                fresh_l[nf], fresh_p[nf], fresh_r[nf] = lr, pt, e
                nf += 1
            if rr != rp:
                fresh_l[nf], fresh_p[nf], fresh_r[nf] = rr, pt, a
                nf += 1
            else:
                ent_u[a, 0], ent_u[a, 1], ent_u[a, 2] = ent_u[e, 0], ent_u[e, 1], ent_u[e, 2]
                ent_v[a] = ent_v[e]
        _bounds(
            nodes[:m], pts[:m], tgt[:m], ent_b, node_f, node_i, set_f, pt_f, jobs, res, jix, dd2
        )
        for i in range(m):  # the smaller of U and the own bound (a NaN U is never taken)
            t = _U(tgt[i])
            if via[i] < ent_b[t]:
                ent_b[t] = via[i]
        for j in range(c0, c1):  # the bounds' copies in `live`, for _select
            live_b[cand_t[j]] = ent_b[cand[j]]
            live_b[n_live + j] = ent_b[n_ent + j]
        n_rays = _contrib(
            fresh_l[f0:nf],
            fresh_p[f0:nf],
            fresh_r[f0:nf],
            ent_u,
            ent_v,
            ray_o,
            ray_d,
            ray_t,
            ray_row,
            n_rays,
            light_f,
            light_set,
            set_f,
            pt_f,
        )
    return n_rays


@njit(**_JIT)
def _totals(cand, n_ent, ent_p, ent_u, par_est, int_l, int_r, total, acc):
    """Running totals after the round's visibility: the per-point sum of the round's deltas,
    then added, as np.bincount does it (the left children's deltas in candidate order, then the
    right ones'; a left delta is child estimate - parent estimate, one rounding each)."""
    k = len(cand)
    acc[:] = 0.0
    for j in range(k):
        e = _U(cand[j])
        p = _U(ent_p[e])
        for q in range(3):
            acc[p, q] += ent_u[e, q] * int_l[j, q] - par_est[j, q]
    for j in range(k):
        a = _U(n_ent + j)
        p = _U(ent_p[a])
        for q in range(3):
            acc[p, q] += ent_u[a, q] * int_r[j, q]
    for i in range(len(total)):
        for q in range(3):
            total[i, q] += acc[i, q]


@njit(**_JIT)
def _finish(
    n_ent, ent_p, ent_node, ent_u, ent_b, ent_v, node_f, node_i, set_f, total, indirect, ratio,
    size, keep, out_node, out_v,
):  # fmt: skip
    """Final sums from the final cut (no accumulated rounding), indirect part, worst ratio;
    where keep, the cut's nodes and visibilities point by point, each point's in entry order
    (out_node, out_v: a counting sort by point, in the pass that reads the entries anyway).
    Why grouped: reconkernels._anchor_cuts then reads each anchor's entries in a row instead of
    gathering them (demo 640x480, 4 samples: 26 -> 17 ns an entry, measured)."""
    n = len(ratio)
    worst = np.zeros(n)
    total[:] = 0.0
    indirect[:] = 0.0
    fill = np.zeros(n if keep else 0, np.int64)
    if keep:
        for i in range(1, n):
            fill[i] = fill[i - 1] + size[i - 1]
    for e in range(n_ent):
        p, nd = _U(ent_p[e]), _U(ent_node[e])
        ind = set_f[_U(node_i[nd, 0]), 6] != 0.0
        for q in range(3):
            est = ent_u[e, q] * node_f[nd, 11 + q]
            total[p, q] += est
            if ind:
                indirect[p, q] += est
        worst[p] = _mx(worst[p], ent_b[e])
        if keep:
            w = _U(fill[p])
            out_node[w] = nd
            out_v[w] = ent_v[e]
            fill[p] += 1
    for i in range(n):
        lum = total[i, 0] * L0 + total[i, 1] * L1 + total[i, 2] * L2
        if lum > 0.0:
            ratio[i] = worst[i] / lum
        else:
            ratio[i] = np.inf if worst[i] > 0.0 else 0.0


# ---------------------------------------------------------------------------------- packing
def pack_forest(forest):
    """The forest's node, light and set arrays in the kernels' layout (cached on the forest)."""
    cached = getattr(forest, "_kernel_pack", None)
    if cached is not None:
        return cached
    # forest.py builds the nodes in this layout (forest.NODE_F / NODE_I): no copy of them here.
    node_f, node_i = forest.node_f, forest.node_i
    node_f[:, 16:19], node_f[:, 19] = unit_axes(forest.cone_axis)
    sets = [forest.light_sets[name] for name in forest.names]
    n_light = sum(len(ls) for ls in sets)
    light_f = np.zeros((n_light, 10))
    light_set = np.empty(n_light, np.int64)
    set_f = np.zeros((len(sets), 8))
    indirect = set(forest.indirect_ids)
    for sid, (name, ls) in enumerate(zip(forest.names, sets)):
        off = forest.light_offset[name]
        sl = slice(off, off + len(ls))
        if ls.kind != "directional":
            light_f[sl, 0:3] = ls.position
        light_f[sl, 3:6] = ls.direction
        light_f[sl, 6], light_f[sl, 7] = ls.cos_outer, ls.blend_width
        if ls.spread_tan is not None:
            light_f[sl, 8], light_f[sl, 9] = ls.spread_tan, ls.spread_norm
        light_set[sl] = sid
        set_f[sid] = (
            KIND_CODE[ls.kind],
            ls.clamp2,
            ls.shadow,
            ls.diffuse,
            ls.glossy,
            ls.spread_tan is not None,
            sid in indirect,
            1.0 / ls.clamp2 if ls.clamp2 > 0.0 else 0.0,
        )
    pack = (node_f, node_i, light_f, light_set, set_f)
    forest._kernel_pack = pack
    return pack


def supports(forest):
    """Whether every light set of the forest is one the kernels cover (else: NumPy path), and
    its nodes fit the entries' int32 indices (Pool)."""
    return len(forest.node_i) < np.iinfo(np.int32).max and all(
        forest.light_sets[n].kind in KIND_CODE for n in forest.names
    )


def pack_points(points):
    """The shading points in the kernels' layout (PT_COLUMNS): the inputs, plus what the kernels
    would otherwise recompute per (point, cluster) pair: unit normal and mirror axes with their
    cos_bound frames, kd / pi, (exponent + 2) / 2 pi (the same operations as per pair).

    Compiled, one row at a time (_pack_points): the NumPy version's ~40 column passes with their
    temporaries took ~30-140 ms for the demo's 73k points, up to a tenth of its cut stage; the
    operations are unit_axes' and frames' own, in their order, so the bits are the same
    (tests/core/test_kernels.py checks against those)."""
    n = len(points)
    pt_f = _raw_array((n, PT_COLUMNS), np.float64)  # (tens of MB per image tile: see there)
    if n:
        _pack_points(
            *(
                np.ascontiguousarray(a, np.float64)
                for a in (
                    points.position,
                    points.normal,
                    points.geo_normal,
                    points.refl,
                    points.kd,
                    points.ks,
                    points.exponent,
                    points.ray_offset,
                )
            ),
            pt_f,
        )
    return pt_f


@njit(**_INLINE)
def _unit_row(ax, ay, az):
    """unit_axes for one row: the unit axis and whether its norm was > 0."""
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    ok = norm > 0.0
    inv = 1.0 / (norm if ok else 1.0)
    return ax * inv, ay * inv, az * inv, ok


@njit(**_INLINE)
def _frame_row(out, i, c, ax, ay, az):
    """frames for one unit axis, into out[i, c : c + 6]."""
    sign = math.copysign(1.0, az)
    fa = -1.0 / (sign + az)
    fb = ax * ay * fa
    out[i, c] = 1.0 + sign * ax * ax * fa
    out[i, c + 1] = sign * fb
    out[i, c + 2] = -sign * ax
    out[i, c + 3] = fb
    out[i, c + 4] = sign + ay * ay * fa
    out[i, c + 5] = -ay


@njit(**_JIT)
def _pack_points(pos, nrm, geo, refl, kd, ks, expo, off, pt_f):
    for i in range(len(pt_f)):
        for q in range(3):
            pt_f[i, q] = pos[i, q]
            pt_f[i, 3 + q] = nrm[i, q]
            pt_f[i, 6 + q] = geo[i, q]
            pt_f[i, 9 + q] = refl[i, q]
            pt_f[i, 12 + q] = kd[i, q]
            pt_f[i, 15 + q] = ks[i, q]
            pt_f[i, 28 + q] = kd[i, q] / _PI
        e = expo[i]
        pt_f[i, 18] = e
        pt_f[i, 19] = off[i]
        ux, uy, uz, ok = _unit_row(nrm[i, 0], nrm[i, 1], nrm[i, 2])
        pt_f[i, 20], pt_f[i, 21], pt_f[i, 22], pt_f[i, 23] = ux, uy, uz, 1.0 if ok else 0.0
        _frame_row(pt_f, i, 32, ux, uy, uz)
        ux, uy, uz, ok = _unit_row(refl[i, 0], refl[i, 1], refl[i, 2])
        pt_f[i, 24], pt_f[i, 25], pt_f[i, 26], pt_f[i, 27] = ux, uy, uz, 1.0 if ok else 0.0
        _frame_row(pt_f, i, 38, ux, uy, uz)
        pt_f[i, 31] = (e + 2.0) / _TWO_PI
        k0, k1, k2 = ks[i, 0], ks[i, 1], ks[i, 2]
        pt_f[i, 44] = _mx(_mx(k0, k1), k2)  # ks.max(axis=1): NaN propagates as there
        finite = math.isfinite(k0) and math.isfinite(k1) and math.isfinite(k2)
        pt_f[i, 45] = 1.0 if (e >= 0.0 and math.isfinite(e) and finite) else 0.0


def pack_points_numpy(points):
    """pack_points with NumPy column operations: the reference the compiled one is tested
    against (the same bits)."""
    pt_f = np.empty((len(points), PT_COLUMNS))
    pt_f[:, 0:3], pt_f[:, 3:6], pt_f[:, 6:9] = points.position, points.normal, points.geo_normal
    pt_f[:, 9:12], pt_f[:, 12:15], pt_f[:, 15:18] = points.refl, points.kd, points.ks
    pt_f[:, 18], pt_f[:, 19] = points.exponent, points.ray_offset
    pt_f[:, 20:23], pt_f[:, 23] = unit_axes(points.normal)
    pt_f[:, 24:27], pt_f[:, 27] = unit_axes(points.refl)
    pt_f[:, 28:31] = points.kd / _PI
    pt_f[:, 31] = (points.exponent + 2.0) / _TWO_PI
    pt_f[:, 32:38] = frames(pt_f[:, 20:23])
    pt_f[:, 38:44] = frames(pt_f[:, 24:27])
    pt_f[:, 44] = points.ks.max(axis=1) if len(points) else 0.0
    pt_f[:, 45] = (
        (points.exponent >= 0.0) & np.isfinite(points.exponent) & np.isfinite(points.ks).all(axis=1)
    )
    return pt_f


def frames(unit):
    """Rows t1, t2 (k, 6) of the frame _cos_bound builds about unit axes (k, 3): the same
    operations in the same order (so the same bits as computing them per pair)."""
    ax, ay, az = unit[:, 0], unit[:, 1], unit[:, 2]
    sign = np.copysign(1.0, az)
    fa = -1.0 / (sign + az)
    fb = ax * ay * fa
    return np.stack(
        [1.0 + sign * ax * ax * fa, sign * fb, -sign * ax, fb, sign + ay * ay * fa, -ay], axis=1
    )


# ------------------------------------------------------------------------------ the tile
def _toward_vpl(tracer, ray_row, nr, ent_node, node_i, set_f):
    """Which of the round's nr shadow rays go to VPLs (the entries whose node is in an
    indirect set), where those have an Embree scene of their own (RayTracer.indirect: some
    object is invisible to diffuse or to shadow rays); else None."""
    if getattr(tracer, "indirect", None) is None:
        return None
    return set_f[node_i[ent_node[ray_row[:nr]], 0], 6] != 0.0


def cut_tile(forest, pack, pt_f, pidx_all, tracer, epsilon, max_cut, keep_cut=False, pool=None):
    """lightcuts._cut_tile with the compiled kernels; same returns. pool: a Pool for the tiles
    one thread cuts in a row (their buffers are reused), or None."""
    node_f, node_i, light_f, light_set, set_f = pack
    n = len(pidx_all)
    pidx_all = np.ascontiguousarray(pidx_all, np.int64)
    roots = np.ascontiguousarray(forest.roots, np.int64)
    k0 = n * len(roots)
    max_cut = int(min(max_cut, np.iinfo(np.int64).max // 2))
    # Entry capacity: every cut's largest possible size (max_cut, or the roots if more; never
    # more than the leaves), up to MAX_RESERVED_CUT per point, reserved at once. Why: growing by
    # doubling copied the entries ~8 times per tile, and the copies' fresh pages cost 100 ns per
    # refinement (page faults, measured: 16% of the cut stage). np.empty only reserves address
    # space: pages are resident once written, so resident memory is what the cut uses (less
    # than before: no doubled copies), and growth stays the fallback beyond the reservation.
    per_point = min(max(max_cut, len(roots)), len(node_i) // 2 + len(roots), MAX_RESERVED_CUT)
    cap = max(16, 2 * k0, n * per_point)
    if cap > np.iinfo(np.int32).max:  # entry indices are int32 (Pool)
        raise MemoryError(f"a tile's cuts would hold {cap} entries")
    if pool is None:
        pool = Pool()
    try:
        entries = pool.entries(cap)
    except MemoryError:
        # The reservation is address space (a limit such as `ulimit -v` counts it although
        # little of it becomes resident): start from the roots and grow as needed instead.
        cap = max(16, 2 * k0)
        entries = pool.entries(cap)
    ent_p, ent_node, ent_u, ent_b, ent_v, live, live_b, live_p = entries
    ray_o, ray_d = np.empty((k0, 3), np.float32), np.empty((k0, 3), np.float32)
    ray_t, ray_row = np.empty(k0, np.float32), np.empty(k0, np.int64)
    work = pool.work
    nr = _init(
        roots,
        n,
        pidx_all,
        ent_p,
        ent_node,
        ent_u,
        ent_b,
        ent_v,
        ray_o,
        ray_d,
        ray_t,
        ray_row,
        node_f,
        node_i,
        light_f,
        light_set,
        set_f,
        pt_f,
        *bound_work(work),
    )
    rays = nr
    if nr:
        ind = _toward_vpl(tracer, ray_row, nr, ent_node, node_i, set_f)
        _shadow(tracer, ray_o[:nr], ray_d[:nr], ray_t[:nr], ray_row, nr, ent_u, ent_v, ind)
    total = np.zeros((n, 3))
    _init_total(k0, ent_p, ent_node, ent_u, node_f, total)
    n_ent = k0
    size = np.full(n, len(roots), np.int64)
    active = np.ones(n, np.bool_)
    acc = np.zeros((n, 3))
    pending = np.zeros(1, np.int64)  # (_select: entries of finished points still in `live`)
    thr = np.empty(n)  # each round's thresholds (_select, for _expand)
    live[:k0] = np.arange(k0)  # entries of the points still active (see _select)
    live_b[:k0], live_p[:k0] = ent_b[:k0], ent_p[:k0]
    n_live = k0
    while True:
        cand, cand_t, n_live = _select(
            n_live,
            live,
            live_b,
            live_p,
            total,
            active,
            size,
            float(epsilon),
            max_cut,
            work.get("cand", n_live, (), np.int64),
            work.get("cand_t", n_live, (), np.int64),
            pending,
            thr,
        )
        k = len(cand)
        if k == 0:
            break
        if n_ent + k > cap:  # grow the entry arrays (amortised, as _Entries)
            cap = max(2 * cap, n_ent + k)
            if cap > np.iinfo(np.int32).max:  # entry and node indices are int32 (Pool)
                raise MemoryError(f"a tile's cuts would hold {cap} entries")
            ent_p, ent_node, ent_u, ent_b, ent_v, live, live_b, live_p = (
                _grown(a, cap, n)
                for a, n in (
                    (ent_p, n_ent),
                    (ent_node, n_ent),
                    (ent_u, n_ent),
                    (ent_b, n_ent),
                    (ent_v, n_ent),
                    (live, n_live),
                    (live_b, n_live),
                    (live_p, n_live),
                )
            )
        cap_k = min(k, 256)  # _expand's chunk
        par_est = work.get("par_est", k, (3,), np.float64)
        int_l = work.get("int_l", k, (3,), np.float64)
        int_r = work.get("int_r", k, (3,), np.float64)
        ray_o = work.get("ray_o", 2 * k, (3,), np.float32)
        ray_d = work.get("ray_d", 2 * k, (3,), np.float32)
        ray_t = work.get("ray_t", 2 * k, (), np.float32)
        ray_row = work.get("ray_row", 2 * k, (), np.int64)
        nr = _expand(
            cand,
            cand_t,
            n_ent,
            n_live,
            live,
            live_b,
            live_p,
            pidx_all,
            ent_p,
            ent_node,
            ent_u,
            ent_b,
            ent_v,
            size,
            par_est,
            int_l,
            int_r,
            ray_o,
            ray_d,
            ray_t,
            ray_row,
            *(work.get(f, 2 * cap_k, (), np.int64) for f in ("nodes", "pts", "tgt")),
            *(work.get(f, 2 * k, (), np.int64) for f in ("fl", "fp", "fr")),
            work.get("via", 2 * cap_k, (), np.float64),
            thr,
            node_f,
            node_i,
            light_f,
            light_set,
            set_f,
            pt_f,
            *bound_work(work),
        )
        rays += nr
        if nr:  # one Embree call per round, from Python (embreex releases the GIL)
            ind = _toward_vpl(tracer, ray_row, nr, ent_node, node_i, set_f)
            _shadow(tracer, ray_o[:nr], ray_d[:nr], ray_t[:nr], ray_row, nr, ent_u, ent_v, ind)
        _totals(cand, n_ent, ent_p, ent_u, par_est, int_l, int_r, total, acc)
        n_ent += k
        n_live += k
    indirect, ratio = np.zeros((n, 3)), np.zeros(n)
    m = n_ent if keep_cut else 0
    out_node, out_v = work.get("out_node", m, (), np.int32), work.get("out_v", m, (), np.int8)
    _finish(
        n_ent,
        ent_p,
        ent_node,
        ent_u,
        ent_b,
        ent_v,
        node_f,
        node_i,
        set_f,
        total,
        indirect,
        ratio,
        size,
        keep_cut,
        out_node,
        out_v,
    )
    # The final cut point by point (as the NumPy path returns it), its nodes and visibilities
    # views into the pool's work buffers (valid until the pool's next cut_tile: the caller
    # copies what it keeps, once, lightcuts_direct).
    final = (np.repeat(np.arange(n), size), out_node, out_v) if keep_cut else None
    return total, indirect, size, ratio, rays, final


class Pool:
    """Buffers one thread reuses from tile to tile: the entries and the per-round work arrays.

    Why: the entries of a tile are tens of MB written once, and freshly mapped pages cost a page
    fault each (with the allocator handing pages back between tiles, the entry writes took
    ~40k faults per cut stage, ~10% of its time, measured). The entry fields share ONE
    allocation, from _raw_array (no transparent-huge-page advice: an earlier version had it and
    its 2 MB first-touch faults cost more than the TLB misses they saved, see there); a reused
    pool faults no more at all. Not thread-safe: one pool per thread."""

    # ent_p, ent_node, ent_u, ent_b, ent_v, live, live_b, live_p. Indices are int32 (a tile's
    # entries and a forest's nodes stay far below 2^31; cut_tile and supports() check): the
    # entries' memory is what bounds a tile (budget.PAIR_BYTES), and _select is memory bound.
    _FIELDS = (
        (np.int32, 1),
        (np.int32, 1),
        (np.float64, 3),
        (np.float64, 1),
        (np.int8, 1),
        (np.int32, 1),
        (np.float64, 1),
        (np.int32, 1),
    )
    ENTRY_BYTES = sum(np.dtype(d).itemsize * w for d, w in _FIELDS)  # 57

    def __init__(self):
        self.work = _Work()
        self._buf = None
        self._cap = 0

    def entries(self, cap):
        """ent_p, ent_node, ent_u, ent_b, ent_v, live, live_b, live_p: views of capacity cap
        (contents stale)."""
        if cap > self._cap:
            self._buf, self._cap = None, 0  # (the old buffer goes before the new one is mapped)
            self._buf = _raw_bytes(cap * self.ENTRY_BYTES + 64 * len(self._FIELDS))
            self._cap = cap
        buf, out, off = self._buf, [], 0
        for dtype, width in self._FIELDS:
            size = cap * np.dtype(dtype).itemsize * width
            off = -(-off // 64) * 64
            a = buf[off : off + size].view(dtype)
            out.append(a.reshape(cap, 3) if width == 3 else a)
            off += size
        return out


@njit(cache=True)
def _raw_bytes(n):
    return np.empty(n, np.uint8)


def _raw_array(shape, dtype):
    """An uninitialised array from numba's allocator (malloc), not NumPy's: the buffers that
    threads keep from tile to tile (Pool, _Work). Why: NumPy advises transparent huge pages for
    every array of 4 MB or more, and with 2 threads rendering, first-touch faults of such pages
    cost ~0.5 s of system time a render -- the kernel zeroes 2 MB per fault while both threads
    fault in the same address space (bunnies 10k, 320x240, 4 samples: system time 0.71 s vs
    0.16 s without the advice, 2 threads vs 1: 1.64x vs 1.83x, measured; at 1 thread the advice
    gained nothing measurable). numba's arrays get no advice."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape, dtype=np.int64))
    return _raw_bytes(max(1, n) * dtype.itemsize)[: n * dtype.itemsize].view(dtype).reshape(shape)


class _Work:
    """Per-tile scratch arrays, grown (x1.5) when a round needs more, handed out as views."""

    def __init__(self):
        self.buf = {}

    def get(self, name, m, tail, dtype):
        a = self.buf.get(name)
        if a is None or len(a) < m:
            a = _raw_array((max(m, int(1.5 * (0 if a is None else len(a)))),) + tail, dtype)
            self.buf[name] = a
        return a[:m]

    def kept(self, name, m, dtype, value):
        """A 1-d buffer its users leave filled with `value` after each use (filled here when
        it is allocated): for marks that a kernel sets and clears sparsely."""
        a = self.buf.get(name)
        if a is None or len(a) < m:
            self.buf[name] = None  # (the old one goes before the new one is allocated)
            a = _raw_array((max(m, int(1.5 * (0 if a is None else len(a)))),), dtype)
            a[...] = value
            self.buf[name] = a
        return a[:m]


def bound_work(work):
    """_bounds' work arrays (see there), from a _Work."""
    return (
        work.get("jobs", JOB_COLUMNS, (3 * BOUND_CHUNK,), np.float64),
        work.get("res", 3 * BOUND_CHUNK, (), np.float64),
        work.get("jix", BOUND_CHUNK, (3,), np.int64),
        work.get("dd2", BOUND_CHUNK, (), np.float64),
    )


def _grown(a, cap, n):
    out = np.empty((cap,) + a.shape[1:], a.dtype)
    out[:n] = a[:n]
    return out
