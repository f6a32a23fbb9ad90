"""Guards for behaviours no other test protected: each was found by changing one line of the
core and seeing every test pass (issue 11, item 6). Every test here names, in its docstring, the
one-line change it was seen to fail under. They check public results -- render passes,
`lightcuts_direct`, `reconstruct` -- against independent references (Exact, the strict
max-heap cut, what the voters know), not private internals, so they guard any implementation of
the same behaviour (the NumPy path and compiled kernels alike)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lightcuts_engine.core import exact, kernels, lightcuts
from lightcuts_engine.core.conversion import LUMINANCE, direct_light_sets
from lightcuts_engine.core.forest import build_forest
from lightcuts_engine.core.raytracer import RayTracer
from lightcuts_engine.core.reconstruction import reconstruct
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import (
    direct_only,
    many_light_scene,
    mesh_scene,
    point,
    quad,
    sun,
    top_camera,
)
from lightcuts_engine.core.surface import camera_points

from .test_lightcuts import _lum, _setup

LUM = LUMINANCE
# Reconstruction cuts have two implementations (NumPy, the reference; compiled kernels): the
# reconstruction guards run on both.
PATHS = [
    "numpy",
    pytest.param(
        "numba",
        marks=pytest.mark.skipif(
            kernels.compiled() is None, reason=f"numba not importable here ({kernels.reason})"
        ),
    ),
]


# ------------------------------------------------------------------------- Error Bound pass
@pytest.mark.parametrize("epsilon,max_cut", [(0.02, 1000), (0.0, 8)])
def test_error_bound_pass_bounds_the_actual_error(epsilon, max_cut):
    """Every cluster of a cut errs by at most its bound, so a pixel's error against Exact over
    the same lights is at most (cut size) x (its largest bound) = Cut Size x Error Bound x the
    estimate. Both the criterion-bound cuts (eps 2%) and capped cuts (max_cut 8, eps 0) must
    satisfy it, and a capped cut must report a bound above 0 (the cap, not eps, stopped it).

    Guards core/lightcuts.py `_cut_tile`: `np.maximum.at(worst, ent_p, ent_b)` ->
    `np.minimum.at(...)` (the pass becomes 0 everywhere; every other test still passed)."""
    s = many_light_scene(300, ("point", "spot"), res=(24, 18))
    ex = _lum(render(s, direct_only(integrator="exact")).passes["Combined"]).astype(np.float64)
    out = render(s, direct_only(epsilon=epsilon, max_cut=max_cut))
    lc = _lum(out.passes["Combined"]).astype(np.float64)
    size = out.passes["Cut Size"][..., 0].astype(np.float64)
    bound = out.passes["Error Bound"][..., 0].astype(np.float64)
    lit = ex > 1e-6 * ex.max()
    err = np.abs(lc - ex)[lit]
    allowed = (size * bound * lc)[lit]
    assert (err > 1e-4 * ex[lit]).mean() > 0.5  # the cuts really approximate here
    # float32 passes: a relative slack of a few float32 ulps of the pixel.
    assert np.all(err <= allowed * (1 + 1e-5) + 1e-6 * ex[lit])
    if max_cut == 8:
        assert (bound[lit] > 0).mean() > 0.9
    else:
        assert bound.max() <= epsilon * (1 + 1e-6)


# ---------------------------------------------------------------- the 1/8-of-the-room quota
def test_capped_cuts_approach_the_strict_largest_first_order():
    """Where max_cut binds, the wavefront refines only the largest 1/8 of the remaining room per
    round, so its cut approaches the paper's strict largest-first cut (`reference_cut`, a
    max-heap). At eps 0, mean error vs Exact on these 60 points, measured: cap 40 4.5% (strict
    1.25%, 3.6x), cap 60 1.5% (strict 0.46%, 3.2x); spending the whole room in one round gave
    14.8% (12x) and 11.7% (25x).

    Guards core/lightcuts.py `_cut_tile`: `quota = np.where(room < n_cand, np.minimum(room,
    np.maximum(1, room // 8)), room)` -> `np.where(room < n_cand, room, room)` (every other
    test still passed)."""
    s = many_light_scene(600, kinds=("point", "spot"), res=(24, 18))
    tr, pts, sets, forest = _setup(s)
    sub = pts.take(np.random.default_rng(0).choice(len(pts), 60, replace=False))
    ex, _ = exact.exact_direct(sub, sets, tr)
    lit = ex @ LUM > 0

    def err(x):
        return float((np.abs((x - ex) @ LUM)[lit] / (ex @ LUM)[lit]).mean())

    for cap in (40, 60):
        rgb, cut, _, _ = lightcuts.lightcuts_direct(sub, forest, tr, 0.0, cap)
        ref = np.array(
            [lightcuts.reference_cut(forest, sub, i, tr, 0.0, cap)[0] for i in range(len(sub))]
        )
        print(f"cap {cap}: wavefront {100 * err(rgb):.2f}%, strict {100 * err(ref):.2f}%")
        assert cut.max() == cap and cut.mean() > cap - 1  # the cap binds
        assert err(rgb) <= 6.0 * err(ref)


# ----------------------------------------------------- reconstruction: who may vote
# An 8x8 orthographic top view of a floor, 0.1 m per pixel. A thin strip (a quarter pixel wide,
# in the middle of column 3, where no anchor of the pixel's strata can land) lies over the floor,
# in the shadow of a rod; the floor around it is lit by a sun from +x. Every anchor that could
# vote for a strip sample is on the lit floor. Only the similarity filter keeps those votes out
# (the strip samples then get a cut of their own, exact for one light); with a vote, a strip
# sample borrows "visible" and is lit.
PX = 0.1


def _rect(x0, x1, y0, y1, z, tilt=0.0):
    dz = 0.5 * (x1 - x0) * np.tan(tilt)  # tilted about its centre line (along y)
    v = np.array([[x0, y0, z - dz], [x1, y0, z + dz], [x1, y1, z + dz], [x0, y1, z - dz]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _strip_scene(height, tan_elev, tilt=0.0, own_material=False):
    """The strip at `height`; the sun at elevation atan(tan_elev), chosen so that the rod's
    shadow on the strip's plane covers column 3 and on the floor lands 2 px away (column 1)."""
    strip = _rect(-0.0625, -0.0375, -0.6, 0.6, height, tilt)
    rod = _rect(0.2, 0.3, -0.6, 0.6, height + 3 * PX * tan_elev)  # column 6
    floor = _rect(-2.0, 2.0, -2.0, 2.0, 0.0)
    d = np.array([-1.0, 0.0, -tan_elev])
    m = np.eye(4)
    m[:3, 3] = (0.0, 0.0, 5.0)
    cam = dict(to_world=m, plane=(-0.4, 0.4, -0.4, 0.4), ortho=True)
    s = mesh_scene(
        [floor, strip, rod], [sun(d / np.linalg.norm(d), 3.0)], camera=cam, resolution=(8, 8)
    )
    if own_material:
        tri_mat = np.zeros(len(s.triangles), np.int32)
        tri_mat[2:4] = 1  # the strip's two triangles
        s = dataclasses.replace(
            s,
            tri_material=tri_mat,
            mat_diffuse=np.array([[0.8] * 3, [0.5, 0.6, 0.7]]),
            mat_specular=np.zeros((2, 3)),
            mat_exponent=np.zeros(2),
            mat_emission=np.zeros((2, 3)),
            mat_names=np.array(["floor", "strip"], "U64"),
        )
    return s


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("case", ["material", "normal", "distance"])
def test_reconstruction_votes_only_from_similar_anchors(case, path, monkeypatch):
    """Reconstruction cuts take visibility only from anchors on a similar surface: same
    material, normals within ~25 degrees, no farther than three pixel footprints. Each case
    differs from the floor in that one respect only (a strip of another material 1.5 px above
    the floor; the same material tilted 45 degrees; the same material and normal 6 px above), so
    the image equals Exact at the same samples (one sun: every cut is exact) only if that term
    of the filter works.

    Guards core/reconstruction.py `_select_voters`, one case per term (each change alone passed
    every other test): `same = (fp.kd[ai] == sp.kd).all(...) & ...` -> `same = ok` (material;
    27% of the brightest pixel off), `... > 0.9` -> `... > -2.0` (normals; 62%),
    `near = gap <= 3.0 * footprint` -> `near = gap >= 0.0` (distance; 38%); and the same terms
    of core/reconkernels.py `_select` on the compiled path: `same = False` never set, `dot > 0.9`
    -> `dot > -2.0`, `gap <= 3.0 * footprint` -> `gap >= 0.0`."""
    monkeypatch.setattr(kernels, "KERNELS", path)
    args = {
        "material": dict(height=0.15, tan_elev=0.75, own_material=True),
        "normal": dict(height=0.15, tan_elev=0.75, tilt=np.radians(-45)),  # faces the sun
        "distance": dict(height=0.6, tan_elev=3.0),
    }[case]
    s = _strip_scene(**args)
    common = dict(indirect=False, samples=16, filter_type="box", filter_width=1.0)
    ex = _lum(render(s, RenderSettings(integrator="exact", **common)).passes["Combined"])
    out = render(s, RenderSettings(**common))
    rec = _lum(out.passes["Combined"])
    assert out.stats["nonfinite_values"] == 0 and out.stats["kernels"] == path
    # The scene is what the test needs: column 3 (the strip's) is darker than its lit
    # neighbours, i.e. the strip is in shadow while the floor around it is lit.
    assert np.all(ex[:, 3] < 0.9 * ex[:, 4]) and np.all(ex[:, 2] == ex[:, 4])
    np.testing.assert_allclose(rec, ex, rtol=1e-6, atol=1e-7 * ex.max())


# ------------------------------------------------------------------------------- min_votes
def _vote_setup():
    """A floor, a blocker and one point light; camera points under the blocker (in shadow)
    and beside it (lit), and the lit ones' full cuts (the anchors')."""
    s = mesh_scene(
        [quad((0, 0, 0), 8.0), quad((0, 0, 1.0), 0.6)],
        [point((0, 0, 2.0), 10.0)],
        camera=top_camera(height=0.9, half_width=0.8),
        resolution=(16, 16),
    )
    tr = RayTracer(s.vertices, s.triangles)
    pts = camera_points(s, tr)
    sets = direct_light_sets(s, RenderSettings(samples=1))
    forest = build_forest(sets, 10.0, 0)
    ex, _ = exact.exact_direct(pts, sets, tr)
    lum = ex @ LUM
    shadowed = np.nonzero(lum == 0)[0][:4]
    lit = np.nonzero(lum > 0.5 * lum.max())[0][:2]
    assert len(shadowed) == 4 and len(lit) == 2
    anchors = pts.take(lit)
    _, _, _, st = lightcuts.lightcuts_direct(anchors, forest, tr, 0.02, 1000, keep_cut=True)
    assert np.all(st["cut"][2] == 1)  # both anchors saw the light
    return tr, forest, pts.take(shadowed), st["cut"]


@pytest.mark.parametrize("path", PATHS)
def test_one_vote_is_not_a_consensus(path):
    """A sample with a single voter traces its own shadow ray (min_votes = 2): a lit voter must
    not light a sample in shadow. With two agreeing voters the sample takes their visibility
    without a ray -- the saving reconstruction cuts exist for -- even where it is wrong (here,
    on purpose: the samples are in shadow, both voters lit).

    Guards core/reconstruction.py `reconstruct`: deleting `known[n_votes < min_votes] = -1`, or
    `MIN_VOTES = 2` (the default, and what renders pass) -> `1` (one vote; every other test
    still passed), and `n_votes < min_votes` -> `n_votes <= min_votes` (two votes); on the
    compiled path
    core/reconkernels.py `_merge`: `known == NO_VOTE or votes < min_votes` -> `known ==
    NO_VOTE`, or `votes < min_votes` -> `votes <= min_votes`."""
    tr, forest, samples, anchor_cut = _vote_setup()
    k = len(samples)
    base = np.zeros(k, np.int64)
    one = np.stack([np.zeros(k, np.int64), np.full(k, -1)], axis=1)
    rgb, _, rays = reconstruct(
        forest, samples, base, one, anchor_cut, tr, samples.ray_offset, kernels=path
    )
    assert rays == k  # each sample traced its light (one leaf: the cut is the light)
    assert np.all(rgb == 0)  # ... and found it blocked
    two = np.stack([np.zeros(k, np.int64), np.ones(k, np.int64)], axis=1)
    rgb2, _, rays2 = reconstruct(
        forest, samples, base, two, anchor_cut, tr, samples.ray_offset, kernels=path
    )
    assert rays2 == 0 and np.all(rgb2 @ LUM > 0)
    # min_votes is honoured as given: with 1, one voter suffices.
    rgb1, _, rays1 = reconstruct(
        forest, samples, base, one, anchor_cut, tr, samples.ray_offset, min_votes=1, kernels=path
    )
    assert rays1 == 0 and np.allclose(rgb1, rgb2)


# ----------------------------------------------------------------- found by the same search
def test_each_refinement_costs_at_most_one_shadow_ray():
    """A child inherits its parent's representative, and with it the parent's shadow ray: a
    cut of c nodes costs at most c rays (one per root, one per refinement), not ~2c.

    Guards core/lightcuts.py `_cut_tile`: `fresh = np.nonzero(forest.rep[child] != ...)[0]` ->
    `fresh = np.arange(len(child))` (every child traced again: same image, ~2x the rays; every
    other test still passed)."""
    s = many_light_scene(400, ("point", "spot"), res=(20, 15))
    out = render(s, direct_only())
    hit = out.passes["Combined"][..., 3] > 0
    nodes = float(out.passes["Cut Size"][..., 0][hit].sum())
    assert out.stats["cut_mean"] > 20  # the cuts were refined well past the roots
    assert out.stats["shadow_rays"] <= nodes
    assert out.stats["shadow_rays"] >= 0.5 * nodes  # ... and the lights are mostly visible


def test_lights_behind_every_surface_cost_no_shadow_rays():
    """A light whose unshadowed contribution is 0 (behind the surface, whose normals face the
    camera) needs no shadow ray: none is traced, for lightcuts (cut roots and refinements) or
    reconstruction cuts, and the image is black.

    Guards core/lightcuts.py `rep_contributions`: `live = val.max(axis=1) > 0.0` -> `>= 0.0`
    (a ray for every zero pair; same image; every other test still passed)."""
    lights = [
        point((0.3 * np.cos(a), 0.3 * np.sin(a), -0.5), 2.0)
        for a in np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ]
    s = mesh_scene(
        [quad((0, 0, 0), 8.0)],
        lights,
        camera=top_camera(height=2, half_width=0.5),
        resolution=(12, 12),
    )
    for samples in (1, 4):
        out = render(s, direct_only(samples=samples, epsilon=0.0))
        assert out.stats["hits"] == 12 * 12 * samples
        assert out.stats["shadow_rays"] == 0
        assert np.all(out.passes["Combined"][..., :3] == 0)


def test_distance_bound_is_conservative_against_the_rounding_of_the_falloff():
    """For a single light (a point box) the omni and oriented bounds equal the falloff up to
    rounding, and must never fall below it -- with no slack at all: the reference computes
    1 / |d|^2 through a square root, and plain 1 / d^2 is an ulp below it in about a third of
    these 20,000 random pairs (the property tests in test_bounds.py allow 1e-9 of slack, which
    hides that).

    Guards core/bounds.py `_inv_d2`: `(1.0 + _REL_MARGIN) / d2` -> `1.0 / d2` (every other test
    still passed)."""
    from lightcuts_engine.core import bounds
    from lightcuts_engine.core.lightset import NO_CONE, LightSet

    rng = np.random.default_rng(0)
    m = 20000
    pos = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
    pts = rng.normal(size=(m, 3))
    to_p = (pts - pos) / np.linalg.norm(pts - pos, axis=1, keepdims=True)
    idx = np.arange(m)
    for kind in ("omni", "oriented"):
        axes = np.zeros((m, 3)) if kind == "omni" else to_p  # emitters facing the point
        ls = LightSet(kind, pos, axes, np.ones((m, 3)), np.full(m, NO_CONE), np.zeros(m), idx)
        true = ls.incident(idx, pts)[0][:, 0]
        if kind == "omni":
            bound = bounds.omni_bound(pts, pos, pos)
        else:
            bound = bounds.oriented_bound(pts, pos, pos, to_p, np.ones(m))
        assert np.all(true <= bound), kind
        np.testing.assert_allclose(bound, true, rtol=1e-12)  # ... and tight
