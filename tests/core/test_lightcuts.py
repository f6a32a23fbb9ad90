"""Lightcuts against the exact sum over the very same lights (no Blender)."""

import numpy as np
import pytest

from lightcuts_engine.core import exact, lightcuts, raytracer, surface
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
