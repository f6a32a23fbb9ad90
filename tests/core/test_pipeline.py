"""The pipeline: prepare -> render_tile (pure) -> assemble, the same bytes however tiles run."""

import pickle

from lightcuts_engine.core import budget, kernels
from lightcuts_engine.core.pipeline import assemble, prepare, render_tile
from lightcuts_engine.core.render import RenderSettings, local_tiles, render
from lightcuts_engine.core.scenes import many_light_scene


def _same(a, b):
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


def _settings(**kw):
    return RenderSettings(vpl_count=400, threads=1, **kw)


def test_tiles_in_any_order_assemble_to_the_render():
    """render() is prepare + render_tile per tile + assemble: the same bytes with the tiles
    rendered in reverse order, and with anti-aliasing (reconstruction cuts) too."""
    s = many_light_scene(200, res=(40, 30))
    for kw in ({}, {"samples": 4}):
        settings = _settings(**kw)
        whole = render(s, settings, tile_size=16)
        frame = prepare(s, settings, tile_size=16)
        assert len(frame.tiles) == 6
        results = [render_tile(frame, t) for t in reversed(frame.tiles)]
        out = assemble(frame, results)
        _same(whole.passes, out.passes)
        assert not out.stats["cancelled"]
        assert out.stats["shadow_rays"] == whole.stats["shadow_rays"] > 0
        assert out.stats["cut_mean"] == whole.stats["cut_mean"]


def test_render_tile_is_pure():
    """The same frame and tile give the same bytes, again and in another tile order (no state
    carried from one tile to the next)."""
    s = many_light_scene(200, res=(40, 30))
    frame = prepare(s, _settings(samples=4), tile_size=16)
    first = render_tile(frame, 3)
    for t in (0, 5, 1):
        render_tile(frame, t)
    again = render_tile(frame, frame.tiles[3])
    _same(first.passes, again.passes)
    assert first.shadow_rays == again.shadow_rays and first.tile == again.tile
    if kernels.compiled() is not None:
        # ... with the compiled cuts' buffers kept from tile to tile (one pool for this thread,
        # its contents stale from the previous tile)
        assert len(frame.cut_pools) == 1


def test_a_pickled_frame_renders_the_same_bytes():
    """What a Dask worker gets: the frame pickled without its Embree scene, which the worker
    builds on first use."""
    s = many_light_scene(200, res=(40, 30))
    frame = prepare(s, _settings(), tile_size=16)
    local = render_tile(frame, 2)
    data = pickle.dumps(frame)
    shipped = pickle.loads(data)
    assert shipped._tracers == {} and shipped.cut_pools == {}
    remote = render_tile(shipped, 2)
    _same(local.passes, remote.passes)
    assert remote.embree_rays == local.embree_rays > 0
    result = pickle.loads(pickle.dumps(remote))  # the result travels back
    _same(local.passes, result.passes)


def test_thread_count_does_not_change_a_byte():
    s = many_light_scene(300, res=(50, 37))
    one = render(s, _settings(), tile_size=16)
    two = render(s, RenderSettings(vpl_count=400, threads=2), tile_size=16)
    _same(one.passes, two.passes)
    assert one.stats["shadow_rays"] == two.stats["shadow_rays"]
    assert two.stats["threads"] == 2


def test_local_tiles_stop_without_starting_the_rest():
    """A stop request keeps at most the tiles already running: of 48 tiles on 2 threads, the
    consumer that stops after the first result sees no more than the 4 in flight."""
    s = many_light_scene(50, res=(64, 48))
    frame = prepare(s, _settings(indirect=False), tile_size=8)
    seen = []
    gen = local_tiles(2)(frame, frame.tiles, lambda: len(seen) >= 1)
    for r in gen:
        seen.append(r)
    assert 1 <= len(seen) <= 4 < len(frame.tiles)


def test_memory_estimate_counts_a_tile_per_thread():
    s = many_light_scene(50, res=(256, 256))
    one = budget.estimate(s, RenderSettings(samples=1, threads=1))
    two = budget.estimate(s, RenderSettings(samples=1, threads=2))
    assert two.parts["samples=1"] == 2 * one.parts["samples=1"]
    small = many_light_scene(50, res=(16, 16))  # one tile: a second thread has nothing to do
    assert (
        budget.estimate(small, RenderSettings(samples=1, threads=2)).parts["samples=1"]
        == budget.estimate(small, RenderSettings(samples=1, threads=1)).parts["samples=1"]
    )


def test_anti_aliasing_without_lights_renders_black_not_an_error():
    """No light at all (an empty forest) with several samples: the reconstruction has no cuts
    to reuse, and the image is the emission alone (here: black), not a KeyError."""
    from lightcuts_engine.core.scenes import mesh_scene, quad

    s = mesh_scene([quad((0, 0, 0), 4.0)], [])
    out = render(s, RenderSettings(samples=4, threads=1))
    assert out.stats["shadow_rays"] == 0
    assert not out.passes["Combined"][..., :3].any()
    assert (out.passes["Combined"][..., 3] == 1).all()


def test_anchors_one_per_pixel_below_eight_samples_two_from_eight():
    """Reconstruction anchors (full cuts): sample 0 of each pixel, plus sample S // 2 from
    SECOND_ANCHOR_FROM samples on; every other sample is reconstructed."""
    from lightcuts_engine.core.pipeline import SECOND_ANCHOR_FROM
    from lightcuts_engine.core.scenes import mesh_scene, point, quad

    lights = [point((0.3 * k - 1.0, 0.2, 1.0 + 0.1 * k), 1.0) for k in range(8)]
    s = mesh_scene([quad((0, 0, 0), 20.0)], lights, resolution=(16, 16))  # all floor
    for samples, per_pixel in ((4, 1), (SECOND_ANCHOR_FROM, 2), (16, 2)):
        frame = prepare(s, _settings(samples=samples, indirect=False), tile_size=16)
        r = render_tile(frame, 0)
        assert r.hits == 16 * 16 * samples
        assert len(r.cut_sizes) == 16 * 16 * per_pixel, samples
