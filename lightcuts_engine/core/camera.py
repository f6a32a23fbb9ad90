"""Camera rays and the inverse projection, in Blender's camera model.

The image plane (`Scene.camera_plane`, computed by export/camera.py from sensor fit, lens or ortho
scale, shift and pixel aspect) spans the full frame; pixels are sampled at their centres. Camera
space is Blender's: the camera looks down -Z with +Y up.
"""
from __future__ import annotations

import numpy as np

from .scene import Scene


def pixel_grid(scene: Scene):
    """Pixel coordinates (i, j) of the crop region, as image rows top-down (row 0 = top row)."""
    x0, y0, x1, y1 = (int(v) for v in scene.crop)
    j, i = np.mgrid[y1 - 1:y0 - 1:-1, x0:x1]
    return i.ravel(), j.ravel()


def _plane_point(scene: Scene, px, py):
    """Camera-space point on the image plane for (fractional) pixel coordinates."""
    xmin, xmax, ymin, ymax = scene.camera_plane
    w, h = scene.resolution
    x = xmin + px / w * (xmax - xmin)
    y = ymin + py / h * (ymax - ymin)
    return x, y


def generate_rays(scene: Scene, i=None, j=None, jitter=(0.5, 0.5)):
    """World-space camera rays through pixels (i, j) (default: the whole crop, top-down).

    Returns origins (n, 3), unit directions (n, 3), tmax (n,) and the factor that converts ray
    distance into planar depth along the view axis. Origins already sit on the near clip plane
    (Embree's tnear is fixed at 0), and tmax reaches the far clip plane.
    """
    if i is None:
        i, j = pixel_grid(scene)
    x, y = _plane_point(scene, np.asarray(i) + jitter[0], np.asarray(j) + jitter[1])
    m = np.asarray(scene.camera_to_world, np.float64)
    rot, eye = m[:3, :3], m[:3, 3]
    near, far = float(scene.camera_clip[0]), float(scene.camera_clip[1])
    n = len(x)
    if scene.camera_ortho:
        local = np.stack([x, y, np.zeros(n)], axis=1)
        view = -rot[:, 2] / np.linalg.norm(rot[:, 2])
        dirs = np.broadcast_to(view, (n, 3)).copy()
        origins = local @ rot.T + eye + near * view
        depth_per_t = np.ones(n)
        tmax = np.full(n, far - near)
    else:
        local = np.stack([x, y, -np.ones(n)], axis=1)
        dirs = local @ rot.T
        length = np.linalg.norm(dirs, axis=1)
        dirs /= length[:, None]
        # Clipping is planar (along the view axis), like Blender's viewport and Cycles: local has
        # z = -1 and the exporter strips scale from the camera matrix, so a unit step along a
        # direction advances 1 / |local| in planar depth.
        depth_per_t = 1.0 / length
        origins = eye + dirs * (near / depth_per_t)[:, None]
        tmax = (far - near) / depth_per_t
    return origins, dirs, tmax, depth_per_t


def project(scene: Scene, points):
    """World points -> fractional pixel coordinates (px, py) and planar depth (Blender's pixel
    convention: (0, 0) is the bottom-left corner of the frame). Inverse of generate_rays."""
    m = np.asarray(scene.camera_to_world, np.float64)
    local = (np.asarray(points, np.float64) - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    depth = -local[:, 2]
    if scene.camera_ortho:
        x, y = local[:, 0], local[:, 1]
    else:
        x, y = local[:, 0] / depth, local[:, 1] / depth
    xmin, xmax, ymin, ymax = scene.camera_plane
    w, h = scene.resolution
    return (x - xmin) / (xmax - xmin) * w, (y - ymin) / (ymax - ymin) * h, depth
