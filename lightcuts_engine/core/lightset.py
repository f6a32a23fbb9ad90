"""Light sets: the scene's lights as arrays by kind, the unit lightcuts clusters.

Three kinds, because each has its own geometric bound (Walter et al. 2005, sec. 4):
- omni:        point lights, and spot lights (a point light with a cone falloff);
- oriented:    cosine emitters (area-light samples, emissive triangles, VPLs), I(w) = I max(0, n.w);
- directional: sun (and environment) lights, I = irradiance at normal incidence, no distance
falloff.
Only kinds the scene has are built. Oriented lights may carry a spread (Cycles' area-light
`spread`, spread.py); a set may exclude shadows or BSDF closures (visibility.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import spread as _spread
from .scene import POINT, SPOT, Scene

KINDS = ("omni", "oriented", "directional")
# Named light sets of a render, in forest order: direct light by kind, then indirect (VPLs).
# A set of lights with other visibility is named "<kind>/<tags>" (visibility.py) and sorts with
# its kind.
SET_NAMES = ("omni", "oriented", "directional", "vpl")
INDIRECT_SETS = ("vpl",)

# cos_outer of a point light: below every cosine, so the cone factor is always 1.
NO_CONE = -2.0


@dataclass
class LightSet:
    kind: str
    position: np.ndarray  # (N, 3) float64; unused for directional lights
    direction: np.ndarray  # (N, 3) spot axis / emitter normal / direction light travels
    intensity: np.ndarray  # (N, 3) W/sr (omni, oriented along its normal) or W/m² (directional)
    cos_outer: np.ndarray  # (N,) spot cone, NO_CONE for no cone (omni only)
    blend_width: np.ndarray  # (N,) smoothstep width in cosine (omni only)
    source: np.ndarray  # (N,) index of the scene light this came from (-1: none)
    # Squared distance below which the 1/d^2 falloff is clamped (VPLs: see vpl.py; 0: none).
    clamp2: float = 0.0
    # Oriented only: Cycles' spread per light as (tan of the half-angle, normalisation), inf / 0
    # for none (spread.py); None: no light of the set has a spread.
    spread_tan: np.ndarray | None = None
    spread_norm: np.ndarray | None = None
    # Per-light visibility flags (scene.NO_* bits) until visibility.split_by_class turns them
    # into the set's class below; None: all ordinary.
    flags: np.ndarray | None = None
    # The set's class: shadow rays are traced; the diffuse / glossy closures see its lights.
    shadow: bool = True
    diffuse: bool = True
    glossy: bool = True

    def __len__(self):
        return len(self.intensity)

    def subset(self, idx) -> "LightSet":
        def pick(a):
            return None if a is None else a[idx]

        return LightSet(
            self.kind,
            self.position[idx],
            self.direction[idx],
            self.intensity[idx],
            self.cos_outer[idx],
            self.blend_width[idx],
            self.source[idx],
            self.clamp2,
            pick(self.spread_tan),
            pick(self.spread_norm),
            pick(self.flags),
            self.shadow,
            self.diffuse,
            self.glossy,
        )

    def material(self, kd, ks):
        """The (kd, ks) this set's lights see: a closure its lights are invisible to is 0."""
        return (kd if self.diffuse else np.zeros_like(kd), ks if self.glossy else np.zeros_like(ks))

    # ------------------------------------------------------------------ evaluation
    def incident(self, idx, points):
        """Unshadowed irradiance terms for pairs (light idx[k], shading point points[k]).

        idx and points broadcast against each other: (k,) with (k, 3) gives pairs, (c, 1) with
        (n, 3) gives every light of idx against every point, shaped (c, n).
        Returns (radiant (k, 3), wi (k, 3) unit direction to the light, distance (k,)):
        radiant * BSDF * cos is the pair's contribution. distance is inf for directional lights.
        A light exactly at the shading point has no direction and contributes 0.
        """
        fall, wi, dist = self.falloff(idx, points)
        return self.intensity[idx] * fall[..., None], wi, dist

    def falloff(self, idx, points):
        """The geometric factor G of incident() without the intensity: 1/d^2 times the spot or
        emitter-cosine factor (omni, oriented), 1 for directional lights. Same shapes."""
        if self.kind == "directional":
            wi = np.broadcast_to(
                -self.direction[idx], np.broadcast_shapes(np.shape(idx) + (3,), np.shape(points))
            )
            return np.ones(wi.shape[:-1]), wi, np.full(wi.shape[:-1], np.inf)
        d = self.position[idx] - points
        dist2 = _dot(d, d)
        ok = dist2 > 0.0
        dist = np.sqrt(dist2)
        inv = np.where(ok, 1.0 / np.where(ok, dist, 1.0), 0.0)
        wi = d * inv[..., None]
        fall = inv * inv
        if self.clamp2 > 0.0:
            fall = np.where(ok, 1.0 / np.maximum(dist2, self.clamp2), 0.0)
        # cosine at the emitter, between its axis and the direction to the shading point
        cos_e = -_dot(wi, self.direction[idx])
        if self.kind == "omni":
            fall = fall * spot_factor(cos_e, self.cos_outer[idx], self.blend_width[idx])
        else:  # oriented: cosine emitter, one-sided along its normal
            fall = fall * np.maximum(cos_e, 0.0)
            if self.spread_tan is not None:
                fall = fall * _spread.attenuation(
                    cos_e, self.spread_tan[idx], self.spread_norm[idx]
                )
        return fall, wi, dist


def _dot(a, b):
    return np.einsum("...k,...k->...", a, b)


def spot_factor(cos_angle, cos_outer, blend_width):
    """Cycles' spot falloff: smoothstep(0, 1, (cos - cos_outer) / blend_width); hard edge at 0."""
    soft = blend_width > 0.0
    t = (cos_angle - cos_outer) / np.where(soft, blend_width, 1.0)
    t = np.where(soft, np.clip(t, 0.0, 1.0), (cos_angle > cos_outer).astype(np.float64))
    return t * t * (3.0 - 2.0 * t)


def omni_lights(scene: Scene) -> LightSet | None:
    """The scene's point and spot lights with non-zero power as one omni set (None if none).
    Every other emitter kind is converted in conversion.py."""
    live = scene.light_color.max(axis=1) > 0.0 if len(scene.light_color) else np.zeros(0, bool)
    omni = np.nonzero(live & np.isin(scene.light_type, (POINT, SPOT)))[0]
    if len(omni) == 0:
        return None
    spot = scene.light_type[omni] == SPOT
    return LightSet(
        "omni",
        scene.light_position[omni].astype(np.float64),
        np.where(spot[:, None], scene.light_direction[omni], 0.0),
        scene.light_color[omni].astype(np.float64),
        np.where(spot, scene.light_spot_cos_outer[omni], NO_CONE),
        np.where(spot, scene.light_spot_blend_width[omni], 0.0),
        omni.astype(np.int64),
        flags=(
            scene.light_flags[omni].copy()
            if len(scene.light_flags) == len(scene.light_type)
            else None
        ),
    )
