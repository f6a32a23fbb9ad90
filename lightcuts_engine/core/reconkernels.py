"""Compiled (numba) reconstruction cuts: reconstruction.py's per-sample work as loops.

Same cuts, votes and values as the NumPy path (reconstruction.reconstruct, the reference), built
differently, because the NumPy path's cost is bookkeeping, not rays (issue #11: 4x slower in
wall time than full cuts while tracing 3.4x fewer rays):
  - the NumPy path gathers every voter's cut per *sample* and sorts all (sample, node) pairs;
    here each anchor's cut is put in DFS-entry order once per tile, and the common refinement is
    a k-way merge of the voters' sorted cuts, done once per run of consecutive samples with the
    same voters (the samples of a pixel mostly share them) and reused;
  - the votes come out of the same merge: when a node of the refinement is emitted, each
    voter's most recently merged node is the node of its cut that covers it (a cut is a
    partition of the lights, so the covering node is the only one of that voter's cut that can
    hold the representative), so no (anchor, light) search table is needed;
  - each anchor's cut comes in DFS order from a walk down the tree that stops at the cut's
    nodes (a cut is a partition of the lights), not from a sort;
  - each cluster's value at the sample is cutkernels._contrib's formula (the full cuts' own:
    the same _incident, the material terms operation for operation, tested bit for bit against
    it), evaluated and summed in one pass
    over the sample's refinement; pairs whose visibility the votes settle add their value at
    once, the rest queue one shadow ray each for ONE Embree call per chunk of samples, from
    Python (embreex releases the GIL; these kernels are `nogil`, so chunks run on threads).

Pixels differ from the NumPy path only by the order of summation (visible-by-vote clusters
first, traced ones after): all terms are >= 0, so ~1e-16 relative. The voter similarity filter
(`select_voters`) is reconstruct_tile's, term by term in the same order of operations.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from .cutkernels import (  # noqa: F401  (pack_forest, pack_points, supports: reconstruction.py)
    _JIT,
    _incident,
    _lobe_pow,
    _mx,
    _Work,
    pack_forest,
    pack_points,
    supports,
)

NO_VOTE = -2
# Shadow rays a thread queues before it traces them (one Embree call): bounds the queue's
# memory (61 bytes a ray) whatever the tile. budget.RECON_BATCH_PAIRS counts it (a test keeps
# the two equal).
PAIRS_PER_BATCH = 1 << 15
_SKIP, _LIT, _OPEN = 0, 1, 2  # a cluster of a reconstruction cut: occluded, visible, traced
# _reconstruct's per-cluster rows: light_f 0-9 (cutkernels' layout), set kind 10, clamp2 11,
# has spread 12, diffuse 13, glossy 14, indirect 15, intensity 16-18.
_CROW_COLUMNS = 19
_BIG = np.iinfo(np.int64).max
# Samples per chunk at least (one Embree call and one thread task each).
MIN_CHUNK = 256
# Neighbour offsets of the 4 voters beyond the pixel's own two anchors (reconstruct_tile's).
_NEIGHBOURS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], np.int64)


@njit(**_JIT)
def _select(
    rows, pix, tw, th, anchor_of_pixel, anchor_rows, pt_f, e0, e1, e2, pixel_size, ortho, nbr, out
):
    """reconstruct_tile's voters: the pixel's two anchors and the first anchor of each
    4-neighbour, kept only on a similar surface (same material, normals' dot > 0.9, no farther
    apart than three pixel footprints at the sample's distance); -1 elsewhere."""
    for q in range(len(rows)):
        sr = rows[q]
        p = pix[q]
        r = p // tw
        c = p - r * tw
        s0, s1, s2 = pt_f[sr, 0], pt_f[sr, 1], pt_f[sr, 2]
        dx, dy, dz = s0 - e0, s1 - e1, s2 - e2
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        footprint = pixel_size * (1.0 if ortho else dist)
        for j in range(6):
            if j < 2:
                a = anchor_of_pixel[p, j]
            else:
                rr, cc = r + nbr[j - 2, 0], c + nbr[j - 2, 1]
                ok = rr >= 0 and rr < th and cc >= 0 and cc < tw
                a = anchor_of_pixel[rr * tw + cc, 0] if ok else -1
            if a >= 0:
                ar = anchor_rows[a]
                same = True
                for k in range(12, 18):  # kd, ks
                    if pt_f[ar, k] != pt_f[sr, k]:
                        same = False
                dot = (
                    pt_f[ar, 3] * pt_f[sr, 3]
                    + pt_f[ar, 4] * pt_f[sr, 4]
                    + pt_f[ar, 5] * pt_f[sr, 5]
                )
                g0, g1, g2 = pt_f[ar, 0] - s0, pt_f[ar, 1] - s1, pt_f[ar, 2] - s2
                gap = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                if not (same and dot > 0.9 and gap <= 3.0 * footprint):
                    a = -1
            out[q, j] = a


@njit(**_JIT)
def _anchor_cuts(
    a_p, a_node, a_vis, tin, roots, left, right, n_anchor, start, fill, raw, node, t, vis, slot,
    stack,
):  # fmt: skip
    """The anchors' final cuts as rows of a CSR, each sorted by DFS entry, into the given
    buffers (anchor_cuts): start (n_anchor + 1,), node, tin, vis (one per entry).

    Sorted without sorting: a cut is a partition of the lights, so a depth-first walk from the
    roots that stops at the cut's nodes (and descends through the refined ones above them)
    meets exactly the cut, in DFS order -- ~2 node visits per cut node instead of a sort's
    log factor (the argsort per anchor was ~6% of a reconstruction render). An entry list
    that is not such a partition (never seen) falls back to the sort.

    slot (len(tin),): all -1 on entry, and left so (it is reused from tile to tile: only the
    cut's nodes are cleared, not the whole tree). stack (len(tin) + len(roots),): scratch."""
    n_ent = len(a_p)
    start[:] = 0
    grouped = True  # (the cut kernels give the entries grouped: lightcuts._cut_tile's final)
    for e in range(n_ent):
        start[a_p[e] + 1] += 1
        if e > 0 and a_p[e] < a_p[e - 1]:
            grouped = False
    for i in range(n_anchor):
        start[i + 1] += start[i]
    if grouped:
        for e in range(n_ent):
            raw[e] = e
    else:
        fill[:] = start[:n_anchor]
        for e in range(n_ent):  # raw: the entries grouped by anchor, in their given order
            raw[fill[a_p[e]]] = e
            fill[a_p[e]] += 1
    # slot[nd]: the grouped position of node nd in the current anchor's cut. Stale values are
    # positions of earlier anchors' rows, outside [s0, s1): no reset between anchors. Every
    # node is pushed at most once per walk: the stack never overflows.
    for i in range(n_anchor):
        s0, s1 = start[i], start[i + 1]
        for k in range(s0, s1):
            slot[a_node[raw[k]]] = k
        n_out, top = s0, 0
        for r in range(len(roots) - 1, -1, -1):
            stack[top] = roots[r]
            top += 1
        while top > 0 and n_out < s1:
            top -= 1
            nd = stack[top]
            k = slot[nd]
            if k >= s0 and k < s1:
                node[n_out], t[n_out], vis[n_out] = nd, tin[nd], a_vis[raw[k]]
                n_out += 1
            elif left[nd] >= 0:
                stack[top], stack[top + 1] = right[nd], left[nd]
                top += 2
        if n_out == s1:
            continue
        for k in range(s0, s1):  # (not a partition: sort by DFS entry)
            e = raw[k]
            node[k], t[k], vis[k] = a_node[e], tin[a_node[e]], a_vis[e]
        order = np.argsort(t[s0:s1])
        sn, st, sv = node[s0:s1].copy(), t[s0:s1].copy(), vis[s0:s1].copy()
        for j in range(s1 - s0):
            node[s0 + j] = sn[order[j]]
            t[s0 + j] = st[order[j]]
            vis[s0 + j] = sv[order[j]]
    for e in range(n_ent):  # back to all -1 for the next call
        slot[a_node[e]] = -1
    return start, node, t, vis


def anchor_cuts(a_p, a_node, a_vis, tin, roots, left, right, n_anchor, work=None):
    """_anchor_cuts with its buffers from `work` (a cutkernels._Work kept per thread: tens of
    MB per image tile that were mapped and faulted in afresh by every tile, ~half of a
    reconstruction render's page faults, measured), or fresh ones. The returned arrays are
    views into `work`: valid until its next use."""
    work = _Work() if work is None else work
    n_ent = len(a_p)
    return _anchor_cuts(
        a_p,
        a_node,
        a_vis,
        tin,
        roots,
        left,
        right,
        n_anchor,
        work.get("rk_start", n_anchor + 1, (), np.int64),
        work.get("rk_fill", n_anchor, (), np.int64),
        work.get("rk_raw", n_ent, (), np.int64),
        work.get("rk_node", n_ent, (), np.int64),
        work.get("rk_tin", n_ent, (), np.int64),
        work.get("rk_vis", n_ent, (), np.int8),
        work.kept("rk_slot", len(tin), np.int64, -1),
        work.get("rk_stack", len(tin) + len(roots), (), np.int64),
    )


@njit(**_JIT)
def _merge(
    voters,
    q,
    start,
    c_node,
    c_tin,
    c_vis,
    tout,
    node_i,
    min_votes,
    ptr,
    end,
    cover,
    m_node,
    m_known,
):
    """Common refinement of sample q's voters' cuts (every node of their union with no other
    union node inside it, in DFS order) into m_node, and each node's visibility from the votes
    into m_known (1 / 0 when at least min_votes voters know and all agree, else -1: trace).
    Returns the refinement's size."""
    nv = 0
    for j in range(voters.shape[1]):
        a = voters[q, j]
        if a >= 0:
            ptr[nv], end[nv], cover[nv] = start[a], start[a + 1], -1
            nv += 1
    best = _BIG
    for v in range(nv):
        if ptr[v] < end[v] and c_tin[ptr[v]] < best:
            best = c_tin[ptr[v]]
    nm = 0
    while best != _BIG:
        nd = -1
        nxt = _BIG
        for v in range(nv):
            if ptr[v] < end[v] and c_tin[ptr[v]] == best:
                cover[v] = ptr[v]
                nd = c_node[ptr[v]]
                ptr[v] += 1
            if ptr[v] < end[v] and c_tin[ptr[v]] < nxt:
                nxt = c_tin[ptr[v]]
        best = nxt
        if nxt < tout[nd]:  # the next union node lies inside this one: the finer one counts
            continue
        rep = node_i[nd, 3]
        known = NO_VOTE
        votes = 0
        for v in range(nv):
            c = cover[v]
            if c >= 0 and node_i[c_node[c], 3] == rep:
                x = c_vis[c]
                if x >= 0:
                    votes += 1
                    if known == NO_VOTE:
                        known = x
                    elif known != x:
                        known = -1  # disagreement (a shadow edge): trace
        if known == NO_VOTE or votes < min_votes:
            known = -1
        m_node[nm] = nd
        m_known[nm] = known
        nm += 1
    return nm


@njit(**_JIT)
def _grow2(a, n, need):
    out = np.empty((max(need, 2 * len(a)), a.shape[1]), a.dtype)
    out[:n] = a[:n]
    return out


@njit(**_JIT)
def _grow1(a, n, need):
    out = np.empty(max(need, 2 * len(a)), a.dtype)
    out[:n] = a[:n]
    return out


@njit(**_JIT)
def _reconstruct(
    q0,
    q1,
    voters,
    rows,
    start,
    c_node,
    c_tin,
    c_vis,
    tout,
    min_votes,
    node_f,
    node_i,
    light_f,
    light_set,
    set_f,
    pt_f,
    rgb,
    ind,
    cap,
    ray_o,
    ray_d,
    ray_t,
    pend_q,
    pend_e,
    pend_i,
):
    """Samples q0.. (point rows rows[q]) up to q1 or until `cap` shadow rays are queued (at a
    sample's end): their reconstruction cuts, the votes' part of their lighting added to
    rgb / ind, and one queued shadow ray per lit cluster whose visibility the votes left open:
    returns (the next sample, rays queued, then the buffers, grown if one sample needed it:
    ray origins, directions, lengths, sample of each ray, value it adds if visible (n, 3),
    whether that is indirect light).

    Per sample, its clusters in refinement order: those the votes found visible (or whose
    light casts no shadow) summed as they are evaluated, the open ones queued with their rays,
    added (if visible) after Embree, in queue order: the order of the additions, so the bits,
    do not depend on where the queue is cut. Why a cap: the queue's memory stays bounded
    (PAIRS_PER_BATCH x 61 bytes per thread), whatever the tile's size."""
    m = voters.shape[1]
    ptr, end, cover = np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m, np.int64)
    m_node, m_known = np.empty(256, np.int64), np.empty(256, np.int8)
    cls = np.empty(256, np.int8)
    crow = np.empty((256, _CROW_COLUMNS))
    n_rays = 0
    q = q0
    while q < q1:
        g1 = q + 1  # the run of samples with the same voters shares one refinement
        while g1 < q1:
            same = True
            for j in range(m):
                if voters[g1, j] != voters[q, j]:
                    same = False
                    break
            if not same:
                break
            g1 += 1
        need = 0
        for j in range(m):
            a = voters[q, j]
            if a >= 0:
                need += start[a + 1] - start[a]
        if need > len(m_node):
            m_node, m_known = _grow1(m_node, 0, need), _grow1(m_known, 0, need)
            cls = _grow1(cls, 0, need)
            crow = _grow2(crow, 0, need)
        nm = _merge(
            voters,
            q,
            start,
            c_node,
            c_tin,
            c_vis,
            tout,
            node_i,
            min_votes,
            ptr,
            end,
            cover,
            m_node,
            m_known,
        )
        # What the votes say, per cluster: visible (or a light without shadows) -> evaluated,
        # no ray (LIT); occluded -> contributes exactly 0, skipped; open -> evaluated with a
        # ray (OPEN). Evaluated in refinement order in one pass: the visible clusters' sums
        # and the open clusters' rays come in the same order as when each kind had a pass.
        n_open = 0
        for i in range(nm):
            nd = m_node[i]
            if m_known[i] == 1 or set_f[node_i[nd, 0], 2] == 0.0:
                cls[i] = _LIT
            elif m_known[i] < 0:
                cls[i] = _OPEN
                n_open += 1
            else:
                cls[i] = _SKIP
                continue
            # The cluster's light, set and intensity in one row (_CROW_COLUMNS), read by every
            # sample of the run: one short contiguous row instead of four tables' rows
            # (measured: ~25% of this kernel's time).
            li = node_i[nd, 3]
            ls = light_set[li]
            for c in range(10):
                crow[i, c] = light_f[li, c]
            crow[i, 10] = set_f[ls, 0]
            crow[i, 11] = set_f[ls, 1]
            crow[i, 12] = set_f[ls, 5]
            crow[i, 13] = set_f[ls, 3]
            crow[i, 14] = set_f[ls, 4]
            crow[i, 15] = set_f[ls, 6]
            crow[i, 16] = node_f[nd, 11]
            crow[i, 17] = node_f[nd, 12]
            crow[i, 18] = node_f[nd, 13]
        for s in range(q, g1):
            if n_rays >= cap:  # (a sample's end: the next call goes on from here)
                return s, n_rays, ray_o, ray_d, ray_t, pend_q, pend_e, pend_i
            if n_rays + n_open > len(ray_t):
                need = n_rays + n_open
                ray_o, ray_d = _grow2(ray_o, n_rays, need), _grow2(ray_d, n_rays, need)
                ray_t = _grow1(ray_t, n_rays, need)
                pend_q, pend_e = _grow1(pend_q, n_rays, need), _grow2(pend_e, n_rays, need)
                pend_i = _grow1(pend_i, n_rays, need)
            pi = rows[s]
            for i in range(nm):
                if cls[i] == _SKIP:
                    continue
                # cutkernels._contrib for the pair (representative, sample): the same
                # _incident (scalars in: as fast as written out; a helper taking the arrays ran
                # 2x slower, measured) and the same material terms, here without _contrib's
                # per-pair rows (lights, points, u, vis), whose writing and re-reading cost ~40%
                # of this kernel. Its one departure: it
                # stops once the falloff or the cosine at the surface is not > 0 (a spot's
                # cone, a light below the horizon): both are >= 0 or NaN, so every channel then
                # is 0 x (...) or NaN, which _contrib marks dark too (u = 0, no ray).
                # tests/core/test_reconkernels.py checks the two against each other.
                p0, p1, p2 = pt_f[pi, 0], pt_f[pi, 1], pt_f[pi, 2]
                w0, w1, w2, fall, dist = _incident(
                    crow[i, 10],
                    crow[i, 11],
                    crow[i, 12] != 0.0,
                    crow[i, 0],
                    crow[i, 1],
                    crow[i, 2],
                    crow[i, 3],
                    crow[i, 4],
                    crow[i, 5],
                    crow[i, 6],
                    crow[i, 7],
                    crow[i, 8],
                    crow[i, 9],
                    p0,
                    p1,
                    p2,
                )
                dark = not fall > 0.0
                v0 = v1 = v2 = 0.0
                if not dark:
                    cos_n = _mx(pt_f[pi, 3] * w0 + pt_f[pi, 4] * w1 + pt_f[pi, 5] * w2, 0.0)
                    dark = not cos_n > 0.0
                    if not dark:
                        dif = crow[i, 13] != 0.0
                        glo = crow[i, 14] != 0.0
                        lobe = 0.0  # (ks x lobe is exactly 0 where ks is: no pow there)
                        if glo and pt_f[pi, 44] > 0.0:
                            cos_r = _mx(
                                pt_f[pi, 9] * w0 + pt_f[pi, 10] * w1 + pt_f[pi, 11] * w2, 0.0
                            )
                            lobe = pt_f[pi, 31] * _lobe_pow(cos_r, pt_f[pi, 18])
                        kd0 = pt_f[pi, 28] if dif else 0.0
                        kd1 = pt_f[pi, 29] if dif else 0.0
                        kd2 = pt_f[pi, 30] if dif else 0.0
                        ks0 = pt_f[pi, 15] if glo else 0.0
                        ks1 = pt_f[pi, 16] if glo else 0.0
                        ks2 = pt_f[pi, 17] if glo else 0.0
                        v0 = fall * ((kd0 + ks0 * lobe) * cos_n)
                        v1 = fall * ((kd1 + ks1 * lobe) * cos_n)
                        v2 = fall * ((kd2 + ks2 * lobe) * cos_n)
                        dark = not _mx(_mx(v0, v1), v2) > 0.0
                        if dark:
                            v0 = v1 = v2 = 0.0
                if cls[i] == _LIT:  # (a dark one adds 0 x intensity, as _contrib's u = 0)
                    e0, e1, e2 = v0 * crow[i, 16], v1 * crow[i, 17], v2 * crow[i, 18]
                    rgb[s, 0] += e0
                    rgb[s, 1] += e1
                    rgb[s, 2] += e2
                    if crow[i, 15] != 0.0:
                        ind[s, 0] += e0
                        ind[s, 1] += e1
                        ind[s, 2] += e2
                elif not dark:  # open: its shadow ray, as _contrib writes it (float32)
                    off = pt_f[pi, 19]
                    g0, g1_, g2 = pt_f[pi, 6], pt_f[pi, 7], pt_f[pi, 8]
                    side = -off if (g0 * w0 + g1_ * w1 + g2 * w2) < 0.0 else off
                    ray_o[n_rays, 0] = p0 + side * g0
                    ray_o[n_rays, 1] = p1 + side * g1_
                    ray_o[n_rays, 2] = p2 + side * g2
                    ray_d[n_rays, 0], ray_d[n_rays, 1], ray_d[n_rays, 2] = w0, w1, w2
                    ray_t[n_rays] = _mx(dist - off, 0.0) * (1.0 - 1e-4)
                    pend_q[n_rays] = s
                    pend_e[n_rays, 0] = v0 * crow[i, 16]
                    pend_e[n_rays, 1] = v1 * crow[i, 17]
                    pend_e[n_rays, 2] = v2 * crow[i, 18]
                    pend_i[n_rays] = crow[i, 15] != 0.0
                    n_rays += 1
        q = g1
    return q1, n_rays, ray_o, ray_d, ray_t, pend_q, pend_e, pend_i


@njit(**_JIT)
def _add_visible(blocked, pend_q, pend_e, pend_i, rgb, ind):
    for j in range(len(blocked)):
        if not blocked[j]:
            s = pend_q[j]
            for c in range(3):
                rgb[s, c] += pend_e[j, c]
                if pend_i[j]:
                    ind[s, c] += pend_e[j, c]


# ------------------------------------------------------------------------------ drivers
def _trace(tracer, o, d, t, pq, pe, pi, rgb, ind):
    """The queued shadow rays, and the values of those that reach their light added."""
    trans = getattr(tracer, "transmittance", None)  # (transparent surfaces)
    if trans is None:
        # (the rays toward VPLs in their own Embree scene, if any: RayTracer.indirect)
        blocked = (
            tracer.occluded(o, d, t)
            if getattr(tracer, "indirect", None) is None
            else tracer.occluded_split(o, d, t, pi)
        )
        _add_visible(blocked, pq, pe, pi, rgb, ind)
    else:
        _add_visible(np.zeros(len(t), np.bool_), pq, pe * trans(o, d, t)[:, None], pi, rgb, ind)


def select_voters(pt_f, rows, pix, th, tw, anchor_of_pixel, anchor_rows, eye, pixel_size, ortho):
    """Voters (k, 6) of the samples at point rows `rows` in tile pixels `pix`."""
    out = np.empty((len(rows), 6), np.int64)
    eye = np.asarray(eye, np.float64)
    _select(
        np.ascontiguousarray(rows, np.int64),
        np.ascontiguousarray(pix, np.int64),
        int(tw),
        int(th),
        np.ascontiguousarray(anchor_of_pixel, np.int64),
        np.ascontiguousarray(anchor_rows, np.int64),
        pt_f,
        float(eye[0]),
        float(eye[1]),
        float(eye[2]),
        float(pixel_size),
        bool(ortho),
        _NEIGHBOURS,
        out,
    )
    return out


def reconstruct(
    forest, pack, pt_f, rows, voters, anchor_cut, tracer, min_votes=2, threads=1, work=None
):
    """reconstruction.reconstruct with the compiled kernels, for samples at point rows `rows`
    of pt_f (pack_points); same returns: (rgb (k, 3), indirect (k, 3), shadow rays).
    work: a cutkernels._Work this thread reuses from call to call (its Pool's), or None."""
    node_f, node_i, light_f, light_set, set_f = pack
    k = len(rows)
    rgb, ind = np.zeros((k, 3)), np.zeros((k, 3))
    if k == 0:
        return rgb, ind, 0
    voters = np.ascontiguousarray(voters, np.int64)
    rows = np.ascontiguousarray(rows, np.int64)
    a_p, a_node, a_vis = (np.ascontiguousarray(a) for a in anchor_cut)
    n_anchor = int(max(a_p.max(initial=-1), voters.max(initial=-1))) + 1
    tin, tout = forest.intervals()
    work = _Work() if work is None else work
    start, c_node, c_tin, c_vis = anchor_cuts(
        a_p.astype(np.int64, copy=False),  # (already int64: no copy)
        a_node.astype(np.int64, copy=False),
        a_vis.astype(np.int8, copy=False),
        tin,
        np.ascontiguousarray(forest.roots, np.int64),
        node_i[:, 4],
        node_i[:, 5],
        n_anchor,
        work,
    )
    # Chunks of samples, one thread each: kernel calls, each followed by one Embree call for
    # the (at most ~PAIRS_PER_BATCH) rays it queued. A sample's result does not depend on the
    # chunking (its clusters are summed within its chunk, in the same order).
    n_chunks = max(1, min(2 * max(1, threads), k // MIN_CHUNK))
    bounds = np.linspace(0, k, n_chunks + 1).astype(np.int64)

    def run_chunk(c):
        q, q1 = int(bounds[c]), int(bounds[c + 1])
        cap = int(PAIRS_PER_BATCH)
        room = cap + 4096  # (the queue is cut at a sample's end: cap plus one sample's rays)
        # The ray queue: from `work` on one thread (reused: 2.2 MB a call), else per chunk.
        w = work if n_chunks == 1 or threads <= 1 else _Work()
        bufs = (
            w.get("rk_ray_o", room, (3,), np.float32),
            w.get("rk_ray_d", room, (3,), np.float32),
            w.get("rk_ray_t", room, (), np.float32),
            w.get("rk_ray_row", room, (), np.int64),
            w.get("rk_ray_u", room, (3,), np.float64),
            w.get("rk_ray_ind", room, (), np.bool_),
        )
        rays = 0
        while q < q1:
            q, n, *bufs = _reconstruct(
                q,
                q1,
                voters,
                rows,
                start,
                c_node,
                c_tin,
                c_vis,
                tout,
                int(min_votes),
                node_f,
                node_i,
                light_f,
                light_set,
                set_f,
                pt_f,
                rgb,
                ind,
                cap,
                *bufs,
            )
            if n:
                _trace(tracer, *(b[:n] for b in bufs), rgb, ind)
            rays += n
        return rays

    if threads > 1 and n_chunks > 1:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            rays = sum(pool.map(run_chunk, range(n_chunks)))
    else:
        rays = sum(run_chunk(c) for c in range(n_chunks))
    return rgb, ind, int(rays)
