"""Multidimensional lightcuts (multidim.py, multidimkernels.py): against the exact sum over the
same gather points, conservative pair bounds, determinism, the refine criterion, the fallback."""

import numpy as np
import pytest

from lightcuts_engine.core import multidim
from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.pipeline import assemble, prepare, render_tile
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import many_light_scene
from lightcuts_engine.core.shading import bsdf_cos
from lightcuts_engine.core.surface import ShadingPoints

pytest.importorskip("numba")
if multidim.unavailable_reason(None) or multidim._module()[0] is None:
    pytest.skip("multidimensional kernels unavailable", allow_module_level=True)


def _dof_scene(res=(24, 18), n=600):
    s = many_light_scene(n, ("point", "spot", "sun"), res=res, suns=1)
    s.camera_aperture, s.camera_focus = 0.15, 7.0  # strong defocus of the near floor
    return s


def _light(out):
    return (out.passes["Direct"][..., :3] + out.passes["Indirect"][..., :3]) @ LUMINANCE


def _rel_err(out, ex):
    le, lt = _light(ex), _light(out)
    lit = le > 1e-4 * le.mean()
    return np.abs(lt - le)[lit] / le[lit]


@pytest.fixture(scope="module")
def dof16():
    s = _dof_scene()
    common = dict(samples=16, indirect=False, seed=3)
    ex = render(s, RenderSettings(integrator="exact", **common))
    md = render(s, RenderSettings(sample_cuts="multidimensional", **common))
    ps = render(s, RenderSettings(sample_cuts="per_sample", **common))
    return s, common, ex, md, ps


def test_product_graph_cut_matches_the_exact_sum_over_the_same_gather_points(dof16):
    """16 samples over filter x lens: every light at every gather point (exact) vs one cut per
    pixel; the error is of the order of epsilon (2%) and the cut traces far fewer rays than a
    cut per sample."""
    _, _, ex, md, ps = dof16
    err = _rel_err(md, ex)
    print(
        f"multidim: mean {100 * err.mean():.2f}% p99 {100 * np.percentile(err, 99):.2f}%, "
        f"{md.stats['shadow_rays_per_pixel']:.0f} rays/px vs per-sample "
        f"{ps.stats['shadow_rays_per_pixel']:.0f}"
    )
    assert md.stats["sample_cuts"] == "multidimensional" and md.stats["kernels"] == "numba"
    assert err.mean() <= 0.02 and np.percentile(err, 99) <= 0.10
    assert md.stats["shadow_rays_per_pixel"] <= 0.25 * ps.stats["shadow_rays_per_pixel"]
    assert md.stats["nonfinite_values"] == 0
    # Normal / Albedo / Depth are per sample, not the method's: identical to per-sample cuts.
    for name in ("Normal", "Albedo", "Depth"):
        assert md.passes[name].tobytes() == ps.passes[name].tobytes(), name


def test_refine_criterion_every_final_pair_is_below_epsilon(dof16):
    """The cut stops only when each pair's bound is <= epsilon x the pixel's estimate (or the
    cap binds): the Error Bound pass says so for every pixel under the cap, and a smaller
    epsilon gives a smaller error."""
    s, common, ex, md, _ = dof16
    bound = md.passes["Error Bound"][..., 0]
    under = md.passes["Cut Size"][..., 0] < 1000
    assert bound[under].max() <= 0.02 * (1 + 1e-9)
    tight = render(s, RenderSettings(sample_cuts="multidimensional", epsilon=0.002, **common))
    assert _rel_err(tight, ex).mean() < 0.5 * _rel_err(md, ex).mean()
    assert tight.passes["Error Bound"][..., 0].max() <= 0.002 * (1 + 1e-9)


def test_same_scene_and_seed_same_bytes_whatever_the_tiling():
    s = _dof_scene((20, 14), 300)
    st = RenderSettings(sample_cuts="multidimensional", samples=8, indirect=False)
    a = render(s, st)
    b = render(s, st)
    frame = prepare(s, st, tile_size=7)
    c = assemble(frame, [render_tile(frame, t) for t in reversed(range(len(frame.tiles)))])
    for name in ("Combined", "Direct", "Cut Size", "Error Bound"):
        assert a.passes[name].tobytes() == b.passes[name].tobytes(), name
        assert a.passes[name].tobytes() == c.passes[name].tobytes(), name


def test_indirect_light_from_vpls_is_split_like_per_sample_cuts():
    """VPLs (oriented, clamped lights; the Indirect pass): the product cut's indirect light is
    the exact sum's about as closely as per-sample cuts get it (the epsilon criterion is on the
    total: a dim indirect part has a larger relative error in both), and the total is right."""
    s = _dof_scene((16, 12), 200)
    common = dict(samples=4, vpl_count=3000, seed=2)
    ex = render(s, RenderSettings(integrator="exact", **common))
    md = render(s, RenderSettings(sample_cuts="multidimensional", **common))
    ps = render(s, RenderSettings(sample_cuts="per_sample", **common))
    le = ex.passes["Indirect"][..., :3] @ LUMINANCE
    lit = le > 1e-3 * le.mean()
    assert le[lit].mean() > 0

    def ind_err(out):
        li = out.passes["Indirect"][..., :3] @ LUMINANCE
        return (np.abs(li - le)[lit] / le[lit]).mean(), abs(li.sum() / le.sum() - 1)

    (md_px, md_sum), (ps_px, _) = ind_err(md), ind_err(ps)
    assert md_px < 1.5 * ps_px and md_sum < 0.08
    assert _rel_err(md, ex).mean() < 0.02


def test_falls_back_to_per_sample_cuts_with_a_warning(monkeypatch):
    monkeypatch.setattr(multidim, "_loaded", (None, "numba unavailable: test"))
    s = _dof_scene((8, 6), 50)
    out = render(s, RenderSettings(sample_cuts="multidimensional", samples=4, indirect=False))
    assert out.stats["sample_cuts"] == "per_sample"
    assert any("per-sample cuts ran instead" in w and "test" in w for w in out.warnings)
    ref = render(s, RenderSettings(sample_cuts="per_sample", samples=4, indirect=False))
    assert out.passes["Combined"].tobytes() == ref.passes["Combined"].tobytes()


def test_sample_cuts_setting_and_the_former_bool():
    assert RenderSettings(reconstruction=False).sample_cuts == "per_sample"
    assert RenderSettings(reconstruction=True).sample_cuts == "reconstruction"
    assert RenderSettings(sample_cuts="multidimensional").sample_cuts == "multidimensional"
    with pytest.raises(ValueError, match="sample_cuts must be one of"):
        RenderSettings(sample_cuts="both")


# -------------------------------------------------------------------------- bounds property
def _random_points(rng, n_px, per_px):
    """Gather points of n_px 'pixels': clusters of various spreads in position, normal and
    material around the scene's floor and boxes (glossy too), as ShadingPoints."""
    m = n_px * per_px
    centre = np.repeat(rng.uniform([-3, -3, 0.0], [3, 3, 1.2], (n_px, 3)), per_px, axis=0)
    spread = np.repeat(rng.choice([1e-3, 0.05, 0.5, 2.0], n_px), per_px)[:, None]
    pos = centre + spread * rng.normal(size=(m, 3))
    up = np.repeat(rng.normal(size=(n_px, 3)) * [0.3, 0.3, 1], per_px, axis=0)
    tilt = np.repeat(rng.choice([0.0, 0.2, 1.0, 3.0], n_px), per_px)[:, None]
    nrm = up + tilt * rng.normal(size=(m, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    wo = nrm + rng.normal(size=(m, 3)) * 0.7
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    refl = 2 * (wo * nrm).sum(1, keepdims=True) * nrm - wo
    kd = rng.uniform(0, 0.9, (m, 3))
    ks = rng.uniform(0, 0.5, (m, 3)) * (rng.uniform(size=(m, 1)) < 0.5)
    e = rng.choice([0.0, 1.0, 10.0, 80.0], m)
    return ShadingPoints(
        np.repeat(np.arange(n_px), per_px), pos, nrm, nrm, wo, refl, kd, ks, e, np.full(m, 1e-4)
    )


def _members(node_i, nd):
    out, stack = [], [nd]
    while stack:
        k = stack.pop()
        if node_i[k, 4] < 0:
            out.append(k)
        else:
            stack += [node_i[k, 4], node_i[k, 5]]
    return np.array(out)


def _tilted_points(rng, n_px, per_px, light):
    """Gather points around a tilted area light's plane: in front, behind and inside the box
    of its lights, in clusters of various spreads (the back planes' cases)."""
    normal = light.direction[0]
    c = light.position.mean(axis=0)
    a = np.cross(normal, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    m = n_px * per_px
    uvw = rng.uniform([-1.3, -1.3, -0.4], [1.3, 1.3, 0.4], (n_px, 3))
    centre = c + uvw[:, :1] * a + uvw[:, 1:2] * b + uvw[:, 2:] * normal
    spread = rng.choice([1e-3, 0.02, 0.1], n_px)[:, None]
    pts = _random_points(rng, n_px, per_px)
    pts.position[:] = np.repeat(centre, per_px, axis=0) + np.repeat(spread, per_px, axis=0) * (
        rng.normal(size=(m, 3))
    )
    return pts


@pytest.mark.parametrize("scene", ["many_lights", "tilted_area"])
def test_pair_bounds_are_conservative_against_brute_force_maxima(scene):
    """For random (gather cluster, light cluster) pairs: the bound >= W_G x sum_c lum_c I_L,c x
    max over every member pair of (G M)_c, computed by the reference formulas
    (LightSet.incident, shading.bsdf_cos) -- point, spot, sun and VPL (oriented, clamped)
    clusters, glossy and diffuse gather points of every spread; and a tilted area light's
    clusters with gather clusters behind, in front of and inside their boxes (the emitters'
    back planes), some of them dark."""
    from lightcuts_engine.core import cutkernels as ck
    from lightcuts_engine.core.scenes import tilted_area_scene

    mk = multidim._module()[0]
    rng = np.random.default_rng(5)
    n_px, per = 12, 16
    if scene == "many_lights":
        s = many_light_scene(300, ("point", "spot", "sun"), res=(8, 6), suns=2)
        frame = prepare(s, RenderSettings(vpl_count=500, samples=1))
        pts = _random_points(rng, n_px, per)
    else:
        s = tilted_area_scene(res=(8, 6), samples=512)
        frame = prepare(s, RenderSettings(indirect=False, samples=1))
        n_px = 40
        pts = _tilted_points(rng, n_px, per, frame.forest.light_sets["oriented"])
    forest = frame.forest
    node_f, node_i, _, _, set_f = ck.pack_forest(forest)
    pt_f = ck.pack_points(pts)
    m = len(pts)
    gf = np.empty((2 * m, mk.GF_COLUMNS))
    gi = np.full((2 * m, mk.GI_COLUMNS), -1, np.int64)
    perm, roots = np.arange(m, dtype=np.int64), np.empty(n_px, np.int64)
    start = np.arange(0, m + 1, per, dtype=np.int64)
    weight = np.full(m, 1.0 / per)
    nn = mk.build_gather_trees(
        start, np.arange(n_px, dtype=np.uint64), weight, pt_f, gf, gi, perm, roots
    )
    assert nn == n_px * (2 * per - 1)
    names = list(forest.names)
    offsets = np.array([forest.light_offset[n] for n in names])
    inner_l = np.nonzero(node_i[:, 4] >= 0)[0]
    checked = tight = dark = 0
    for trial in range(400):
        g = int(rng.integers(nn))
        nd = int(rng.choice(inner_l)) if trial % 4 else int(rng.integers(len(node_i)))
        if gi[g, 1] < 0 and node_i[nd, 4] < 0:
            continue
        b = np.zeros(1)
        mk.pair_bounds(np.array([g]), np.array([nd]), b, gf, gi, node_f, node_i, set_f)
        rows = perm[gi[g, 4] : gi[g, 4] + gi[g, 5]]
        leaves = _members(node_i, nd)
        glob = node_i[leaves, 3]
        sid = int(node_i[nd, 0])
        lights = forest.light_sets[names[sid]]
        lidx = (glob - offsets[sid])[:, None]
        sub = pts.take(rows)
        radiant, wi, _ = lights.incident(lidx, sub.position)
        kd, ks = lights.material(sub.kd, sub.ks)
        value = radiant * bsdf_cos(kd, ks, sub.exponent, sub.normal, sub.refl, wi)
        inten = node_f[leaves, 11:14][:, None, :]
        unit = np.where(inten > 0, value / np.where(inten > 0, inten, 1.0), 0.0)
        peak = unit.reshape(-1, 3).max(axis=0)
        truth = gf[g, 24] * float((peak * node_f[nd, 11:14]) @ LUMINANCE)
        assert b[0] >= truth * (1 - 1e-12), (trial, names[sid], b[0], truth)
        # and the sum over every member pair (what the bound stands for)
        total = float(((value.sum(axis=0) * weight[rows][:, None]).sum(axis=0)) @ LUMINANCE)
        assert b[0] >= total * (1 - 1e-12)
        checked += 1
        tight += truth > 0.05 * b[0]
        dark += b[0] == 0.0 and node_i[nd, 4] >= 0
    assert checked > 250 and tight > 20  # the pairs are not all trivially dark or loose
    if scene == "tilted_area":
        assert dark > 20  # gather clusters behind the light: a bound of 0


def test_shadow_rays_go_to_the_scene_of_their_gather_points_time_step():
    """Motion blur traces a gather point's shadow rays in its instant's scene (tracer_of(step)):
    pixels whose gather points are at a step where everything is in shadow get no light, the
    others exactly what one scene gives."""
    from lightcuts_engine.core.surface import camera_points

    s = _dof_scene((12, 9), 200)
    frame = prepare(s, RenderSettings(samples=1, indirect=False))
    tracer = frame.tracer("shadow")
    pts = camera_points(s, frame.tracer("camera"))
    npx = int(np.prod(s.crop_size))
    keys = np.arange(npx, dtype=np.uint64)

    class Dark:
        def occluded(self, o, d, t):
            return np.ones(len(o), bool)

    def run(step=None, tracer_of=None):
        return multidim.multidim_tile(
            frame.forest, pts, pts.pixel, keys, 1, tracer, 0.02, 1000, step, tracer_of
        )

    ref = run()
    same = run(np.zeros(len(pts), np.int64), lambda k: tracer)
    assert same[0].tobytes() == ref[0].tobytes()
    odd = (pts.pixel % 2).astype(np.int64)
    mixed = run(odd, lambda k: Dark() if k == 1 else tracer)
    assert np.all(mixed[0][odd == 1] == 0) and ref[0][odd == 1].max() > 0
    assert mixed[0][odd == 0].tobytes() == ref[0][odd == 0].tobytes()


def test_a_worker_without_the_kernels_renders_its_tiles_with_per_sample_cuts(monkeypatch):
    """A frame prepared where the kernels load, rendered where they do not (a cluster worker
    without numba): the tiles fall back to per-sample cuts and the statistics say so."""
    s = _dof_scene((8, 6), 50)
    st = RenderSettings(sample_cuts="multidimensional", samples=4, indirect=False)
    frame = prepare(s, st)
    assert frame.sample_cuts == "multidimensional"
    monkeypatch.setattr(multidim, "_loaded", (None, "numba unavailable: worker"))
    out = assemble(frame, [render_tile(frame, t) for t in range(len(frame.tiles))])
    assert out.stats["sample_cuts"] == "per_sample"
    ref = render(s, RenderSettings(sample_cuts="per_sample", samples=4, indirect=False))
    assert out.passes["Combined"].tobytes() == ref.passes["Combined"].tobytes()


def test_the_kernels_copies_of_the_cone_margin_and_frame_match_their_owners():
    """multidimkernels fits its cones as bounds.bounding_cone does (numba freezes globals, so the
    margin is a copy): the same margin, and the same cone for the same directions."""
    from lightcuts_engine.core import bounds

    mk = multidim._module()[0]
    assert mk._CONE_MARGIN == bounds._CONE_MARGIN
    rng = np.random.default_rng(1)
    for spread in (0.01, 0.5, 3.0):
        d = np.array([0.2, -0.3, 1.0]) + spread * rng.normal(size=(9, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        pt_f = np.zeros((9, 45))
        pt_f[:, 20:23] = d
        ax, ay, az, ok, c = mk._cone(pt_f, np.arange(9), 0, 9, 20)
        axis, cos_beta = bounds.bounding_cone(d)
        assert ok == 1.0
        np.testing.assert_allclose([ax, ay, az], axis, rtol=0, atol=1e-15)
        assert abs(c - cos_beta) <= 1e-15


def test_shadows_through_a_partly_transparent_card_scale_by_its_transmittance():
    """A card of alpha 0.4 between the lights and the floor (transparency.py): the pairs'
    shadow rays carry the transmittance (not a yes/no), so the light under the card's shadow
    is Exact's (summed over the shadow: the pairs' estimates are unbiased)."""
    import dataclasses

    from lightcuts_engine.core.scenes import mesh_scene, point, quad, top_camera

    rng = np.random.default_rng(5)
    lights = [  # to one side: the card's shadow falls on the floor beside it, in view
        point(p, w)
        for p, w in zip(
            rng.uniform([1.5, -0.5, 2], [2.5, 0.9, 3], (200, 3)), rng.uniform(0.1, 1, 200)
        )
    ]
    parts = [quad((0, 0, 0), 6.0), quad((0.3, 0.2, 1.0), 1.5)]
    s = mesh_scene(parts, lights, camera=top_camera(4.0, 1.5), resolution=(16, 16))
    s = dataclasses.replace(
        s,
        tri_material=s.tri_object.astype(np.int32),
        mat_diffuse=np.array([[0.8] * 3, [0.3] * 3]),
        mat_specular=np.zeros((2, 3)),
        mat_exponent=np.zeros(2),
        mat_emission=np.zeros((2, 3)),
        mat_names=np.array(["floor", "card"], "U64"),
        mat_alpha=np.array([1.0, 0.4]),
    )
    common = dict(samples=8, indirect=False)
    ex = render(s, RenderSettings(integrator="exact", **common))
    md = render(s, RenderSettings(sample_cuts="multidimensional", **common))
    assert md.stats["sample_cuts"] == "multidimensional"
    le, lm = _light(ex), _light(md)
    floor = ex.passes["Albedo"][..., 0] > 0.5
    shade = floor & (le < 0.8 * np.percentile(le[floor], 90))  # the card's shadow on the floor
    assert shade.sum() > 20
    ratio = lm[shade].sum() / le[shade].sum()
    print(f"light in the card's shadow / Exact's: {ratio:.4f}")
    assert abs(ratio - 1) < 0.02  # the shadow is 0.6 x, not 1 (the card ignored: +6%) or 0
    assert _rel_err(md, ex).mean() < 2 * 0.02  # (visibility inside a pair: ~1 epsilon here)


def test_light_clusters_draw_their_own_gather_points():
    """A plain lit floor, 8 samples over a 1.5 px filter: with one gather point per gather
    cluster for all its light clusters, their errors add up (the light at one point of the
    footprint instead of the footprint's mean: 3.2% measured); drawn per light they average
    out, to within about twice the per-sample cuts' error at an eighth of their rays."""
    from lightcuts_engine.core.scenes import mesh_scene, point, quad, top_camera

    rng = np.random.default_rng(5)
    lights = [
        point(p, w)
        for p, w in zip(rng.uniform([-2, -2, 2], [2, 2, 3], (200, 3)), rng.uniform(0.1, 1, 200))
    ]
    s = mesh_scene([quad((0, 0, 0), 6.0)], lights, camera=top_camera(4.0, 1.5), resolution=(16, 16))
    common = dict(samples=8, indirect=False)
    ex = render(s, RenderSettings(integrator="exact", **common))
    md = render(s, RenderSettings(sample_cuts="multidimensional", **common))
    ps = render(s, RenderSettings(sample_cuts="per_sample", **common))
    e_md, e_ps = _rel_err(md, ex).mean(), _rel_err(ps, ex).mean()
    print(f"plain floor, 8 samples: multidim {100 * e_md:.2f}%, per sample {100 * e_ps:.2f}%")
    assert e_md < 0.015 and e_md < 2.5 * e_ps
    assert md.stats["shadow_rays_per_pixel"] < 0.25 * ps.stats["shadow_rays_per_pixel"]


def test_a_threads_reused_buffers_give_each_tile_the_bytes_of_fresh_ones():
    """multidim_tile takes its gather trees, pairs and round arrays from the thread's buffers
    (`pools`) and keeps them for its next tile, uninitialised. A buffer it forgot to fill would
    carry the last tile's data: here every buffer is filled with junk (NaN, 3) after a whole
    tile, then parts of it run through the same pools; each must equal the same part run with
    fresh buffers, bit for bit."""
    from lightcuts_engine.core.surface import camera_points

    s = _dof_scene((12, 9), 200)
    frame = prepare(s, RenderSettings(samples=1, indirect=False))
    tracer = frame.tracer("shadow")
    pts = camera_points(s, frame.tracer("camera"))
    npx = int(np.prod(s.crop_size))

    def run(a, b, pools):
        idx = np.nonzero((pts.pixel >= a) & (pts.pixel < b))[0]
        keys = np.arange(a, b, dtype=np.uint64)
        out = multidim.multidim_tile(
            frame.forest, pts.take(idx), pts.pixel[idx] - a, keys, 1, tracer, 0.02, 1000,
            pools=pools,
        )  # fmt: skip
        return [np.asarray(x).tobytes() for x in out]

    pools = {}
    run(0, npx, pools)
    (pool,) = pools.values()
    assert any(name.startswith("md_ent") for name in pool.work.buf)  # the pairs are pooled
    for buf in pool.work.buf.values():
        buf[...] = np.nan if buf.dtype.kind == "f" else 3
    for a, b in ((0, npx // 2), (npx // 3, npx), (0, npx)):
        assert run(a, b, pools) == run(a, b, None), (a, b)
