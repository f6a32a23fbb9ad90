"""Any world node tree -> an equirectangular radiance map, rendered by Cycles itself.

Cycles knows every world node (Sky Texture, gradients, Mix, Math, ...); rather than re-implement
them, the exporter renders the world alone with a panoramic equirectangular camera into a
temporary EXR and reads it back. Measured (bpy 4.2.23 and 5.3.0): a render of another scene from
inside RenderEngine.render works headless (`bpy.ops.render.render(scene=...)` returns FINISHED
and writes the file; the outer render's result is unaffected), 512x256 at 16 samples takes ~2 s
on this 2-core machine; with the camera rotated (90°, 0, -90°) the map's pixel (row, column) is
the Blender/Cycles equirectangular convention exactly (a baked Environment Texture equals its
source image to 1e-4). Outside background mode (the UI renders in a job thread, where operators
must not run) the bake is not attempted.

A sun disc (Sky Texture) is smaller than a texel: at 16 samples per texel its energy is a coin
toss (measured: +15% irradiance from a 35° sun at 512x256, 0.0% at 256 samples), so texels far
brighter than the rest are rendered again through a render border with REFINE_SAMPLES.

The camera sees what camera rays see: a world that differs for other ray types (Light Path node)
is baked as the camera sees it (warned by the caller).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile

import bpy
import numpy as np

from ..core.conversion import LUMINANCE

BAKE_SAMPLES = 16  # box-filtered over each texel: a texel's mean radiance, not a point sample
REFINE_SAMPLES = 1024  # for the few texels holding a sun disc
HOT = 100.0  # a texel this many times the median luminance is re-rendered ...
HOT_MAX_FRACTION = 0.002  # ... when such texels are few (a disc, not a bright image region)


class BakeUnavailable(Exception):
    pass


def _hot_box(img):
    """(row0, row1, col0, col1) inclusive around the texels far brighter than the rest, padded
    by one texel; None when there are none, too many, or their box is over 1% of the map."""
    lum = img @ LUMINANCE.astype(np.float32)
    med = float(np.median(lum))
    hot = lum > HOT * max(med, 1e-30)
    if not hot.any() or hot.mean() > HOT_MAX_FRACTION:
        return None
    rows, cols = np.nonzero(hot)
    h, w = lum.shape
    box = (
        max(rows.min() - 1, 0),
        min(rows.max() + 1, h - 1),
        max(cols.min() - 1, 0),
        min(cols.max() + 1, w - 1),
    )
    # Spread-out hot texels (two suns, the seam) would make the border most of the map: skip.
    if (box[1] - box[0] + 1) * (box[3] - box[2] + 1) > 0.01 * h * w:
        return None
    return box


def bake_world(world, width, height, samples=BAKE_SAMPLES, refine=True):
    """(height, width, 3) float32 radiance of `world`, rows top-down (row 0 = zenith)."""
    if not bpy.app.background:
        raise BakeUnavailable("the Cycles world bake runs only in background renders")
    world = getattr(world, "original", world)
    folder = tempfile.mkdtemp(prefix="lightcuts-world-")
    scene = bpy.data.scenes.new(".lightcuts world bake")
    cam = bpy.data.cameras.new(".lightcuts world bake")
    obj = bpy.data.objects.new(".lightcuts world bake", cam)
    try:
        scene.world = world
        cam.type = "PANO"
        if hasattr(cam, "panorama_type"):  # 4.0+: on the camera (before: cam.cycles)
            cam.panorama_type = "EQUIRECTANGULAR"
        else:
            cam.cycles.panorama_type = "EQUIRECTANGULAR"
        scene.collection.objects.link(obj)
        scene.camera = obj
        obj.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)
        r = scene.render
        try:
            r.engine = "CYCLES"
        except TypeError:  # the enum refuses an engine that is not registered
            raise BakeUnavailable("Cycles is not available") from None
        r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
        r.use_border = False
        r.film_transparent = False
        r.use_file_extension = False
        r.image_settings.file_format = "OPEN_EXR"
        r.image_settings.color_depth = "32"
        c = scene.cycles
        c.device = "CPU"
        c.use_adaptive_sampling = False
        c.use_denoising = False
        c.pixel_filter_type = "BOX"
        c.filter_width = 1.0
        c.seed = 0
        img = _render(scene, os.path.join(folder, "world.exr"), samples)
        box = _hot_box(img) if refine else None
        if box is not None:
            r0, r1, c0, c1 = box
            # Border in Blender's pixel coordinates (y from the bottom), on texel edges; the
            # uncropped result holds the re-rendered texels in place and zeros elsewhere.
            r.use_border, r.use_crop_to_border = True, False
            r.border_min_x, r.border_max_x = c0 / width, (c1 + 1) / width
            r.border_min_y, r.border_max_y = (height - 1 - r1) / height, (height - r0) / height
            from .camera import crop_region  # the texels Blender actually renders

            x0, y0, x1, y1 = crop_region(r, width, height)
            hot = _render(scene, os.path.join(folder, "hot.exr"), REFINE_SAMPLES)
            rows = slice(height - y1, height - y0)
            img[rows, x0:x1] = hot[rows, x0:x1]
        return img
    except RuntimeError as e:  # an operator error is a RuntimeError carrying Blender's message
        raise BakeUnavailable(str(e).strip().splitlines()[-1]) from None
    finally:
        bpy.data.scenes.remove(scene)
        bpy.data.objects.remove(obj)
        bpy.data.cameras.remove(cam)
        shutil.rmtree(folder, ignore_errors=True)


def _render(scene, path, samples):
    scene.cycles.samples = samples
    scene.render.filepath = path
    ret = bpy.ops.render.render(scene=scene.name, write_still=True)
    if "FINISHED" not in ret or not os.path.exists(path):
        raise BakeUnavailable("the Cycles world render did not finish")
    image = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = image.size
        buf = np.empty(w * h * image.channels, np.float32)
        image.pixels.foreach_get(buf)
        px = buf.reshape(h, w, image.channels)[::-1, :, :3]  # bottom-up -> top-down
        return np.ascontiguousarray(px, np.float32)
    finally:
        bpy.data.images.remove(image)
