"""A light's node tree -> the constant RGB factor Cycles multiplies its power by.

Cycles evaluates a light's shader and scales the light's colour x energy by the emission it
returns (measured in the same bpy, 4.2 and 5.3: Emission Strength 3 -> 3x, Emission Color c ->
c x, for point and area lights). Lights emit the same in every direction, so a tree of constant
nodes is one RGB factor, evaluated here once per light:

- shaders: Emission (Color x Strength), Add Shader, Mix Shader (constant Fac);
- values and colours: RGB, Value, Blackbody (export/blackbody.py), Math, Mix / MixRGB (colour
  and float), Invert, Gamma, Light Falloff's Quadratic output with Smooth 0 (the physical
  falloff: its Strength), Reroute; float <-> colour conversions as Cycles does them (a colour
  read as a float is its luminance).

Anything else (textures, geometry, Light Falloff's Constant / Linear, ...) cannot be a constant:
its socket is read as its unlinked default value, with a warning naming the light, the node and
the socket.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from ..core.conversion import LUMINANCE
from .blackbody import blackbody_rgb

ONE = np.ones(3)


class _Unsupported(Exception):
    def __init__(self, node, socket):
        super().__init__(node.name)
        self.node, self.socket = node, socket


def node_factor(light, light_name, warnings) -> np.ndarray:
    """RGB factor of the light's node tree (ones without a tree, or with use_nodes off in 4.x)."""
    tree = getattr(light, "node_tree", None)
    if tree is None:
        return ONE
    if bpy.app.version < (5, 0, 0) and not getattr(light, "use_nodes", False):
        return ONE
    out = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    surface = out.inputs.get("Surface") if out is not None else None
    if surface is None or not surface.is_linked:
        # No Light Output, or nothing plugged into it: Cycles renders the light black
        # (measured, 4.2 and 5.3).
        warnings.append(
            f"light '{light_name}': its node tree has no emission connected to a "
            "Light Output, the light is black (as in Cycles)"
        )
        return np.zeros(3)
    ev = _Evaluator(light_name, warnings)
    return np.maximum(ev.shader(surface), 0.0)


class _Evaluator:
    def __init__(self, light_name, warnings):
        self.light_name, self.warnings = light_name, warnings

    def _warn(self, node, socket, what):
        self.warnings.append(
            f"light '{self.light_name}': node '{node.name}' on socket "
            f"'{socket.name}' of '{socket.node.name}' {what}"
        )

    # -------------------------------------------------------------------- shaders
    def shader(self, socket):
        """Emission (RGB) arriving at a shader input socket."""
        if not socket.is_linked:
            return np.zeros(3)
        link = socket.links[0]
        if not link.is_valid or getattr(link, "is_muted", False):
            return np.zeros(3)
        node = link.from_node
        kind = node.bl_idname
        if kind == "NodeReroute":
            return self.shader(node.inputs[0])
        if kind == "ShaderNodeEmission":
            return self.color(node.inputs["Color"]) * self.value(node.inputs["Strength"])
        if kind == "ShaderNodeAddShader":
            return self.shader(node.inputs[0]) + self.shader(node.inputs[1])
        if kind == "ShaderNodeMixShader":
            f = min(max(self.value(node.inputs[0]), 0.0), 1.0)
            return (1.0 - f) * self.shader(node.inputs[1]) + f * self.shader(node.inputs[2])
        self._warn(node, socket, "is not supported on lights, rendered as a plain Emission")
        return ONE

    # -------------------------------------------------------------------- data
    def value(self, socket):
        v = self._socket(socket)
        return float(v @ LUMINANCE) if np.ndim(v) else float(v)

    def color(self, socket):
        v = self._socket(socket)
        return np.array(v, np.float64) if np.ndim(v) else np.full(3, float(v))

    def _socket(self, socket):
        """Value (float or RGB array) at an input socket: its default, or the linked output."""
        if (
            socket.is_linked
            and socket.links[0].is_valid
            and not getattr(socket.links[0], "is_muted", False)
        ):
            link = socket.links[0]
            try:
                return self._output(link.from_node, link.from_socket)
            except _Unsupported as e:
                self._warn(
                    e.node,
                    socket,
                    "cannot be evaluated as a constant, using the socket's default value",
                )
        return _default(socket)

    def _output(self, node, out):
        kind = node.bl_idname
        if kind == "NodeReroute":
            return self._socket(node.inputs[0])
        if kind in ("ShaderNodeRGB", "ShaderNodeValue"):
            return _default(out)
        if kind == "ShaderNodeBlackbody":
            return blackbody_rgb(self.value(node.inputs["Temperature"]))
        if kind == "ShaderNodeMath":
            return self._math(node)
        if kind == "ShaderNodeMix" and node.data_type in ("RGBA", "FLOAT"):
            return self._mix(node, out)
        if kind == "ShaderNodeMixRGB":
            f = self.value(node.inputs["Fac"])
            res = _blend(
                node.blend_type,
                min(max(f, 0.0), 1.0),
                self.color(node.inputs[1]),
                self.color(node.inputs[2]),
            )
            if res is None:
                raise _Unsupported(node, out)
            return np.clip(res, 0.0, 1.0) if node.use_clamp else res
        if kind == "ShaderNodeInvert":
            f, c = self.value(node.inputs["Fac"]), self.color(node.inputs["Color"])
            return (1.0 - f) * c + f * (1.0 - c)
        if kind == "ShaderNodeGamma":
            c, g = self.color(node.inputs["Color"]), self.value(node.inputs["Gamma"])
            return np.where(c > 0.0, np.power(np.maximum(c, 0.0), g), c)
        if (
            kind == "ShaderNodeLightFalloff"
            and out.name == "Quadratic"
            and self.value(node.inputs["Smooth"]) == 0.0
        ):
            return self.value(node.inputs["Strength"])
        raise _Unsupported(node, out)

    def _math(self, node):
        ins = [s for s in node.inputs if s.enabled]
        a = self.value(ins[0]) if ins else 0.0
        b = self.value(ins[1]) if len(ins) > 1 else 0.0
        ops = {
            "ADD": lambda: a + b,
            "SUBTRACT": lambda: a - b,
            "MULTIPLY": lambda: a * b,
            "DIVIDE": lambda: a / b if b != 0.0 else 0.0,
            "POWER": lambda: a**b if a > 0.0 or float(b).is_integer() else 0.0,
            "MINIMUM": lambda: min(a, b),
            "MAXIMUM": lambda: max(a, b),
            "ABSOLUTE": lambda: abs(a),
            "SQRT": lambda: math.sqrt(a) if a > 0 else 0.0,
            "EXPONENT": lambda: math.exp(a),
        }
        if node.operation == "MULTIPLY_ADD":
            c = self.value(ins[2]) if len(ins) > 2 else 0.0
            r = a * b + c
        elif node.operation in ops:
            r = ops[node.operation]()
        else:
            raise _Unsupported(node, node.outputs[0])
        return min(max(r, 0.0), 1.0) if node.use_clamp else r

    def _mix(self, node, out):
        ins = {s.identifier: s for s in node.inputs}
        if node.data_type == "FLOAT":
            f, a, b = (self.value(ins[k]) for k in ("Factor_Float", "A_Float", "B_Float"))
            if node.clamp_factor:
                f = min(max(f, 0.0), 1.0)
            return (1.0 - f) * a + f * b
        f = self.value(ins["Factor_Float"])
        if node.clamp_factor:
            f = min(max(f, 0.0), 1.0)
        res = _blend(node.blend_type, f, self.color(ins["A_Color"]), self.color(ins["B_Color"]))
        if res is None:
            raise _Unsupported(node, out)
        return np.clip(res, 0.0, 1.0) if node.clamp_result else res


def _blend(mode, f, a, b):
    """Blender's colour blend modes that are plain arithmetic (others: unsupported)."""
    if mode == "MIX":
        return (1.0 - f) * a + f * b
    if mode == "MULTIPLY":
        return (1.0 - f) * a + f * a * b
    if mode == "ADD":
        return a + f * b
    if mode == "SUBTRACT":
        return a - f * b
    if mode == "SCREEN":
        return 1.0 - ((1.0 - f) + f * (1.0 - b)) * (1.0 - a)
    if mode == "DIVIDE":
        return np.where(b != 0.0, (1.0 - f) * a + f * a / np.where(b != 0.0, b, 1.0), a)
    if mode == "DIFFERENCE":
        return (1.0 - f) * a + f * np.abs(a - b)
    if mode == "DARKEN":
        return (1.0 - f) * a + f * np.minimum(a, b)
    if mode == "LIGHTEN":
        return (1.0 - f) * a + f * np.maximum(a, b)
    return None


def _default(socket):
    v = getattr(socket, "default_value", 0.0)
    if hasattr(v, "__len__"):
        return np.array(tuple(v)[:3], np.float64)
    return float(v)
