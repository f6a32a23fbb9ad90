"""Blender world -> the background radiance the camera sees (lighting from it comes later)."""
from __future__ import annotations

import bpy
import numpy as np


def export_world(world, warnings):
    if world is None:
        return np.zeros(3)
    tree = world.node_tree
    if tree is None or (bpy.app.version < (5, 0, 0) and not world.use_nodes):
        return np.array(world.color[:3], np.float64)
    out = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    surface = out.inputs.get("Surface") if out is not None else None
    if surface is None or not surface.is_linked:
        return np.zeros(3)
    node = surface.links[0].from_node
    if node.bl_idname != "ShaderNodeBackground":
        warnings.append(f"world '{world.name}': {node.name} not supported, "
                        "using the viewport colour")
        return np.array(world.color[:3], np.float64)
    color, strength = node.inputs["Color"], node.inputs["Strength"]
    if color.is_linked or strength.is_linked:
        warnings.append(f"world '{world.name}': textured background not supported yet, "
                        "using the viewport colour")
        return np.array(world.color[:3], np.float64)
    return np.array(color.default_value[:3], np.float64) * float(strength.default_value)
