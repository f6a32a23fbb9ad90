"""Blender world -> what the camera sees in the background and what lights the scene.

Three paths, cheapest first, so each scene pays only for what it uses:
1. a Background shader with a constant Color and Strength -> a constant world;
2. its Color fed by an equirectangular Environment Texture, optionally through Texture
   Coordinate / Mapping / Vector Rotate (world_mapping.py) -> the image, read through Blender's
   image API (HDR/EXR or 8-bit), resampled once when the vector is mapped;
3. anything else (Sky Texture, gradients, Mix, Math, linked Strength, node groups, ...) ->
   rendered by Cycles into an equirectangular map (world_bake.py), with a warning saying so.
   Where that bake cannot run (not in background mode), the viewport colour, with a warning
   naming the world and the node.
"""

from __future__ import annotations

import bpy
import numpy as np

from .world_bake import BakeUnavailable, bake_world
from .world_mapping import Unsupported, resample, vector_chain

BAKE_MIN_WIDTH, BAKE_MAX_WIDTH = 512, 2048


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
    elif (
        space not in ("Linear Rec.709", "Linear", "sRGB", "Non-Color", "Linear CIE-XYZ E")
        and not image.is_float
    ):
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
        parts = [
            f"{n} {label}"
            for n, label in ((neg, "negative"), (bad_nan, "NaN"), (bad_inf, "infinite"))
            if n
        ]
        warnings.append(f"{what}: {', '.join(parts)} of {rgb.size} channel values set to 0")
        rgb = np.where(finite & (rgb > 0), rgb, np.float32(0.0))
    return np.ascontiguousarray(rgb, np.float32)


def export_world(world, warnings):
    """-> dict(world_color, world_image, world_lighting) for core.Scene."""
    none = dict(
        world_color=np.zeros(3), world_image=np.zeros((0, 0, 3), np.float32), world_lighting=False
    )
    if world is None:
        return none
    tree = world.node_tree
    if tree is None or (bpy.app.version < (5, 0, 0) and not world.use_nodes):
        color = sanitize_radiance(
            np.array(world.color[:3]), warnings, f"world '{world.name}': colour"
        ).astype(np.float64)
        return dict(none, world_color=color, world_lighting=bool(color.max() > 0))
    out = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    surface = out.inputs.get("Surface") if out is not None else None
    if surface is None or not surface.is_linked:
        return none
    node = surface.links[0].from_node
    try:
        return _simple(world, node, warnings, none)
    except Unsupported as e:
        return _baked(world, surface, str(e), warnings, none)


def _constant(value, warnings, what):
    return sanitize_radiance(np.array(value[:3]), warnings, what).astype(np.float64)


def _simple(world, node, warnings, none):
    """Paths 1 and 2; raises Unsupported for anything else (the caller bakes it)."""
    what = f"world '{world.name}'"
    if node.bl_idname != "ShaderNodeBackground":
        raise Unsupported(f"{what}: surface shader '{node.name}'")
    color, strength = node.inputs["Color"], node.inputs["Strength"]
    if strength.is_linked:
        raise Unsupported(f"{what}: linked Strength of '{node.name}'")
    k = float(strength.default_value)
    if not k >= 0:  # Blender accepts a negative Strength; negative light is not modelled
        warnings.append(f"{what}: Strength {k:g} is negative or not a number, using 0")
        k = 0.0
    if not color.is_linked:
        c = _constant(color.default_value, warnings, f"{what}: background colour") * k
        return dict(none, world_color=c, world_lighting=bool(c.max() > 0))
    src = color.links[0].from_node
    if src.bl_idname != "ShaderNodeTexEnvironment" or color.links[0].from_socket.name != "Color":
        raise Unsupported(f"{what}: '{src.name}' on the background colour")
    if src.image is None:  # whatever Cycles shows for it, the bake shows too
        raise Unsupported(f"{what}: '{src.name}' has no image")
    if src.projection != "EQUIRECTANGULAR":
        raise Unsupported(f"{what}: {src.projection.lower()} projection of '{src.name}'")
    lookup = vector_chain(src.inputs["Vector"], what)  # raises Unsupported
    img = read_equirect(src.image, warnings, world.name)
    if img is None:
        return dict(none, world_color=np.zeros(3))
    if src.inputs["Vector"].is_linked:
        img = resample(img, lookup, nearest=src.interpolation == "Closest")
    img = img * np.float32(k)
    return dict(
        world_color=np.zeros(3), world_image=img, world_lighting=bool(k > 0 and img.max() > 0)
    )


def _upstream(socket):
    """Nodes feeding `socket`, nearest first (each once)."""
    seen, order, stack = set(), [], [socket]
    while stack:
        for link in stack.pop().links:
            n = link.from_node
            if n.name not in seen:
                seen.add(n.name)
                order.append(n)
                stack.extend(s for s in n.inputs if s.is_linked)
    return order


def _baked(world, surface, reason, warnings, none):
    """Path 3: the world rendered by Cycles into an equirectangular map."""
    what = f"world '{world.name}'"
    nodes = _upstream(surface)
    images = [n.image.size[0] for n in nodes if getattr(n, "image", None) is not None]
    width = int(np.clip(max(images, default=BAKE_MIN_WIDTH), BAKE_MIN_WIDTH, BAKE_MAX_WIDTH))
    width -= width % 2
    viewport = _constant(world.color, warnings, f"{what}: viewport colour")
    try:
        img = bake_world(world, width, width // 2)
    except BakeUnavailable as e:
        warnings.append(f"{reason} not supported ({e}), using the viewport colour")
        return dict(none, world_color=viewport, world_lighting=bool(viewport.max() > 0))
    names = ", ".join(f"'{n.name}'" for n in nodes[:4]) + (", ..." if len(nodes) > 4 else "")
    warnings.append(
        f"{what}: node tree ({names}) evaluated by Cycles into a {width}x{width // 2} "
        "environment map"
    )
    if any(n.bl_idname == "ShaderNodeLightPath" for n in nodes):
        warnings.append(f"{what}: Light Path node: lit by the world as the camera sees it")
    img = sanitize_radiance(img, warnings, f"{what}: Cycles world map")
    return dict(world_color=np.zeros(3), world_image=img, world_lighting=bool(img.max() > 0))
