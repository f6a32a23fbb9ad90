"""The RenderEngine: a thin facade. Export the depsgraph, run the core, write the passes."""

import time

import bpy
import numpy as np

from .core.render import PASSES, render
from .core.report import render_report
from .export import ExportError, export_scene
from .properties import render_settings


class LightcutsRenderEngine(bpy.types.RenderEngine):
    bl_idname = "LIGHTCUTS"
    bl_label = "Lightcuts"
    bl_use_preview = False
    bl_use_postprocess = True
    bl_use_shading_nodes_custom = False

    # The last render's core scene and statistics, for the command line's report and for tests
    # (Blender's Render Result has no pixels in background mode).
    last_scene = None
    last_stats = None
    last_error = None
    last_report = None
    # Set by the command line's `tree`: export through the render depsgraph, then stop.
    export_only = False
    # Set by the command line: called as progress(done, total, seconds) after every tile.
    progress = None

    def __init__(self, *args, **kwargs):
        # Blender 4.4+: a RenderEngine that defines __init__ must pass everything on.
        super().__init__(*args, **kwargs)

    def update_render_passes(self, scene=None, renderlayer=None):
        for name, channels, chan_id, kind in PASSES:
            self.register_pass(scene, renderlayer, name, channels, chan_id, kind)

    def render(self, depsgraph):
        scene = depsgraph.scene
        try:
            core_scene, warnings = export_scene(depsgraph)
            settings = render_settings(scene.lightcuts, scene.render)
        except (ExportError, ValueError) as e:
            type(self).last_error = str(e)
            self.report({"ERROR"}, f"Lightcuts: {e}")
            self.error_set(f"Lightcuts: {e}")
            return
        for w in warnings:
            self.report({"WARNING"}, f"Lightcuts: {w}")
        self.update_stats("", "Lightcuts | rendering")
        type(self).last_scene = core_scene
        if type(self).export_only:
            type(self).last_stats = {"warnings": warnings}
            return

        width, height = (int(v) for v in core_scene.resolution)
        result = self.begin_result(0, 0, width, height, layer=depsgraph.view_layer.name)
        rw, rh = result.resolution_x, result.resolution_y
        passes = {p.name: p for p in result.layers[0].passes}
        if (rh, rw) != tuple(int(v) for v in core_scene.crop_size[::-1]):
            self.report({"ERROR"}, f"Lightcuts: internal error, render region {rw}x{rh} is not "
                        f"the exported crop {core_scene.crop_size}")
            self.end_result(result)
            return
        t0 = time.perf_counter()

        def rect(image):
            # Core images are top-down rows; Blender's rect is bottom-up.
            return np.ascontiguousarray(image.reshape(rh, rw, -1)[::-1].reshape(rw * rh, -1),
                                        np.float32)

        shown = [0.0]

        def on_tile(done, total, tile, images, stats):
            # Show the image as it grows: Combined, at most every 3 s (copying the frame's rect
            # into Blender costs ~0.2 s at 640x480, measured; tile-sized results opened beside
            # the frame's crash Blender 4.2).
            now = time.perf_counter()
            if now - shown[0] >= 3.0 or done == total:
                passes["Combined"].rect = rect(images["Combined"])
                self.update_result(result)
                shown[0] = time.perf_counter()
            self.update_progress(done / total)
            cuts = images["Cut Size"][:, 0]
            cuts = cuts[cuts > 0]
            line = f"Lightcuts | Tile {done}/{total}"
            if len(cuts):
                line += f" | mean cut {cuts.mean():.0f}"
            self.update_stats("", line + f" | {time.perf_counter() - t0:.1f} s")
            if type(self).progress is not None:
                type(self).progress(done, total, time.perf_counter() - t0)

        output = render(core_scene, settings, on_tile=on_tile, should_stop=self.test_break)
        output.stats["warnings"] = warnings
        type(self).last_stats = output.stats
        type(self).last_report = render_report(output.stats, settings, warnings, {
            "blender": bpy.app.version_string, "scene": scene.name,
            "frame": scene.frame_current, "resolution": [width, height],
            "crop": [int(v) for v in core_scene.crop]})
        for name, image in output.passes.items():
            if name in passes:
                passes[name].rect = rect(image)
        self.end_result(result)
        st = output.stats
        line = f"Lightcuts | {st['seconds']['total']:.2f} s"
        if "cut_mean" in st:
            hr = st["heatmap_range"]
            line += (f" | mean cut {st['cut_mean']:.0f} (p99 {st['cut_p99']:.0f})"
                     f" | heatmap {hr['scale']} {hr['min']:.0f}..{hr['max']:.0f}")
        self.update_stats("", line)
