"""The lightcuts integrator (Walter et al. 2005), vectorised over shading points.

For each shading point the cut starts from all roots of the forest. A cut node's estimate is its
representative light's exact contribution (with visibility) scaled by the node's intensity; its
error bound is (node intensity) x (bound of G over the node) x (bound of the material over the
node) (bounds.py; V <= 1). The cut is refined until every node's bound is <= epsilon x the
point's current total estimate, or the cut has max_cut nodes.

Wavefront, not per point: each round, every shading point refines *all* its nodes whose bound is
above the threshold (largest first when the size cap binds), and the new representatives' shadow
rays of all points go to Embree in one call. A child inherits its parent's representative, so each
refinement costs one new shadow ray. This relaxes the paper's strict largest-first order (which
refines one node per point per step); `reference_cut` below is the strict per-point max-heap
version, used by tests and benchmarks to measure what the relaxation costs.

Error is compared in luminance (Rec. 709 weights): Weber's law, which the 2% default comes from,
is about perceived brightness.
"""

from __future__ import annotations

import heapq
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import bounds
from . import kernels as _kernels
from .conversion import LUMINANCE
from .lightset import INDIRECT_SETS
from .raytracer import shadow_rays
from .shading import bsdf_cos

# Entries (shading point x cut node) held at once: bounds the memory of one tile (2M: ~0.2 GB
# per thread at 1M lights, issue 11; smaller calls were also measured faster, not slower).
ENTRIES_PER_TILE = 1 << 21


def _lum(rgb):
    return rgb @ LUMINANCE


def node_bounds(forest, node, points, pidx):
    """Scalar (luminance) error bound of cut nodes `node` at shading points `pidx`.

    Leaves get 0: their estimate is exact. A bound is inf where the point lies on or inside the
    node's box (no finite distance bound: the node must be refined), unless the node's
    intensity or material bound is exactly 0 (then every light in it contributes exactly 0).
    """
    out = np.zeros(len(node))
    inner = forest.left[node] >= 0
    for sid, name in enumerate(forest.names):
        sel = np.nonzero(inner & (forest.node_set[node] == sid))[0]
        if len(sel) == 0:
            continue
        lights = forest.light_sets[name]
        kind = lights.kind
        nd, pi = node[sel], pidx[sel]
        p = points.position[pi]
        lo, hi = forest.bmin[nd], forest.bmax[nd]
        if kind == "omni":
            g = bounds.omni_bound(p, lo, hi)
            spot = np.nonzero(forest.has_spot[nd])[0]  # the cone test only where it can apply
            if len(spot):
                ns = nd[spot]
                g[spot] = bounds.omni_bound(
                    p[spot],
                    lo[spot],
                    hi[spot],
                    forest.cone_axis[ns],
                    forest.cone_cos[ns],
                    forest.cos_outer_min[ns],
                    forest.has_spot[ns],
                )
            rel_lo, rel_hi = lo - p, hi - p
        elif kind == "oriented":
            spread = None
            if lights.spread_tan is not None:
                spread = (forest.spread_lambert[nd], forest.spread_tan[nd], forest.spread_norm[nd])
            g = bounds.oriented_bound(
                p, lo, hi, forest.cone_axis[nd], forest.cone_cos[nd], spread, forest.plane[nd]
            )
            if lights.clamp2 > 0.0:
                # Clamped falloff cos / max(d^2, r^2) <= min(cos / d_min^2, 1 / r^2).
                g = np.minimum(g, 1.0 / lights.clamp2)
            rel_lo, rel_hi = lo - p, hi - p
        else:
            g = bounds.directional_bound(p)
            rel_lo, rel_hi = bounds.to_light_box(lo, hi)
        kd, ks = lights.material(points.kd[pi], points.ks[pi])  # the set's visibility class
        m = bounds.material_bound(
            kd, ks, points.exponent[pi], points.normal[pi], points.refl[pi], rel_lo, rel_hi
        )
        mi = _lum(m * forest.intensity[nd])
        pos = mi > 0.0  # inf * 0 must give 0 (see docstring): multiply only where mi > 0
        out[sel[pos]] = g[pos] * mi[pos]
    return out


def rep_contributions(forest, light, points, pidx, offset, tracer, known=None):
    """Unit contribution u (k, 3) of global lights `light` at points `pidx`: G x material x V.
    A node's estimate is u x its intensity. All shadow rays go to Embree in one call.

    known (k,) int8, optional: visibility already known (1 visible, 0 occluded, -1 unknown);
    only unknown pairs with a non-zero contribution are shadow-tested (reconstruction cuts).
    Returns (u, shadow rays traced, vis): vis is 1/0 for tested or known pairs, -1 where the
    unshadowed contribution is 0 (visibility never mattered)."""
    k = len(light)
    u = np.zeros((k, 3))
    vis = np.full(k, -1, np.int8)
    rays_o, rays_d, rays_t, rows, toward_vpl = [], [], [], [], []
    for name in forest.names:
        lights = forest.light_sets[name]
        off = forest.light_offset[name]
        sel = np.nonzero((light >= off) & (light < off + len(lights)))[0]
        if len(sel) == 0:
            continue
        pi = pidx[sel]
        fall, wi, dist = lights.falloff(light[sel] - off, points.position[pi])
        kd, ks = lights.material(points.kd[pi], points.ks[pi])
        val = fall[:, None] * bsdf_cos(
            kd, ks, points.exponent[pi], points.normal[pi], points.refl[pi], wi
        )
        live = val.max(axis=1) > 0.0
        sel, pi, wi, dist, val = sel[live], pi[live], wi[live], dist[live], val[live]
        u[sel] = val
        if not lights.shadow:  # Cast Shadow off: visible by definition, no shadow ray
            vis[sel] = 1
            continue
        if known is not None:
            kv = known[sel]
            vis[sel] = kv
            test = kv < 0
            sel, pi, wi, dist = sel[test], pi[test], wi[test], dist[test]
        o, t = shadow_rays(points.position[pi], points.geo_normal[pi], wi, dist, offset[pi])
        rays_o.append(o), rays_d.append(wi), rays_t.append(t), rows.append(sel)
        toward_vpl.append(np.full(len(sel), name in INDIRECT_SETS))
    n_rays = 0
    if rows:
        rows = np.concatenate(rows)
        n_rays = len(rows)
        trans = getattr(tracer, "transmittance", None)  # (transparent surfaces)
        o, d, t = np.concatenate(rays_o), np.concatenate(rays_d), np.concatenate(rays_t)
        if trans is None:
            # (the rays toward VPLs in their own Embree scene, if any: RayTracer.indirect)
            blocked = (
                tracer.occluded(o, d, t)
                if getattr(tracer, "indirect", None) is None
                else tracer.occluded_split(o, d, t, np.concatenate(toward_vpl))
            )
            vis[rows] = np.where(blocked, 0, 1)
        else:  # T in [0, 1]: 1 / 0 known, between not known (reconstruction traces it)
            tr = trans(o, d, t)
            vis[rows] = np.where(tr > 0.0, np.where(tr >= 1.0, 1, -1), 0)
            u[rows] *= tr[:, None]
    u[vis == 0] = 0.0
    return u, n_rays, vis


def _rank_within(group, key):
    """Rank of each element among those of its group, by descending key (0 = largest)."""
    order = np.lexsort((-key, group))
    g = group[order]
    start = np.r_[0, np.nonzero(np.diff(g))[0] + 1]
    counts = np.diff(np.r_[start, len(g)])
    rank = np.empty(len(g), np.int64)
    rank[order] = np.arange(len(g)) - np.repeat(start, counts)
    return rank


class _Entries:
    """The cuts of one tile as flat, growable arrays: entry k is node[k] in the cut of point
    p[k], with its representative's unit contribution u[k] and its error bound b[k]. A refined
    entry is overwritten by its left child and the right child is appended (no per-round copies
    of the whole cut)."""

    FIELDS = ("p", "node", "u", "b", "v")

    def __init__(self, p, node, u, b, v):
        self.n = len(p)
        cap = max(16, 2 * self.n)
        for name, val in zip(self.FIELDS, (p, node, u, b, v)):
            arr = np.empty((cap,) + np.shape(val)[1:], np.asarray(val).dtype)
            arr[: self.n] = val
            setattr(self, name, arr)

    def view(self):
        n = self.n
        return tuple(getattr(self, name)[:n] for name in self.FIELDS)

    def append(self, *values):
        k = len(values[0])
        if self.n + k > len(self.p):
            cap = max(int(1.5 * len(self.p)), self.n + k)
            for name in self.FIELDS:
                old = getattr(self, name)
                new = np.empty((cap,) + old.shape[1:], old.dtype)
                new[: self.n] = old[: self.n]
                setattr(self, name, new)
        sl = slice(self.n, self.n + k)
        for name, val in zip(self.FIELDS, values):
            getattr(self, name)[sl] = val
        self.n += k


def _cut_tile(forest, points, pidx_all, tracer, epsilon, max_cut, offset, keep_cut=False):
    """Lightcuts for the shading points pidx_all. Returns (rgb (n, 3), indirect (n, 3),
    cut size (n,), final max bound / estimate (n,), shadow rays, final cut or None): the final
    cut (point, node, representative visibility) when keep_cut, for reconstruction cuts,
    grouped by point."""
    n = len(pidx_all)
    # Initial cut: all roots at every point.
    p0 = np.repeat(np.arange(n), len(forest.roots))
    node0 = np.tile(forest.roots, n)
    u0, rays, v0 = rep_contributions(
        forest, forest.rep[node0], points, pidx_all[p0], offset, tracer
    )
    cut = _Entries(p0, node0, u0, node_bounds(forest, node0, points, pidx_all[p0]), v0)
    total = _per_point(p0, u0 * forest.intensity[node0], n)
    size = np.bincount(p0, minlength=n)
    active = np.ones(n, bool)
    while True:
        ent_p, ent_node, ent_u, ent_b, ent_v = cut.view()
        threshold = thresholds(total, active, epsilon)
        cand = np.nonzero(ent_b > threshold[ent_p])[0]
        if len(cand) == 0:
            break
        cp = ent_p[cand]
        room = max_cut - size[cp]
        # Where the size cap binds, approach the strict largest-first order: refine only the
        # largest 1/8 of the remaining room this round, so the budget goes to the clusters whose
        # bounds stay largest after refinement (taking all `room` largest at once spent it
        # breadth-first: 6.8% vs 0.8% error on capped pixels at eps 0.1%, benchmarks/trade.py).
        n_cand = np.bincount(cp, minlength=n)[cp]
        if (room < n_cand).any():
            quota = np.where(room < n_cand, np.minimum(room, np.maximum(1, room // 8)), room)
            keep = _rank_within(cp, ent_b[cand]) < quota
            cand, cp = cand[keep], cp[keep]
        # Points with nothing left to refine are done (their threshold can no longer matter).
        active[:] = False
        active[cp] = True
        if len(cand) == 0:
            break
        parent = ent_node[cand]
        child = np.concatenate([forest.left[parent], forest.right[parent]])
        child_p = np.concatenate([cp, cp])
        parent_u, parent_v = ent_u[cand], ent_v[cand]
        child_u = np.concatenate([parent_u, parent_u])
        child_v = np.concatenate([parent_v, parent_v])
        fresh = np.nonzero(forest.rep[child] != np.concatenate([forest.rep[parent]] * 2))[0]
        child_u[fresh], r, child_v[fresh] = rep_contributions(
            forest, forest.rep[child[fresh]], points, pidx_all[child_p[fresh]], offset, tracer
        )
        rays += r
        child_b = cut_bounds(
            forest, child, points, pidx_all[child_p], ent_b[cand], threshold[child_p]
        )
        delta = child_u * forest.intensity[child]
        delta[: len(cand)] -= parent_u * forest.intensity[parent]
        total += _per_point(child_p, delta, n)
        size += np.bincount(cp, minlength=n)
        k = len(cand)
        ent_node[cand], ent_u[cand], ent_b[cand] = child[:k], child_u[:k], child_b[:k]
        ent_v[cand] = child_v[:k]
        cut.append(cp, child[k:], child_u[k:], child_b[k:], child_v[k:])
    ent_p, ent_node, ent_u, ent_b, ent_v = cut.view()
    # The sum is recomputed from the final cut (not the running total) so rounding does not
    # accumulate over rounds: at epsilon = 0 the result is the exact sum to float rounding.
    est = ent_u * forest.intensity[ent_node]
    total = _per_point(ent_p, est, n)
    ind = np.isin(forest.node_set[ent_node], forest.indirect_ids)
    indirect = _per_point(ent_p[ind], est[ind], n) if ind.any() else np.zeros((n, 3))
    worst = np.zeros(n)
    np.maximum.at(worst, ent_p, ent_b)
    lum = _lum(total)
    ratio = np.where(lum > 0, worst / np.where(lum > 0, lum, 1.0), np.where(worst > 0, np.inf, 0))
    final = None
    if keep_cut:  # point by point, each point's in entry order (reconkernels._anchor_cuts)
        order = np.argsort(ent_p, kind="stable")
        final = (ent_p[order], ent_node[order], ent_v[order])
    return total, indirect, size, ratio, rays, final


def thresholds(total, active, epsilon):
    """A round's refinement thresholds: epsilon x the luminance of each point's running total,
    inf where the point is done. Never below 0: a running total is a sum of estimates added
    and taken away round by round, and where the true total is ~0 (every representative left
    in the cut shadowed) rounding can leave it a few ulps below 0; a threshold below 0 would
    make every bound of 0 a candidate, leaves included, which have no children to split into
    (cutkernels._select clamps the same way). A NaN stays NaN: no bound exceeds it."""
    return np.where(active, np.maximum(epsilon * _lum(total), 0.0), np.inf)


def cut_bounds(forest, child, points, pidx, parent_b, threshold):
    """The bounds a cut gives the children `child` (the left children of the candidates, then
    the right ones) of candidates with bounds parent_b, at points whose threshold this round
    is `threshold`: U = parent bound x the child's share of its parent's intensity
    (bounds.child_shares; it bounds the child's error too) where U is at most the threshold,
    else the smaller of U and the child's own bound (node_bounds); 0 for a leaf.

    Why: U costs a product, the own bound ~34 ns (compiled, the demo's pairs): where U already
    says "no need to refine" (a quarter of the demo's children), the own bound is not computed
    (cutkernels._expand). A child whose U falls above a later round's threshold is refined
    (a valid bound above the threshold), as it would be with any bound."""
    own = node_bounds(forest, child, points, pidx)
    with np.errstate(invalid="ignore"):  # inf x 0 (a child without intensity of an inf bound)
        via = np.concatenate([parent_b, parent_b]) * forest.child_share[child]
    b = np.where(via <= threshold, via, np.where(via < own, via, own))
    return np.where(forest.left[child] >= 0, b, 0.0)


def _per_point(p, rgb, n):
    return np.stack([np.bincount(p, rgb[:, c], n) for c in range(3)], axis=1)


def thread_pool(pools, compiled):
    """This thread's compiled-kernel buffers (a cutkernels.Pool) in `pools` (thread ident ->
    Pool), made on first use. A live thread's own key: no other thread uses its pool."""
    pool = pools.get(threading.get_ident())
    if pool is None:
        pool = pools[threading.get_ident()] = compiled.Pool()
    return pool


def lightcuts_direct(
    points,
    forest,
    tracer,
    epsilon=0.02,
    max_cut=1000,
    threads=1,
    indirect_out=None,
    keep_cut=False,
    kernels=None,
    pools=None,
):
    """Lighting (n, 3) by lightcuts from every tree of the forest, plus per-point cut size and
    error-bound ratio. One cut covers all trees (the paper's single cut); the part from the
    indirect (VPL) tree is also written to indirect_out (n, 3) when given.

    Shading points are cut in tiles (bounded memory); with threads > 1 tiles run concurrently:
    Embree and NumPy's large-array kernels release the GIL, so both cores are used. Results do
    not depend on the thread count (each tile is computed independently, then placed).

    kernels: None (the default path: compiled where numba loaded, kernels.py), "numpy" or
    "numba" (tests and benchmarks compare the two); stats["kernels"] says which ran.

    pools: a dict the compiled cuts keep their buffers in from call to call (thread ident ->
    cutkernels.Pool), e.g. one per rendered frame (pipeline.Frame.cut_pools); None: this
    call's own. Why: a fresh pool's pages are faulted in and zeroed by the kernel on first
    write, tens of MB per call, once per image tile (perf, 10k scene: 3.6% of the cut stage in
    the kernel, 0.4% with the pool kept; ~10% less CPU time in all)."""
    n = len(points)
    out = np.zeros((n, 3))
    cut = np.zeros(n, np.int64)
    ratio = np.zeros(n)
    compiled = _kernels.compiled() if (kernels or _kernels.KERNELS) == "numba" else None
    if compiled is not None and forest is not None and not compiled.supports(forest):
        compiled = None  # a light feature the kernels do not cover: NumPy for this render
    stats = {"shadow_rays": 0, "kernels": "numba" if compiled is not None else "numpy"}
    if n == 0 or forest is None:
        return out, cut, ratio, stats
    if compiled is not None:
        pack, pt_f = compiled.pack_forest(forest), compiled.pack_points(points)
    offset = points.ray_offset
    # Tile so entries (points x expected cut) stay bounded in memory, and so there are enough
    # tiles to keep every thread busy.
    expected = min(max_cut, len(forest.rep))
    per_tile = max(256, ENTRIES_PER_TILE // max(1, min(expected, 256) * 2))
    per_tile = min(per_tile, max(256, -(-n // (4 * max(1, threads)))))
    starts = range(0, n, per_tile)

    if pools is None:
        pools = {}  # one buffer pool per thread, for this call's tiles only

    def work(start):
        pidx = np.arange(start, min(n, start + per_tile))
        if compiled is not None:
            pool = thread_pool(pools, compiled)
            rgb, ind, size, r, rays, final = compiled.cut_tile(
                forest, pack, pt_f, pidx, tracer, epsilon, max_cut, keep_cut, pool
            )
        else:
            rgb, ind, size, r, rays, final = _cut_tile(
                forest, points, pidx, tracer, epsilon, max_cut, offset, keep_cut
            )
        if final is not None:  # (the compiled cut's are views into the pool: copied now, once)
            final = (pidx[final[0]], final[1].astype(np.int64), np.array(final[2], np.int8))
        return pidx, (rgb, ind, size, r, rays, final)

    if threads > 1 and len(starts) > 1:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            results = list(pool.map(work, starts))
    else:
        results = [work(st) for st in starts]
    cuts = []
    for pidx, (rgb, ind, size, r, rays, final) in results:
        out[pidx], cut[pidx], ratio[pidx] = rgb, size, r
        if indirect_out is not None:
            indirect_out[pidx] = ind
        stats["shadow_rays"] += rays
        if final is not None:
            cuts.append(final)
    if keep_cut:
        stats["cut"] = tuple(_joined([c[k] for c in cuts], compiled) for k in range(3))
    return out, cut, ratio, stats


def _joined(parts, compiled):
    """np.concatenate; into an array from the compiled kernels' allocator when they run (MBs
    per image tile: see cutkernels._raw_array for why not NumPy's)."""
    if compiled is None:
        return np.concatenate(parts)
    out = compiled._raw_array((sum(len(p) for p in parts),), parts[0].dtype)
    return np.concatenate(parts, out=out)


def reference_cut(forest, points, i, tracer, epsilon=0.02, max_cut=1000):
    """The paper's strict order for one shading point i, with a max-heap: refine the single node
    of largest bound until it is <= epsilon x total or the cut has max_cut nodes.
    Slow (Python per refinement); for tests and benchmarks only. Returns (rgb, cut size)."""
    one = np.array([i])
    offset = points.ray_offset

    def evaluate(nodes, u=None):
        nodes = np.asarray(nodes)
        if u is None:
            u, _, _ = rep_contributions(
                forest, forest.rep[nodes], points, np.repeat(one, len(nodes)), offset, tracer
            )
        b = node_bounds(forest, nodes, points, np.repeat(one, len(nodes)))
        return u, b

    u, b = evaluate(forest.roots)
    heap = [(-b[k], int(nd), tuple(u[k])) for k, nd in enumerate(forest.roots)]
    heapq.heapify(heap)
    total = sum(np.array(e[2]) * forest.intensity[e[1]] for e in heap)
    while heap:
        nb, nd, uu = heap[0]
        if -nb <= epsilon * _lum(total) or len(heap) >= max_cut or forest.left[nd] < 0:
            break
        heapq.heappop(heap)
        total = total - np.array(uu) * forest.intensity[nd]
        kids = [forest.left[nd], forest.right[nd]]
        ku = np.zeros((2, 3))
        for j, c in enumerate(kids):
            if forest.rep[c] == forest.rep[nd]:
                ku[j] = uu
            else:
                ku[j] = evaluate([c])[0][0]
        _, kb = evaluate(kids, ku)
        for j, c in enumerate(kids):
            heapq.heappush(heap, (-kb[j], int(c), tuple(ku[j])))
            total = total + ku[j] * forest.intensity[c]
    return total, len(heap)
