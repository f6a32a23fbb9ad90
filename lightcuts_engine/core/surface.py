"""Shading points: what the integrators need to know about each camera-ray hit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import textures
from .raytracer import max_norm, shadow_ray_offset
from .shading import reflect


@dataclass
class ShadingPoints:
    pixel: np.ndarray  # (n,) index into the crop's pixel list
    position: np.ndarray  # (n, 3) world position, from barycentrics in float64
    normal: np.ndarray  # (n, 3) shading normal, facing the viewer
    geo_normal: np.ndarray  # (n, 3) geometric normal, facing the viewer
    wo: np.ndarray  # (n, 3) unit direction to the viewer
    refl: np.ndarray  # (n, 3) mirror direction of wo about the shading normal
    kd: np.ndarray  # (n, 3)
    ks: np.ndarray  # (n, 3)
    exponent: np.ndarray  # (n,)
    ray_offset: np.ndarray  # (n,) origin offset of rays leaving the point (shadow_ray_offset)

    def __len__(self):
        return len(self.pixel)

    def take(self, idx) -> "ShadingPoints":
        return ShadingPoints(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0)


def shading_points(scene, pixel, prim, u, v, ray_origins, ray_dirs, geometry=None) -> ShadingPoints:
    """Build shading points for hits (prim >= 0) of rays (ray_origins, ray_dirs).
    geometry: (vertices, corner normals) of a motion-blur time step (Frame.step_geometry)
    instead of the scene's own."""
    vertices, corner_normals = (
        (scene.vertices, scene.corner_normals) if geometry is None else geometry
    )
    tri = scene.triangles[prim]
    p0, p1, p2 = (vertices[tri[:, k]] for k in range(3))
    w = (1.0 - u - v)[:, None]
    ng = _unit(np.cross(p1 - p0, p2 - p0))
    # Embree's barycentrics are float32; the hit position is recomputed in float64 as the
    # ray-plane intersection (it drives every light's distance and angle).
    denom = np.sum(ray_dirs * ng, axis=-1)
    ok = np.abs(denom) > 1e-12
    t = np.sum((p0 - ray_origins) * ng, axis=-1) / np.where(ok, denom, 1.0)
    position = np.where(
        ok[:, None], ray_origins + t[:, None] * ray_dirs, w * p0 + u[:, None] * p1 + v[:, None] * p2
    )
    cn = corner_normals[prim].astype(np.float64)
    ns = _unit(w * cn[:, 0] + u[:, None] * cn[:, 1] + v[:, None] * cn[:, 2])
    # Degenerate corner normals fall back to the geometric normal.
    bad = np.sum(ns * ns, axis=-1) < 0.5
    ns[bad] = ng[bad]
    wo = -ray_dirs
    # Two-sided shading, as Cycles does: both normals face the viewer. The shading normal is
    # flipped with the geometric one so a back face of a smooth mesh shades like its front.
    mat = scene.tri_material[prim]
    kd, ks, exponent = scene.mat_diffuse[mat], scene.mat_specular[mat], scene.mat_exponent[mat]
    if textures.has_textures(scene):  # (a scene without textures pays this one test)
        # Programs see the surface's own side (Cycles' N before any flip to the viewer); a
        # normal map's result is flipped below like the mesh normal.
        tex_pos = position
        if geometry is not None:
            # A moving object's Object / Generated coordinates follow it: the same surface
            # point (barycentrics) at the frame's instant, where object_local holds.
            b0, b1, b2 = (scene.vertices[tri[:, k]] for k in range(3))
            tex_pos = w * b0 + u[:, None] * b1 + v[:, None] * b2
        # (the bump's step: a fraction of the ray's length, about a pixel's footprint)
        step = textures.BUMP_STEP * np.linalg.norm(position - ray_origins, axis=-1)
        kd, ks, exponent, ns = textures.shade(
            scene,
            mat,
            prim,
            u,
            v,
            tex_pos,
            ns,
            kd,
            ks,
            exponent,
            footprint=step,
            incoming=ray_dirs,
        )
    flip = np.sum(ng * wo, axis=-1) < 0
    ng[flip] *= -1
    ns[flip] *= -1
    # The offset's floor is the magnitude of the point's own triangle (what float32 rounds it
    # at), not an absolute length: see shadow_ray_offset.
    tri_mag = max_norm(np.maximum(np.maximum(np.abs(p0), np.abs(p1)), np.abs(p2)))
    return ShadingPoints(
        pixel,
        position,
        ns,
        ng,
        wo,
        reflect(wo, ns),
        kd,
        ks,
        exponent,
        shadow_ray_offset(position, tri_mag),
    )


def camera_points(scene, tracer) -> ShadingPoints:
    """Shading points of every pixel centre of the crop that sees geometry (tests, benchmarks)."""
    from .camera import generate_rays

    origins, dirs, tmax, _ = generate_rays(scene)
    prim, _, u, v = tracer.intersect(origins, dirs, tmax)
    hit = np.nonzero(prim >= 0)[0]
    return shading_points(scene, hit, prim[hit], u[hit], v[hit], origins[hit], dirs[hit])
