"""The core render: scene arrays -> camera hits -> light sets -> integrator -> passes.

`render(scene, settings)` is everything the Blender engine, the CLI, tests and benchmarks call.
Passes come back as float32 images, rows top-down, shaped (h, w, channels).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, fields

import numpy as np

from . import budget
from .camera import generate_rays
from .conversion import MAX_AREA_SAMPLES, direct_light_sets, lookup_environment
from .exact import exact_direct
from .forest import build_forest
from .heatmap import heatmap
from .lightcuts import lightcuts_direct
from .raytracer import RayTracer
from .reconstruction import reconstruct_tile
from .sampling import sample_offsets
from .vpl import clamp_loss, trace_vpls
from .scene import Scene
from .surface import shading_points

# (name, channels, channel ids, Blender pass type) -- what update_render_passes registers.
PASSES = (
    ("Combined", 4, "RGBA", "COLOR"),
    ("Depth", 1, "Z", "VALUE"),
    ("Normal", 3, "XYZ", "VECTOR"),
    ("Albedo", 3, "RGB", "COLOR"),
    ("Direct", 3, "RGB", "COLOR"),
    ("Indirect", 3, "RGB", "COLOR"),
    ("Cut Size", 1, "X", "VALUE"),
    ("Cut Heatmap", 3, "RGB", "COLOR"),
    ("Error Bound", 1, "X", "VALUE"),
)

# Depth of pixels that see no geometry: Blender's own convention for the Z pass (finite).
BACKGROUND_DEPTH = 1.0e10

INTEGRATORS = ("lightcuts", "exact")
HEATMAP_SCALES = ("log", "linear")
F32_MAX = float(np.finfo(np.float32).max)

# Hard ranges of the numeric settings (the UI's min/max in properties.py are the same, so the
# CLI's --set refuses what the core would). Beyond them a setting is no longer a choice but a
# typo or an attack: vpl_count=2147483647 asked for 128 GiB. Within them, budget.check()
# refuses a render that does not fit in memory.
RANGES = {
    "epsilon": (0.0, 1.0),
    "max_cut": (0, 10_000_000),
    "seed": (0, 2**31 - 1),
    "threads": (0, 1024),
    "area_density": (0.0, 1e6),
    "area_min_samples": (0, 1 << 16),
    "emission_lights": (0, 10_000_000),
    "world_lights": (0, 10_000_000),
    "sun_samples": (0, 1 << 16),
    "soft_spacing": (0.0, 90.0),  # degrees
    "max_bounces": (0, 64),
    "vpl_count": (0, 10_000_000),
    "vpl_clamp": (0.0, 1.0),
    "samples": (1, 4096),
    "filter_width": (0.01, 100.0),
}


@dataclass
class RenderSettings:
    integrator: str = "lightcuts"
    epsilon: float = 0.02  # error bound, as a fraction of the pixel's total estimate
    max_cut: int = 1000  # cut size cap per shading point (0: no cap)
    heatmap_scale: str = "log"
    seed: int = 0
    threads: int = 0  # 0: all cores
    # Light conversion (conversion.py)
    area_density: float = 64.0  # area-light samples per m² ...
    area_min_samples: int = 16  # ... but at least this many per light (per-light override wins)
    emission_lights: int = 4096  # oriented lights on emissive meshes (two per sample point)
    world_lights: int = 2048  # directional lights for a world that emits
    sun_samples: int = 16  # directional lights over the disc of a sun with angle > 0, at least
    # Soft lights (sun discs, area lights, point/spot radius): one sample per soft_spacing² (degrees)
    # of the light's solid angle seen from the nearest geometry (0: fixed counts).
    soft_spacing: float = 1.0
    # Indirect light (vpl.py)
    indirect: bool = True
    max_bounces: int = 2
    vpl_count: int = 100_000
    vpl_clamp: float = 0.02  # VPL distance clamp, as a fraction of the scene diagonal
    # Anti-aliasing (sampling.py, reconstruction.py)
    samples: int = 1  # per pixel; 1: the pixel centre
    filter_type: str = "blackman_harris"  # or "box"
    filter_width: float = 1.5  # pixels
    reconstruction: bool = True  # reconstruction cuts for all but one sample per pixel

    @property
    def thread_count(self) -> int:
        return self.threads if self.threads > 0 else (os.cpu_count() or 1)

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, "
                             f"not '{self.integrator}'")
        if self.heatmap_scale not in HEATMAP_SCALES:
            raise ValueError(f"heatmap_scale must be log or linear, not '{self.heatmap_scale}'")
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0):
            raise ValueError(f"epsilon must be a finite number >= 0, not {self.epsilon}")
        if self.max_cut < 0:
            raise ValueError(f"max_cut must be >= 0 (0: no cap), not {self.max_cut}")
        for name, (lo, hi) in RANGES.items():
            v = getattr(self, name)
            if not (lo <= v <= hi):  # (NaN and inf fail too: no separate finiteness checks)
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], not {v:g}")
        if self.filter_type not in ("blackman_harris", "box"):
            raise ValueError(f"filter_type must be blackman_harris or box, not "
                             f"'{self.filter_type}'")

    @classmethod
    def names(cls):
        return [f.name for f in fields(cls)]


@dataclass
class RenderOutput:
    passes: dict
    stats: dict = field(default_factory=dict)
    # One line per value the render clamped, zeroed or ignored (the engine reports each).
    warnings: list = field(default_factory=list)


class _Store:
    """Writes float64 results into the float32 passes and keeps the numerics promise there:
    NaN/inf (a bug, counted) and finite values past float32's range (a legitimately huge
    light 1 mm from a wall, counted and warned) become 0, per pass. Checking per tile keeps
    the full-frame images float32 (4 bytes a channel, not 8 + a converted copy)."""

    def __init__(self, images):
        self.images = images
        self.nonfinite = dict.fromkeys(images, 0)
        self.overflow = dict.fromkeys(images, 0)

    def __call__(self, name, index, values):
        v = np.asarray(values, np.float64)
        with np.errstate(over="ignore", invalid="ignore"):
            v32 = v.astype(np.float32)
        bad = ~np.isfinite(v32)
        if bad.any():
            nonfinite = int((~np.isfinite(v)).sum())
            self.nonfinite[name] += nonfinite
            self.overflow[name] += int(bad.sum()) - nonfinite
            v32[bad] = 0.0
        if index is None:
            self.images[name][...] = v32
        else:
            self.images[name][index] = v32


def all_light_sets(scene: Scene, settings: RenderSettings, tracer, stats, lap):
    """Every light set a render uses: the converted emitters by kind, plus the VPLs when
    indirect light is on. VPL statistics go to `stats`; `lap(stage)` times each stage."""
    light_sets = direct_light_sets(scene, settings)
    lap("light_conversion")
    if settings.indirect and settings.max_bounces > 0 and settings.vpl_count > 0:
        vpls, vstats = trace_vpls(scene, light_sets, tracer, settings.vpl_count,
                                  settings.max_bounces, settings.vpl_clamp, settings.seed)
        stats.update(vstats)
        if vpls is not None:
            light_sets["vpl"] = vpls
        if vstats["vpls"] < settings.vpl_count and vstats.get("particles", 0) > 0:
            stats.setdefault("warnings", []).append(
                f"vpl_count={settings.vpl_count}: only {vstats['vpls']} VPLs landed (light "
                "that hits no surface makes none)")
        lap("vpl_tracing")
    stats["lights"] = {kind: len(s) for kind, s in light_sets.items()}
    return light_sets


def render_warnings(scene: Scene, settings: RenderSettings) -> list:
    """What the render will cap or ignore in this scene, known before it starts."""
    out = []
    over = np.nonzero(scene.area_samples > MAX_AREA_SAMPLES)[0]
    for i in over[:3]:
        name = scene.area_names[i] if i < len(scene.area_names) else str(i)
        out.append(f"light '{name}': Samples {int(scene.area_samples[i])} capped to "
                   f"{MAX_AREA_SAMPLES}")
    if len(over) > 3:
        out.append(f"{len(over) - 3} more area lights: Samples capped to {MAX_AREA_SAMPLES}")
    return out


def tiles_of(scene: Scene, size: int):
    """Tiles (x0, y0, w, h) of the crop in image coordinates (row 0 = top), top row first."""
    w, h = scene.crop_size
    return [(x, y, min(size, w - x), min(size, h - y))
            for y in range(0, h, size) for x in range(0, w, size)]


def render(scene: Scene, settings: RenderSettings | None = None, on_tile=None,
           should_stop=None, tile_size: int = 128) -> RenderOutput:
    """Render the scene's crop. Work goes tile by tile (rows top-down); after each tile
    on_tile(done, total, (x0, y0, w, h), images, stats) is called with the images filled so far,
    and should_stop() is polled: when it returns True the finished tiles are kept, the rest stay
    empty (background), and stats["cancelled"] is True."""
    settings = settings or RenderSettings()
    stats = {"seconds": {}}
    clock = time.perf_counter()
    # Refuse what cannot fit before allocating any of it (ResourceLimitError, one line).
    tile_size = budget.tile_side(settings.samples, tile_size)
    stats["memory_estimate"] = budget.check(scene, settings, tile_size).total
    warnings = render_warnings(scene, settings)

    def lap(stage):
        nonlocal clock
        now = time.perf_counter()
        stats["seconds"][stage] = stats["seconds"].get(stage, 0.0) + now - clock
        clock = now

    w, h = scene.crop_size
    n = w * h
    x0c, y0c, x1c, y1c = (int(v) for v in scene.crop)
    tracer = RayTracer(scene.vertices, scene.triangles)
    lap("embree_build")

    # --- lights: the same for every tile ------------------------------------------------
    light_sets = all_light_sets(scene, settings, tracer, stats, lap)
    direct_sets = {k: v for k, v in light_sets.items() if k != "vpl"}
    forest = None
    if settings.integrator == "lightcuts":
        lo, hi = scene.bounds
        forest = build_forest(light_sets, float(np.linalg.norm(hi - lo)), settings.seed)
        lap("light_trees")
        if forest is not None:
            stats["trees"] = {k: {"nodes": len(t), "build_seconds": t.build_seconds}
                              for k, t in forest.trees.items()}
    max_cut = settings.max_cut if settings.max_cut > 0 else np.iinfo(np.int64).max

    # --- images, filled tile by tile ----------------------------------------------------------
    # float32 from the start: a 7680x4320 frame is 2.9 GB of passes, not 5.8 GB + a copy.
    images = {name: np.zeros((n, ch), np.float32) for name, ch, _, _ in PASSES}
    images["Depth"][:] = BACKGROUND_DEPTH
    store = _Store(images)
    if not scene.film_transparent:
        images["Combined"][:, :3] = scene.world_color  # (<= RAD_MAX: fits float32)
        images["Combined"][:, 3] = 1.0
    stats["shadow_rays"] = 0
    hits_total, cut_sizes, clamp_points = 0, [], None
    tiles = tiles_of(scene, tile_size)
    stats["tiles"] = len(tiles)
    stats["cancelled"] = False
    for done, (tx, ty, tw, th) in enumerate(tiles, start=1):
        jj, ii = np.mgrid[ty:ty + th, tx:tx + tw]
        flat = (jj * w + ii).ravel()  # index into the crop's top-down pixel list
        i_px = x0c + ii.ravel()  # Blender pixel coordinates (y from the bottom)
        j_px = y1c - 1 - jj.ravel()
        S = settings.samples
        off = sample_offsets(j_px * int(scene.resolution[0]) + i_px, S, settings.seed,
                             settings.filter_type, settings.filter_width)
        ns = len(flat) * S  # samples of the tile, pixel-major: sample q = pixel * S + s
        origins, dirs, tmax, depth_per_t = generate_rays(
            scene, np.repeat(i_px, S) + off[..., 0].ravel() - 0.5,
            np.repeat(j_px, S) + off[..., 1].ravel() - 0.5)
        prim, t, u, v = tracer.intersect(origins, dirs, tmax)
        hit = np.nonzero(prim >= 0)[0]
        points = shading_points(scene, hit, prim[hit], u[hit], v[hit], origins[hit], dirs[hit])
        lap("camera_rays")
        n_hit = len(hit)
        direct, indirect = np.zeros((n_hit, 3)), np.zeros((n_hit, 3))
        cut_size, bound_ratio = np.zeros(n_hit), np.zeros(n_hit)
        full = np.ones(n_hit, bool)  # samples that get a full lightcut / exact sum
        if settings.integrator == "lightcuts" and S > 1 and settings.reconstruction:
            # The anchors: two samples per pixel (in different strata) get full cuts.
            full = (hit % S == 0) | (hit % S == S // 2)
        fp = points.take(np.nonzero(full)[0])
        if settings.integrator == "exact":
            d, istats = exact_direct(fp, direct_sets, tracer)
            direct[full] = d
            if "vpl" in light_sets:
                ind, vs = exact_direct(fp, {"vpl": light_sets["vpl"]}, tracer)
                indirect[full] = ind
                istats["shadow_rays"] += vs["shadow_rays"]
        else:
            ind = np.zeros((len(fp), 3))
            total, cs, br, istats = lightcuts_direct(
                fp, forest, tracer, settings.epsilon, max_cut, settings.thread_count,
                indirect_out=ind, keep_cut=not full.all())
            direct[full], indirect[full] = total - ind, ind
            cut_size[full], bound_ratio[full] = cs, br
            cut_sizes.append(cs)
            if not full.all():
                istats["shadow_rays"] += reconstruct_tile(
                    forest, points, hit, full, S, th, tw, istats.pop("cut"), tracer, direct,
                    indirect, cut_size, bound_ratio, fp, settings, max_cut,
                    np.asarray(scene.camera_to_world)[:3, 3],
                    float(scene.camera_plane[1] - scene.camera_plane[0]) / float(
                        scene.resolution[0]), bool(scene.camera_ortho))
        stats["shadow_rays"] += istats["shadow_rays"]
        if "kernels" in istats:  # which cut path ran: "numba" (compiled) or "numpy"
            stats["kernels"] = istats["kernels"]
        lap("cuts" if settings.integrator == "lightcuts" else "exact")
        if clamp_points is None and n_hit:
            clamp_points = points
        # Per sample -> per pixel: the filter is importance sampled, so every sample of a
        # pixel weighs 1 / S. Depth is the first sample's (the pixel centre when S = 1).
        comb = np.zeros((ns, 4))
        if not scene.film_transparent:
            comb[:, :3] = scene.world_color
            comb[:, 3] = 1.0
            miss = np.nonzero(prim < 0)[0]
            if scene.world_image.size and len(miss):
                comb[miss, :3] = lookup_environment(scene.world_image, dirs[miss])
        # Emitters are seen with their radiance (Combined = emission/background + direct +
        # indirect).
        emission = scene.mat_emission[scene.tri_material[prim[hit]]]
        comb[hit, :3] = emission + direct + indirect
        comb[hit, 3] = 1.0
        per_sample = {"Combined": comb}
        for name, value in (("Normal", points.normal), ("Albedo", points.kd),
                            ("Direct", direct), ("Indirect", indirect)):
            arr = np.zeros((ns, value.shape[1]))
            arr[hit] = value
            per_sample[name] = arr
        for name, arr in per_sample.items():
            store(name, flat, arr.reshape(len(flat), S, -1).mean(axis=1))
        first = hit[hit % S == 0]
        fi = np.nonzero(hit % S == 0)[0]
        px = flat[first // S]
        store("Depth", (px, 0), scene.camera_clip[0] + t[first] * depth_per_t[first])
        store("Cut Size", (px, 0), cut_size[fi])
        # Error Bound: the final largest node bound / the estimate. inf (a pixel lit only by
        # bounds, with a zero estimate) is written as the largest float32: no inf in a pixel.
        store("Error Bound", (px, 0), np.minimum(bound_ratio[fi], F32_MAX))
        hits_total += n_hit
        lap("passes")
        if on_tile is not None:
            on_tile(done, len(tiles), (tx, ty, tw, th), images, stats)
            lap("display")
        if should_stop is not None and done < len(tiles) and should_stop():
            stats["cancelled"] = True
            stats["tiles_done"] = done
            break
    stats["shadow_rays_per_pixel"] = stats["shadow_rays"] / max(1, n)
    stats["shadow_rays_per_sample"] = stats["shadow_rays"] / max(1, n * settings.samples)
    stats["samples"] = settings.samples
    if cut_sizes:
        cs = np.concatenate(cut_sizes)
        if len(cs):
            stats["cut_mean"] = float(cs.mean())
            stats["cut_p99"] = float(np.percentile(cs, 99))
            stats["cut_max"] = int(cs.max())
    if "vpl" in light_sets and clamp_points is not None:
        stats["vpl_clamp_energy_removed"] = clamp_loss(clamp_points, light_sets["vpl"], tracer,
                                                       settings.seed)
        lap("clamp_estimate")
    # The heatmap's range from the whole frame, its colours a chunk at a time (bounded
    # temporaries: the colour map holds ~15 float64 values per pixel).
    sizes = images["Cut Size"][:, 0]
    positive = sizes[sizes > 0]
    lo = float(positive.min()) if len(positive) else None
    hi = float(positive.max()) if len(positive) else None
    del positive
    heat_range = heatmap(np.zeros(0), settings.heatmap_scale, lo, hi)[1]
    for start in range(0, n, 1 << 20):
        part = slice(start, min(n, start + (1 << 20)))
        store("Cut Heatmap", part, heatmap(sizes[part], settings.heatmap_scale, lo, hi)[0])
    stats["heatmap_range"] = {"scale": settings.heatmap_scale, "min": heat_range[0],
                              "max": heat_range[1]}

    # The numerics promise: nothing non-finite reaches a pixel. NaN/inf is a bug to fix at its
    # cause, so it is counted (tests assert 0) as well as kept out of the image; finite values
    # past float32 (a huge light next to a wall) are counted apart and warned about.
    stats["nonfinite_values"] = sum(store.nonfinite.values())
    stats["overflow_values"] = sum(store.overflow.values())
    for name in images:
        if store.overflow[name]:
            warnings.append(f"{store.overflow[name]} pixel values exceeded float32 and were "
                            f"set to 0 in pass {name}")
        if store.nonfinite[name]:
            warnings.append(f"{store.nonfinite[name]} NaN/inf pixel values were set to 0 in "
                            f"pass {name} (a bug: please report the scene)")
    warnings.extend(stats.pop("warnings", []))
    passes = {name: img.reshape(h, w, -1) for name, img in images.items()}
    stats["pixels"] = n
    stats["hits"] = int(hits_total)
    stats["embree_seconds"] = tracer.seconds
    stats["embree_rays"] = tracer.rays
    lap("passes")
    stats["seconds"]["total"] = sum(stats["seconds"].values())
    stats["warnings"] = list(warnings)
    return RenderOutput(passes, stats, warnings)
