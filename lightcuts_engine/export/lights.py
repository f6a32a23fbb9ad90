"""Blender lights -> core light arrays, in Cycles' units (README "Light units").

S = colour x energy (x blackbody(temperature) x 2^exposure where the Blender version has them);
point and spot: radiant intensity I = S / (4 pi) W/sr; sun: irradiance S W/m².
Point-light radius and sun angle are treated as 0 (documented, warned when non-zero).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.scene import POINT, SPOT, SUN
from .blackbody import blackbody_rgb

_TYPES = {"POINT": POINT, "SPOT": SPOT, "SUN": SUN}


def light_power(light):
    """RGB S of a light: colour x energy x temperature colour x 2^exposure."""
    s = np.array(light.color[:3], np.float64) * light.energy
    if getattr(light, "use_temperature", False):
        s = s * blackbody_rgb(light.temperature)
    return s * 2.0 ** getattr(light, "exposure", 0.0)


def export_light(obj, matrix, warnings):
    """One light instance -> dict of per-light values, or None if it is not (yet) supported."""
    light = obj.data
    kind = _TYPES.get(light.type)
    if kind is None:
        warnings.append(f"light '{obj.name}': {light.type.lower()} lights are not supported yet, "
                        "ignored")
        return None
    m = np.array(matrix, np.float64)
    direction = -m[:3, 2]
    norm = np.linalg.norm(direction)
    if not norm > 0:
        warnings.append(f"light '{obj.name}': degenerate transform, ignored")
        return None
    direction /= norm
    s = light_power(light)
    radius = getattr(light, "shadow_soft_size", 0.0)
    if kind == SUN:
        color = s
        if getattr(light, "angle", 0.0) > 0.0:
            warnings.append(f"light '{obj.name}': sun angle is treated as 0 (hard shadows)")
    else:
        color = s / (4.0 * math.pi)
        if radius > 0.0:
            warnings.append(f"light '{obj.name}': radius is treated as 0 (hard shadows)")
    cos_outer, width = 0.0, 0.0
    if kind == SPOT:
        cos_outer = math.cos(light.spot_size / 2.0)
        width = light.spot_blend * (1.0 - cos_outer)
    return dict(type=kind, position=m[:3, 3].copy(), direction=direction, color=color,
                cos_outer=cos_outer, blend_width=width, name=obj.name)


def pack_lights(lights):
    """List of per-light dicts -> the core's light_* arrays."""
    n = len(lights)

    def col(key, shape=(), dtype=np.float64):
        return np.array([l[key] for l in lights], dtype).reshape((n, *shape))

    return dict(
        light_type=col("type", dtype=np.int8), light_position=col("position", (3,)),
        light_direction=col("direction", (3,)), light_color=col("color", (3,)),
        light_spot_cos_outer=col("cos_outer"), light_spot_blend_width=col("blend_width"),
        light_names=np.array([l["name"] for l in lights], "U64").reshape(n))
