"""The exact direct-lighting integrator: every light, every shading point, with visibility.

It is the reference every lightcuts error is measured against, so it takes no shortcut beyond
skipping pairs whose unshadowed contribution is exactly 0 (they cannot change the sum).
Work is batched as (points x lights) blocks so each Embree call carries ~1M shadow rays.
"""
from __future__ import annotations

import numpy as np

from .raytracer import shadow_rays
from .shading import bsdf_cos

PAIRS_PER_BATCH = 1 << 20


def pair_contribution(lights, light_idx, points, point_idx):
    """Unshadowed contributions of (light, point) pairs and their shadow rays."""
    sub = points.take(point_idx)
    radiant, wi, dist = lights.incident(light_idx, sub.position)
    value = radiant * bsdf_cos(sub.kd, sub.ks, sub.exponent, sub.normal, sub.refl, wi)
    origins, dists = shadow_rays(sub.position, sub.geo_normal, wi, dist)
    return value, origins, wi, dists


def exact_direct(points, light_sets, tracer):
    """Direct lighting (n, 3) at every shading point from every light in light_sets."""
    n = len(points)
    out = np.zeros((n, 3))
    stats = {"shadow_rays": 0}
    if n == 0:
        return out, stats
    for lights in light_sets.values():
        per_batch = max(1, PAIRS_PER_BATCH // n)
        for start in range(0, len(lights), per_batch):
            lidx = np.arange(start, min(start + per_batch, len(lights)))
            point_idx = np.tile(np.arange(n), len(lidx))
            light_idx = np.repeat(lidx, n)
            value, origins, wi, dists = pair_contribution(lights, light_idx, points, point_idx)
            live = value.max(axis=1) > 0.0
            blocked = tracer.occluded(origins[live], wi[live], dists[live])
            stats["shadow_rays"] += int(live.sum())
            keep = np.nonzero(live)[0][~blocked]
            for c in range(3):
                out[:, c] += np.bincount(point_idx[keep], weights=value[keep, c], minlength=n)
    return out, stats
