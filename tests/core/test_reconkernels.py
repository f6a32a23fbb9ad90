"""Compiled reconstruction cuts (core/reconkernels.py) against the NumPy path, the reference:
the same voters, the same shadow rays and the same sample values (to 1e-12 relative), inside
real renders on scenes covering every light feature, and for hand-made voter sets; results
independent of the thread count; the fallback when numba is forced off."""

import numpy as np
import pytest

from lightcuts_engine.core import conversion, kernels, lightcuts, pipeline
from lightcuts_engine.core import reconstruction as rc
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import many_light_scene

from .test_kernels import CASES, needs_numba
from .test_lightcuts import _setup

LUM = conversion.LUMINANCE


def _close(b, a):
    """Per sample: |b - a| <= 1e-12 x the sample's largest channel (a: the NumPy result)."""
    scale = np.abs(a).max(axis=1, keepdims=True)
    return bool((np.abs(b - a) <= 1e-12 * scale).all())


def _render_both(monkeypatch, scene, settings):
    """Render once; inside, every tile's reconstruction runs on both paths from the same anchors
    (the tile's full cuts), and both results are kept. Returns the per-tile records."""
    tiles, voters = [], {}
    orig_tile = rc.reconstruct_tile

    def capture(name, fn):
        def run(*a, **k):
            out = fn(*a, **k)
            voters[name] = out.copy()
            return out

        return run

    monkeypatch.setattr(rc, "_select_voters", capture("numpy", rc._select_voters))

    def both(
        forest, points, hit, full, S, th, tw, anchor_cut, tracer, direct, indirect, *rest, **kw
    ):
        rk = rc.compiled(forest, "numba")
        assert rk is not None
        monkeypatch.setattr(rk, "select_voters", capture("numba", rk.select_voters))
        res = {}
        for path in ("numpy", "numba"):
            d, i = direct.copy(), indirect.copy()
            rays = orig_tile(
                forest,
                points,
                hit,
                full,
                S,
                th,
                tw,
                anchor_cut,
                tracer,
                d,
                i,
                *rest,
                kernels=path,
                **kw,
            )
            res[path] = (d, i, rays, voters.pop(path))
        tiles.append((res, ~full))
        direct[:], indirect[:] = res["numba"][0], res["numba"][1]
        return res["numba"][2]

    monkeypatch.setattr(pipeline, "reconstruct_tile", both)
    out = render(scene, settings)
    assert tiles and out.stats["nonfinite_values"] == 0
    return tiles, out


@needs_numba
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_reconstruction_is_the_numpy_reconstruction(monkeypatch, case):
    build, kw = CASES[case]
    samples = 16 if case == "point+spot+sun" else 4
    tiles, out = _render_both(
        monkeypatch, build(), RenderSettings(threads=1, samples=samples, **kw)
    )
    rays = settled = 0
    for res, rest in tiles:
        a, b = res["numpy"], res["numba"]
        np.testing.assert_array_equal(b[3], a[3])  # voters, after the similarity filter
        assert b[2] == a[2]  # shadow rays
        assert _close(b[0][rest], a[0][rest]) and _close(b[1][rest], a[1][rest])
        assert (a[3] >= 0).any(axis=1).mean() > 0.5  # most samples were reconstructed
        rays += a[2]
        settled += rest.sum()
    assert max(float((r["numba"][0] @ LUM).max()) for r, _ in tiles) > 0
    # Both halves of the work ran: some clusters traced (the votes disagreed or were too few),
    # most settled by votes (a refinement has at least cut_mean clusters per sample).
    print(f"{case}: {rays} rays for {settled} samples, anchor cut mean {out.stats['cut_mean']}")
    assert 0 < rays < 0.5 * settled * out.stats["cut_mean"]
    if case == "VPLs with clamp":
        assert max(np.abs(r["numba"][1]).max() for r, _ in tiles) > 0  # indirect is there


def _anchors(n_lights=400, n_anchor=40, seed=0):
    s = many_light_scene(n_lights, ("point", "spot"), res=(24, 18), suns=1)
    tr, pts, _, forest = _setup(s)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pts), n_anchor + 60, replace=False)
    anchors, samples = pts.take(pick[:n_anchor]), pts.take(pick[n_anchor:])
    _, _, _, st = lightcuts.lightcuts_direct(anchors, forest, tr, 0.02, 1000, keep_cut=True)
    return tr, forest, samples, st["cut"], rng


@needs_numba
@pytest.mark.parametrize("min_votes", [1, 2, 3])
def test_any_voter_sets_give_the_numpy_result(min_votes):
    """Hand-made voters: missing ones (-1), a voter twice, runs of samples with the same
    voters and without; anchors that disagree (random anchors over a shadowed scene)."""
    tr, forest, samples, cut, rng = _anchors()
    k = len(samples)
    voters = rng.integers(-1, 40, (k, 6))
    voters[::7, 3] = voters[::7, 0]  # the same anchor twice
    voters[10:20] = voters[10]  # a run sharing one refinement
    voters[voters[:, 0] < 0, 0] = 5
    base = voters[:, 0]
    res = {
        path: rc.reconstruct(
            forest,
            samples,
            base,
            voters,
            cut,
            tr,
            samples.ray_offset,
            min_votes=min_votes,
            kernels=path,
        )
        for path in ("numpy", "numba")
    }
    a, b = res["numpy"], res["numba"]
    assert b[2] == a[2] and a[2] > 0
    assert _close(b[0], a[0]) and _close(b[1], a[1])
    assert (a[0] @ LUM > 0).mean() > 0.5


@needs_numba
def test_thread_count_changes_no_bit():
    tr, forest, samples, cut, rng = _anchors(n_anchor=40)
    big = samples.take(np.repeat(np.arange(len(samples)), 12))  # > 2 chunks of samples
    voters = rng.integers(-1, 40, (len(big), 6))
    voters[:, 0] = rng.integers(0, 40, len(big))
    out = [
        rc.reconstruct(
            forest, big, voters[:, 0], voters, cut, tr, big.ray_offset, kernels="numba", threads=t
        )
        for t in (1, 2, 3)
    ]
    for o in out[1:]:
        assert o[0].tobytes() == out[0][0].tobytes() and o[2] == out[0][2]


def test_forced_numpy_runs_the_numpy_reconstruction(monkeypatch):
    monkeypatch.setattr(kernels, "KERNELS", "numpy")
    called = []
    monkeypatch.setattr(
        rc, "_select_voters", lambda *a, **k: called.append(1) or _orig_select(*a, **k)
    )
    s = many_light_scene(60, res=(8, 6))
    out = render(s, RenderSettings(threads=1, indirect=False, samples=4))
    assert out.stats["kernels"] == "numpy" and called
    assert rc.compiled(None) is None


_orig_select = rc._select_voters


def _reference_run(args):
    """What reconkernels._reconstruct computes for its samples, built from the full cuts' own
    pair formula (cutkernels._contrib, one call per sample and kind of cluster) and sums in the
    same order: the visible clusters' values in refinement order, then one ray per lit open
    cluster. Returns (rgb, indirect, rays as (origin, direction, length, sample, value,
    indirect))."""
    from lightcuts_engine.core import cutkernels as ck
    from lightcuts_engine.core import reconkernels as rk

    (q0, q1, voters, rows, start, c_node, c_tin, c_vis, tout, min_votes) = args[:10]
    node_f, node_i, light_f, light_set, set_f, pt_f = args[10:16]
    no_shadow = set_f.copy()
    no_shadow[:, 2] = 0.0  # _contrib marks these visible without a ray
    rgb, ind = np.zeros((len(voters), 3)), np.zeros((len(voters), 3))
    m = voters.shape[1]
    ptr, end, cover = (np.empty(m, np.int64) for _ in range(3))
    m_node, m_known = np.empty(len(c_node) + 1, np.int64), np.empty(len(c_node) + 1, np.int8)
    rays = [[] for _ in range(6)]
    for q in range(q0, q1):
        nm = rk._merge(
            voters, q, start, c_node, c_tin, c_vis, tout, node_i, min_votes, ptr, end, cover,
            m_node, m_known,
        )  # fmt: skip
        nodes, known = m_node[:nm], m_known[:nm]
        shadow = set_f[node_i[nodes, 0], 2] != 0.0
        for group, sf in (
            (nodes[(known == 1) | ~shadow], no_shadow),
            (nodes[(known < 0) & shadow], set_f),
        ):
            n = len(group)
            u, vis = np.empty((n, 3)), np.empty(n, np.int8)
            ro, rd = np.empty((n, 3), np.float32), np.empty((n, 3), np.float32)
            rt, rr = np.empty(n, np.float32), np.empty(n, np.int64)
            nr = ck._contrib(
                node_i[group, 3], np.full(n, rows[q]), np.arange(n), u, vis, ro, rd, rt, rr, 0,
                light_f, light_set, sf, pt_f,
            )  # fmt: skip
            e = u * node_f[group, 11:14]
            indirect = set_f[node_i[group, 0], 6] != 0.0
            if sf is no_shadow:  # sequential sums from 0: cumsum adds left to right
                if n:
                    rgb[q] = np.cumsum(e, axis=0)[-1]
                if indirect.any():
                    ind[q] = np.cumsum(e[indirect], axis=0)[-1]
            else:
                r = rr[:nr]
                for out, v in zip(rays, (ro[:nr], rd[:nr], rt[:nr], np.full(nr, q), e[r])):
                    out.append(v)
                rays[5].append(indirect[r])
    return rgb, ind, [np.concatenate(r) for r in rays]


@needs_numba
@pytest.mark.parametrize(
    "case",
    ["point+spot+sun", "glossy point+spot", "area/radius/sun disc", "spread area lights",
     "world (directional)", "VPLs with clamp"],
)  # fmt: skip
def test_reconstruction_kernel_is_contrib_bit_for_bit(monkeypatch, case):
    """_reconstruct evaluates each (sample, cluster) pair with its own copy of _contrib's
    arithmetic and sums as it goes: every sum, ray and queued value must be the bits of
    _contrib's, for every light feature (the NumPy comparison above allows 1e-12)."""
    from lightcuts_engine.core import reconkernels as rk

    calls = []
    orig = rk._reconstruct

    def spy(*args):
        out = orig(*args)
        calls.append((args[:19], out[0]))
        return out

    monkeypatch.setattr(rk, "_reconstruct", spy)
    build, kw = CASES[case]
    render(build(), RenderSettings(threads=1, samples=4, **kw))
    assert calls
    n_rays = 0
    for args, q_end in calls:
        rgb, ind = np.zeros_like(args[16]), np.zeros_like(args[17])
        bufs = (np.empty((1, 3), np.float32), np.empty((1, 3), np.float32))
        bufs += (np.empty(1, np.float32), np.empty(1, np.int64), np.empty((1, 3)))
        out = orig(*args[:16], rgb, ind, args[18], *bufs, np.empty(1, np.bool_))
        assert out[0] == q_end
        rays = [b[: out[1]] for b in out[2:]]
        rows = np.arange(args[0], q_end)
        ref_rgb, ref_ind, ref_rays = _reference_run((args[0], q_end, *args[2:16]))
        assert rgb[rows].tobytes() == ref_rgb[rows].tobytes()
        assert ind[rows].tobytes() == ref_ind[rows].tobytes()
        for a, b in zip(rays, ref_rays):
            assert a.shape == b.shape and a.tobytes() == b.tobytes()
        n_rays += len(rays[2])
    assert n_rays > 0


@needs_numba
def test_ray_queue_cut_anywhere_changes_no_bit(monkeypatch):
    """The queue of shadow rays is traced every PAIRS_PER_BATCH rays (at a sample's end):
    where it is cut must not change a bit or a ray count."""
    from lightcuts_engine.core import reconkernels as rk

    build, kw = CASES["point+spot+sun"]
    scene, settings = build(), RenderSettings(threads=1, samples=4, **kw)
    ref = render(scene, settings)
    monkeypatch.setattr(rk, "PAIRS_PER_BATCH", 7)
    calls = []
    orig = rk._reconstruct
    monkeypatch.setattr(rk, "_reconstruct", lambda *a: calls.append(1) or orig(*a))
    out = render(scene, settings)
    assert len(calls) > 100  # the queue was cut many times
    assert out.stats["shadow_rays"] == ref.stats["shadow_rays"]
    for name, img in ref.passes.items():
        assert out.passes[name].tobytes() == img.tobytes(), name


@needs_numba
def test_anchor_cuts_come_sorted_by_dfs_entry():
    """_anchor_cuts orders each anchor's cut by a walk from the roots; it must be the order of
    a sort by DFS entry, for real cuts and for entry lists that are no partition (the sort
    it falls back to), whether the entries come grouped by anchor (as the cut kernels give
    them: read in place) or in any order (grouped first)."""
    from lightcuts_engine.core import reconkernels as rk

    tr, forest, samples, cut, rng = _anchors()
    a_p, a_node, a_vis = cut
    tin, _ = forest.intervals()
    node_i = forest.node_i
    assert (np.diff(a_p) >= 0).all()  # the final cuts come grouped by point
    bad = rng.integers(0, len(tin), 30)  # anchor 40: random nodes (ancestors and descendants)
    perm = rng.permutation(len(a_p))
    cases = [
        (a_p, a_node, a_vis),
        (a_p[perm], a_node[perm], a_vis[perm]),
        (np.r_[a_p, np.full(30, 40)], np.r_[a_node, bad], np.r_[a_vis, np.zeros(30, np.int8)]),
    ]
    # One work buffer for every call, as a thread reuses it from tile to tile: its node marks
    # must be all clear again after each call (a stale mark can stop another anchor's walk at
    # a node outside its cut; the sort fallback then hides it, at the sort's cost). The
    # shifted repeats put the earlier calls' mark values inside other anchors' rows.
    work = rk._Work()
    cases += [(p + s, nd, vis) for p, nd, vis in cases[:1] for s in (1, 7)]
    cases += cases[:3]
    for p, nd, vis in cases:
        n_anchor = int(p.max()) + 1
        start, node, t, v = rk.anchor_cuts(
            p.astype(np.int64), nd.astype(np.int64), vis.astype(np.int8), tin,
            np.asarray(forest.roots, np.int64), node_i[:, 4], node_i[:, 5], n_anchor, work,
        )  # fmt: skip
        assert (work.buf["rk_slot"] == -1).all()
        order = np.lexsort((tin[nd], p))
        np.testing.assert_array_equal(start, np.r_[0, np.cumsum(np.bincount(p))])
        np.testing.assert_array_equal(node, nd[order])
        np.testing.assert_array_equal(t, tin[nd[order]])
        np.testing.assert_array_equal(v, vis[order])
