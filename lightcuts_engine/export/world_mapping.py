"""The vector an Environment Texture looks up, as Cycles computes it, and the rotated image.

A world's Environment Texture is usually rotated with Texture Coordinate -> Mapping (and sometimes
Vector Rotate). Those nodes are linear maps of the view direction, so instead of teaching the core
about them the exporter resamples the image once: output pixel (direction D) takes the texel the
node chain sends D to. Cycles' formulas (intern/cycles/kernel/svm/mapping_util.h, vector_rotate.h):

- Mapping POINT:   R (v * S) + L         TEXTURE: R^T (v - L) / S
          VECTOR:  R (v * S)             NORMAL:  normalize(R (v / S))
  with R the XYZ Euler rotation (Rz Ry Rx);
- Vector Rotate: v' = rot(v - C) + C (axis-angle or Euler, inverted if `invert`);
- Environment Texture: looks up normalize(v) (equirectangular), so a location shifts directions.

Verified against Cycles itself (tests/blender/test_world_parity.py bakes the same world with a
panoramic camera and compares).
"""

from __future__ import annotations

import numpy as np

from ..core.conversion import direction_equirect, equirect_direction


class Unsupported(Exception):
    """The chain holds a node or a linked socket this module does not evaluate."""


def euler_xyz(rot):
    """Blender's XYZ Euler rotation matrix (X applied first): Rz @ Ry @ Rx."""
    x, y, z = rot
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def axis_angle(axis, angle):
    """Rodrigues' rotation matrix about a unit axis (right-handed)."""
    x, y, z = axis
    c, s, t = np.cos(angle), np.sin(angle), 1 - np.cos(angle)
    return np.array(
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    )


def _apply(mat, v):
    """v @ mat.T for v (n, 3), column by column: NumPy's matmul with a 3-wide inner dimension
    runs ~1.4 us per row here (2.9 s for a 2K map), the columns take milliseconds."""
    return v[:, :1] * mat[:, 0] + v[:, 1:2] * mat[:, 1] + v[:, 2:3] * mat[:, 2]


def _safe_div(a, b):
    b = np.asarray(b, np.float64)
    return np.where(b != 0, a / np.where(b != 0, b, 1.0), 0.0)


def _const(node, name, what):
    sock = node.inputs[name]
    if sock.is_linked:
        raise Unsupported(f"{what}: linked input '{name}' of '{node.name}'")
    return np.array(
        sock.default_value[:3] if hasattr(sock.default_value, "__len__") else sock.default_value,
        np.float64,
    )


def _mapping(node, v, what):
    loc = (
        _const(node, "Location", what) if node.vector_type in ("POINT", "TEXTURE") else np.zeros(3)
    )
    rot = euler_xyz(_const(node, "Rotation", what))
    scale = _const(node, "Scale", what)
    kind = node.vector_type
    if kind == "POINT":
        return _apply(rot, v * scale) + loc
    if kind == "TEXTURE":
        return _safe_div(_apply(rot.T, v - loc), scale)
    if kind == "VECTOR":
        return _apply(rot, v * scale)
    out = _apply(rot, _safe_div(v, scale))  # NORMAL
    n = np.linalg.norm(out, axis=-1, keepdims=True)
    return np.where(n > 0, out / np.where(n > 0, n, 1.0), 0.0)


def _vector_rotate(node, v, what):
    center = _const(node, "Center", what)
    kind = node.rotation_type
    if kind == "EULER_XYZ":
        rot = euler_xyz(_const(node, "Rotation", what))
        if node.invert:
            rot = rot.T
        return _apply(rot, v - center) + center
    axis = {"X_AXIS": (1.0, 0, 0), "Y_AXIS": (0, 1.0, 0), "Z_AXIS": (0, 0, 1.0)}.get(kind)
    axis = np.array(axis if axis is not None else _const(node, "Axis", what), np.float64)
    angle = float(_const(node, "Angle", what)) * (-1.0 if node.invert else 1.0)
    length = np.linalg.norm(axis)
    if length == 0:
        return v
    return _apply(axis_angle(axis / length, angle), v - center) + center


def vector_chain(socket, what, implicit=True):
    """f(D) -> the vector reaching `socket` for view directions D (n, 3), or raise Unsupported.

    An unlinked Environment Texture Vector (implicit=True) is the view direction itself, as is
    Texture Coordinate's Generated (and Object without an object) in a world; an unlinked
    Mapping / Vector Rotate input is its constant default (Cycles gives those no implicit
    coordinates). A muted link counts as no link, a muted node passes its Vector through."""
    link = next((k for k in socket.links if not k.is_muted), None) if socket.is_linked else None
    if link is None:
        if implicit:
            return lambda d: d
        const = np.array(socket.default_value[:3], np.float64)
        return lambda d: np.broadcast_to(const, d.shape)
    node, out = link.from_node, link.from_socket.name
    if node.bl_idname == "NodeReroute":
        return vector_chain(node.inputs[0], what, implicit)
    if node.bl_idname == "ShaderNodeTexCoord":
        if out == "Generated" or (out == "Object" and node.object is None):
            return lambda d: d
        raise Unsupported(f"{what}: Texture Coordinate output '{out}'")
    if node.bl_idname in ("ShaderNodeMapping", "ShaderNodeVectorRotate"):
        inner = vector_chain(node.inputs["Vector"], what, implicit=False)
        if node.mute:
            return inner
        step = _mapping if node.bl_idname == "ShaderNodeMapping" else _vector_rotate
        step(node, np.zeros((1, 3)), what)  # raise now if a socket is linked
        return lambda d: step(node, inner(d), what)
    raise Unsupported(f"{what}: node '{node.name}' on the texture vector")


CHUNK_TEXELS = 1 << 18  # resampled per block of rows: bounded temporaries for 8K images


def resample(image, lookup, nearest=False):
    """The equirect map seen through `lookup`: output texel with direction D takes the source
    image at direction normalize(lookup(D)) (bilinear, wrapping in longitude, as Cycles)."""
    h, w = image.shape[:2]
    out = np.empty((h, w, image.shape[2]), np.float32)
    step = max(1, CHUNK_TEXELS // w)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        out[r0:r1] = _resample_rows(image, lookup, nearest, r0, r1)
    return out


def _resample_rows(image, lookup, nearest, r0, r1):
    h, w = image.shape[:2]
    r, c = np.mgrid[r0:r1, 0:w]
    d = equirect_direction((c.ravel() + 0.5) / w, 1.0 - (r.ravel() + 0.5) / h)
    v = lookup(d)
    n = np.linalg.norm(v, axis=1, keepdims=True)
    # Cycles' safe_normalize: a zero vector stays zero, which looks up direction (0, 0, 0) ->
    # equirect (0.5, 0.5) after atan2(0, 0) = 0: the horizon texel at u = 0.5.
    v = np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0)
    u, vv = direction_equirect(v)
    x, y = u * w - 0.5, (1.0 - vv) * h - 0.5  # texel-centre coordinates, rows top-down
    if nearest:
        xi = np.floor(x + 0.5).astype(np.int64) % w
        yi = np.clip(np.floor(y + 0.5).astype(np.int64), 0, h - 1)
        return image[yi, xi].reshape(r1 - r0, w, -1)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    xa, xb = x0 % w, (x0 + 1) % w
    ya, yb = np.clip(y0, 0, h - 1) * w, np.clip(y0 + 1, 0, h - 1) * w
    flat = image.reshape(h * w, -1)
    out = np.empty((len(x), flat.shape[1]), np.float32)
    for ch in range(flat.shape[1]):  # np.take on one contiguous channel: the cheap gather
        col = np.ascontiguousarray(flat[:, ch])
        top = np.take(col, ya + xa) * (1 - fx) + np.take(col, ya + xb) * fx
        bot = np.take(col, yb + xa) * (1 - fx) + np.take(col, yb + xb) * fx
        out[:, ch] = top * (1 - fy) + bot * fy
    return out.reshape(r1 - r0, w, -1)
