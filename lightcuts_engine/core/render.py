"""The core render: scene arrays -> camera hits -> light sets -> integrator -> passes.

`render(scene, settings)` is everything the Blender engine, the CLI, tests and benchmarks call.
Passes come back as float32 images, rows top-down, shaped (h, w, channels).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, fields

import numpy as np

from .camera import generate_rays
from .exact import exact_direct
from .lightset import build_light_sets
from .raytracer import RayTracer
from .scene import Scene
from .surface import shading_points

# (name, channels, channel ids, Blender pass type) -- what update_render_passes registers.
PASSES = (
    ("Combined", 4, "RGBA", "COLOR"),
    ("Depth", 1, "Z", "VALUE"),
    ("Normal", 3, "XYZ", "VECTOR"),
    ("Albedo", 3, "RGB", "COLOR"),
    ("Direct", 3, "RGB", "COLOR"),
)

# Depth of pixels that see no geometry: Blender's own convention for the Z pass (finite).
BACKGROUND_DEPTH = 1.0e10

INTEGRATORS = ("exact",)


@dataclass
class RenderSettings:
    integrator: str = "exact"
    seed: int = 0

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, "
                             f"not '{self.integrator}'")

    @classmethod
    def names(cls):
        return [f.name for f in fields(cls)]


@dataclass
class RenderOutput:
    passes: dict
    stats: dict = field(default_factory=dict)


def render(scene: Scene, settings: RenderSettings | None = None) -> RenderOutput:
    settings = settings or RenderSettings()
    stats = {"seconds": {}}
    clock = time.perf_counter()

    def lap(stage):
        nonlocal clock
        now = time.perf_counter()
        stats["seconds"][stage] = stats["seconds"].get(stage, 0.0) + now - clock
        clock = now

    w, h = scene.crop_size
    tracer = RayTracer(scene.vertices, scene.triangles)
    lap("embree_build")

    origins, dirs, tmax, depth_per_t = generate_rays(scene)
    prim, t, u, v = tracer.intersect(origins, dirs, tmax)
    hit = np.nonzero(prim >= 0)[0]
    points = shading_points(scene, hit, prim[hit], u[hit], v[hit], origins[hit], dirs[hit])
    lap("camera_rays")

    light_sets = build_light_sets(scene)
    stats["lights"] = {kind: len(s) for kind, s in light_sets.items()}
    lap("light_sets")

    direct, istats = exact_direct(points, light_sets, tracer)
    stats.update(istats)
    lap("direct")

    n = w * h
    combined = np.zeros((n, 4))
    if not scene.film_transparent:
        combined[:, :3] = scene.world_color
        combined[:, 3] = 1.0
    combined[hit, :3] = direct
    combined[hit, 3] = 1.0
    depth = np.full((n, 1), BACKGROUND_DEPTH)
    depth[hit, 0] = scene.camera_clip[0] + t[hit] * depth_per_t[hit]
    normal = np.zeros((n, 3))
    normal[hit] = points.normal
    albedo = np.zeros((n, 3))
    albedo[hit] = points.kd
    direct_img = np.zeros((n, 3))
    direct_img[hit] = direct
    images = {"Combined": combined, "Depth": depth, "Normal": normal, "Albedo": albedo,
              "Direct": direct_img}

    # The numerics promise: nothing non-finite reaches a pixel. A violation is a bug to fix at
    # its cause, so it is counted (tests assert 0) as well as kept out of the image.
    stats["nonfinite_values"] = 0
    passes = {}
    for name, img in images.items():
        bad = ~np.isfinite(img)
        stats["nonfinite_values"] += int(bad.sum())
        img = np.where(bad, 0.0, img)
        passes[name] = img.astype(np.float32).reshape(h, w, -1)
    stats["pixels"] = n
    stats["hits"] = int(len(hit))
    stats["embree_seconds"] = tracer.seconds
    stats["embree_rays"] = tracer.rays
    lap("passes")
    stats["seconds"]["total"] = sum(stats["seconds"].values())
    return RenderOutput(passes, stats)
