"""The core render: scene arrays -> Frame (lights, VPLs, trees) -> tiles -> passes.

`render(scene, settings)` is what the Blender engine, the command line, tests and benchmarks
call: pipeline.prepare, then pipeline.render_tile for every tile -- on local threads, or on
whatever `run_tiles` the caller gives (a Dask cluster: distributed.py) -- then the Assembly.
Passes come back as float32 images, rows top-down, shaped (h, w, channels).
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor

from .pipeline import Assembly, Frame, prepare, render_tile
from .scene import Scene

# The settings and the output are render()'s own types (defined apart so the pipeline and the
# Blender properties can import them without the driver).
from .settings import BACKGROUND_DEPTH, PASSES, RANGES, RenderOutput, RenderSettings  # noqa: F401


def local_tiles(threads: int):
    """run_tiles on this machine's threads, results in tile order (top row first, as a single
    thread gives them: progress and an interrupt keep the same tiles whatever the timing), with
    at most 2 tiles in flight per thread (bounded memory; a stop request is seen within a tile
    or two). The heavy parts of a tile release the GIL (Embree, the numba kernels, NumPy's
    large loops)."""

    def run(frame: Frame, tiles, should_stop):
        tiles = list(tiles)
        if threads <= 1:
            for i, tile in enumerate(tiles):
                if i and should_stop():
                    return
                yield render_tile(frame, tile)
            return
        with ThreadPoolExecutor(max_workers=threads) as pool:
            queue, pending = iter(tiles), deque()
            try:
                while True:
                    while len(pending) < 2 * threads:
                        tile = next(queue, None)
                        if tile is None:
                            break
                        pending.append(pool.submit(render_tile, frame, tile))
                    if not pending:
                        return
                    yield pending.popleft().result()
                    if should_stop():
                        return
            finally:  # stopped, or the consumer went away: drop what has not started
                for f in pending:
                    f.cancel()

    return run


def render(
    scene: Scene,
    settings: RenderSettings | None = None,
    on_tile=None,
    should_stop=None,
    tile_size: int = 128,
    run_tiles=None,
) -> RenderOutput:
    """Render the scene's crop. After each tile on_tile(done, total, (x0, y0, w, h), images,
    stats) is called with the images filled so far, and should_stop() is polled: when it
    returns True the finished tiles are kept, the rest stay empty (background), and
    stats["cancelled"] is True. run_tiles(frame, tiles, should_stop) -> TileResults in any
    order (default: local_tiles(settings.thread_count))."""
    settings = settings or RenderSettings()
    t0 = time.perf_counter()
    frame = prepare(scene, settings, tile_size)
    should_stop = should_stop or (lambda: False)
    run_tiles = run_tiles or local_tiles(settings.thread_count)
    asm = Assembly(frame)
    total = len(frame.tiles)
    results = run_tiles(frame, frame.tiles, should_stop)
    try:
        for result in results:
            asm.add(result)
            if on_tile is not None:
                t1 = time.perf_counter()
                on_tile(len(asm.done), total, result.tile, asm.images, asm.stats(cuts=False))
                asm.seconds["display"] = asm.seconds.get("display", 0.0) + time.perf_counter() - t1
            if len(asm.done) < total and should_stop():
                break
    finally:  # closing run_tiles drops the tiles not started (running ones finish)
        close = getattr(results, "close", None)
        if close is not None:
            close()
    cancelled = len(asm.done) < total
    out = asm.finish(cancelled=cancelled)
    # Stage times are summed over threads (CPU-seconds per stage); the total is the wall time.
    out.stats["seconds"]["total"] = time.perf_counter() - t0
    out.stats["threads"] = settings.thread_count
    return out
