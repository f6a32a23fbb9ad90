"""Blender world -> what the camera sees in the background and what lights the scene.

Supported: a Background shader with a constant colour, or with its Color fed by an Environment
Texture (equirectangular image, read through Blender's image API, HDR/EXR or 8-bit), times a
constant Strength. Anything else falls back to the world's viewport colour, with a warning.
"""
from __future__ import annotations

import bpy
import numpy as np


def _srgb_to_linear(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def read_equirect(image, warnings, owner):
    """Image -> (H, W, 3) float32 linear radiance, rows top-down (row 0 = the zenith)."""
    w, h = image.size
    if w == 0 or h == 0:
        warnings.append(f"world '{owner}': image '{image.name}' has no pixels, ignored")
        return None
    buf = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(buf)
    px = buf.reshape(h, w, image.channels)[::-1]  # Blender rows are bottom-up
    rgb = px[..., :3] if image.channels >= 3 else np.repeat(px[..., :1], 3, axis=-1)
    # Float images are scene-linear already; 8-bit images hold their colour space's values.
    space = image.colorspace_settings.name
    if not image.is_float and space.lower().startswith("srgb"):
        rgb = _srgb_to_linear(rgb)
    elif space not in ("Linear Rec.709", "Linear", "sRGB", "Non-Color", "Linear CIE-XYZ E") \
            and not image.is_float:
        warnings.append(f"world '{owner}': colour space '{space}' read as sRGB")
        rgb = _srgb_to_linear(rgb)
    return sanitize_radiance(rgb, warnings, f"world '{owner}': image '{image.name}'")


def sanitize_radiance(rgb, warnings, what):
    """Radiance with negative and non-finite values set to 0, counted in one warning.

    Real HDRIs hold a few slightly negative pixels (all 8 in Blender's own studiolights do, down
    to -0.003); a negative channel reached the light tree as a negative intensity and the render
    failed mid-way (issue #9.6). Negative radiance emits nothing, so 0 is also the physical value.
    """
    rgb = np.asarray(rgb, np.float32)
    finite = np.isfinite(rgb)
    bad_nan = int(np.isnan(rgb).sum())
    bad_inf = int((~finite).sum()) - bad_nan
    neg = int((rgb[finite] < 0).sum())
    if bad_nan or bad_inf or neg:
        parts = [f"{n} {label}" for n, label in ((neg, "negative"), (bad_nan, "NaN"),
                                                 (bad_inf, "infinite")) if n]
        warnings.append(f"{what}: {', '.join(parts)} of {rgb.size} channel values set to 0")
        rgb = np.where(finite & (rgb > 0), rgb, np.float32(0.0))
    return np.ascontiguousarray(rgb, np.float32)


def export_world(world, warnings):
    """-> dict(world_color, world_image, world_lighting) for core.Scene."""
    none = dict(world_color=np.zeros(3), world_image=np.zeros((0, 0, 3), np.float32),
                world_lighting=False)
    if world is None:
        return none
    tree = world.node_tree
    if tree is None or (bpy.app.version < (5, 0, 0) and not world.use_nodes):
        color = np.array(world.color[:3], np.float64)
        return dict(none, world_color=color, world_lighting=bool(color.max() > 0))
    out = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    surface = out.inputs.get("Surface") if out is not None else None
    if surface is None or not surface.is_linked:
        return none
    node = surface.links[0].from_node
    viewport = np.array(world.color[:3], np.float64)
    if node.bl_idname != "ShaderNodeBackground":
        warnings.append(f"world '{world.name}': {node.name} not supported, "
                        "using the viewport colour")
        return dict(none, world_color=viewport, world_lighting=bool(viewport.max() > 0))
    color, strength = node.inputs["Color"], node.inputs["Strength"]
    if strength.is_linked:
        warnings.append(f"world '{world.name}': linked Strength not supported, using 1")
        k = 1.0
    else:
        k = float(strength.default_value)
    if not k >= 0:  # Blender accepts a negative Strength; negative light is not modelled
        warnings.append(f"world '{world.name}': Strength {k:g} is negative or not a number, "
                        "using 0")
        k = 0.0
    if not color.is_linked:
        c = sanitize_radiance(np.array(color.default_value[:3]), warnings,
                              f"world '{world.name}': background colour") * np.float64(k)
        return dict(none, world_color=c.astype(np.float64), world_lighting=bool(c.max() > 0))
    src = color.links[0].from_node
    if src.bl_idname == "ShaderNodeTexEnvironment" and src.image is not None:
        if src.projection != "EQUIRECTANGULAR":
            warnings.append(f"world '{world.name}': {src.projection.lower()} projection not "
                            "supported, read as equirectangular")
        if src.inputs["Vector"].is_linked:
            warnings.append(f"world '{world.name}': texture coordinates / mapping not "
                            "supported, the environment is not rotated")
        img = read_equirect(src.image, warnings, world.name)
        if img is not None:
            img = img * np.float32(k)
            return dict(world_color=np.zeros(3), world_image=img,
                        world_lighting=bool(k > 0 and img.max() > 0))
    warnings.append(f"world '{world.name}': {src.name} on the background colour not supported, "
                    "using the viewport colour")
    c = viewport * k
    return dict(none, world_color=c, world_lighting=bool(c.max() > 0))
