"""Blender camera -> image plane, clip range, resolution and crop (border render)."""
from __future__ import annotations

import numpy as np


class CameraError(ValueError):
    pass


def render_size(render):
    """Pixel size after resolution %, as Blender computes it (integer division)."""
    pct = render.resolution_percentage
    return render.resolution_x * pct // 100, render.resolution_y * pct // 100


def crop_region(render, width, height):
    """(x0, y0, x1, y1) of a border render, Blender pixel coordinates (y from the bottom)."""
    if not render.use_border:
        return 0, 0, width, height
    x0 = int(render.border_min_x * width)
    x1 = int(render.border_max_x * width)
    y0 = int(render.border_min_y * height)
    y1 = int(render.border_max_y * height)
    x1, y1 = max(x1, x0 + 1), max(y1, y0 + 1)
    return x0, y0, min(x1, width), min(y1, height)


def image_plane(cam, width, height, aspect_x=1.0, aspect_y=1.0):
    """(xmin, xmax, ymin, ymax) of the frame at distance 1 (perspective) or in world units
    (orthographic), following Blender's viewplane computation: the sensor (or ortho scale) spans
    the fitted dimension, shift is in units of that dimension."""
    fit = cam.sensor_fit
    sensor = cam.sensor_height if fit == "VERTICAL" else cam.sensor_width
    if fit == "AUTO":
        fit = "HORIZONTAL" if aspect_x * width >= aspect_y * height else "VERTICAL"
    view = width * aspect_x if fit == "HORIZONTAL" else height * aspect_y
    if cam.type == "ORTHO":
        size = cam.ortho_scale
    else:
        if cam.lens <= 0:
            raise CameraError(f"camera '{cam.name}': focal length must be positive")
        size = sensor / cam.lens
    pix = size / view
    ycor = aspect_y / aspect_x
    xmin, xmax = -0.5 * width, 0.5 * width
    ymin, ymax = -0.5 * ycor * height, 0.5 * ycor * height
    dx, dy = cam.shift_x * view, cam.shift_y * view
    return np.array([xmin + dx, xmax + dx, ymin + dy, ymax + dy]) * pix


def export_camera(scene, depsgraph, resolution=None):
    """Camera fields of core.Scene as a dict. `resolution` overrides the scene's (w, h)."""
    cam_obj = scene.camera
    if cam_obj is None:
        raise CameraError("the scene has no active camera")
    cam_obj = cam_obj.evaluated_get(depsgraph)
    cam = cam_obj.data
    warnings = []
    if cam.type == "PANO":
        warnings.append(f"camera '{cam_obj.name}': panoramic cameras are not supported, "
                        "rendered as perspective")
    render = scene.render
    width, height = resolution or render_size(render)
    if width < 1 or height < 1:
        raise CameraError(f"resolution {width}x{height} is empty")
    m = np.array(cam_obj.matrix_world, np.float64)
    # Strip scale (Blender cameras ignore it) so the rotation is orthonormal.
    m[:3, :3] /= np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
    if cam.clip_start <= 0 or cam.clip_end <= cam.clip_start:
        raise CameraError(f"camera '{cam_obj.name}': clip start must be > 0 and < clip end")
    fields = dict(
        camera_to_world=m,
        camera_ortho=cam.type == "ORTHO",
        camera_plane=image_plane(cam, width, height, render.pixel_aspect_x,
                                 render.pixel_aspect_y),
        camera_clip=np.array([cam.clip_start, cam.clip_end], np.float64),
        resolution=np.array([width, height], np.int64),
        crop=np.array(crop_region(render, width, height), np.int64),
        film_transparent=bool(render.film_transparent),
    )
    return fields, warnings
