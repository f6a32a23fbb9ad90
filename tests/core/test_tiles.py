"""Tiled rendering: progress callbacks, cancellation keeps finished tiles, tiling is invisible."""

import numpy as np

from lightcuts_engine.core.pipeline import tiles_of
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import many_light_scene


def test_tiles_cover_the_crop_once():
    s = many_light_scene(50, res=(70, 45))
    seen = np.zeros((45, 70), int)
    for x, y, w, h in tiles_of(s, 32):
        seen[y : y + h, x : x + w] += 1
    assert np.all(seen == 1)


def test_tile_size_does_not_change_a_byte():
    s = many_light_scene(300, res=(50, 37))
    a = render(s, RenderSettings(samples=1, vpl_count=500), tile_size=64).passes
    b = render(s, RenderSettings(samples=1, vpl_count=500), tile_size=16).passes
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_progress_and_cancel_keep_the_finished_tiles():
    s = many_light_scene(300, res=(48, 32))
    settings = RenderSettings(samples=1, indirect=False)
    full = render(s, settings, tile_size=16).passes["Combined"]
    calls = []

    def on_tile(done, total, rect, images, stats):
        calls.append((done, total, rect))

    out = render(s, settings, tile_size=16, on_tile=on_tile, should_stop=lambda: len(calls) >= 2)
    assert [c[0] for c in calls] == [1, 2] and calls[0][1] == 6
    assert out.stats["cancelled"] and out.stats["tiles_done"] == 2
    img = out.passes["Combined"]
    np.testing.assert_array_equal(img[:16, :32], full[:16, :32])  # the two finished tiles
    assert np.all(img[16:, :, :3] == 0) and np.all(img[:16, 32:, :3] == 0)
    assert out.stats["nonfinite_values"] == 0
