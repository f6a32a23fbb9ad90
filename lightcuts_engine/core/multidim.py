"""Multidimensional lightcuts for a tile: every pixel's gather points x the light forest, one
product-graph cut per pixel (the method and its bounds: multidimkernels.py).

Compiled only: where numba cannot load (or the forest has a light kind the kernels do not
cover), `available` says why and the pipeline renders per-sample cuts instead, with a warning
(pipeline.prepare) -- never silently.
"""

from __future__ import annotations

import threading

import numpy as np

from . import kernels as _kernels
from .lightcuts import thread_pool

_loaded = None
_lock = threading.Lock()


def _module():
    global _loaded
    with _lock:
        if _loaded is None:
            _loaded = _kernels._load("multidimkernels") if _kernels.KERNELS == "numba" else None
            if _loaded is None:
                _loaded = (None, _kernels.reason or "compiled kernels disabled")
        return _loaded


def unavailable_reason(forest) -> str:
    """'' when multidimensional cuts can run on this forest, else why not (one line)."""
    if forest is None:
        return ""
    mod, why = _module()
    if mod is None:
        return why or "numba unavailable"
    from . import cutkernels

    if not cutkernels.supports(forest):
        return "a light kind the compiled kernels do not cover"
    return ""


class _Shadows:
    """Visibility of a round's shadow rays, each in the Embree scene of its gather point's
    instant: one call when the geometry does not move (step is None), else one per time step
    present (motion blur: a gather point's shadow rays belong to its sample's time,
    tracer_of(step)). A tracer with `transmittance` (transparent surfaces, transparency.py)
    scales the pair's value by T, as cutkernels._shadow does."""

    def __init__(self, tracer, step, tracer_of):
        self.tracer, self.step, self.tracer_of = tracer, step, tracer_of

    def __call__(self, ck, o, d, t, pts, ray_row, nr, u, vis):
        if self.step is None:
            ck._shadow(self.tracer, o, d, t, ray_row, nr, u, vis)
            return
        trans = np.empty(nr)
        st = self.step[pts]
        for k in np.unique(st):
            i = np.nonzero(st == k)[0]
            tr = self.tracer_of(k)
            f = getattr(tr, "transmittance", None)
            trans[i] = f(o[i], d[i], t[i]) if f is not None else ~tr.occluded(o[i], d[i], t[i])
        ck._set_trans(trans, ray_row, nr, u, vis)


# The names of multidim_tile's buffers in a cutkernels._Work (md_: cut_tile shares the _Work).
_ENTRY_INDICES = ("md_ent_p", "md_ent_g", "md_ent_l", "md_ent_r")
_LIVE = (("md_live", np.int64), ("md_live_b", np.float64), ("md_live_p", np.int64))


def _grown_in(work, name, a, cap, n):
    """`a`'s buffer in `work` grown to cap rows (at least), its first n rows kept. (When the
    buffer already holds cap rows, `a` is a view of it and the copy is onto itself.)"""
    out = work.get(name, cap, a.shape[1:], a.dtype)
    out[:n] = a[:n]
    return out


def multidim_tile(
    forest,
    points,
    pixel_of,
    keys,
    samples,
    tracer,
    epsilon,
    max_cut,
    step=None,
    tracer_of=None,
    pools=None,
):
    """Light at the tile's gather points by one product-graph cut per pixel.

    points: ShadingPoints of the tile's camera hits, pixel-major (pixel_of: each hit's local
    pixel, ascending); keys (npx,): per-pixel seeds of the gather trees; every gather point
    weighs 1 / samples (the pipeline averages a pixel's samples). Returns (total (m, 3),
    indirect (m, 3)) per gather point -- the pixel's pairs' values spread over the gather points
    of their clusters, so that the samples' mean is the pixel's estimate -- the pixel's cut size
    (npx,) (pairs), its final bound ratio (npx,) and the shadow rays traced.
    step (m,), tracer_of: each gather point's motion-blur time step and the shadow tracer of a
    step (None: one scene, `tracer`). pools: lightcuts_direct's buffer pools (the frame's,
    pipeline.Frame.cut_pools): the tile's gather trees, pairs and rounds use its thread's
    buffers, kept for the thread's next tile (see below); None: this tile's own."""
    from . import cutkernels as ck

    mk = _module()[0]
    m, npx = len(points), len(keys)
    out = np.zeros((m, 6))
    sizes, ratio = np.zeros(npx, np.int64), np.zeros(npx)
    if m == 0 or forest is None:
        return out[:, :3], out[:, 3:], sizes, ratio, 0
    shadows = _Shadows(tracer, None if step is None else np.asarray(step), tracer_of)
    node_f, node_i, light_f, light_set, set_f = ck.pack_forest(forest)
    pt_f = ck.pack_points(points)
    # Every array of the tile but its results comes from `work`, the thread's buffers: fresh
    # ones cost a page fault per 4 KB written (the pairs are tens of MB a tile), measured on the
    # bunnies, 10k point lights, 320x240, 4 samples, 1 thread: 0.81 s of system time in a 5.4 s
    # render; pooled, 0.07 s in 4.4 s (the same bytes; tests/core/test_multidim.py).
    # A buffer that must start filled is filled here (np.full / np.arange / np.zeros did it).
    work = ck._Work() if pools is None else thread_pool(pools, ck).work
    pixel_of = np.ascontiguousarray(pixel_of, np.int64)
    start = np.searchsorted(pixel_of, np.arange(npx + 1)).astype(np.int64)
    weight = work.get("md_weight", m, (), np.float64)
    weight[:] = 1.0 / samples
    gf = work.get("md_gf", 2 * m, (mk.GF_COLUMNS,), np.float64)
    gi = work.get("md_gi", 2 * m, (mk.GI_COLUMNS,), np.int64)  # (every node's row written)
    perm = work.get("md_perm", m, (), np.int64)
    perm[:] = np.arange(m, dtype=np.int64)
    roots_g = work.get("md_roots_g", npx, (), np.int64)
    n_nodes = mk.build_gather_trees(
        start, np.ascontiguousarray(keys, np.uint64), weight, pt_f, gf, gi, perm, roots_g
    )
    roots_l = np.ascontiguousarray(forest.roots, np.int64)
    has = roots_g >= 0
    k0 = int(has.sum()) * len(roots_l)
    cap = max(16, 2 * k0, 128 * int(has.sum()))  # (a pixel's final cut: ~100-400 pairs)
    ent_p, ent_g, ent_l, ent_r = (work.get(f, cap, (), np.int64) for f in _ENTRY_INDICES)
    ent_u = work.get("md_ent_u", cap, (3,), np.float64)
    ent_b = work.get("md_ent_b", cap, (), np.float64)
    ent_v = work.get("md_ent_v", cap, (), np.int8)
    fl, fp = work.get("md_fl0", k0, (), np.int64), work.get("md_fp0", k0, (), np.int64)
    keys = np.ascontiguousarray(keys, np.uint64)
    k = mk.init_entries(roots_g, roots_l, keys, ent_p, ent_g, ent_l, ent_r, fl, fp, gf, gi, node_i)
    ray_o, ray_d = work.get("ro", k, (3,), np.float32), work.get("rd", k, (3,), np.float32)
    ray_t, ray_row = work.get("rt", k, (), np.float32), work.get("rr", k, (), np.int64)
    nr = ck._contrib(
        fl, fp, np.arange(k), ent_u, ent_v, ray_o, ray_d, ray_t, ray_row, 0,
        light_f, light_set, set_f, pt_f,
    )  # fmt: skip
    rays = nr
    if nr:
        pts = ent_r[ray_row[:nr]]  # each ray leaves its pair's representative gather point
        shadows(ck, ray_o[:nr], ray_d[:nr], ray_t[:nr], pts, ray_row, nr, ent_u, ent_v)
    mk.pair_bounds(ent_g[:k], ent_l[:k], ent_b[:k], gf, gi, node_f, node_i, set_f)
    total = work.get("md_total", npx, (3,), np.float64)
    total[:] = 0.0
    mk.add_totals(k, ent_p, ent_g, ent_l, ent_u, gf, node_f, total)
    size = np.where(has, len(roots_l), 0).astype(np.int64)
    active = has.copy()
    acc = work.get("md_acc", npx, (3,), np.float64)  # (mk.apply zeroes it each round)
    max_cut = int(min(max_cut, np.iinfo(np.int64).max // 2))
    # The live entries (pixels still refining) with copies of their bound and pixel, as
    # cutkernels._select scans them.
    live, live_b, live_p = (work.get(f, cap, (), t) for f, t in _LIVE)
    live[:k] = np.arange(k)
    live_b[:k], live_p[:k] = ent_b[:k], ent_p[:k]
    n_ent = n_live = k
    pending = np.zeros(1, np.int64)  # (cutkernels._select's count of finished entries in live)
    while True:
        cand, cand_t, n_live = ck._select(
            n_live, live, live_b, live_p, total, active, size, float(epsilon), max_cut,
            work.get("cand", n_live, (), np.int64), work.get("cand_t", n_live, (), np.int64),
            pending, work.get("md_thr", npx, (), np.float64),
        )  # fmt: skip
        kc = len(cand)
        if kc == 0:
            break
        if n_ent + kc > cap:  # grown in `work`: the thread's next tiles start this large
            cap = max(2 * cap, n_ent + kc)
            ent_p, ent_g, ent_l, ent_r, ent_u, ent_b, ent_v = (
                _grown_in(work, f, a, cap, n_ent)
                for f, a in zip(
                    (*_ENTRY_INDICES, "md_ent_u", "md_ent_b", "md_ent_v"),
                    (ent_p, ent_g, ent_l, ent_r, ent_u, ent_b, ent_v),
                )
            )
            live, live_b, live_p = (
                _grown_in(work, f, a, cap, n_live)
                for (f, _), a in zip(_LIVE, (live, live_b, live_p))
            )
        c2 = 2 * kc
        child_g, child_l, child_r, child_p = (
            work.get(f, c2, (), np.int64) for f in ("cg", "cl", "cr", "cp")
        )
        child_u, child_b = work.get("cu", c2, (3,), np.float64), work.get("cb", c2, (), np.float64)
        child_v = work.get("cv", c2, (), np.int8)
        fl, fp, fr = (work.get(f, c2, (), np.int64) for f in ("fl", "fp", "fr"))
        nf = mk.expand(
            cand, ent_p, ent_g, ent_l, ent_r, ent_u, ent_v, child_g, child_l, child_r, child_p,
            child_u, child_v, child_b, fl, fp, fr, keys, roots_g, gf, gi, node_f, node_i, set_f,
        )  # fmt: skip
        mk.pair_bounds(child_g, child_l, child_b, gf, gi, node_f, node_i, set_f)
        ray_o, ray_d = work.get("ro", nf, (3,), np.float32), work.get("rd", nf, (3,), np.float32)
        ray_t, ray_row = work.get("rt", nf, (), np.float32), work.get("rr", nf, (), np.int64)
        nr = ck._contrib(
            fl[:nf], fp[:nf], fr[:nf], child_u, child_v, ray_o, ray_d, ray_t, ray_row, 0,
            light_f, light_set, set_f, pt_f,
        )  # fmt: skip
        rays += nr
        if nr:  # one Embree call per round for the whole tile (per time step with motion)
            pts = child_r[ray_row[:nr]]
            shadows(ck, ray_o[:nr], ray_d[:nr], ray_t[:nr], pts, ray_row, nr, child_u, child_v)
        n_ent = mk.apply(
            cand, cand_t, n_ent, n_live, live, live_b, live_p, child_g, child_l, child_r, child_p,
            child_u, child_v, child_b, ent_p, ent_g, ent_l, ent_r, ent_u, ent_b, ent_v, gf,
            node_f, total, size, acc,
        )  # fmt: skip
        n_live += kc
    mk.finish(
        n_ent, n_nodes, ent_p, ent_g, ent_l, ent_u, ent_b, gf, gi, node_f, node_i, set_f, out,
        ratio,
    )  # fmt: skip
    return out[:, :3], out[:, 3:], size, ratio, rays
