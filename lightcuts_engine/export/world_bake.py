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

BAKE_SAMPLES = 16  # box-filtered over each texel: a texel's mean radiance, not a point sample


class BakeUnavailable(Exception):
    pass


def bake_world(world, width, height, samples=BAKE_SAMPLES):
    """(height, width, 3) float32 radiance of `world`, rows top-down (row 0 = zenith)."""
    if not bpy.app.background:
        raise BakeUnavailable("the Cycles world bake runs only in background renders")
    world = getattr(world, "original", world)
    folder = tempfile.mkdtemp(prefix="lightcuts-world-")
    path = os.path.join(folder, "world.exr")
    scene = bpy.data.scenes.new(".lightcuts world bake")
    cam = bpy.data.cameras.new(".lightcuts world bake")
    obj = bpy.data.objects.new(".lightcuts world bake", cam)
    image = None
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
        r.filepath = path
        r.image_settings.file_format = "OPEN_EXR"
        r.image_settings.color_depth = "32"
        c = scene.cycles
        c.device = "CPU"
        c.samples = samples
        c.use_adaptive_sampling = False
        c.use_denoising = False
        c.pixel_filter_type = "BOX"
        c.filter_width = 1.0
        c.seed = 0
        ret = bpy.ops.render.render(scene=scene.name, write_still=True)
        if "FINISHED" not in ret or not os.path.exists(path):
            raise BakeUnavailable("the Cycles world render did not finish")
        image = bpy.data.images.load(path, check_existing=False)
        buf = np.empty(width * height * image.channels, np.float32)
        image.pixels.foreach_get(buf)
        px = buf.reshape(height, width, image.channels)[::-1, :, :3]  # bottom-up -> top-down
        return np.ascontiguousarray(px, np.float32)
    except RuntimeError as e:  # an operator error is a RuntimeError carrying Blender's message
        raise BakeUnavailable(str(e).strip().splitlines()[-1]) from None
    finally:
        if image is not None:
            bpy.data.images.remove(image)
        bpy.data.scenes.remove(scene)
        bpy.data.objects.remove(obj)
        bpy.data.cameras.remove(cam)
        shutil.rmtree(folder, ignore_errors=True)
