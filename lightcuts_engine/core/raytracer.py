"""embreex behind a small, trap-free interface (see README "Embree notes").

embreex is fast but has silent traps, all handled here so no caller meets them:
- it only takes float32, C-contiguous arrays;
- OCCLUDED returns int32 with 0 = occluded and -1 = free (not a bool);
- tnear is fixed at 0, so callers offset origins themselves (shadow_rays() does it);
- a `dists` array is overwritten in place and its length is not checked: we pass fresh copies;
- geometry added after the first query is ignored: all geometry goes in at construction.
Every call is timed into `self.seconds` so reports can say how much of a render was Embree.
"""

from __future__ import annotations

import copy
import threading
import time

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

_FAR = np.float32(1e30)


def _f32(a):
    return np.ascontiguousarray(a, dtype=np.float32)


class RayTracer:
    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, subset=None):
        """subset: indices of the triangles this tracer sees (embreex has no ray masks: rays
        that must pass through some objects get their own Embree scene); hits report the
        index into `triangles`, not into the subset."""
        self.subset = None if subset is None else np.asarray(subset, np.int64)
        if self.subset is not None:
            triangles = triangles[self.subset]
        self.seconds = 0.0
        self.rays = 0
        # The Embree scene of the shadow rays toward VPLs (Cycles' diffuse bounce rays: they see
        # what diffuse rays see), when it is not this one; None: this one. See occluded_split.
        self.indirect = None
        self._lock = threading.Lock()  # callers may trace from several threads
        self.empty = len(triangles) == 0
        # Max-norm of the geometry's coordinates: the scale float32 rounds the scene at, for ray
        # offsets of points that are not on a known triangle (see shadow_ray_offset).
        self.magnitude = 0.0 if self.empty else float(np.abs(vertices).max())
        t0 = time.perf_counter()
        # Robust mode: fast mode misses ~14% of rays aimed exactly at vertices (measured).
        self._scene = rtcore_scene.EmbreeScene(robust=True)
        if not self.empty:
            TriangleMesh(self._scene, _f32(vertices), np.ascontiguousarray(triangles, np.int32))
        self.build_seconds = time.perf_counter() - t0

    def view(self) -> "RayTracer":
        """The same Embree scene with its own counters: a tile's Embree time and rays, whatever
        other threads trace meanwhile."""
        v = copy.copy(self)
        v.seconds, v.rays, v._lock = 0.0, 0, threading.Lock()
        return v

    def _count(self, t0, n):
        with self._lock:
            self.seconds += time.perf_counter() - t0
            self.rays += n

    def intersect(self, origins, directions, tmax=None):
        """Closest hits. Returns (prim (n,) int, t (n,), u (n,), v (n,)); prim = -1 for a miss."""
        n = len(origins)
        if self.empty or n == 0:
            return (np.full(n, -1, np.int64), np.full(n, np.inf), np.zeros(n), np.zeros(n))
        t0 = time.perf_counter()
        dists = None if tmax is None else _f32(np.minimum(tmax, _FAR))
        hit = self._scene.run(_f32(origins), _f32(directions), dists=dists, output=1)
        self._count(t0, n)
        prim = hit["primID"].astype(np.int64)
        if self.subset is not None:
            prim = np.where(prim >= 0, self.subset[np.maximum(prim, 0)], -1)
        t = np.where(prim >= 0, hit["tfar"].astype(np.float64), np.inf)
        return prim, t, hit["u"].astype(np.float64), hit["v"].astype(np.float64)

    def _blocked(self, origins, directions, dists):
        if self.empty or len(origins) == 0:
            return np.zeros(len(origins), bool)
        res = self._scene.run(
            _f32(origins), _f32(directions), dists=_f32(np.minimum(dists, _FAR)), query="OCCLUDED"
        )
        return res == 0

    def occluded(self, origins, directions, dists):
        """True where something blocks the segment [origin, origin + dist * direction]."""
        n = len(origins)
        if self.empty or n == 0:
            return np.zeros(n, bool)
        t0 = time.perf_counter()
        res = self._blocked(origins, directions, dists)
        self._count(t0, n)
        return res

    def toward_vpls(self):
        """This tracer for callers whose every shadow ray goes to a VPL (the exact sum over the
        VPLs): occluded() in the VPL rays' Embree scene, counted here."""
        return self if self.indirect is None else _TowardVpls(self)

    def occluded_split(self, origins, directions, dists, indirect):
        """occluded(), but the rays flagged in `indirect` (toward VPLs) go to self.indirect's
        Embree scene when there is one (an object invisible to diffuse rays does not block
        them; one visible to them but not to shadow rays does); counted here."""
        if self.indirect is None:
            return self.occluded(origins, directions, dists)
        n = len(origins)
        t0 = time.perf_counter()
        ind = np.asarray(indirect, bool)
        out = np.empty(n, bool)
        out[~ind] = self._blocked(origins[~ind], directions[~ind], dists[~ind])
        out[ind] = self.indirect._blocked(origins[ind], directions[ind], dists[ind])
        self._count(t0, n)
        return out


class _TowardVpls:
    def __init__(self, tracer):
        self.tracer, self.magnitude = tracer, tracer.magnitude

    def occluded(self, origins, directions, dists):
        return self.tracer.occluded_split(origins, directions, dists, np.ones(len(origins), bool))


def shadow_ray_offset(points, scale):
    """Origin offset that scales with coordinate magnitude (float32 rounding grows with |P|):
    a fixed 1e-4 gave 82% false occlusion at |P| ~ 1e4 (measured).

    1e-5 x max(|P|, scale) (max-norm), where `scale` (scalar or per point) is the coordinate
    magnitude of the geometry at the point: for a surface point the max-norm of its triangle's
    vertices (ShadingPoints.ray_offset), whose float32 rounding is what the ray must clear.
    Why not a fixed floor of 1 (as before): that is an absolute length, and a scene scaled to
    1e-4 then got offsets of 1e-5 = 10% of a 1e-4 box: light leaked under every contact
    (measured: 4% of lit pixels off by up to 85% against the unscaled render). A floor taken
    from the geometry itself keeps the offset scale-free and still non-zero at the origin.
    """
    return 1e-5 * np.maximum(max_norm(np.abs(points)), scale)


def max_norm(a):
    """a.max(axis=-1) for a last axis of length 3, as two np.maximum of its columns: the same
    values (NaN included), ~12x faster (NumPy reduces a short axis element by element: 0.15 s
    vs 0.012 s for the 1.2M rows of a 640x480 4-sample image, measured)."""
    return np.maximum(np.maximum(a[..., 0], a[..., 1]), a[..., 2])


def shadow_rays(points, geo_normals, wi, distance, offset):
    """Shadow-ray origins and lengths from surface points toward lights.

    The origin moves off the surface by `offset` (ShadingPoints.ray_offset) along the
    geometric normal, flipped to the light's side. The ray then stops short of the light: moving
    the origin by offset changes the distance to the light by at most offset (triangle
    inequality), so (distance - offset) * (1 - 1e-4) never reaches the light's own surface.
    distance = inf (sun, environment) gives a ray to infinity; a light closer than the offset
    gets a zero-length (never occluded) ray.
    """
    side = np.where(np.einsum("...k,...k->...", geo_normals, wi) < 0.0, -offset, offset)
    origins = points + side[..., None] * geo_normals
    dists = np.maximum(distance - offset, 0.0) * (1.0 - 1e-4)
    return origins, dists
