"""Anti-aliasing samples and reconstruction cuts against full lightcuts and the exact sum."""

import numpy as np
import pytest

from lightcuts_engine.core.forest import build_forest
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.sampling import sample_offsets
from lightcuts_engine.core.scenes import many_light_scene

from .test_lightcuts import _lum


def test_sample_offsets_are_stratified_reproducible_and_inside_the_filter():
    ids = np.arange(100)
    a = sample_offsets(ids, 16, seed=1, filter_type="box", width=1.0)
    b = sample_offsets(ids, 16, seed=1, filter_type="box", width=1.0)
    assert a.tobytes() == b.tobytes()
    assert np.all((a >= 0) & (a < 1))
    cells = (a[0] * 4).astype(int)  # one sample per 4x4 stratum
    assert len({tuple(c) for c in cells}) == 16
    bh = sample_offsets(ids, 64, seed=1, width=1.5)
    assert np.all(np.abs(bh - 0.5) <= 0.75) and abs(bh.mean() - 0.5) < 0.01
    assert np.all(sample_offsets(ids, 1) == 0.5)


def test_forest_intervals_nest_like_the_tree():
    s = many_light_scene(300)
    from lightcuts_engine.core.conversion import direct_light_sets

    f = build_forest(direct_light_sets(s, RenderSettings(samples=1)), 10.0)
    tin, tout = f.intervals()
    inner = np.nonzero(f.left >= 0)[0]
    for child in (f.left[inner], f.right[inner]):
        assert np.all((tin[inner] < tin[child]) & (tout[child] <= tout[inner]))
    assert len(np.unique(tin)) == len(tin)


def test_reconstruction_cuts_trace_far_fewer_rays_at_the_same_error():
    # 400 lights (was 800): the same margins (4.2x fewer rays, error ratio 0.83; at 800 3.8x
    # and 0.85) for half the exact reference, which was most of this test's time.
    s = many_light_scene(400, ("point", "spot"), res=(48, 36), suns=2)
    common = dict(indirect=False, samples=16)
    ex = _lum(render(s, RenderSettings(integrator="exact", **common)).passes["Combined"])
    full = render(s, RenderSettings(sample_cuts="per_sample", **common))
    rec = render(s, RenderSettings(sample_cuts="reconstruction", **common))
    lit = ex > 1e-6 * ex.max()

    def err(out):
        return float((np.abs(_lum(out.passes["Combined"]) - ex)[lit] / ex[lit]).mean())

    fewer = full.stats["shadow_rays_per_sample"] / rec.stats["shadow_rays_per_sample"]
    print(
        f"16 spp: full cuts {full.stats['shadow_rays_per_sample']:.1f} rays/sample, error "
        f"{100 * err(full):.3f}%; reconstruction {rec.stats['shadow_rays_per_sample']:.1f} "
        f"rays/sample ({fewer:.1f}x fewer), error {100 * err(rec):.3f}%"
    )
    assert fewer >= 3.0
    assert err(rec) <= 1.5 * err(full)
    assert rec.stats["nonfinite_values"] == 0


def test_antialiasing_converges_to_the_exact_pixel_average():
    """Edges: at 64 samples the box-filtered Exact image is the pixel-area average; lightcuts
    with reconstruction cuts stays within 1% of it on average."""
    s = many_light_scene(300, ("point",), res=(16, 12))
    common = dict(indirect=False, samples=64, filter_type="box", filter_width=1.0)
    ex = _lum(render(s, RenderSettings(integrator="exact", **common)).passes["Combined"])
    lc = _lum(render(s, RenderSettings(**common)).passes["Combined"])
    lit = ex > 1e-6 * ex.max()
    assert (np.abs(lc - ex)[lit] / ex[lit]).mean() <= 0.01
    centre = _lum(
        render(s, RenderSettings(samples=1, integrator="exact", indirect=False)).passes["Combined"]
    )
    assert np.abs(centre - ex).max() > 0  # the samples really moved off the pixel centres


@pytest.mark.parametrize(
    "bad", [dict(samples=0), dict(filter_type="gauss"), dict(filter_width=0.0)]
)
def test_bad_sampling_settings_are_refused(bad):
    with pytest.raises(ValueError):
        RenderSettings(**bad)
