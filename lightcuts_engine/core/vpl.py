"""Indirect light by instant radiosity (Keller 1997): virtual point lights.

Particles leave every converted light in proportion to its power (stratified choice of light and
of direction), are traced through the scene in batches (one Embree call per bounce for all of
them), and at each diffuse hit deposit a VPL: an oriented cosine emitter whose intensity along the
surface normal is (particle flux) x albedo / pi. Paths continue diffusely for up to `max_bounces`
deposits, with Russian roulette (survival prob. min(1, max albedo)). A VPL deposited at the k-th
hit carries light that reflected k times before the shading point's own reflection: deposits
1..B match Cycles' `max_bounces` = B for diffuse scenes.

Exactly `count` VPLs are produced: particles are emitted in order and traced whole; the first
`count` deposits in particle order are kept, and the flux is normalised by the number of particles
that contributed them.

The 1/d^2 of a VPL spikes where it lies close to the shading point (corners). The documented clamp:
a VPL's falloff uses max(d^2, r^2) with r = clamp x scene diagonal (LightSet.clamp2); the energy
this removes is estimated by `clamp_loss` and written to the render stats.
"""
from __future__ import annotations

import numpy as np

from .conversion import LUMINANCE, oriented_set
from .raytracer import shadow_ray_offset
from .spread import emission_directions
from .surface import shading_points


def _tangent_frame(n):
    a = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(n, t1)


def cosine_directions(n, xy):
    """Cosine-weighted directions about unit normals n (k, 3) from uniform xy (k, 2)."""
    r = np.sqrt(xy[:, 0])
    phi = 2 * np.pi * xy[:, 1]
    t1, t2 = _tangent_frame(n)
    z = np.sqrt(np.maximum(0.0, 1.0 - xy[:, 0]))
    return (r * np.cos(phi))[:, None] * t1 + (r * np.sin(phi))[:, None] * t2 + z[:, None] * n


def _spot_power_factor(cos_outer, width, samples=256):
    """Integral of the spot falloff over the sphere (sr), per light: point lights 4 pi.

    Evaluated once per distinct (cos_outer, width) pair, a chunk of pairs at a time (same
    values, bit for bit). It used to be a (lights, samples) array, and _emit calls it per
    particle: (100k particles x 256) temporaries of 200 MB each per batch, 60 s for a scene whose
    particles never hit (measured), and 2 GB each for 1M lights."""
    from .lightset import spot_factor

    c = -1.0 + (np.arange(samples) + 0.5) / samples * 2.0  # midpoint rule in cos(theta)
    cos_outer, width = np.asarray(cos_outer, np.float64), np.asarray(width, np.float64)
    order = np.lexsort((width, cos_outer))  # distinct pairs by a sort (np.unique's is slow)
    co, wd = cos_outer[order], width[order]
    first = np.r_[True, (co[1:] != co[:-1]) | (wd[1:] != wd[:-1])]
    co, wd = co[first], wd[first]
    out = np.empty(len(co))
    step = 4096
    for s in range(0, len(co), step):
        f = spot_factor(c[None, :], co[s:s + step, None], wd[s:s + step, None])
        out[s:s + step] = 2 * np.pi * f.sum(axis=1) * (2.0 / samples)
    result = np.empty(len(order))
    result[order] = out[np.cumsum(first) - 1]
    return result


def _emitters(light_sets, center, radius):
    """Per light: RGB power and a sampler of (origin, direction, weight) for particles."""
    out = []
    for name, ls in light_sets.items():
        # A light diffuse rays do not see lights no diffuse surface: nothing to bounce
        # (visibility.py).
        if len(ls) == 0 or not ls.diffuse:
            continue
        if ls.kind == "omni":
            power = ls.intensity * _spot_power_factor(ls.cos_outer, ls.blend_width)[:, None]
        elif ls.kind == "oriented":
            power = ls.intensity * np.pi
        else:  # directional: the irradiance over the disc that covers the scene
            power = ls.intensity * (np.pi * radius**2)
        out.append((ls, power))
    return out


def _emit(ls, idx, xy, center, radius):
    """Origins, directions and a per-particle weight (emitted radiance relative to the light's
    average, so that flux = power x weight) for particles of lights idx of set ls."""
    k = len(idx)
    if ls.kind == "omni":
        # Uniform direction on the sphere, weighted by the spot falloff / its mean.
        z = 1.0 - 2.0 * xy[:, 0]
        r = np.sqrt(np.maximum(0.0, 1 - z * z))
        phi = 2 * np.pi * xy[:, 1]
        d = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        from .lightset import spot_factor
        f = spot_factor(np.einsum("ij,ij->i", d, ls.direction[idx]), ls.cos_outer[idx],
                        ls.blend_width[idx])
        mean = _spot_power_factor(ls.cos_outer[idx], ls.blend_width[idx]) / (4 * np.pi)
        return ls.position[idx], d, f / np.maximum(mean, 1e-300)
    if ls.kind == "oriented":
        if ls.spread_tan is not None:  # area-light spread: directions inside its cone
            d, wgt = emission_directions(ls.spread_tan[idx], ls.spread_norm[idx],
                                         ls.direction[idx], xy, cosine_directions)
            return ls.position[idx], d, wgt
        return ls.position[idx], cosine_directions(ls.direction[idx], xy), np.ones(k)
    d = ls.direction[idx]
    t1, t2 = _tangent_frame(d)
    r = radius * np.sqrt(xy[:, 0])
    phi = 2 * np.pi * xy[:, 1]
    o = (center - 2.0 * radius * d + (r * np.cos(phi))[:, None] * t1
         + (r * np.sin(phi))[:, None] * t2)
    return o, d.copy(), np.ones(k)


def trace_vpls(scene, light_sets, tracer, count=100_000, max_bounces=2, clamp=0.02, seed=0):
    """Returns (LightSet of `count` VPLs or None, stats)."""
    stats = {"vpls": 0, "particles": 0, "vpl_rays": 0}
    if count <= 0 or max_bounces <= 0 or len(scene.triangles) == 0:
        return None, stats
    lo, hi = scene.bounds
    center = 0.5 * (lo + hi)
    diag = float(np.linalg.norm(hi - lo))
    radius = 0.5 * max(diag, 1e-9)
    emitters = _emitters(light_sets, center, radius)
    if not emitters:
        return None, stats
    lum = np.concatenate([np.maximum(p @ LUMINANCE, 0) for _, p in emitters])
    total = lum.sum()
    if not total > 0:
        return None, stats
    cdf = np.cumsum(lum) / total
    owners = np.concatenate([np.full(len(ls), k) for k, (ls, _) in enumerate(emitters)])
    local = np.concatenate([np.arange(len(ls)) for ls, _ in emitters])
    power = np.concatenate([p for _, p in emitters])
    rng = np.random.default_rng([seed, 505])
    pos_l, nrm_l, int_l, pid_l = [], [], [], []
    emitted, kept = 0, 0
    batch = count
    while kept < count and emitted < 50 * count:
        # Stratified choice of light: particle i of the batch at CDF position (i + u) / batch.
        u = (np.arange(batch) + rng.random(batch)) / batch
        pick = np.minimum(np.searchsorted(cdf, u, side="right"), len(cdf) - 1)
        origins = np.empty((batch, 3))
        dirs = np.empty((batch, 3))
        flux = np.empty((batch, 3))
        xy = rng.random((batch, 2))
        for k, (ls, _) in enumerate(emitters):
            sel = np.nonzero(owners[pick] == k)[0]
            if len(sel) == 0:
                continue
            li = local[pick[sel]]
            o, d, wgt = _emit(ls, li, xy[sel], center, radius)
            origins[sel], dirs[sel] = o, d
            # Unnormalised flux: power / probability of the light (divided by particles later).
            p = power[pick[sel]]
            flux[sel] = p * (total / np.maximum(p @ LUMINANCE, 1e-300))[:, None] * wgt[:, None]
        pid = emitted + np.arange(batch)
        # Oriented emitters sit on surfaces: start their particles just off them (the surface is
        # unknown here: the floor is the whole geometry's magnitude, see shadow_ray_offset).
        origins = origins + dirs * shadow_ray_offset(origins, tracer.magnitude)[:, None]
        alive = np.ones(batch, bool)
        for bounce in range(max_bounces):
            idx = np.nonzero(alive)[0]
            if len(idx) == 0:
                break
            prim, _, hu, hv = tracer.intersect(origins[idx], dirs[idx])
            stats["vpl_rays"] += len(idx)
            hit = prim >= 0
            idx = idx[hit]
            alive[:] = False
            if len(idx) == 0:
                break
            sp = shading_points(scene, idx, prim[hit], hu[hit], hv[hit], origins[idx], dirs[idx])
            kd = sp.kd
            dep = kd.max(axis=1) > 0
            pos_l.append(sp.position[dep])
            nrm_l.append(sp.normal[dep])
            int_l.append(flux[idx[dep]] * kd[dep] / np.pi)
            pid_l.append(pid[idx[dep]] * (max_bounces + 1) + bounce)
            # Continue diffusely with Russian roulette on the albedo.
            q = np.minimum(1.0, kd.max(axis=1))
            go = rng.random(len(idx)) < q
            cont = idx[go & dep]
            flux[cont] *= (kd[go & dep] / q[go & dep][:, None])
            origins[cont] = sp.position[go & dep] + sp.geo_normal[go & dep] * \
                sp.ray_offset[go & dep][:, None]
            dirs[cont] = cosine_directions(sp.normal[go & dep], rng.random((len(cont), 2)))
            # A diffuse direction below the geometric surface (shading-normal tilt) is lost.
            below = np.einsum("ij,ij->i", dirs[cont], sp.geo_normal[go & dep]) <= 0
            alive[cont[~below]] = True
        emitted += batch
        kept = sum(len(p) for p in pos_l)
        # At most 4 x count a batch: when (almost) no particle hits anything (geometry that rays
        # never hit, e.g. only zero-area triangles), kept ~ 0 made this emitted x count = 1e10
        # particles (an 89 GiB allocation, measured); the 50 x count budget still ends the loop.
        batch = min(max(1024, int(1.2 * (count - kept) * emitted / max(kept, 1))), 4 * count)
    if kept == 0:
        return None, stats
    order = np.argsort(np.concatenate(pid_l), kind="stable")[:count]
    keys = np.concatenate(pid_l)[order]
    particles = int(keys[-1] // (max_bounces + 1)) + 1  # particles that contributed
    pos = np.concatenate(pos_l)[order]
    nrm = np.concatenate(nrm_l)[order]
    inten = np.concatenate(int_l)[order] / particles
    vpls = oriented_set(pos, nrm, inten, np.full(len(pos), -1))
    vpls.clamp2 = (clamp * diag) ** 2
    stats.update(vpls=len(pos), particles=particles, clamp_distance=clamp * diag)
    return vpls, stats


def clamp_loss(points, vpls, tracer, seed=0, samples=32):
    """Fraction of the indirect light the VPL clamp removes, estimated with the exact sum over all
    VPLs (with visibility) at `samples` random shading points: (unclamped - clamped) / unclamped.
    """
    from .exact import exact_direct

    if vpls.clamp2 <= 0 or len(points) == 0:
        return 0.0
    rng = np.random.default_rng([seed, 606])
    sub = points.take(rng.choice(len(points), min(samples, len(points)), replace=False))
    clamped, _ = exact_direct(sub, {"vpl": vpls}, tracer)
    free = vpls.subset(np.arange(len(vpls)))
    free.clamp2 = 0.0
    unclamped, _ = exact_direct(sub, {"vpl": free}, tracer)
    a, b = float((unclamped @ LUMINANCE).sum()), float((clamped @ LUMINANCE).sum())
    return (a - b) / a if a > 0 else 0.0
