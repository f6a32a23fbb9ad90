"""The RenderEngine: a thin facade. Export the depsgraph, run the core, write the passes.

Nothing raised from export to the last pass may escape `render`: an exception leaving a
RenderEngine callback makes Blender write a half-built result and crash (exit 139, measured on
4.2 and 5.3). Every failure therefore ends here in one report line, `error_set` and a cleanly
ended result; an interrupt (Ctrl-C, or the command line's SIGTERM) behaves like Esc.
"""

import time
import traceback

import bpy
import numpy as np

from . import session
from .core import kernels
from .core.heatmap import heatmap
from .core.render import PASSES, render
from .core.report import message_line, render_report
from .distributed import source_digest
from .export import export_scene
from .properties import render_settings


def _rect_flat(image, rw, rh):
    """A core image (top-down rows) as the flat float32 sequence Blender's bottom-up rect takes.
    foreach_set with it costs ~0.7 ms per 640x480 pass; `pass.rect = array` 117 ms (4.2) /
    540 ms (5.3), measured (GUIDE section 7)."""
    img = np.asarray(image).reshape(rh, rw, -1)[::-1]
    with np.errstate(over="ignore", invalid="ignore"):
        flat = np.ascontiguousarray(img, np.float32).ravel()
    # Only the finished-tiles path of an interrupt hands us unchecked float64 images; the core's
    # passes are already finite.
    if not np.isfinite(flat).all():
        flat = np.where(np.isfinite(flat), flat, np.float32(0.0))
    return flat


class LightcutsRenderEngine(bpy.types.RenderEngine):
    bl_idname = "LIGHTCUTS"
    bl_label = "Lightcuts"
    bl_use_preview = False
    bl_use_postprocess = True
    bl_use_shading_nodes_custom = False

    def __init__(self, *args, **kwargs):
        # Blender 4.4+: a RenderEngine that defines __init__ must pass everything on.
        super().__init__(*args, **kwargs)

    def update_render_passes(self, scene=None, renderlayer=None):
        for name, channels, chan_id, kind in PASSES:
            self.register_pass(scene, renderlayer, name, channels, chan_id, kind)

    def render(self, depsgraph):
        # What the caller asked and where the outcome goes (session.py); state the failure
        # paths need: the open result and the images of the finished tiles.
        self._request = req = session.current()
        self._result, self._tiles = None, None
        try:
            self._render(depsgraph)
        except KeyboardInterrupt as e:
            req.interrupt, req.error_kind = e, "interrupted"
            kept = self._end_with_finished_tiles()
            self.report({"WARNING"}, f"Lightcuts: interrupted ({kept})")
            self.update_stats("", f"Lightcuts | interrupted ({kept})")
        except Exception as e:
            user = isinstance(e, ValueError)  # bad input / refused settings: the user's to fix
            req.error_kind = "input" if user else "internal"
            req.error = message_line(e) if user else f"{type(e).__name__}: {message_line(e)}"
            if not user:
                req.traceback = traceback.format_exc()
            self._end_result(cancel=True)
            message = f"Lightcuts: {'' if user else 'internal error: '}{req.error}"
            self.report({"ERROR"}, message)
            self.error_set(message)
        except BaseException:  # SystemExit and the like: end cleanly, then let it go
            self._end_result(cancel=True)
            raise

    def _stage(self, name):
        if self._request.stage is not None:
            self._request.stage(name)

    def _end_result(self, cancel=False):
        result, self._result = self._result, None
        if result is not None:
            self.end_result(result, cancel=cancel)

    def _end_with_finished_tiles(self) -> str:
        """Esc semantics for an interrupt: write what the finished tiles hold, end the result.
        A tile's pixels are written only after the whole tile is computed, so an interrupt
        inside a tile leaves that tile empty (background)."""
        if self._result is None:
            return "nothing rendered"
        done, total = 0, 0
        if self._tiles is not None:
            done, total, images, passes, rw, rh, scale = self._tiles
            try:
                images = dict(images)
                images["Cut Heatmap"] = heatmap(images["Cut Size"][:, 0], scale)[0]
                for name, image in images.items():
                    if name in passes:
                        passes[name].rect.foreach_set(_rect_flat(image, rw, rh))
            except KeyboardInterrupt:  # a second Ctrl-C: give up on the pixels, still end
                pass
        self._end_result()
        return f"{done} of {total} tiles kept" if total else "nothing rendered"

    def _render(self, depsgraph):
        req = self._request
        scene = depsgraph.scene
        if req.output is not None and req.exported is not None:
            # Rendered elsewhere from this export: only the files are written here.
            core_scene, settings, warnings = req.exported
        else:
            self._stage("export")
            core_scene, warnings = export_scene(depsgraph, engine=self)
            settings = render_settings(scene.lightcuts, scene.render)
        for w in warnings:
            self.report({"WARNING"}, f"Lightcuts: {w}")
        self.update_stats("", "Lightcuts | rendering")
        req.scene, req.settings, req.warnings = core_scene, settings, list(warnings)
        if req.export_only:
            req.stats = {"warnings": list(warnings)}
            return

        width, height = (int(v) for v in core_scene.resolution)
        self._result = result = self.begin_result(
            0, 0, width, height, layer=depsgraph.view_layer.name
        )
        rw, rh = result.resolution_x, result.resolution_y
        passes = {p.name: p for p in result.layers[0].passes}
        if (rh, rw) != tuple(int(v) for v in core_scene.crop_size[::-1]):
            raise RuntimeError(
                f"render region {rw}x{rh} is not the exported crop {core_scene.crop_size}"
            )
        # Headless (command line, farms) nothing shows the growing image: copying it into
        # Blender after tiles cost 124 s of a 456 s 1920x1080 render, measured.
        display = not bpy.app.background
        t0 = time.perf_counter()
        shown = [0.0]

        def on_tile(done, total, tile, images, stats):
            self._tiles = (done, total, images, passes, rw, rh, settings.heatmap_scale)
            now = time.perf_counter()
            if display and (now - shown[0] >= 3.0 or done == total):
                # At most every 3 s: update_result redraws the image editor (tile-sized
                # results opened beside the frame's crash Blender 4.2).
                passes["Combined"].rect.foreach_set(_rect_flat(images["Combined"], rw, rh))
                self.update_result(result)
                shown[0] = time.perf_counter()
            self.update_progress(done / total)
            cuts = images["Cut Size"][:, 0]
            cuts = cuts[cuts > 0]
            line = f"Lightcuts | Tile {done}/{total}"
            if len(cuts):
                line += f" | mean cut {cuts.mean():.0f}"
            self.update_stats("", line + f" | {time.perf_counter() - t0:.1f} s")
            if req.progress is not None:
                req.progress(done, total, time.perf_counter() - t0)

        self._stage("render")
        output = req.output  # rendered elsewhere (a cluster): only written here
        if output is None:
            if kernels.pending():
                # The first render of a session imports numba and compiles (or loads from the
                # cache) the cut kernels: seconds with nothing else on screen. The first tile's
                # line replaces this one, so it also covers the compile inside the first cut.
                self.update_stats("", "Lightcuts | compiling kernels")
                kernels.load()
            output = render(
                core_scene,
                settings,
                on_tile=on_tile,
                should_stop=self.test_break,
                run_tiles=req.run_tiles,
            )
        # The core's own notes (values it clamped or zeroed), reported like export warnings.
        core_warnings = list(getattr(output, "warnings", None) or [])
        for w in core_warnings:
            self.report({"WARNING"}, f"Lightcuts: {w}")
        warnings = list(warnings) + core_warnings
        output.stats["warnings"] = warnings
        t_copy = time.perf_counter()
        for name, image in output.passes.items():
            if name in passes:
                passes[name].rect.foreach_set(_rect_flat(image, rw, rh))
        output.stats["seconds"]["pass_copy"] = time.perf_counter() - t_copy
        self._tiles = None
        self._end_result()
        req.stats, req.warnings = output.stats, warnings
        req.report = render_report(
            output.stats,
            settings,
            warnings,
            {
                "blender": bpy.app.version_string,
                # SHA-256 of the sources that make the pixels (the digest a cluster's workers
                # must match): two renders to compare name the code that ran them (~2 ms).
                "sources": source_digest(),
                "scene": scene.name,
                "frame": scene.frame_current,
                "resolution": [width, height],
                "crop": [int(v) for v in core_scene.crop],
            },
        )
        session.remember_report(req.report)
        st = output.stats
        line = f"Lightcuts | {st['seconds']['total']:.2f} s"
        if "cut_mean" in st:
            hr = st["heatmap_range"]
            line += (
                f" | mean cut {st['cut_mean']:.0f} (p99 {st['cut_p99']:.0f})"
                f" | heatmap {hr['scale']} {hr['min']:.0f}..{hr['max']:.0f}"
            )
        if "kernels" in st:
            line += f" | kernels {st['kernels']}"
        if st.get("samples", 1) > 1 and "sample_cuts" in st:
            line += f" | {st['sample_cuts'].replace('_', '-')} cuts"
        self.update_stats("", line)
