"""Reconstruction cuts (Walter et al. 2005, sec. 5): cheap lightcuts for anti-aliasing samples.

Full lightcuts are computed at a sparse set of *anchor* samples (two per pixel, in different
strata). Every other sample gets a cut at least as fine as each of its voters' (the anchors of
its pixel and the first anchors of the 4 neighbouring pixels, those on a similar surface): for
every light, the deepest cluster that covers it in any voter's cut --
the common refinement of their cuts, itself a cut. Each cluster is evaluated at the sample's own
point with its representative (material and geometric terms are exact for the sample).
Visibility is where the saving is: the voters report what their shadow rays found for the same
representative light; when at least `min_votes` (2) of them know and all agree (all visible, or all
occluded) the sample takes that visibility without a shadow ray; where they disagree (a shadow
boundary) or too few know, it traces one.

Two paths give the same cuts, rays and pixels (to summation order): the compiled kernels
(reconkernels.py, the default where numba loads, as for full cuts: kernels.py) and the NumPy code
below, the reference and the fallback (`LIGHTCUTS_KERNELS=numpy` forces it).
"""

from __future__ import annotations

import numpy as np

from . import kernels as _kernels
from .lightcuts import lightcuts_direct, rep_contributions, thread_pool

NO_VOTE = -2
MIN_VOTES = 2  # voters that must know a cluster's visibility (and agree) to skip its ray
_recon = []  # the compiled module once imported, or None when it could not be


def compiled(forest, kernels=None):
    """The compiled reconstruction kernels for this forest, or None (then NumPy runs): numba
    must be the chosen path and load (kernels.py), and the forest's lights ones it covers."""
    if (kernels or _kernels.KERNELS) != "numba" or forest is None or _kernels.compiled() is None:
        return None
    if not _recon:
        try:
            from . import reconkernels
        except Exception:  # noqa: BLE001  (as kernels.py: numba trouble never breaks a render)
            reconkernels = None
        _recon.append(reconkernels)
    mod = _recon[0]
    return mod if mod is not None and mod.supports(forest) else None


def reconstruct(
    forest,
    points,
    base_anchor,
    voters,
    anchor_cut,
    tracer,
    offset,
    min_votes=MIN_VOTES,
    kernels=None,
    threads=1,
):
    """Lighting of sample shading points from their anchors' cuts.

    points: ShadingPoints of the samples (k); base_anchor (k,): index of the anchor whose cut is
    reused (>= 0); voters (k, m): anchors whose visibility votes count (-1: none);
    anchor_cut: (anchor (E,), node (E,), vis (E,)) final cuts of the anchors (each a whole cut,
    as lightcuts_direct keeps them), vis 1 visible, 0 occluded, -1 never tested.
    kernels: None (the default path), "numpy" or "numba", as lightcuts_direct.
    Returns (rgb (k, 3), indirect (k, 3), shadow rays)."""
    k = len(base_anchor)
    mod = compiled(forest, kernels)
    if mod is not None:
        pt_f = mod.pack_points(points)
        pt_f[:, 19] = offset
        return mod.reconstruct(
            forest,
            mod.pack_forest(forest),
            pt_f,
            np.arange(k),
            voters,
            anchor_cut,
            tracer,
            min_votes,
            threads,
        )
    rgb, ind = np.zeros((k, 3)), np.zeros((k, 3))
    if k == 0:
        return rgb, ind, 0
    a_p, a_node, a_vis = anchor_cut
    order = np.argsort(a_p, kind="stable")
    a_p, a_node, a_vis = a_p[order], a_node[order], a_vis[order]
    n_anchor = int(max(a_p.max(initial=-1), base_anchor.max(), voters.max(initial=-1))) + 1
    counts = np.bincount(a_p, minlength=n_anchor)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    # Pairs (sample, node) from every voter's cut ...
    samp_l, node_l = [], []
    for j in range(voters.shape[1]):
        a = voters[:, j]
        s_idx = np.nonzero(a >= 0)[0]
        cnt = counts[a[s_idx]]
        first = np.repeat(starts[a[s_idx]], cnt)
        within = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        samp_l.append(np.repeat(s_idx, cnt))
        node_l.append(a_node[first + within])
    samp, node = np.concatenate(samp_l), np.concatenate(node_l)
    # ... reduced to their common refinement: sorted by (sample, DFS entry), a node whose next
    # node (same sample) lies inside its interval is an ancestor of it and is dropped.
    tin, tout = forest.intervals()
    key = np.unique(samp * len(tin) + tin[node])
    samp, t_node = np.divmod(key, len(tin))
    node_of_tin = np.empty(len(tin), np.int64)
    node_of_tin[tin] = np.arange(len(tin))
    node = node_of_tin[t_node]
    nxt_same = np.r_[samp[1:] == samp[:-1], False]
    nxt_tin = np.r_[t_node[1:], 0]
    keep = ~(nxt_same & (nxt_tin < tout[node]))
    samp, node = samp[keep], node[keep]
    rep = forest.rep[node]
    # Votes: anchor x representative -> visibility (a representative is in a cut at most once).
    n_lights = int(forest.rep.max()) + 1
    keys = a_p * n_lights + forest.rep[a_node]
    korder = np.argsort(keys, kind="stable")
    keys, kvis = keys[korder], a_vis[korder]
    known = np.full(len(samp), NO_VOTE, np.int8)
    n_votes = np.zeros(len(samp), np.int64)
    for j in range(voters.shape[1]):
        nb = voters[samp, j]
        key = np.where(nb >= 0, nb, 0) * n_lights + rep
        pos = np.minimum(np.searchsorted(keys, key), len(keys) - 1)
        found = (nb >= 0) & (keys[pos] == key)
        v = np.where(found, kvis[pos], -1)
        has = v >= 0
        n_votes += has
        first_vote = has & (known == NO_VOTE)
        known[first_vote] = v[first_vote]
        known[has & ~first_vote & (known != v)] = -1  # disagreement: trace a shadow ray
    known[known == NO_VOTE] = -1  # nobody knows: trace
    known[n_votes < min_votes] = -1  # one opinion is not a consensus: trace
    u, rays, _ = rep_contributions(forest, rep, points, samp, offset, tracer, known=known)
    est = u * forest.intensity[node]
    for c in range(3):
        rgb[:, c] = np.bincount(samp, est[:, c], k)
    indirect = np.isin(forest.node_set[node], forest.indirect_ids)
    if indirect.any():
        for c in range(3):
            ind[:, c] = np.bincount(samp[indirect], est[indirect, c], k)
    return rgb, ind, rays


# Measured (benchmarks/reconstruction.py, 16 spp, 48x36): one anchor per pixel and a single
# vote sufficing gave 10x fewer shadow rays but 10% p99 error at shadow edges on the bunny scene;
# two anchors and two agreeing votes give 3-4x fewer rays at the error of full cuts.


def reconstruct_tile(
    forest,
    points,
    hit,
    full,
    S,
    th,
    tw,
    anchor_cut,
    tracer,
    direct,
    indirect,
    cut_size,
    bound_ratio,
    fp,
    settings,
    max_cut,
    eye,
    pixel_size,
    ortho,
    kernels=None,
    pools=None,
):
    """Samples other than the anchors get reconstruction cuts from the anchors of their pixel
    and its 4 neighbours within the tile; a sample with no anchor around gets a full cut.
    Fills direct/indirect in place; returns the shadow rays traced. pools: lightcuts_direct's
    buffer pools for those full cuts (the frame's, pipeline.Frame.cut_pools), or None."""
    # Anchors per pixel: slot 0 is sample 0, slot 1 sample S // 2 (another stratum).
    anchor_of_pixel = np.full((th * tw, 2), -1, np.int64)
    idx = np.arange(int(full.sum()))
    anchors = hit[full]
    anchor_of_pixel[anchors // S, (anchors % S != 0).astype(int)] = idx
    rest = np.nonzero(~full)[0]
    pix = hit[rest] // S
    mod = compiled(forest, kernels)
    if mod is not None:
        pt_f = mod.pack_points(points)
        voters = mod.select_voters(
            pt_f, rest, pix, th, tw, anchor_of_pixel, np.nonzero(full)[0], eye, pixel_size, ortho
        )
    else:
        voters = _select_voters(
            points, fp, rest, pix, th, tw, anchor_of_pixel, eye, pixel_size, ortho
        )
    # Base cut: the pixel's own anchor, else the first neighbour that has one.
    has = voters >= 0
    base = np.where(has.any(axis=1), voters[np.arange(len(rest)), np.argmax(has, axis=1)], -1)
    rays = 0
    lone = rest[base < 0]
    if len(lone):  # no anchor anywhere near: a full cut of its own
        sub = points.take(lone)
        ind = np.zeros((len(lone), 3))
        # One thread per tile: the tiles themselves run on the threads (render.py).
        total, _, _, st = lightcuts_direct(
            sub,
            forest,
            tracer,
            settings.epsilon,
            max_cut,
            1,
            indirect_out=ind,
            kernels=kernels,
            pools=pools,
        )
        direct[lone], indirect[lone] = total - ind, ind
        rays += st["shadow_rays"]
    ok = base >= 0
    rec = rest[ok]
    if mod is not None:
        # This thread's buffers (the full cuts' pool, kept from tile to tile), or fresh ones.
        work = None if pools is None else thread_pool(pools, _kernels.compiled()).work
        rgb, ind, r2 = mod.reconstruct(
            forest,
            mod.pack_forest(forest),
            pt_f,
            rec,
            voters[ok],
            anchor_cut,
            tracer,
            MIN_VOTES,
            1,
            work,
        )
    else:
        sub = points.take(rec)
        rgb, ind, r2 = reconstruct(
            forest,
            sub,
            base[ok],
            voters[ok],
            anchor_cut,
            tracer,
            sub.ray_offset,
            MIN_VOTES,
            kernels="numpy",
        )
    direct[rec], indirect[rec] = rgb - ind, ind
    return rays + r2


def _select_voters(points, fp, rest, pix, th, tw, anchor_of_pixel, eye, pixel_size, ortho):
    """Voters (k, 6) of the samples `rest` (NumPy path; reconkernels.select_voters compiled):
    the pixel's two anchors and the first anchor of each 4-neighbour pixel, -1 where none or
    not similar."""
    r, c = np.divmod(pix, tw)
    votes = [anchor_of_pixel[pix, 0], anchor_of_pixel[pix, 1]]
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        rr, cc = r + dr, c + dc
        ok = (rr >= 0) & (rr < th) & (cc >= 0) & (cc < tw)
        votes.append(
            np.where(
                ok, anchor_of_pixel[np.clip(rr, 0, th - 1) * tw + np.clip(cc, 0, tw - 1), 0], -1
            )
        )
    voters = np.stack(votes, axis=1)
    # Only similar anchors vote (Walter et al. reuse cuts between samples on the same surface):
    # a sample on the floor next to a silhouette must not borrow the visibility of the object
    # in front. Similar: same material, normals within ~25 degrees, and no farther apart than
    # three pixel footprints at the sample's distance (a depth discontinuity is farther).
    sp = points.take(rest)
    dist = np.linalg.norm(sp.position - eye, axis=1)
    footprint = pixel_size * (1.0 if ortho else dist)
    for j in range(voters.shape[1]):
        a = voters[:, j]
        ok = a >= 0
        ai = np.where(ok, a, 0)
        same = (fp.kd[ai] == sp.kd).all(axis=1) & (fp.ks[ai] == sp.ks).all(axis=1)
        close_n = np.einsum("ij,ij->i", fp.normal[ai], sp.normal) > 0.9
        gap = np.linalg.norm(fp.position[ai] - sp.position, axis=1)
        near = gap <= 3.0 * footprint
        voters[:, j] = np.where(ok & same & close_n & near, a, -1)
    return voters
