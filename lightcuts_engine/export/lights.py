"""Blender lights -> core light arrays, in Cycles' units (README "Light units").

S = colour x energy (x blackbody(temperature) x 2^exposure where the Blender version has them);
point and spot: radiant intensity I = S / (4 pi) W/sr; sun: irradiance S W/m² (its angle is kept:
the core spreads it over the sun's disc); area: radiance L = S / (pi A), one-sided along the
light's -Z, A the world-space area (x pi/4 for disk and ellipse): S is the emitted power in watts.
(Measured against Cycles 4.2 and 5.3 in the same bpy, square and disk: S / (4 A) -- what our
shared GUIDE says -- renders pi/4 too dark.) With `normalize` off, L = S / pi.
Point and spot radius (`shadow_soft_size`) is kept: the core spreads the light through its ball
(conversion.radius_lights), which looks like Cycles' emitting disc facing the shading point.
A light's node tree scales S by its constant emission (light_nodes.py); an area light's `spread`
is kept (core/spread.py); Cast Shadow and the object's diffuse / glossy ray visibility become
per-light flags (core/visibility.py).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.scene import NO_DIFFUSE, NO_GLOSSY, NO_SHADOW, POINT, SPOT, SUN
from ..core.spread import MIN_SPREAD
from .blackbody import blackbody_rgb
from .light_nodes import node_factor

_TYPES = {"POINT": POINT, "SPOT": SPOT, "SUN": SUN}


def light_power(light, name=None, warnings=None):
    """RGB S of a light: colour x energy x temperature colour x 2^exposure x its node tree's
    constant emission (when `warnings` is given: what cannot be evaluated is warned there)."""
    s = np.array(light.color[:3], np.float64) * light.energy
    if getattr(light, "use_temperature", False):
        s = s * blackbody_rgb(light.temperature)
    if warnings is not None:
        s = s * node_factor(light, name or light.name, warnings)
    return s * 2.0 ** getattr(light, "exposure", 0.0)


def light_flags(obj):
    """Cycles' Cast Shadow and the object's diffuse / glossy ray visibility as scene NO_* bits."""
    light = obj.data
    flags = 0
    if not getattr(light, "use_shadow", True):
        flags |= NO_SHADOW
    if not getattr(obj, "visible_diffuse", True):
        flags |= NO_DIFFUSE
    if not getattr(obj, "visible_glossy", True):
        flags |= NO_GLOSSY
    return flags


def export_light(obj, matrix, warnings):
    """One light instance -> dict of per-light values, or None if it is not (yet) supported."""
    light = obj.data
    if light.type == "AREA":
        return export_area_light(obj, matrix, warnings)
    kind = _TYPES.get(light.type)
    if kind is None:
        warnings.append(
            f"light '{obj.name}': {light.type.lower()} lights are not supported, ignored"
        )
        return None
    m = np.array(matrix, np.float64)
    direction = -m[:3, 2]
    norm = np.linalg.norm(direction)
    if not norm > 0:
        warnings.append(f"light '{obj.name}': degenerate transform, ignored")
        return None
    direction /= norm
    s = light_power(light, obj.name, warnings)
    radius = getattr(light, "shadow_soft_size", 0.0)
    angle = 0.0
    if kind == SUN:
        color = s
        angle = float(getattr(light, "angle", 0.0))
    else:
        color = s / (4.0 * math.pi)
        radius = max(0.0, float(radius))
    cos_outer, width = 0.0, 0.0
    if kind == SPOT:
        cos_outer = math.cos(light.spot_size / 2.0)
        width = light.spot_blend * (1.0 - cos_outer)
    return dict(
        type=kind,
        position=m[:3, 3].copy(),
        direction=direction,
        color=color,
        cos_outer=cos_outer,
        blend_width=width,
        angle=angle,
        radius=radius if kind != SUN else 0.0,
        name=obj.name,
        flags=light_flags(obj),
    )


def export_area_light(obj, matrix, warnings):
    """Area light -> dict(area=True, ...) for pack_area_lights."""
    light = obj.data
    m = np.array(matrix, np.float64)
    sx = light.size
    sy = light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size
    u = m[:3, 0] * (sx / 2.0)
    v = m[:3, 1] * (sy / 2.0)
    normal = -m[:3, 2]
    n_len = np.linalg.norm(normal)
    ellipse = light.shape in ("DISK", "ELLIPSE")
    area = 4.0 * np.linalg.norm(np.cross(u, v)) * (np.pi / 4.0 if ellipse else 1.0)
    if not (n_len > 0 and area > 0):
        warnings.append(f"light '{obj.name}': zero-size area light, ignored")
        return None
    s = light_power(light, obj.name, warnings)
    radiance = s / np.pi / (area if getattr(light, "normalize", True) else 1.0)
    spread = float(getattr(light, "spread", np.pi))
    if spread < MIN_SPREAD:
        warnings.append(
            f"light '{obj.name}': spread {np.degrees(spread):.2f}° rendered as "
            f"{np.degrees(MIN_SPREAD):.0f}° (a collimated beam has no point samples)"
        )
        spread = float(MIN_SPREAD)
    override = getattr(getattr(light, "lightcuts", None), "samples", 0)
    return dict(
        area=True,
        position=m[:3, 3].copy(),
        u=u,
        v=v,
        normal=normal / n_len,
        shape=1 if ellipse else 0,
        radiance=radiance,
        samples=int(override),
        name=obj.name,
        spread=min(spread, np.pi),
        flags=light_flags(obj),
    )


def pack_area_lights(lights):
    n = len(lights)

    def col(key, shape=(), dtype=np.float64):
        return np.array([l[key] for l in lights], dtype).reshape((n, *shape))

    return dict(
        area_position=col("position", (3,)),
        area_u=col("u", (3,)),
        area_v=col("v", (3,)),
        area_normal=col("normal", (3,)),
        area_shape=col("shape", dtype=np.int8),
        area_radiance=col("radiance", (3,)),
        area_samples=col("samples", dtype=np.int64),
        area_spread=col("spread"),
        area_flags=col("flags", dtype=np.int8),
        area_names=np.array([l["name"] for l in lights], "U64").reshape(n),
    )


def pack_lights(lights):
    """List of per-light dicts -> the core's light_* arrays."""
    n = len(lights)

    def col(key, shape=(), dtype=np.float64):
        return np.array([l[key] for l in lights], dtype).reshape((n, *shape))

    return dict(
        light_type=col("type", dtype=np.int8),
        light_position=col("position", (3,)),
        light_direction=col("direction", (3,)),
        light_color=col("color", (3,)),
        light_spot_cos_outer=col("cos_outer"),
        light_spot_blend_width=col("blend_width"),
        light_angle=col("angle"),
        light_radius=col("radius"),
        light_flags=col("flags", dtype=np.int8),
        light_names=np.array([l["name"] for l in lights], "U64").reshape(n),
    )
