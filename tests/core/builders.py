"""Small core scenes for tests and benchmarks, built directly as arrays (no Blender)."""
from __future__ import annotations

import numpy as np

from lightcuts_engine.core.render import RenderSettings
from lightcuts_engine.core.scene import POINT, SPOT, SUN, Scene


def quad(center, size, normal_axis=2, flip=False):
    """Two triangles of a square of side `size` perpendicular to a coordinate axis."""
    c = np.asarray(center, np.float64)
    a, b = [k for k in range(3) if k != normal_axis]
    h = size / 2.0
    corners = []
    for da, db in ((-h, -h), (h, -h), (h, h), (-h, h)):
        p = c.copy()
        p[a] += da
        p[b] += db
        corners.append(p)
    v = np.array(corners)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    if flip:
        f = f[:, ::-1]
    return v, f


def mesh_scene(parts, lights=(), camera=None, resolution=(32, 32), albedo=0.8, **kw):
    """parts: list of (vertices, faces); lights: list of dicts(type, position, direction, color,
    cos_outer, blend_width); camera: dict(to_world, plane, ortho)."""
    verts, faces, obj = [], [], []
    off = 0
    for k, (v, f) in enumerate(parts):
        verts.append(v)
        faces.append(f + off)
        obj.append(np.full(len(f), k))
        off += len(v)
    V = np.concatenate(verts) if verts else np.zeros((0, 3))
    F = (np.concatenate(faces) if faces else np.zeros((0, 3))).astype(np.int32)
    tri = V[F] if len(F) else np.zeros((0, 3, 3))
    ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) if len(F) else np.zeros((0, 3))
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    cn = np.repeat(ng[:, None, :], 3, axis=1).astype(np.float32)
    cam = camera or top_camera()
    n = len(lights)

    def col(key, default, shape=()):
        return np.array([l.get(key, default) for l in lights], np.float64).reshape((n, *shape))

    w, h = resolution
    return Scene(
        vertices=V, triangles=F, corner_normals=cn,
        tri_material=np.zeros(len(F), np.int32),
        tri_object=(np.concatenate(obj) if obj else np.zeros(0)).astype(np.int32),
        object_names=np.array([f"part{k}" for k in range(len(parts))], "U64"),
        mat_diffuse=np.full((1, 3), albedo), mat_specular=np.zeros((1, 3)),
        mat_exponent=np.zeros(1),
        light_type=np.array([l.get("type", POINT) for l in lights], np.int8),
        light_position=col("position", (0, 0, 0), (3,)),
        light_direction=col("direction", (0, 0, -1), (3,)),
        light_color=col("color", (1, 1, 1), (3,)),
        light_spot_cos_outer=col("cos_outer", 0.0), light_spot_blend_width=col("blend_width", 0.0),
        light_names=np.array([f"light{k}" for k in range(n)], "U64"),
        camera_to_world=cam["to_world"], camera_ortho=cam.get("ortho", False),
        camera_plane=np.asarray(cam["plane"], np.float64),
        camera_clip=np.array(cam.get("clip", (0.01, 1e6))),
        resolution=np.array(resolution, np.int64), crop=np.array([0, 0, w, h], np.int64), **kw)


def top_camera(height=5.0, half_width=0.5, center=(0.0, 0.0)):
    """A camera at (cx, cy, height) looking straight down -Z (Blender camera default frame)."""
    m = np.eye(4)
    m[:3, 3] = (center[0], center[1], height)
    return dict(to_world=m, plane=(-half_width, half_width, -half_width, half_width))


def point(position, watts_per_sr, **kw):
    return dict(type=POINT, position=position, color=(watts_per_sr,) * 3, **kw)


def spot(position, direction, watts_per_sr, cos_outer, blend_width):
    return dict(type=SPOT, position=position, direction=direction, color=(watts_per_sr,) * 3,
                cos_outer=cos_outer, blend_width=blend_width)


def sun(direction, irradiance):
    return dict(type=SUN, direction=direction, color=(irradiance,) * 3)


def direct_only(**kw):
    """Render settings for direct light only (these tests check direct lighting)."""
    return RenderSettings(indirect=False, **kw)


def sky_image(w, h):
    """Equirectangular sky (rows top-down, row 0 = zenith): a blue gradient, a dim ground and a
    bright warm sun blob 40 degrees up towards -X +Y (the HDRI parity test and benchmarks/trade.py)."""
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    theta = v[:, None] * np.pi
    phi = (0.5 - u[None, :]) * 2 * np.pi
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                  np.cos(theta) * np.ones_like(phi)], axis=-1)
    sky = np.clip(d[..., 2:3], 0, 1) * np.array([0.2, 0.35, 0.8]) + 0.05
    sun = np.array([-np.cos(np.radians(40)) * 0.6, np.cos(np.radians(40)) * 0.8,
                    np.sin(np.radians(40))])
    blob = np.exp((d @ sun - 1.0) / 0.01)[..., None] * np.array([40.0, 30.0, 20.0])
    return np.ascontiguousarray((sky + blob).astype(np.float32))
