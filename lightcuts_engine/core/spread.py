"""Area-light spread: Cycles' soft-box cone on the emission of each point of an area light.

Cycles (kernel/light/area.h, `area_light_spread_attenuation`; the normalisation in
scene/light.cpp) scales an area light's radiance in a direction at angle theta from its normal by

    att(theta) = max(0, (tan a - tan theta) * N),   a = spread / 2,
    N = 1 / (tan a - a)   (3 / a^3 below a = 0.05, its Taylor form),

the share of a soft box's grid that is not hidden by the slats. N keeps the emitted power: the
integral of cos(theta) att(theta) over the hemisphere is pi for every spread, as for the plain
cosine emitter (spread = 180 degrees, att = 1). Each area-light sample is then an oriented light
with falloff cos(theta) att(theta) / d^2 (LightSet.falloff).

A cluster's bound (bounds.oriented_bound) needs a bound of att over the cluster: each light's att
decreases with tan theta, so max_i att_i <= max(N_max (t_max - tan theta_min), 1 if any light has
no spread), with t_max, N_max the largest tan a and N of the cluster's spread lights: the node
terms of `leaf_terms`, merged by max / any in the tree.
"""

from __future__ import annotations

import numpy as np

# Spread below this is rendered as this (warned by the exporter): a zero spread is Cycles'
# collimated beam, a delta in direction that point samples of the light cannot carry.
MIN_SPREAD = np.radians(1.0)
_TAYLOR_BELOW = 0.05  # half-angle under which Cycles uses 3 / a^3 for N


def spread_parameters(spread):
    """Full spread angles (radians) -> (tan of the half-angle, N) per light; inf, 0 for 180 deg
    (no spread: the plain cosine emitter)."""
    spread = np.asarray(spread, np.float64)
    full = spread >= np.pi - 1e-6
    a = 0.5 * np.clip(spread, MIN_SPREAD, np.pi - 1e-3)
    t = np.tan(a)
    norm = np.where(a > _TAYLOR_BELOW, 1.0 / (t - a), 3.0 / a**3)
    return np.where(full, np.inf, t), np.where(full, 0.0, norm)


# Automatic sample counts of spread lights scale by SAMPLE_K / tan^2(a), at most SAMPLE_MAX x.
# Why: each sample lights a disc of radius ~ d tan(a) on a receiver at distance d, with an edge;
# the image shows the discs' edges until the sample spacing is small against d tan(a), so the
# samples needed grow as 1 / tan^2(a) (measured on the parity scene, 4x4 bins vs Cycles: a 30
# degree spread at the plain 64 / m2 was 11.6% off, at 1024 / m2 0.76%; 90 degrees 2.4% -> 0.2%).
SAMPLE_K = 4.0
SAMPLE_MAX = 256.0


def sample_factor(spread):
    """Per area light: the factor on its automatic sample count (1 without spread)."""
    spread = np.asarray(spread, np.float64)
    a = 0.5 * np.clip(spread, MIN_SPREAD, np.pi - 1e-3)
    f = np.clip(SAMPLE_K / np.tan(a) ** 2, 1.0, SAMPLE_MAX)
    return np.where(spread >= np.pi - 1e-6, 1.0, f)


def attenuation(cos_e, tan_half, norm):
    """att(theta) for emitter cosines cos_e (any shape), per-light tan_half, norm (broadcast).
    1 where tan_half is inf; 0 behind the emitter (the cosine factor is 0 there anyway)."""
    c = np.asarray(cos_e, np.float64)
    front = c > 0.0
    tan_e = _tan(c, front)
    finite = np.isfinite(tan_half)
    att = np.maximum((np.where(finite, tan_half, 0.0) - tan_e) * norm, 0.0)
    return np.where(finite, np.where(front, att, 0.0), 1.0)


def _tan(c, front):
    """tan(acos(c)) for c > 0. The bound evaluates the very same float expression: every step is
    monotone in c, so a larger cosine can never give a larger tangent, rounding included."""
    return np.sqrt(np.maximum(1.0 - c * c, 0.0)) / np.where(front, c, 1.0)


def leaf_terms(tan_half, norm):
    """Per light -> (lambert, t_max, n_max) node terms (see spread_bound_terms)."""
    finite = np.isfinite(tan_half)
    return ~finite, np.where(finite, tan_half, 0.0), np.where(finite, norm, 0.0)


def bound_factor(cos_bound, lambert, t_max, n_max):
    """Upper bound of att over a cluster given an upper bound cos_bound (k,) of the emitter
    cosine of every light of it at the shading point (the angle is at least acos(cos_bound)).

    Why: att_i decreases in tan theta and tan theta >= tan(acos(cos_bound)) =: tan_lo; so
    att_i <= N_i (t_i - tan_lo) <= n_max (t_max - tan_lo) for spread lights, and 1 for the others.
    Rounding: cos_bound dominates the reference's rounded cosine, and tan_lo is the same float
    expression as the reference's tangent (_tan, monotone step by step), so it is <= the
    reference's; the subtraction and product are monotone too. A few ulps are added on top."""
    c = np.clip(np.asarray(cos_bound, np.float64), 0.0, 1.0)
    pos = c > 0.0
    tan_lo = _tan(c, pos)
    spread = np.maximum((t_max - tan_lo) * n_max, 0.0) * (1.0 + 64.0 * np.finfo(np.float64).eps)
    return np.where(pos, np.maximum(spread, np.where(lambert, 1.0, 0.0)), 0.0)


def emission_directions(tan_half, norm, normal, xy, cosine_directions):
    """Particle directions for spread emitters (vpl.py): cosine-weighted inside the cone of
    half-angle a (not over the hemisphere, where most would carry 0), and the weight that makes
    flux = power x weight unbiased: cos-weighted pdf restricted to the cap is cos / (pi sin^2 a),
    so weight = att(theta) sin^2 a (mean 1, as the power is preserved)."""
    finite = np.isfinite(tan_half)
    s2 = np.where(finite, np.sin(np.arctan(np.where(finite, tan_half, 0.0))) ** 2, 1.0)
    xy = np.array(xy, np.float64)
    xy[:, 0] *= s2
    d = cosine_directions(normal, xy)
    cos_e = np.einsum("ij,ij->i", d, normal)
    return d, attenuation(cos_e, tan_half, norm) * s2
