"""Hair Curves objects (Blender's `Curves` type) -> tubes of triangles.

Cycles renders hair as round 3D curves through the points; here each strand becomes a tube: a
ring of TUBE_SIDES vertices around every point (radius from the `radius` attribute), joined
ring to ring by quads, with radial corner normals so it shades like a round strand. The rings of
one strand share one reference direction projected off each point's tangent (no twist between
neighbouring rings, and no per-point loop). Strands are straight between points (Cycles
interpolates a smooth curve through them: visible only on coarse strands).
"""

from __future__ import annotations

import numpy as np

from ..core.conversion import tangent_frame

TUBE_SIDES = 6
# The radius of a strand without a `radius` attribute: Cycles renders such hair exactly as with
# radius 0.005 (identical pixels at 256x192; 0.01 and 0 differ), measured on bpy 4.2.
DEFAULT_RADIUS = 0.005


def _read(curves):
    n = len(curves.points)
    pos = np.empty(n * 3, np.float32)
    curves.attributes["position"].data.foreach_get("vector", pos)
    offsets = np.empty(len(curves.curves) + 1, np.int32)
    curves.curve_offset_data.foreach_get("value", offsets)
    radius = np.full(n, DEFAULT_RADIUS, np.float32)
    attr = curves.attributes.get("radius")
    if attr is not None and attr.domain == "POINT" and attr.data_type == "FLOAT":
        attr.data.foreach_get("value", radius)
    slot = np.zeros(len(curves.curves), np.int32)
    attr = curves.attributes.get("material_index")
    if attr is not None and attr.domain == "CURVE" and attr.data_type == "INT":
        attr.data.foreach_get("value", slot)
    return pos.reshape(n, 3).astype(np.float64), offsets, radius.astype(np.float64), slot


def tubes(pos, offsets, radius, curve_slot, sides=TUBE_SIDES):
    """Local-space arrays of strands as tubes: vertices (V,3), triangles (T,3), corner normals
    (T,3,3), slot index per triangle (T,). pos (N,3); offsets (C+1,): the strands' first points;
    radius (N,); curve_slot (C,)."""
    n = len(pos)
    counts = np.diff(offsets)
    curve_of = np.repeat(np.arange(len(counts)), counts)
    first = offsets[:-1][curve_of]
    last = offsets[1:][curve_of] - 1
    # Tangents: central differences inside a strand, one-sided at its ends.
    nxt, prv = np.minimum(np.arange(n) + 1, last), np.maximum(np.arange(n) - 1, first)
    tangent = pos[nxt] - pos[prv]
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    ok = (length[:, 0] > 0) & np.isfinite(length[:, 0])
    tangent = np.where(ok[:, None], tangent / np.where(length > 0, length, 1.0), [[0, 0, 1.0]])
    # One reference direction per strand (from its root's frame), projected off each tangent.
    root_ref = tangent_frame(tangent[offsets[:-1][counts > 0]])[0]
    ref = np.zeros((len(counts), 3))
    ref[counts > 0] = root_ref
    ref = ref[curve_of]
    u = ref - np.sum(ref * tangent, axis=1, keepdims=True) * tangent
    ulen = np.linalg.norm(u, axis=1, keepdims=True)
    fallback = tangent_frame(tangent)[0]
    u = np.where(ulen > 1e-3, u / np.where(ulen > 0, ulen, 1.0), fallback)
    v = np.cross(tangent, u)
    theta = 2 * np.pi * np.arange(sides) / sides
    radial = (
        np.cos(theta)[None, :, None] * u[:, None, :] + np.sin(theta)[None, :, None] * v[:, None, :]
    )  # (N, K, 3)
    verts = (pos[:, None, :] + np.maximum(radius, 0.0)[:, None, None] * radial).reshape(-1, 3)
    # Segments (i, i + 1) inside a strand; a quad per side, two triangles per quad.
    seg = np.nonzero(np.arange(n) < last)[0]
    k = np.arange(sides)
    a = seg[:, None] * sides + k[None, :]
    b = seg[:, None] * sides + (k[None, :] + 1) % sides
    c, d = b + sides, a + sides
    tri = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=2).reshape(-1, 3)
    normals = radial.reshape(-1, 3)[tri].astype(np.float32)
    slot = np.repeat(curve_slot[curve_of[seg]], 2 * sides).astype(np.int32)
    return verts, tri.astype(np.int32), normals, slot


def read_hair(curves):
    """read_mesh's arrays for a Curves data block."""
    if len(curves.points) == 0 or len(curves.curves) == 0:
        return None
    return tubes(*_read(curves))
