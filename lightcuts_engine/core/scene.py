"""The core scene: a small, flat set of NumPy arrays, saved to and loaded from one `.npz` file.

Everything the renderer needs and nothing else. Units follow Cycles (see README, "Light units"):
point/spot `light_color` is radiant intensity in W/sr, sun `light_color` is irradiance in W/m².
Pixel coordinates follow Blender: column i from the left, row j from the *bottom*.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

# Light kinds as stored in `Scene.light_type`.
POINT, SPOT, SUN = 0, 1, 2
LIGHT_TYPE_NAMES = {POINT: "point", SPOT: "spot", SUN: "sun"}
# Area-light shapes as stored in `Scene.area_shape`.
RECTANGLE, ELLIPSE = 0, 1
# Per-light flags (`Scene.light_flags`, `Scene.area_flags`), bits set where a light departs from
# Cycles' defaults: no shadow rays (Cast Shadow off), not seen by diffuse / glossy reflection
# (the object's ray visibility). 0 = an ordinary light. See core/visibility.py.
NO_SHADOW, NO_DIFFUSE, NO_GLOSSY = 1, 2, 4

FORMAT_VERSION = 1


def _f64(*shape):
    return field(default_factory=lambda: np.zeros(shape, np.float64))


@dataclass
class Scene:
    # --- geometry (world space) ---
    vertices: np.ndarray = _f64(0, 3)  # (V, 3) float64
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int32))  # (T, 3)
    corner_normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3), np.float32))
    tri_material: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # (T,)
    tri_object: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # (T,)
    object_names: np.ndarray = field(default_factory=lambda: np.zeros(0, "U64"))

    # --- materials: the reduced shading model of shading.py (diffuse + normalised Phong lobe) ---
    mat_diffuse: np.ndarray = field(default_factory=lambda: np.full((1, 3), 0.8))  # kd (M, 3)
    mat_specular: np.ndarray = _f64(1, 3)  # ks (M, 3)
    mat_exponent: np.ndarray = field(default_factory=lambda: np.ones(1))  # Phong exponent (M,)
    mat_emission: np.ndarray = _f64(1, 3)  # emitted radiance (M, 3), W/(m² sr), both sides
    mat_names: np.ndarray = field(default_factory=lambda: np.array(["<default>"], "U64"))

    # --- lights ---
    light_type: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # (L,)
    light_position: np.ndarray = _f64(0, 3)
    light_direction: np.ndarray = _f64(0, 3)  # direction light travels (spot axis, sun rays)
    light_color: np.ndarray = _f64(0, 3)  # W/sr (point, spot) or W/m² (sun), RGB
    light_spot_cos_outer: np.ndarray = _f64(0)  # cos(spot_size / 2)
    light_spot_blend_width: np.ndarray = _f64(0)  # spot_blend * (1 - cos_outer)
    light_angle: np.ndarray = _f64(0)  # sun: angular diameter in radians (others: 0)
    light_flags: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # NO_* bits
    light_names: np.ndarray = field(default_factory=lambda: np.zeros(0, "U64"))

    # --- area lights (one-sided, emitting along area_normal) ---
    area_position: np.ndarray = _f64(0, 3)  # centre
    area_u: np.ndarray = _f64(0, 3)  # half extent along the light's local X, world space
    area_v: np.ndarray = _f64(0, 3)  # half extent along the light's local Y, world space
    area_normal: np.ndarray = _f64(0, 3)  # unit emission direction (the light's -Z)
    area_shape: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    area_radiance: np.ndarray = _f64(0, 3)  # W/(m² sr), RGB
    area_samples: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # 0: auto
    # Full spread angle in radians (Cycles' `spread`; pi: an ordinary cosine emitter).
    area_spread: np.ndarray = field(default_factory=lambda: np.zeros(0))
    area_flags: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # NO_* bits
    area_names: np.ndarray = field(default_factory=lambda: np.zeros(0, "U64"))

    # --- camera ---
    camera_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    camera_ortho: bool = False
    # Image plane extent (xmin, xmax, ymin, ymax), shift included: at distance 1 for a
    # perspective camera, in world units for an orthographic one.
    camera_plane: np.ndarray = field(default_factory=lambda: np.array([-0.5, 0.5, -0.5, 0.5]))
    camera_clip: np.ndarray = field(default_factory=lambda: np.array([0.1, 1000.0]))
    resolution: np.ndarray = field(default_factory=lambda: np.array([64, 64], np.int64))
    # Rendered region (x0, y0, x1, y1), half-open, Blender pixel coordinates (y from the bottom).
    crop: np.ndarray = field(default_factory=lambda: np.array([0, 0, 64, 64], np.int64))

    # --- world ---
    world_color: np.ndarray = _f64(3)  # background radiance seen by the camera
    # Equirectangular environment (H, W, 3) radiance, rows top-down (row 0 = zenith); empty when
    # the world is a constant colour. world_lighting: the world lights the scene.
    world_image: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3), np.float32))
    world_lighting: bool = False
    film_transparent: bool = False

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise ValueError with a one-line message naming the first bad thing found.

        Non-finite inputs are refused here, at the door, so that no NaN/inf can reach a pixel and
        the user learns which object to fix instead of getting a render of garbage.
        """
        t = self.triangles
        if t.ndim != 2 or t.shape[1] != 3:
            raise ValueError("triangles must have shape (T, 3)")
        if len(t) and (t.min() < 0 or t.max() >= len(self.vertices)):
            raise ValueError("triangle index out of range")
        bad = ~np.isfinite(self.vertices).all(axis=1)
        if bad.any():
            vi = int(np.argmax(bad))
            tri = np.nonzero((t == vi).any(axis=1))[0]
            name = (self.object_names[self.tri_object[tri[0]]]
                    if len(tri) and len(self.object_names) else "<unknown>")
            raise ValueError(f"object '{name}': vertex position is not finite (NaN or inf)")
        # Corner normals too (they were not checked): an inf normal normalises to inf/inf = NaN,
        # which passes surface.py's degenerate-normal fallback (NaN < 0.5 is False) and became
        # NaN pixels (measured: every pixel of a floor; a NaN one fell back silently instead).
        cn = self.corner_normals
        bad = ~np.isfinite(cn).all(axis=tuple(range(1, cn.ndim)))
        if bad.any():
            ti = int(np.argmax(bad))
            name = (self.object_names[self.tri_object[ti]]
                    if ti < len(self.tri_object) and len(self.object_names) else "<unknown>")
            raise ValueError(f"object '{name}': normal is not finite (NaN or inf)")
        if len(self.light_angle) != len(self.light_type):
            self.light_angle = np.zeros(len(self.light_type))
        # Fields added later default to "as before" (scenes saved without them, older callers).
        if len(self.light_flags) != len(self.light_type):
            self.light_flags = np.zeros(len(self.light_type), np.int8)
        if len(self.area_flags) != len(self.area_position):
            self.area_flags = np.zeros(len(self.area_position), np.int8)
        if len(self.area_spread) != len(self.area_position):
            self.area_spread = np.full(len(self.area_position), np.pi)
        self._check_rows("light", self.light_names, "light_", (
            "light_position", "light_direction", "light_color", "light_spot_cos_outer",
            "light_spot_blend_width", "light_angle"))
        if (self.light_color < 0).any():
            i = int(np.argmax((self.light_color < 0).any(axis=1)))
            raise ValueError(f"light '{self.light_names[i]}': negative power")
        self._check_rows("light", self.area_names, "area_", (
            "area_position", "area_u", "area_v", "area_normal", "area_radiance", "area_spread"))
        bad = (self.area_spread <= 0.0) | (self.area_spread > np.pi)
        if bad.any():
            i = int(np.argmax(bad))
            name = self.area_names[i] if i < len(self.area_names) else str(i)
            raise ValueError(f"light '{name}': spread must be in (0, pi] radians")
        # Axes that must exist (found by the extremes suite): a zero sun direction was normalised
        # to 0/0 = NaN and the light tree refused it mid-render; a zero spot axis or area normal
        # carries no direction at all (a zero normal made NaN particle directions).
        axis = np.isin(self.light_type, (SPOT, SUN))
        self._check_nonzero("light", self.light_names, "direction", self.light_direction, axis)
        self._check_nonzero("light", self.area_names, "normal", self.area_normal)
        if len(self.mat_emission) != len(self.mat_diffuse):
            self.mat_emission = np.zeros_like(self.mat_diffuse)
        self._check_rows("material", self.mat_names, "mat_", (
            "mat_diffuse", "mat_specular", "mat_exponent", "mat_emission"))
        # Negative values, like a light's negative power: a negative Phong exponent made
        # max(0, cos)^e = 0^-1 = inf (NaN pixels, measured); negative radiance, emission or
        # albedo break the bounds (every term is assumed >= 0) or the light tree refused them
        # mid-render.
        self._check_negative("light", self.area_names, "area_", ("area_radiance",))
        self._check_negative("material", self.mat_names, "mat_", (
            "mat_diffuse", "mat_specular", "mat_exponent", "mat_emission"))
        for key in ("world_color", "world_image", "camera_to_world", "camera_plane",
                    "camera_clip"):
            if not np.isfinite(getattr(self, key)).all():
                raise ValueError(f"{key} is not finite (NaN or inf)")
        x0, y0, x1, y1 = (int(v) for v in self.crop)
        w, h = (int(v) for v in self.resolution)
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            raise ValueError(f"crop region {x0, y0, x1, y1} is empty or outside {w}x{h}")

    def _check_rows(self, what, names, prefix, keys):
        """ValueError naming the first row (light, material) with a non-finite value."""
        for key in keys:
            arr = getattr(self, key)
            bad = ~np.isfinite(arr).all(axis=tuple(range(1, arr.ndim)))
            if bad.any():
                i = int(np.argmax(bad))
                name = names[i] if i < len(names) else str(i)
                raise ValueError(f"{what} '{name}': {key[len(prefix):]} is not finite "
                                 "(NaN or inf)")

    def _check_negative(self, what, names, prefix, keys):
        """ValueError naming the first row (light, material) with a negative value."""
        for key in keys:
            arr = getattr(self, key)
            bad = (arr < 0).any(axis=tuple(range(1, arr.ndim)))
            if bad.any():
                i = int(np.argmax(bad))
                name = names[i] if i < len(names) else str(i)
                raise ValueError(f"{what} '{name}': {key[len(prefix):]} is negative")

    @staticmethod
    def _check_nonzero(what, names, label, vectors, rows=None):
        """ValueError naming the first row (of `rows`, default all) whose vector is zero."""
        bad = ~(np.abs(vectors).max(axis=1) > 0) if len(vectors) else np.zeros(0, bool)
        if rows is not None:
            bad &= rows
        if bad.any():
            i = int(np.argmax(bad))
            name = names[i] if i < len(names) else str(i)
            raise ValueError(f"{what} '{name}': {label} is zero")

    # ------------------------------------------------------------------ sizes
    @property
    def crop_size(self) -> tuple[int, int]:
        x0, y0, x1, y1 = (int(v) for v in self.crop)
        return x1 - x0, y1 - y0

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box of geometry and non-sun lights (empty scene: the unit box)."""
        pts = [self.vertices, self.light_position[self.light_type != SUN], self.area_position]
        pts = np.concatenate([p for p in pts if len(p)] or [np.zeros((1, 3))])
        return pts.min(axis=0), pts.max(axis=0)

    # ------------------------------------------------------------------ .npz
    def save(self, path) -> None:
        arrays = {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}
        np.savez_compressed(path, format_version=FORMAT_VERSION, **arrays)

    @classmethod
    def load(cls, path) -> "Scene":
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format_version"]) if "format_version" in data else -1
            if version != FORMAT_VERSION:
                raise ValueError(f"{path}: scene format {version}, expected {FORMAT_VERSION}")
            kwargs = {}
            for f in dataclasses.fields(cls):
                if f.name in data:
                    value = data[f.name]
                    kwargs[f.name] = value.item() if value.ndim == 0 else value
            return cls(**kwargs)
