"""The extremes suite: scenes at the edges of what the core accepts (no Blender).

Every case renders without an exception, with stats["nonfinite_values"] == 0 (NaN/inf the render
produced, then zeroed: the passes are finite by construction, so the counter is the check) and
stats["overflow_values"] == 0, and matches an exact answer where one is known: a scaled copy of the
scene (up to the
physical factor), the Exact integrator on the same lights, or plain 0. Non-finite inputs are
refused at Scene construction with a one-line message naming what to fix.

Sized for CI: small images, few VPLs; the whole file runs in well under a minute on one core.
"""

import dataclasses

import numpy as np
import pytest

from lightcuts_engine.core import conversion, raytracer, vpl
from lightcuts_engine.core import pipeline as render_mod
from lightcuts_engine.core.camera import generate_rays
from lightcuts_engine.core.render import BACKGROUND_DEPTH, RenderSettings, render
from lightcuts_engine.core.scenes import (
    box,
    many_light_scene,
    mesh_scene,
    point,
    quad,
    spot,
    sun,
    top_camera,
    with_area,
)

LUM = conversion.LUMINANCE


def _lum(img):
    return img[..., :3] @ LUM


def _finite(out):
    """The numerics promise of render(): nothing non-finite was produced, nothing overflowed
    float32. render() zeroes such values before the passes are returned, so the passes' own
    isfinite check below holds by construction (it guards the zeroing); the counters are what
    can fail (test_an_injected_nan_is_counted_and_fails_the_suite proves they do)."""
    assert out.stats["nonfinite_values"] == 0, out.warnings
    assert out.stats["overflow_values"] == 0, out.warnings
    for name, img in out.passes.items():
        assert np.isfinite(img).all(), name
    return out


def _render(scene, **kw):
    kw.setdefault("threads", 1)
    kw.setdefault("samples", 1)  # pixel centres: the analytic answers are there
    return _finite(render(scene, RenderSettings(**kw)))


def _rel(a, b, lit):
    """Relative luminance error of image a against reference b on the pixels `lit`."""
    la, lb = _lum(a), _lum(b)
    return np.abs(la - lb)[lit] / lb[lit]


def _hits(out):
    return out.passes["Depth"][..., 0] < BACKGROUND_DEPTH


def _against_exact(scene, share=0.97, **kw):
    """Lightcuts (eps 2%) against Exact on the same scene and lights. Returns (lightcuts output,
    exact output). Checks the per-cluster criterion (every final cluster's bound <= 2% of the
    pixel's estimate: these scenes have fewer lights than max_cut, so it always holds) and the
    image error on the lit pixels:
    - direct light only: <= 2% on >= share of them, mean <= 1%, none above 10%;
    - with VPLs: mean <= 2%, <= 5% on >= 99% of them.
    The criterion is per cluster, as in the paper: the errors of a cut's clusters add up, and a
    pixel can pass 2% where several clusters of similar bound meet (soft shadows, many VPLs).
    Measured: 98.4-100% of the pixels within 2% with direct light, 82-99% in a closed room lit
    mostly by VPLs."""
    ex = _render(scene, integrator="exact", **kw)
    lc = _render(scene, **kw)
    assert lc.passes["Error Bound"].max() <= 0.02 * (1 + 1e-9)
    ref = ex.passes["Combined"]
    lit = _lum(ref) > 0
    if not lit.any():
        assert np.all(lc.passes["Combined"][..., :3] == 0)
        return lc, ex
    rel = _rel(lc.passes["Combined"], ref, lit)
    if kw.get("indirect", True) and "vpl" in ex.stats["lights"]:
        assert rel.mean() <= 0.02 and (rel <= 0.05).mean() >= 0.99, (rel.mean(), rel.max())
    else:
        within = (rel <= 0.02).mean()
        assert within >= share and rel.mean() <= 0.01 and rel.max() <= 0.1, (
            within,
            rel.mean(),
            rel.max(),
        )
    return lc, ex


# ------------------------------------------------------------------------------------ scale
def _scale_scene(kind):
    """Floor + box lit by three point lights ("point") or by one area light ("area", with a
    fixed sample count: the auto count is per m², which is not scale-free by design)."""
    parts = [quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 1.0)]
    cam = top_camera(height=6.0, half_width=0.45)
    if kind == "point":
        lights = [
            point((-1.0, 0.5, 2.5), 3.0),
            point((1.5, -1.0, 1.5), 1.0),
            point((0.2, 1.4, 0.8), 0.5),
        ]
        return mesh_scene(parts, lights, camera=cam, resolution=(24, 24))
    s = with_area(mesh_scene(parts, [], camera=cam, resolution=(24, 24)), samples=32)
    s.area_position = np.array([[-0.8, -0.6, 2.0]])
    return s


def _scaled(s, k):
    """The scene scaled by k about the origin: geometry, lights, camera position and clip range.
    Intensities and radiances are kept."""
    m = s.camera_to_world.copy()
    m[:3, 3] *= k
    return dataclasses.replace(
        s,
        vertices=s.vertices * k,
        light_position=s.light_position * k,
        area_position=s.area_position * k,
        area_u=s.area_u * k,
        area_v=s.area_v * k,
        camera_to_world=m,
        camera_clip=s.camera_clip * k,
    )


@pytest.mark.parametrize("indirect", [False, True], ids=["direct", "indirect"])
@pytest.mark.parametrize("integrator", ["exact", "lightcuts"])
@pytest.mark.parametrize("kind", ["point", "area"])
@pytest.mark.parametrize("k", [1e-4, 1e5])
def test_scene_scale_changes_only_the_physical_factor(k, kind, integrator, indirect):
    """Point lights of fixed intensity I give E = I cos / d^2: the image scales as 1/k^2. An
    area light of fixed radiance L gives E = L x (projected solid angle): scale-invariant.
    VPLs: the particle flux follows the emitters' power, so indirect light scales alike, and the
    VPL clamp distance is relative to the scene diagonal, so it scales by k too.
    Was broken at 1e-4: the shadow-ray offset had an absolute floor of 1 (see raytracer)."""
    settings = dict(integrator=integrator, indirect=indirect, vpl_count=300)
    ref = _render(_scale_scene(kind), **settings)
    out = _render(_scaled(_scale_scene(kind), k), **settings)
    factor = k * k if kind == "point" else 1.0
    a = ref.passes["Combined"].astype(np.float64)
    b = out.passes["Combined"].astype(np.float64) * factor
    lit = _lum(a) > 1e-3 * _lum(a).max()
    assert lit.mean() > 0.5
    rel = _rel(b, a, lit)
    if integrator == "exact":
        assert rel.max() <= 1e-3
    else:
        # Measured: identical to float32 rounding on all but ~0.7% of the pixels, where a cut
        # decision flips (the area samples' tree has exact metric ties that rounding breaks
        # differently at another scale); those stay within the two renders' error bounds.
        assert (rel <= 1e-3).mean() >= 0.98 and rel.max() <= 2 * 0.02
    if indirect:
        assert out.stats["vpls"] == ref.stats["vpls"] == 300
        assert out.stats["clamp_distance"] == pytest.approx(
            k * ref.stats["clamp_distance"], rel=1e-12
        )


def test_huge_area_light_gets_a_capped_sample_count():
    """The auto sample count is per m²: at 1e5 scale a 0.5 m² light is 5e9 m² and asked for
    3.2e11 samples (a 2.3 TiB allocation). Capped now; the image stays scale-invariant up to
    sampling (the light is sampled with more points than the unscaled one)."""
    s = _scale_scene("area")
    s.area_samples[:] = 0  # auto
    ref = _render(s, indirect=False, integrator="exact")
    out = _render(_scaled(s, 1e5), indirect=False)  # lightcuts: Exact would take 37M rays
    assert out.stats["lights"] == {"oriented": conversion.MAX_AUTO_AREA_SAMPLES}
    a, b = ref.passes["Combined"], out.passes["Combined"]
    lit = _lum(a) > 1e-3 * _lum(a).max()
    # 32 samples against 65536: the soft shadow edge differs, the open floor agrees.
    assert np.median(_rel(b, a, lit)) <= 0.02
    huge = _scaled(s, 1e12)  # an area past 1e17 m² (the int cast used to wrap)
    assert conversion.area_light_counts(huge, 64.0, 16)[0] == conversion.MAX_AUTO_AREA_SAMPLES


# ------------------------------------------------------------------------------------ power
def test_light_power_spanning_forty_orders_of_magnitude():
    """300 point lights of 1e-10 ... 1e20 W/sr over a floor, and 100 of 1e-20 ... 1e-10 inside
    an open-topped box that walls them off from the bright ones (the camera looks in from
    above), plus a 1e-20 sun: one tree mixes all forty orders, and one image shows 3e-11 ...
    6e20 (measured: every lit pixel within 2%, mean 0.3%)."""
    rng = np.random.default_rng(7)
    c, h = np.array([1.5, 1.5]), 0.75
    walls = [quad((c[0] + dx, c[1], h), 2 * h, normal_axis=0) for dx in (-h, h)]
    walls += [quad((c[0], c[1] + dy, h), 2 * h, normal_axis=1) for dy in (-h, h)]
    n_out, n_in = 300, 100
    out_xy = rng.uniform(-3, 3, (4 * n_out, 2))
    out_xy = out_xy[np.any(np.abs(out_xy - c) > h + 0.3, axis=1)][:n_out]
    lights = [
        point((x, y, z), w)
        for (x, y), z, w in zip(
            out_xy,
            rng.uniform(0.3, 1.2, n_out),
            10.0 ** rng.permutation(np.linspace(-10, 20, n_out)),
        )
    ]
    in_xy = c + rng.uniform(-0.6, 0.6, (n_in, 2))
    lights += [
        point((x, y, z), w)
        for (x, y), z, w in zip(
            in_xy, rng.uniform(0.2, 1.2, n_in), 10.0 ** rng.permutation(np.linspace(-20, -10, n_in))
        )
    ]
    lights += [sun((0.3, 0.2, -1.0) / np.linalg.norm((0.3, 0.2, -1.0)), 1e-20)]
    s = mesh_scene(
        [quad((0, 0, 0), 8.0), box((-0.5, -0.4, 0.5), 1.0)] + walls,
        lights,
        camera=top_camera(height=6, half_width=0.5),
        resolution=(24, 24),
    )
    # (the helper also checks every final cluster's bound against 2% of its pixel's estimate)
    _, ex = _against_exact(s, share=0.99, indirect=False)
    lum = _lum(ex.passes["Combined"])
    assert lum.max() > 1e20 and lum[lum > 0].min() < 1e-10
    _against_exact(s, vpl_count=300)


def test_all_lights_zero_power_is_black_without_trees():
    lights = [
        point((0, 0, 2), 0.0),
        spot((1, 0, 2), (0, 0, -1), 0.0, 0.5, 0.1),
        sun((0, 0, -1), 0.0),
    ]
    s = with_area(mesh_scene([quad((0, 0, 0), 6.0), box((0, 0, 0.5), 1.0)], lights), radiance=0.0)
    s.mat_emission = np.zeros((1, 3))
    for integrator in ("lightcuts", "exact"):
        out = _render(s, integrator=integrator)  # indirect on: nothing to trace either
        assert out.stats["lights"] == {}
        assert "trees" not in out.stats and out.stats.get("vpls", 0) == 0
        assert np.all(out.passes["Combined"][..., :3] == 0)
        assert np.all(out.passes["Cut Size"] == 0)


@pytest.mark.parametrize(
    "light",
    [
        point((0.3, 0.2, 2.0), 5.0),
        spot((0.3, 0.2, 2.0), (0, 0, -1.0), 5.0, 0.9, 0.05),
        sun((0.2, 0.1, -1.0) / np.linalg.norm((0.2, 0.1, -1.0)), 2.0),
        "area",
    ],
    ids=["point", "spot", "sun", "area"],
)
def test_single_light_is_exact(light):
    parts = [quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 1.0)]
    s = mesh_scene(parts, [] if light == "area" else [light])
    if light == "area":
        s = with_area(s, samples=1)
    ex = _render(s, integrator="exact", indirect=False)
    lc = _render(s, indirect=False)
    assert _lum(ex.passes["Combined"]).max() > 0
    np.testing.assert_allclose(lc.passes["Combined"], ex.passes["Combined"], rtol=1e-6, atol=0)
    assert np.all(lc.passes["Cut Size"][_hits(lc)] == 1)
    _against_exact(s, vpl_count=300)


def _peak_rss_reset():
    """Reset the kernel's peak-RSS mark (Linux: VmHWM); False where that is not available."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


@pytest.fixture(scope="module")
def million():
    """1M point lights of random colours over a floor and a box, an 8x8 image."""
    n = 1_000_000
    rng = np.random.default_rng(1)
    s = mesh_scene(
        [quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 1.0)],
        [],
        camera=top_camera(height=6.0, half_width=0.45),
        resolution=(8, 8),
    )
    s.light_type = np.zeros(n, np.int8)
    s.light_position = np.c_[rng.uniform(-4, 4, (n, 2)), rng.uniform(2, 4, n)]
    s.light_direction = np.tile([0, 0, -1.0], (n, 1))
    s.light_color = rng.uniform(0.5, 1.0, (n, 3)) * (10.0 / n)
    s.light_spot_cos_outer, s.light_spot_blend_width = np.zeros(n), np.zeros(n)
    s.light_angle = np.zeros(n)
    s.light_names = np.array([f"l{k}" for k in range(n)], "U8")
    s.validate()
    return s


# Time bounds catch a hang or a blow-up (minutes, a MemoryError), not speed: ~10x what an idle
# machine needs, because the machine is shared (20 s failed at 20.02 s, and at 33 s and 43 s,
# under a load of 11 on 2 cores). Speed is measured by the benchmarks.
HUNG = 180.0


def _bounded(render_it, seconds=HUNG, megabytes=2000.0):
    """Run render_it() and check its time and (on Linux) its peak memory above the start.

    The time limit only catches a hang or a blow-up (a render that took minutes): it is ~10x
    what an idle machine needs, because the machine is shared (speed is measured by the
    benchmarks, not here; 20 s failed at 20.02 s under a load of 11 on 2 cores)."""
    tracked = _peak_rss_reset()
    before = _peak_rss_mb() if tracked else 0.0
    out = render_it()
    assert out.stats["seconds"]["total"] < seconds
    if tracked:
        assert _peak_rss_mb() - before < megabytes
    return out


def test_a_million_point_lights_direct(million):
    """Bounded time and memory (measured: ~5 s, all in the tree build, and ~820 MB), the cut
    stays far below the cap, every final cluster meets the 2% criterion, and a 2x2 crop matches
    Exact (1M shadow rays per pixel). The criterion is per cluster (as in the paper), so the
    summed error of a ~150-cluster cut can pass 2% at a pixel: measured 0.05%, 0.2%, 1.3%,
    2.6%."""
    n = len(million.light_type)
    out = _bounded(lambda: _render(million, indirect=False))
    assert out.stats["lights"] == {"omni": n}
    assert out.stats["cut_max"] < 1000
    assert out.passes["Error Bound"].max() <= 0.02 * (1 + 1e-9)
    crop = dataclasses.replace(million, crop=np.array([3, 3, 5, 5]))
    ex = _render(crop, indirect=False, integrator="exact").passes["Combined"]
    lc = out.passes["Combined"][3:5, 3:5]  # crop rows 3..4 from the bottom = rows 3..4 of 8
    rel = _rel(lc, ex, _lum(ex) > 0)
    assert len(rel) == 4 and rel.mean() <= 0.02 and rel.max() <= 2 * 0.02


def test_a_million_point_lights_with_default_settings(million):
    """Default settings: 100k VPLs on top. The particles' spot-power integral was a (lights x
    256) float64 array: 2 GB per temporary for 1M lights (MemoryError under a 6 GB limit,
    measured); now ~7 s and ~1 GB."""
    out = _bounded(lambda: _render(million))
    assert out.stats["lights"] == {"omni": len(million.light_type), "vpl": 100_000}
    assert out.stats["cut_max"] <= 1000


# ------------------------------------------------------------------------------- placement
def test_all_lights_at_one_point():
    p = (0.3, -0.2, 1.5)
    lights = [dict(point(p, 0.5), color=(1.0, 0.2 * (k % 5), 0.1)) for k in range(30)]
    lights += [
        spot(p, (np.sin(a), 0.0, -np.cos(a)), 2.0, np.cos(0.4), 0.05)
        for a in np.linspace(-0.6, 0.6, 30)
    ]
    s = mesh_scene([quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 0.6)], lights)
    _against_exact(s, indirect=False)
    _against_exact(s, vpl_count=300)
    # A zero-size area light (all samples at one point, zero area): no power, black.
    z = with_area(mesh_scene([quad((0, 0, 0), 6.0)], []), size=(0.0, 0.0))
    for integrator in ("lightcuts", "exact"):
        assert np.all(_render(z, integrator=integrator).passes["Combined"][..., :3] == 0)


def test_lights_exactly_on_a_surface():
    """Point, spot and area lights lying in the plane of the floor, emitting along it, up from
    it and down into it: finite, and lightcuts agrees with Exact."""
    lights = [point((x, 0.1, 0.0), 1.0) for x in np.linspace(-1, 1, 9)]
    lights += [spot((0.2, y, 0.0), (0, 0, 1.0), 1.0, 0.5, 0.1) for y in np.linspace(-1, 1, 5)]
    lights += [point((0.4, 0.2, 1.0), 1.0)]  # on the top face of the box
    parts = [quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 1.0)]
    cam = top_camera(height=4, half_width=0.5)
    for normal in (1.0, -1.0):
        s = with_area(mesh_scene(parts, lights, camera=cam), size=(1.0, 1.0))
        s.area_position = np.array([[-0.5, -0.5, 0.0]])
        s.area_normal = np.array([[0, 0, normal]])
        _against_exact(s, indirect=False)
        _against_exact(s, vpl_count=300)


def test_shading_points_inside_the_cluster_boxes():
    """Lights all around the visible floor, above and below it, so every shading point lies
    inside the root boxes (no finite distance bound there: the cut must refine, not clamp)."""
    rng = np.random.default_rng(3)
    n = 100
    pos = np.c_[rng.uniform(-1.5, 1.5, (n, 2)), rng.choice([-0.3, 0.3], n)]
    lights = [point(p, 0.05) for p in pos[: n // 2]]
    lights += [spot(p, (0, 0, -np.sign(p[2])), 0.05, 0.3, 0.1) for p in pos[n // 2 :]]
    s = mesh_scene([quad((0, 0, 0), 6.0)], lights, camera=top_camera(height=3, half_width=0.5))
    # plus an area light straddling the floor: samples above and below the shading points
    s = with_area(s, samples=64, size=(3.0, 3.0))
    s.area_position = np.array([[0.0, 0.0, 0.0]])
    s.area_u = np.array([[1.5, 0.0, 0.5]])
    s.area_normal = np.array([[-0.31622777, 0.0, 0.9486833]])
    lc, _ = _against_exact(s, indirect=False)
    # (the visible floor points are inside the box of the point and spot lights)
    o, d, _, _ = generate_rays(s)
    floor = o + d * (-o[:, 2] / d[:, 2])[:, None]
    lo, hi = s.light_position.min(axis=0), s.light_position.max(axis=0)
    assert np.all((floor >= lo) & (floor <= hi), axis=1).mean() > 0.9
    _against_exact(s, vpl_count=300)


def _light_in_a_box():
    """A closed box floating over a floor, a point, a spot and an area light inside it."""
    lights = [point((0.1, 0.1, 1.0), 5.0), spot((-0.1, 0.0, 1.2), (0, 0, -1.0), 5.0, 0.5, 0.1)]
    s = mesh_scene(
        [quad((0, 0, 0), 6.0), box((0, 0, 1.0), 1.0)],
        lights,
        camera=top_camera(height=5.0, half_width=0.5),
    )
    s = with_area(s, size=(0.4, 0.4))
    s.area_position = np.array([[0.0, 0.0, 1.3]])
    return s


def test_light_inside_a_closed_box_lights_nothing_outside():
    s = _light_in_a_box()
    for integrator in ("lightcuts", "exact"):
        for indirect in (False, True):
            out = _render(s, integrator=integrator, indirect=indirect, vpl_count=500)
            assert np.all(out.passes["Combined"][..., :3] == 0), (integrator, indirect)
            assert out.stats["hits"] == 32 * 32
    # The particles never leave the box: every VPL is on its inner walls.
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings(samples=1))
    vp, _ = vpl.trace_vpls(s, sets, tr, 2000, 3, 0.02, 0)
    assert len(vp) == 2000
    inside = np.all(np.abs(vp.position - (0, 0, 1.0)) <= 0.5 + 1e-9, axis=1)
    assert inside.all()


# ------------------------------------------------------------------------- cut parameters
def _param_scene():
    return with_area(many_light_scene(300, ("point", "spot"), suns=2, res=(24, 18)), samples=16)


def _roots(out):
    return len(out.stats["trees"])


@pytest.mark.parametrize("indirect", [False, True], ids=["direct", "indirect"])
def test_epsilon_zero_without_cap_is_exact(indirect):
    s = _param_scene()
    ex = _render(s, integrator="exact", indirect=indirect, vpl_count=300).passes
    lc = _render(s, epsilon=0.0, max_cut=0, indirect=indirect, vpl_count=300).passes
    for name in ("Combined", "Direct", "Indirect"):
        np.testing.assert_allclose(lc[name], ex[name], rtol=1e-6, atol=1e-12, err_msg=name)


def test_epsilon_tiny_is_nearly_exact():
    s = _param_scene()
    ex = _render(s, integrator="exact", indirect=False).passes["Combined"]
    out = _render(s, epsilon=1e-6, indirect=False)
    lit = _lum(ex) > 0
    # every cluster within 1e-6 of the total, at most max_cut of them: <= 1e-3 in all
    assert _rel(out.passes["Combined"], ex, lit).max() <= 1e-3


@pytest.mark.parametrize("indirect", [False, True], ids=["direct", "indirect"])
def test_epsilon_one_gives_tiny_cuts(indirect):
    """epsilon = 1: a cluster stays when its bound is at most the whole estimate. That is not
    "the roots only": a node's bound is >= its own estimate (it bounds it), so a tree whose
    root carries (nearly) all the light always refines once or more. Measured on this scene:
    cuts of 6-26 nodes (median 16) against 13-83 at 2%, never the 3 or 4 roots alone."""
    s = _param_scene()
    out = _render(s, epsilon=1.0, indirect=indirect, vpl_count=300)
    ref = _render(s, epsilon=0.02, indirect=indirect, vpl_count=300)
    hit = _hits(out)
    size, size_ref = out.passes["Cut Size"][..., 0][hit], ref.passes["Cut Size"][..., 0][hit]
    assert size.min() >= _roots(out)
    assert np.median(size) <= 0.7 * np.median(size_ref) and size.mean() <= 0.7 * size_ref.mean()
    assert out.passes["Error Bound"].max() <= 1.0 * (1 + 1e-9)


def test_max_cut_one_keeps_only_the_roots():
    s = _param_scene()
    out = _render(s, max_cut=1, vpl_count=300)
    hit = _hits(out)
    # The initial cut is every tree's root; a cap below that refines nothing (it cannot shrink).
    assert np.all(out.passes["Cut Size"][..., 0][hit] == _roots(out))
    one = many_light_scene(300, ("point",), res=(16, 12))
    out = _render(one, max_cut=1, indirect=False)
    hit = _hits(out)
    assert np.all(out.passes["Cut Size"][..., 0][hit] == 1)


# ------------------------------------------------------------------------------- geometry
def test_degenerate_triangles():
    """Zero-area triangles (a repeated vertex, three equal vertices, collinear vertices) mixed
    into the geometry, some of them emissive: ignored by rays and by emission sampling."""
    floor_v, floor_f = quad((0, 0, 0), 6.0)
    dv = np.array(
        [
            [0.2, 0.2, 0.5],
            [0.2, 0.2, 0.5],
            [0.6, 0.1, 0.5],  # repeated vertex
            [-0.3, 0.1, 0.4],
            [-0.3, 0.1, 0.4],
            [-0.3, 0.1, 0.4],  # one point
            [-1, -1, 0.3],
            [0, 0, 0.3],
            [1, 1, 0.3],
        ]
    )  # collinear
    df = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8], [0, 0, 0]])
    s = mesh_scene(
        [(floor_v, floor_f), (dv, df)], [point((0.3, 0.2, 2.0), 3.0), point((-1.0, 0.5, 1.0), 1.0)]
    )
    s.mat_diffuse = np.array([[0.8] * 3, [0.5] * 3])
    s.mat_specular, s.mat_exponent = np.zeros((2, 3)), np.zeros(2)
    s.mat_emission = np.array([[0.0] * 3, [5.0] * 3])
    s.mat_names = np.array(["floor", "glow"])
    s.tri_material = np.array([0, 0, 1, 1, 1, 1], np.int32)
    _against_exact(s, indirect=False)
    _against_exact(s, vpl_count=300)
    assert conversion.emissive_lights(s) is None  # zero area: nothing to sample
    # A mesh of degenerate triangles only: nothing is hit, the background stays.
    only = mesh_scene([(dv, df)], [point((0, 0, 2), 1.0)], world_color=np.array([0.1, 0.2, 0.3]))
    # Default settings: 100k VPLs wanted, but no particle can hit anything. This used to ask for
    # a batch of 1e10 particles (MemoryError), and then took 60 s (a per-particle spot integral)
    # before giving up after 50 x 100k particles; measured now: ~2.5 s (idle).
    out = _render(only)
    assert out.stats["hits"] == 0 and out.stats["vpls"] == 0
    assert out.stats["seconds"]["total"] < HUNG
    np.testing.assert_allclose(
        out.passes["Combined"][..., :3], np.broadcast_to([0.1, 0.2, 0.3], (32, 32, 3))
    )


def test_non_manifold_meshes():
    """Three faces on one edge (a 'book' of three pages standing on the floor) and isolated
    triangles floating in the air, in one object."""
    v = np.array(
        [
            [0, -0.5, 0],
            [0, 0.5, 0],  # the shared edge
            [0.5, -0.5, 0.5],
            [0.5, 0.5, 0.5],
            [-0.5, -0.5, 0.5],
            [-0.5, 0.5, 0.5],
            [0, -0.5, 0.7],
            [0, 0.5, 0.7],
            [1, 1, 1],
            [1.4, 1, 1],
            [1, 1.4, 1.1],
            [-1, 1, 0.8],
            [-1.4, 1, 0.8],
            [-1, 1.3, 0.9],
        ],
        float,
    )
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [0, 1, 5], [0, 5, 4], [0, 1, 7], [0, 7, 6], [8, 9, 10], [11, 12, 13]]
    )
    lights = [
        point((0.8, 0.3, 2.0), 3.0),
        point((-0.9, -0.4, 1.5), 2.0),
        spot((0.0, 0.0, 2.0), (0, 0, -1.0), 4.0, 0.8, 0.1),
    ]
    s = mesh_scene(
        [quad((0, 0, 0), 6.0), (v, f)], lights, camera=top_camera(height=5, half_width=0.4)
    )
    _against_exact(s, indirect=False)
    _against_exact(s, vpl_count=300)


def test_camera_inside_a_closed_box_with_a_light():
    m = np.eye(4)
    m[:3, 3] = (0.1, -0.1, 0.2)
    cam = dict(to_world=m, plane=(-0.8, 0.8, -0.8, 0.8), clip=(0.01, 100.0))
    s = mesh_scene(
        [box((0, 0, 0), 2.0), box((0.3, 0.2, -0.7), 0.4)],
        [point((-0.3, 0.4, 0.6), 2.0), spot((0.5, 0.5, 0.8), (0, 0, -1), 3, 0.7, 0.1)],
        camera=cam,
        resolution=(24, 24),
    )
    lc, _ = _against_exact(s, indirect=False)
    assert lc.stats["hits"] == 24 * 24  # every ray hits a wall
    _against_exact(s, vpl_count=500)


# -------------------------------------------------------------------------- invalid input
def _named_scene():
    s = mesh_scene(
        [quad((0, 0, 0), 6.0), box((0, 0, 0.5), 1.0)],
        [
            point((0, 0, 2), 1.0),
            spot((1, 0, 2), (0, 0, -1.0), 1.0, 0.5, 0.1),
            sun((0, 0, -1.0), 1.0),
        ],
    )
    s = with_area(s)
    s.object_names = np.array(["Floor", "Cube"])
    s.light_names = np.array(["Key", "Spot", "Sun"])
    s.area_names = np.array(["Panel"])
    s.mat_names = np.array(["Paint"])
    s.world_image = np.ones((4, 8, 3), np.float32)
    s.validate()
    return s


# (field, index to spoil, words the message must contain)
BAD_FIELDS = [
    ("vertices", (5, 1), "object 'Cube': vertex position"),
    ("corner_normals", (3, 0, 2), "object 'Cube': normal"),
    ("light_position", (0, 2), "light 'Key': position"),
    ("light_direction", (1, 0), "light 'Spot': direction"),
    ("light_color", (2, 1), "light 'Sun': color"),
    ("light_spot_cos_outer", (1,), "light 'Spot': spot_cos_outer"),
    ("light_spot_blend_width", (1,), "light 'Spot': spot_blend_width"),
    ("light_angle", (2,), "light 'Sun': angle"),
    ("area_position", (0, 0), "light 'Panel': position"),
    ("area_u", (0, 1), "light 'Panel': u"),
    ("area_v", (0, 2), "light 'Panel': v"),
    ("area_normal", (0, 2), "light 'Panel': normal"),
    ("area_radiance", (0, 0), "light 'Panel': radiance"),
    ("mat_diffuse", (0, 1), "material 'Paint': diffuse"),
    ("mat_specular", (0, 1), "material 'Paint': specular"),
    ("mat_exponent", (0,), "material 'Paint': exponent"),
    ("mat_emission", (0, 2), "material 'Paint': emission"),
    ("camera_to_world", (0, 3), "camera_to_world"),
    ("camera_to_world", (2, 2), "camera_to_world"),
    ("camera_plane", (1,), "camera_plane"),
    ("camera_clip", (1,), "camera_clip"),
    ("world_color", (0,), "world_color"),
    ("world_image", (1, 2, 0), "world_image"),
]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(
    "field,index,words", BAD_FIELDS, ids=[f"{f}{list(i)}" for f, i, _ in BAD_FIELDS]
)
def test_non_finite_input_is_refused_at_the_door(field, index, words, bad):
    s = _named_scene()
    arr = np.array(getattr(s, field), dtype=np.result_type(getattr(s, field), np.float32))
    arr[index] = bad
    with pytest.raises(ValueError) as err:
        dataclasses.replace(s, **{field: arr})
    msg = str(err.value)
    assert words in msg and "not finite (NaN or inf)" in msg and "\n" not in msg, msg


# (field, index, value, message): invalid but finite values that used to crash a render midway
# or turn into NaN pixels, refused at the door now.
BAD_VALUES = [
    ("light_direction", 2, 0.0, "light 'Sun': direction is zero"),  # was: light tree ValueError
    ("light_direction", 1, 0.0, "light 'Spot': direction is zero"),
    ("area_normal", 0, 0.0, "light 'Panel': normal is zero"),  # was: NaN particle directions
    ("area_radiance", (0, 1), -1.0, "light 'Panel': radiance is negative"),
    ("mat_diffuse", (0, 0), -0.1, "material 'Paint': diffuse is negative"),
    ("mat_specular", (0, 2), -0.1, "material 'Paint': specular is negative"),
    ("mat_exponent", 0, -1.0, "material 'Paint': exponent is negative"),  # was: 0^-1 = inf
    ("mat_emission", (0, 1), -1.0, "material 'Paint': emission is negative"),
]


@pytest.mark.parametrize(
    "field,index,value,message",
    BAD_VALUES,
    ids=[m.split(": ")[1].replace(" ", "_") + f"-{f}" for f, _, _, m in BAD_VALUES],
)
def test_invalid_finite_input_is_refused_at_the_door(field, index, value, message):
    s = _named_scene()
    arr = np.array(getattr(s, field), np.float64)
    arr[index] = value
    with pytest.raises(ValueError, match=f"^{message}$"):
        dataclasses.replace(s, **{field: arr})


def test_what_the_door_still_lets_through_renders_finite():
    """Degenerate but meaningful settings: a non-unit area normal (normalised now: a length of 2
    gave twice the light and broke the bounds), point lights with any direction, spot cones of
    zero and full width, an albedo above 1, a huge Phong exponent (1e10), suns with a huge
    disc."""
    s = with_area(
        mesh_scene(
            [quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 1.0)],
            [
                dict(point((0, 0, 2), 1.0), direction=(0, 0, 0)),
                spot((1, 0, 2), (0, 0, -3.0), 1.0, 1.0, 0.0),
                spot((-1, 0, 2), (0, 0, -1.0), 1.0, -1.0, 0),
                sun((0.1, 0, -1.0), 0.5),
                sun((0, 0.1, -1.0), 0.5),
            ],
            resolution=(16, 16),
        )
    )
    s.light_angle = np.array([0, 0, 0, np.pi, 10.0])
    unit = _render(s, integrator="exact", vpl_count=300).passes["Combined"]
    s.area_normal = s.area_normal * 2.0
    np.testing.assert_array_equal(
        _render(s, integrator="exact", vpl_count=300).passes["Combined"], unit
    )
    # Fixed sun counts for the comparisons: from its solid angle a hemisphere-sized sun gets
    # MAX_SOFT_SAMPLES lights, a sky of equal clusters where the per-cluster criterion adds up
    # past this helper's 97%-within-2% (see README, Accuracy); finiteness is checked above.
    _against_exact(s, indirect=False, soft_spacing=0)
    s.mat_diffuse = np.full((1, 3), 3.0)
    # (the largest exponent the door accepts: (e + 2) / 2pi scales radiance, and 1e300 made it
    # overflow float64 with a bright light)
    s.mat_specular, s.mat_exponent = np.full((1, 3), 0.5), np.array([1e10])
    _against_exact(s, indirect=False, soft_spacing=0)
    _against_exact(s, vpl_count=300, soft_spacing=0)


def _overflow_scene(watts_per_sr):
    """A light 10 um over a small tile on the floor, right above one pixel's hit point: that
    pixel's irradiance (I / d^2 = 1e40 at 1e30 W/sr, the largest intensity the door accepts) is
    past float32; every other pixel is far below it."""
    z = 1e-3
    c = 0.078125 * (5 - z) / 5  # the centre of pixel (16, 16) on the tile (camera at height 5)
    return mesh_scene(
        [quad((0, 0, 0), 6.0), quad((c, c, z), 0.01)],
        [point((c, c, z + 1e-5), watts_per_sr)],
        resolution=(32, 32),
    )


@pytest.mark.parametrize("integrator", ["lightcuts", "exact"])
def test_pixels_past_float32_are_zeroed_with_a_warning(integrator):
    """Such pixels used to be zeroed with no warning (only the JSON counted them, and as
    "non-finite", like a bug). Now: counted as overflow, one warning per pass, and only those
    pixels touched -- every other one is 100x the same scene with a 100x dimmer light."""
    kw = dict(indirect=False, threads=1, integrator=integrator, samples=1)
    out = render(_overflow_scene(1e30), RenderSettings(**kw))
    assert out.stats["nonfinite_values"] == 0
    assert out.stats["overflow_values"] == 6  # RGB of one pixel in Combined and in Direct
    assert out.warnings == [
        "3 pixel values exceeded float32 and were set to 0 in pass Combined",
        "3 pixel values exceeded float32 and were set to 0 in pass Direct",
    ]
    comb = out.passes["Combined"][..., :3]
    zeroed = np.argwhere((comb == 0).all(axis=-1))
    assert zeroed.tolist() == [[15, 16]]  # row 15 from the top = pixel row 16 from the bottom
    dim = _render(_overflow_scene(1e28), **kw).passes["Combined"][..., :3]
    assert dim[15, 16].max() > 1e36  # (the dim one fits)
    keep = np.ones((32, 32), bool)
    keep[15, 16] = False
    np.testing.assert_allclose(comb[keep], 100 * dim[keep], rtol=1e-5)


def _inject(monkeypatch, value, where="lightcuts_direct"):
    """Make the integrator return `value` at the first shading point of every call."""
    real = getattr(render_mod, where)

    def spoiled(*args, **kw):
        result = real(*args, **kw)
        total = np.array(result[0])
        if len(total):
            total[0, 1] = value
        return (total,) + tuple(result[1:])

    monkeypatch.setattr(render_mod, where, spoiled)


@pytest.mark.parametrize("integrator", ["lightcuts", "exact"])
def test_an_injected_nan_is_counted_and_fails_the_suite(monkeypatch, integrator):
    """The counter is the only check here that can see a NaN (the passes are zeroed). One NaN
    per tile injected into the integrator's result: counted in Combined and Direct (Combined =
    emission + direct + indirect), warned about, zeroed -- and the suite's own check fails."""
    s = mesh_scene([quad((0, 0, 0), 6.0)], [point((0, 0, 2), 1.0)], resolution=(40, 8))
    kw = dict(indirect=False, threads=1, integrator=integrator, samples=1)
    clean = _render(s, **kw)  # (counters 0 before the injection)
    _inject(
        monkeypatch, np.nan, "lightcuts_direct" if integrator == "lightcuts" else "exact_direct"
    )
    out = render(s, RenderSettings(**kw), tile_size=16)  # 3 tiles
    assert out.stats["tiles"] == 3
    assert out.stats["nonfinite_values"] == 2 * 3 and out.stats["overflow_values"] == 0
    assert out.warnings == [
        "3 NaN/inf pixel values were set to 0 in pass Combined (a bug: please report the scene)",
        "3 NaN/inf pixel values were set to 0 in pass Direct (a bug: please report the scene)",
    ]
    g = out.passes["Combined"][..., 1]
    assert (
        np.isfinite(g).all()
        and (g == 0).sum() == 3
        and (clean.passes["Combined"][..., 1] > 0).all()
    )
    with pytest.raises(AssertionError):
        _finite(out)
    # inf is a non-finite value too; a finite float64 past float32 is an overflow
    _inject(monkeypatch, 1e300)
    over = render(s, RenderSettings(samples=1, indirect=False, threads=1))
    assert over.stats["nonfinite_values"] == 0 and over.stats["overflow_values"] == 2
    with pytest.raises(AssertionError):
        _finite(over)


def test_max_norm_is_numpys_last_axis_max_bit_for_bit():
    """raytracer.max_norm (two np.maximum over the columns) stands for `.max(axis=-1)` in the
    shadow-ray offsets: the same bits on every edge value, NaN and inf included, for rows and
    for one point. Fails if a column is left out or NaN stops propagating (np.fmax)."""
    import itertools

    from lightcuts_engine.core.raytracer import max_norm

    vals = [0.0, -0.0, 1.0, -2.0, np.inf, -np.inf, np.nan, 5e-324, 1.7e308, 3.0]
    grid = np.array(list(itertools.product(vals, repeat=3)))
    for a in (np.abs(grid), grid):
        ref, got = a.max(axis=-1), max_norm(a)
        assert np.array_equal(got, ref, equal_nan=True)
        assert np.array_equal(np.signbit(got[~np.isnan(ref)]), np.signbit(ref[~np.isnan(ref)]))
    one = np.array([-4.0, 2.0, np.nan])
    assert np.isnan(max_norm(one)) and max_norm(np.abs(np.array([-4.0, 2.0, 1.0]))) == 4.0
