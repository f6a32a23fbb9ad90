"""Lightcuts against the exact sum over the very same lights (no Blender)."""

import numpy as np
import pytest

from lightcuts_engine.core import exact, kernels, lightcuts, raytracer, surface
from lightcuts_engine.core import forest as forest_mod
from lightcuts_engine.core.conversion import LUMINANCE, direct_light_sets
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import (
    box,
    direct_only,
    many_light_scene,
    mesh_scene,
    point,
    quad,
    top_camera,
)

LUM = LUMINANCE


def _lum(img):
    return img[..., :3] @ LUM


def test_epsilon_zero_without_cap_equals_exact():
    s = many_light_scene(300)
    ex = render(s, direct_only(integrator="exact")).passes["Combined"]
    lc = render(s, direct_only(epsilon=0.0, max_cut=0)).passes["Combined"]
    np.testing.assert_allclose(lc, ex, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "kinds,suns", [(("point",), 0), (("spot",), 0), (("point", "spot"), 0), (("point", "spot"), 3)]
)
def test_two_percent_error_on_99_percent_of_lit_pixels(kinds, suns):
    s = many_light_scene(1500, kinds, suns=suns)
    ex = _lum(render(s, direct_only(integrator="exact")).passes["Combined"])
    out = render(s, direct_only(epsilon=0.02))
    lc = _lum(out.passes["Combined"])
    lit = ex > 1e-6 * ex.max()
    rel = np.abs(lc - ex)[lit] / ex[lit]
    share = float((rel <= 0.02).mean())
    print(
        f"{kinds}: mean cut {out.stats['cut_mean']:.1f} of {len(s.light_type)} lights, "
        f"mean error {100 * rel.mean():.3f}%, {100 * share:.2f}% of lit pixels within 2%"
    )
    assert share >= 0.99
    # Every cluster of every final cut is within the criterion (the cap was not reached).
    assert out.passes["Error Bound"].max() <= 0.02 * (1 + 1e-9)
    assert out.stats["cut_max"] < 1000
    assert out.stats["cut_mean"] < 0.2 * len(s.light_type)


def test_many_suns_keep_the_per_cluster_criterion():
    """1500 suns from random directions (a sky of point-like suns over occluders): every final
    cluster is within epsilon; the summed error of ~60 clusters exceeds 2% on a few % of
    pixels (the criterion is per cluster, as in the paper). Measured: 96% within 2%."""
    s = many_light_scene(1500, ("sun",))
    ex = _lum(render(s, direct_only(integrator="exact")).passes["Combined"])
    out = render(s, direct_only(epsilon=0.02))
    lc = _lum(out.passes["Combined"])
    lit = ex > 1e-6 * ex.max()
    rel = np.abs(lc - ex)[lit] / ex[lit]
    print(
        f"suns: mean cut {out.stats['cut_mean']:.1f}, mean error {100 * rel.mean():.3f}%, "
        f"{100 * (rel <= 0.02).mean():.2f}% of lit pixels within 2%"
    )
    assert out.passes["Error Bound"].max() <= 0.02 * (1 + 1e-9)
    assert (rel <= 0.02).mean() >= 0.95 and rel.mean() <= 0.01


def test_same_bytes_for_same_seed_and_any_thread_count():
    s = many_light_scene(800)
    a = render(s, direct_only(seed=3, threads=1)).passes
    b = render(s, direct_only(seed=3, threads=2)).passes
    c = render(s, direct_only(seed=3, threads=2)).passes
    for name in a:
        assert a[name].tobytes() == b[name].tobytes() == c[name].tobytes(), name


def test_cut_size_cap_is_respected():
    s = many_light_scene(800, kinds=("point",))
    for cap in (1, 5, 40):
        out = render(s, direct_only(max_cut=cap, epsilon=0.0))
        hit = out.passes["Combined"][..., 3] > 0
        sizes = out.passes["Cut Size"][..., 0][hit]
        assert sizes.max() <= max(cap, 1)
        if cap == 40:
            assert sizes.max() == 40  # epsilon 0 always wants more: the cap binds


def _setup(s):
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    pts = surface.camera_points(s, tr)
    sets = direct_light_sets(s, RenderSettings(samples=1))
    lo, hi = s.bounds
    return tr, pts, sets, forest_mod.build_forest(sets, float(np.linalg.norm(hi - lo)), 0)


def test_wavefront_order_costs_little_against_the_strict_max_heap():
    """The relaxed (all-above-threshold) order vs the paper's one-at-a-time max-heap order, on
    the same pixels: cut sizes within 10%, errors of the same size."""
    s = many_light_scene(1000, kinds=("point", "spot"))
    tr, pts, sets, forest = _setup(s)
    sel = np.random.default_rng(0).choice(len(pts), 120, replace=False)
    sub = pts.take(sel)
    ex, _ = exact.exact_direct(sub, sets, tr)
    rgb, cut, _, _ = lightcuts.lightcuts_direct(sub, forest, tr, 0.02, 1000)
    ref = [lightcuts.reference_cut(forest, sub, i, tr, 0.02, 1000) for i in range(len(sub))]
    ref_rgb = np.array([r[0] for r in ref])
    ref_cut = np.array([r[1] for r in ref])
    lit = ex @ LUM > 0
    err = np.abs((rgb - ex) @ LUM)[lit] / (ex @ LUM)[lit]
    ref_err = np.abs((ref_rgb - ex) @ LUM)[lit] / (ex @ LUM)[lit]
    print(
        f"wavefront: mean cut {cut.mean():.1f}, mean error {100 * err.mean():.3f}%; "
        f"strict: mean cut {ref_cut.mean():.1f}, mean error {100 * ref_err.mean():.3f}%"
    )
    assert abs(cut.mean() - ref_cut.mean()) <= 0.1 * ref_cut.mean()
    assert err.mean() <= 1.5 * ref_err.mean() + 1e-4


def test_zero_one_and_coincident_lights():
    floor = quad((0, 0, 0), 8.0)
    blocker = box((0.3, 0.0, 0.6), 0.4)
    cases = {
        "none": [],
        "one": [point((0.2, 0.1, 2.0), 3.0)],
        "coincident": [point((0.2, 0.1, 2.0), 0.3 * (1 + k % 3)) for k in range(40)],
        "zero_power": [point((0.2, 0.1, 2.0), 0.0) for _ in range(5)],
        "on_surface": [point((x, 0.0, 0.0), 1.0) for x in np.linspace(-1, 1, 30)],
    }
    for name, lights in cases.items():
        s = mesh_scene([floor, blocker], lights, camera=top_camera(height=4, half_width=0.4))
        ex = render(s, direct_only(integrator="exact"))
        lc = render(s, direct_only())
        assert lc.stats["nonfinite_values"] == 0, name
        assert np.isfinite(lc.passes["Error Bound"]).all(), name
        if name in ("none", "zero_power"):
            assert np.all(lc.passes["Combined"][..., :3] == 0), name
            assert "omni" not in lc.stats["lights"], name  # no tree for a kind with no power
        else:
            lum_ex, lum_lc = _lum(ex.passes["Combined"]), _lum(lc.passes["Combined"])
            lit = lum_ex > 0
            rel = np.abs(lum_lc - lum_ex)[lit] / lum_ex[lit]
            assert (rel <= 0.02).mean() >= 0.99, name
        if name == "coincident":
            # Coincident lights are exact: one cluster, one direction, the cut is the root.
            np.testing.assert_allclose(lc.passes["Combined"], ex.passes["Combined"], rtol=1e-9)


def _pure_coloured_sets(rng, n):
    """Omni, directional and clamped oriented (VPL-like) lights, each of one pure colour: a
    child's share of its parent's intensity then differs from channel to channel (0 in some)."""
    from lightcuts_engine.core.lightset import NO_CONE, LightSet

    def colours(m):
        out = np.zeros((m, 3))
        out[np.arange(m), rng.integers(3, size=m)] = rng.uniform(0.1, 5.0, m)
        return out

    pos = rng.uniform((-2, -2, 0.3), (2, 2, 2.5), (n, 3))
    omni = LightSet(
        "omni", pos, np.zeros((n, 3)), colours(n), np.full(n, NO_CONE), np.zeros(n), np.arange(n)
    )
    d = rng.normal(size=(n, 3))
    d[:, 2] = -np.abs(d[:, 2]) - 0.3
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sun_set = LightSet(
        "directional", np.zeros((n, 3)), d, colours(n), np.full(n, NO_CONE), np.zeros(n),
        np.arange(n),
    )  # fmt: skip
    up = rng.normal(size=(n, 3))
    up[:, 2] = -np.abs(up[:, 2]) - 0.2  # VPLs on a ceiling, facing down-ish
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    vpl = LightSet(
        "oriented", rng.uniform((-2, -2, 1.0), (2, 2, 2.0), (n, 3)), up, colours(n),
        np.full(n, NO_CONE), np.zeros(n), np.arange(n), clamp2=0.05,
    )  # fmt: skip
    return {"omni": omni, "directional": sun_set, "vpl": vpl}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_childs_bound_from_its_parents_bounds_every_light_of_the_child(seed):
    """cut_bounds' U (parent bound x bounds.child_shares; an infinite threshold takes it
    everywhere) bounds the child's error like the child's own bound does: at every child of
    every internal node, at shading points with diffuse and glossy materials, U >= sum over the
    channels of luminance x child intensity x the largest unshadowed unit contribution of any of
    the child's lights. Lights of pure colours make the channels' shares differ.
    Fails if child_shares takes the smallest ratio over the channels instead of the largest."""
    import dataclasses

    rng = np.random.default_rng(seed)
    s = mesh_scene([quad((0, 0, 0), 6.0)], [], camera=top_camera(6.0, 3.0), resolution=(6, 5))
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    pts = surface.camera_points(s, tr)
    n = len(pts)
    glossy = rng.random(n) < 0.5
    pts = dataclasses.replace(
        pts,
        ks=np.where(glossy[:, None], 0.4, 0.0),
        exponent=np.where(glossy, rng.choice([1.0, 30.0, 500.0], n), 1.0),
    )
    sets = _pure_coloured_sets(rng, 40)
    forest = forest_mod.build_forest(sets, 8.0, seed)
    nobody = raytracer.RayTracer(np.zeros((0, 3)), np.zeros((0, 3), np.int32))
    n_lights = sum(len(v) for v in sets.values())
    pi = np.repeat(np.arange(n), n_lights)
    li = np.tile(np.arange(n_lights), n)
    u, _, _ = lightcuts.rep_contributions(forest, li, pts, pi, pts.ray_offset, nobody)
    u = u.reshape(n, n_lights, 3)
    tin, tout = forest.intervals()
    leaf = np.nonzero(forest.left < 0)[0]
    parents = np.nonzero(forest.left >= 0)[0]
    children = np.concatenate([forest.left[parents], forest.right[parents]])
    checked = 0
    for p in range(n):
        pidx = np.full(len(parents), p)
        parent_b = lightcuts.node_bounds(forest, parents, pts, pidx)
        via = lightcuts.cut_bounds(
            forest, children, pts, np.full(len(children), p), parent_b, np.inf
        )
        own = lightcuts.node_bounds(forest, children, pts, np.full(len(children), p))
        for c, b_via, b_own in zip(children, via, own):
            if forest.left[c] < 0:
                assert b_via == 0.0  # a leaf's estimate is exact
                continue
            under = leaf[(tin[leaf] >= tin[c]) & (tin[leaf] < tout[c])]
            worst = u[p, forest.rep[under]].max(axis=0)
            true = float(forest.intensity[c] * worst @ LUM)
            assert true <= b_own * (1 + 1e-12), (p, c, true, b_own)  # the reference holds
            assert true <= b_via * (1 + 1e-12), (p, c, true, b_via)
            checked += true > 0
    assert checked > 100


def test_cut_bounds_take_the_parents_where_it_suffices():
    """A child gets U (parent bound x its share) where U is at most its point's threshold,
    else the smaller of U and its own bound, and a leaf 0: at thresholds 0 (own bounds where
    they are smaller), inf (U) and in between, on a many-light scene's children. Fails if the
    threshold test or the smaller-of-two choice is dropped."""
    s = many_light_scene(300, kinds=("point", "spot", "sun"), res=(8, 6))
    tr, pts, sets, forest = _setup(s)
    parents = np.nonzero(forest.left >= 0)[0]
    children = np.concatenate([forest.left[parents], forest.right[parents]])
    leaf = forest.left[children] < 0
    # Shares scaled down for half the children (this forest only): there U is below the own
    # bound too, so both sides of the smaller-of-two choice are taken.
    rng = np.random.default_rng(0)
    forest.child_share[children] *= np.where(rng.random(len(children)) < 0.5, 0.05, 1.0)
    below = above = 0
    for p in range(0, len(pts), 7):
        pp = np.full(len(parents), p)
        pc = np.full(len(children), p)
        parent_b = lightcuts.node_bounds(forest, parents, pts, pp)
        own = lightcuts.node_bounds(forest, children, pts, pc)
        u = np.concatenate([parent_b, parent_b]) * forest.child_share[children]
        thr = np.median(u) * np.linspace(0.5, 2.0, len(children))
        for threshold in (0.0, np.inf, thr):
            b = lightcuts.cut_bounds(forest, children, pts, pc, parent_b, threshold)
            want = np.where(u <= threshold, u, np.minimum(u, own))
            assert np.array_equal(b, np.where(leaf, 0.0, want))
        below += ((u < own) & ~leaf).sum()
        above += ((u > own) & ~leaf).sum()
    assert below and above


def test_a_running_total_below_zero_refines_no_bound_of_zero():
    """Guards the clamp of the thresholds at 0 (lightcuts.thresholds, cutkernels._select): a
    running total a rounding below 0 (estimates added and taken away round by round where
    every representative left is shadowed) must not make the bounds of 0 candidates -- they
    are leaves, which have no children (the compiled path would index node -1)."""
    total = np.array([[-1e-17, -2e-17, -1e-17], [1.0, 2.0, 0.5], [np.nan, 0.0, 0.0]])
    active = np.array([True, True, True])
    thr = lightcuts.thresholds(total, active, 0.02)
    lum = total @ LUMINANCE
    assert thr[0] == 0.0 and lum[0] < 0.0
    assert thr[1] == 0.02 * lum[1]
    assert np.isnan(thr[2])
    assert lightcuts.thresholds(total, ~active, 0.02).tolist() == [np.inf] * 3
    ck = kernels.compiled()
    if ck is None:
        return
    # The compiled rounds' selection on the same totals: per point, bounds 0, 0, 1e-30 (point
    # 0), 0.5, 0.001 (point 1), 1.0 (point 2, NaN total: nothing exceeds its threshold).
    live_b = np.array([0.0, 0.0, 1e-30, 0.5, 0.001, 1.0])
    live_p = np.array([0, 0, 0, 1, 1, 2], np.int32)
    n = len(live_b)
    live = np.arange(n, dtype=np.int32)
    cand, cand_t = np.empty(n, np.int64), np.empty(n, np.int64)
    got, _, _ = ck._select(
        n,
        live,
        live_b,
        live_p,
        total,
        active.copy(),
        np.array([3, 2, 1]),
        0.02,
        1000,
        cand,
        cand_t,
        np.zeros(1, np.int64),
        np.empty(3),
    )
    assert got.tolist() == [2, 3]


@pytest.mark.parametrize("path", ["numpy", "numba"])
def test_points_behind_a_tilted_area_light_keep_the_root(path):
    """Guards the back planes of oriented clusters (bounds.back_planes, forest.plane): the floor
    under a tilted area light's lower edge lies inside the box of its lights and behind every
    one of them. Its cut is the root alone (a bound of 0), where the box alone refines up to
    hundreds of clusters there (inside the box: no finite bound); the lit floor stays within
    the criterion (every cluster's bound within epsilon of its point's estimate) and close to
    the exact sum over the same lights (one smooth light: many clusters each near its bound,
    so the per-point error, unlike each cluster's, can pass 2%)."""
    from lightcuts_engine.core.pipeline import prepare
    from lightcuts_engine.core.scenes import tilted_area_scene

    if path == "numba" and kernels.compiled() is None:
        pytest.skip(f"numba kernels unavailable: {kernels.reason}")
    s = tilted_area_scene(res=(32, 32), samples=2048)
    frame = prepare(s, direct_only())
    tr, forest = frame.tracer(), frame.forest
    pts = surface.camera_points(s, tr)
    rgb, cut, ratio, _ = lightcuts.lightcuts_direct(pts, forest, tr, 0.02, 1000, 1, kernels=path)
    light = forest.light_sets["oriented"]
    normal = light.direction[0]
    offset = pts.position @ normal - (light.position @ normal).min()
    behind = offset < -1e-6  # behind every light of the area (all on one plane)
    inside = (pts.position >= forest.bmin[forest.roots[0]]).all(axis=1) & (
        pts.position <= forest.bmax[forest.roots[0]]
    ).all(axis=1)
    assert (behind & inside).sum() >= 8  # the case the box alone cannot see
    assert (cut[behind] == 1).all() and (rgb[behind] == 0).all()
    ex, _ = exact.exact_direct(pts, {"oriented": light}, tr)
    lit = _lum(ex) > 1e-6 * _lum(ex).max()
    rel = np.abs(_lum(rgb) - _lum(ex))[lit] / _lum(ex)[lit]
    assert lit.sum() > 200 and ratio.max() <= 0.02 * (1 + 1e-9) and cut.max() < 1000
    assert rel.mean() < 0.015 and rel.max() < 0.05 and (rel <= 0.02).mean() > 0.9
