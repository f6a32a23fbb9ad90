"""The render pipeline: prepare(scene, settings) -> Frame, render_tile(frame, tile) -> TileResult,
assemble(frame, results) -> RenderOutput.

A frame's lights do not depend on the pixel, so `prepare` does everything that is per frame once:
light conversion, VPL tracing, the light forest, the VPL clamp statistic and the tiling.
`render_tile` is pure -- the same frame and tile give the same bytes, on any thread, process or
machine -- which is what lets tiles run on threads (render.py), on a Dask cluster
(distributed.py), in any order, and be re-run after a lost worker. `Assembly` places tiles as
they arrive and finishes the frame-wide parts (the heatmap's range, warnings, statistics).

A Frame pickles without its Embree scene (embreex objects do not pickle); each process builds
its own on first use.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import budget
from .camera import generate_rays
from .conversion import MAX_AREA_SAMPLES, direct_light_sets, lookup_environment
from .exact import exact_direct
from .forest import build_forest
from .heatmap import heatmap
from .lightcuts import lightcuts_direct
from .motion import (
    StepTracer,
    camera_at,
    has_motion,
    moves_geometry,
    moving_tracer,
    patched_geometry,
    same_as_base,
    shutter_times,
    step_of,
)
from .multidim import multidim_tile
from .multidim import unavailable_reason as multidim_unavailable
from .raytracer import RayTracer
from .reconstruction import reconstruct_tile
from .sampling import lens_samples, sample_offsets, time_samples
from .scene import Scene
from .settings import BACKGROUND_DEPTH, F32_MAX, PASSES, RenderOutput, RenderSettings
from .specular import sharp_materials, trace_paths
from .surface import shading_points
from .transparency import ShadowTransmittance, camera_layers, transparent_materials
from .vpl import frame_clamp_loss, trace_vpls

# Ray kinds with an Embree scene of their own where some object is invisible to them: the index
# into Scene.triangle_visibility.
RAY_KINDS = {"camera": 0, "shadow": 1, "diffuse": 3, "glossy": 4, "transmission": 5}
# Samples per pixel from which a pixel has two anchors (see render_tile).
SECOND_ANCHOR_FROM = 8
PIXEL_PASSES = tuple(name for name, *_ in PASSES if name != "Cut Heatmap")


@dataclass
class FrameStats:
    """What preparing the frame did: light counts by kind, tree sizes, VPL tracing, memory."""

    lights: dict = field(default_factory=dict)
    trees: dict = field(default_factory=dict)
    vpl: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    memory_estimate: int = 0
    vpl_clamp_energy_removed: float | None = None


@dataclass
class Frame:
    scene: Scene
    settings: RenderSettings
    light_sets: dict  # kind -> LightSet, VPLs under "vpl"
    forest: object  # Forest or None (the exact integrator, or no lights)
    tile_size: int
    tiles: list  # (x0, y0, w, h) in crop coordinates, rows top-down, top row first
    stats: FrameStats
    warnings: list  # known before any pixel: what the render caps or ignores

    def __post_init__(self):
        self._tracers = {}
        self._geometry = {}  # motion-blur step -> (vertices, corner normals)
        # The compiled cuts' buffers per thread (lightcuts_direct's `pools`), kept from tile to
        # tile of the frame and freed with it.
        self.cut_pools = {}
        self._lock = threading.Lock()
        # (camera, shadow, holdout) per triangle, None when every object is ordinary.
        self.visibility = self.scene.triangle_visibility()
        # Materials with sharp specular paths (specular.py), None when the scene has none.
        self.sharp = sharp_materials(self.scene)
        # Materials that let light through (transparency.py), None when every one is opaque.
        self.alpha = transparent_materials(self.scene)
        lobe = self.scene.tex_lobe
        self.textured_emission = bool(len(lobe) and (lobe[:, 4] >= 0).any())
        # The sample-cut method that runs (settings.sample_cuts, or per-sample cuts where the
        # multidimensional kernels cannot run: `fallback` says why, prepare warns).
        self.sample_cuts, self.fallback = self.settings.sample_cuts, ""
        if self.settings.integrator != "lightcuts":
            self.sample_cuts = "per_sample"
        elif self.sample_cuts == "multidimensional":
            self.fallback = multidim_unavailable(self.forest)
            if self.fallback:
                self.sample_cuts = "per_sample"

    def tracer(self, rays: str = "all", step: int | None = None) -> RayTracer:
        """This process's Embree scene for `rays`: "all" (particles' first segment: the whole
        geometry), "camera", "shadow", "diffuse" (particles' bounces), "glossy" / "transmission"
        (sharp reflection / refraction rays): the triangles those rays see -- the same Embree
        scene as "all" unless some object is invisible to them, so a scene whose objects are all
        ordinary builds one Embree scene. Built once, shared by threads (queries on a
        committed Embree scene are thread-safe). `step`: a motion-blur time step (motion.py;
        None: the frame's instant); a step whose geometry is the frame's instant (or a scene
        where only the camera moves) shares the frame's Embree scene."""
        seen = None
        if rays != "all" and self.visibility is not None:
            seen = self.visibility[RAY_KINDS[rays]]
            if seen.all():
                seen = None
        key = "all" if seen is None else rays
        if step is not None and not same_as_base(self.scene, step):
            return self._step_tracer(key, seen, int(step))
        if key not in self._tracers:
            with self._lock:
                if key not in self._tracers:
                    subset = None if seen is None else np.nonzero(seen)[0]
                    self._tracers[key] = RayTracer(
                        self.scene.vertices, self.scene.triangles, subset
                    )
        return self._tracers[key]

    def _step_tracer(self, key, seen, step):
        """A time step's tracer: the still triangles' Embree scene (one for every step) and
        the moving triangles' at this step (motion.StepTracer), so a big still scene is not
        built once per step."""
        with self._lock:
            if (key, step) not in self._tracers:
                still_key = (key, "still")
                if still_key not in self._tracers:
                    still = np.ones(len(self.scene.triangles), bool)
                    still[self.scene.motion_triangles] = False
                    if seen is not None:
                        still &= seen
                    self._tracers[still_key] = RayTracer(
                        self.scene.vertices, self.scene.triangles, np.nonzero(still)[0]
                    )
                self._tracers[(key, step)] = StepTracer(
                    self._tracers[still_key], moving_tracer(self.scene, step, seen)
                )
        return self._tracers[(key, step)]

    def step_geometry(self, step: int | None):
        """(vertices, corner normals) at motion-blur time step `step` (None: the frame's
        instant), built once per process."""
        if step is None or not moves_geometry(self.scene):
            return self.scene.vertices, self.scene.corner_normals
        step = int(step)
        if step not in self._geometry:
            with self._lock:
                if step not in self._geometry:
                    self._geometry[step] = patched_geometry(self.scene, step)
        return self._geometry[step]

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_tracers"], state["_lock"], state["_geometry"] = {}, None, {}
        state["cut_pools"] = {}
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def lightcuts(self, points, tracer, indirect_out, keep_cut=False):
        """lightcuts_direct with this frame's forest, epsilon, cut cap and buffer pools, on one
        thread (the tiles themselves run on the threads: render.py)."""
        return lightcuts_direct(
            points,
            self.forest,
            tracer,
            self.settings.epsilon,
            self.max_cut,
            1,
            indirect_out=indirect_out,
            keep_cut=keep_cut,
            pools=self.cut_pools,
        )

    @property
    def max_cut(self) -> int:
        return self.settings.max_cut if self.settings.max_cut > 0 else np.iinfo(np.int64).max


@dataclass
class TileResult:
    """A tile's pixels (float32, rows top-down, (h * w, channels) per pass; no Cut Heatmap:
    its colours need the whole frame's range) and what computing them cost."""

    tile: tuple
    passes: dict
    shadow_rays: int = 0
    hits: int = 0
    cut_sizes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    kernels: str | None = None
    sample_cuts: str = ""  # the method that ran (per-sample where a worker cannot run the frame's)
    seconds: dict = field(default_factory=dict)
    embree_seconds: float = 0.0
    embree_rays: int = 0
    nonfinite: dict = field(default_factory=dict)  # pass -> NaN/inf values set to 0 (a bug)
    overflow: dict = field(default_factory=dict)  # pass -> values past float32 set to 0


def render_warnings(scene: Scene, settings: RenderSettings) -> list:
    """What the render will cap or ignore in this scene, known before it starts."""
    out = []
    over = np.nonzero(scene.area_samples > MAX_AREA_SAMPLES)[0]
    for i in over[:3]:
        name = scene.area_names[i] if i < len(scene.area_names) else str(i)
        out.append(
            f"light '{name}': Samples {int(scene.area_samples[i])} capped to {MAX_AREA_SAMPLES}"
        )
    if len(over) > 3:
        out.append(f"{len(over) - 3} more area lights: Samples capped to {MAX_AREA_SAMPLES}")
    if moves_geometry(scene) and len(scene.tex_mat):
        # A normal map's / bump's tilt is computed in the frame's orientation of the object.
        mats = np.unique(scene.tri_material[scene.motion_triangles])
        bent = [int(m) for m in mats if m < len(scene.tex_mat) and scene.tex_mat[m, 6] >= 0]
        if bent:
            names = ", ".join(f"'{scene.mat_names[m]}'" for m in bent[:3])
            out.append(
                f"motion blur: normal maps / bump on moving objects ({names}) keep the "
                "orientation of the shutter's centre"
            )
    return out


def tiles_of(scene: Scene, size: int):
    """Tiles (x0, y0, w, h) of the crop in image coordinates (row 0 = top), top row first."""
    w, h = scene.crop_size
    return [
        (x, y, min(size, w - x), min(size, h - y))
        for y in range(0, h, size)
        for x in range(0, w, size)
    ]


class _Timer:
    def __init__(self, seconds: dict):
        self.seconds, self.clock = seconds, time.perf_counter()

    def __call__(self, stage):
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self.clock
        self.clock = now


def all_light_sets(
    scene: Scene,
    settings: RenderSettings,
    tracer,
    stats: FrameStats,
    lap,
    warnings: list,
    diffuse_tracer=None,
):
    """Every light set a render uses: the converted emitters by kind, plus the VPLs when
    indirect light is on. diffuse_tracer: the particles' bounces (None: `tracer`)."""
    light_sets = direct_light_sets(scene, settings)
    lap("light_conversion")
    if settings.indirect and settings.max_bounces > 0 and settings.vpl_count > 0:
        vpls, vstats = trace_vpls(
            scene,
            light_sets,
            tracer,
            settings.vpl_count,
            settings.max_bounces,
            settings.vpl_clamp,
            settings.seed,
            diffuse_tracer=diffuse_tracer,
        )
        stats.vpl = dict(vstats)
        if vpls is not None:
            light_sets["vpl"] = vpls
        if vstats["vpls"] < settings.vpl_count and vstats.get("particles", 0) > 0:
            warnings.append(
                f"vpl_count={settings.vpl_count}: only {vstats['vpls']} VPLs landed (light "
                "that hits no surface makes none)"
            )
        lap("vpl_tracing")
    stats.lights = {kind: len(s) for kind, s in light_sets.items()}
    return light_sets


def prepare(
    scene: Scene,
    settings: RenderSettings | None = None,
    tile_size: int = 128,
    tracer: RayTracer | None = None,
) -> Frame:
    """Everything per frame, before any pixel: refuse what cannot fit in memory (one line,
    ResourceLimitError), convert the lights, trace the VPLs, build the forest, tile the crop."""
    settings = settings or RenderSettings()
    stats = FrameStats()
    lap = _Timer(stats.seconds)
    tile_size = budget.tile_side(settings.samples, tile_size)
    stats.memory_estimate = budget.check(scene, settings, tile_size).total
    warnings = render_warnings(scene, settings)
    tracer = tracer or RayTracer(scene.vertices, scene.triangles)
    lap("embree_build")
    # Particles (VPLs) leave the lights seeing the whole geometry, and bounce seeing what
    # diffuse rays see; shadow and camera rays what they see.
    vis = scene.triangle_visibility()
    diffuse_tracer = None
    if vis is not None and not vis[3].all() and settings.indirect:
        diffuse_tracer = RayTracer(scene.vertices, scene.triangles, np.nonzero(vis[3])[0])
    light_sets = all_light_sets(
        scene, settings, tracer, stats, lap, warnings, diffuse_tracer=diffuse_tracer
    )
    forest = None
    if settings.integrator == "lightcuts":
        lo, hi = scene.bounds
        forest = build_forest(light_sets, float(np.linalg.norm(hi - lo)), settings.seed)
        if forest is not None:
            stats.trees = {
                k: {"nodes": len(t), "build_seconds": t.build_seconds}
                for k, t in forest.trees.items()
            }
            _warm_kernel_pack(forest)
        lap("light_trees")
    frame = Frame(
        scene, settings, light_sets, forest, tile_size, tiles_of(scene, tile_size), stats, warnings
    )
    frame._tracers["all"] = tracer
    if frame.fallback:
        warnings.append(
            f"multidimensional cuts unavailable ({frame.fallback}): per-sample cuts ran instead"
        )
    if diffuse_tracer is not None:
        frame._tracers["diffuse"] = diffuse_tracer
    if frame.sharp is not None:  # what the sharp paths leave out, named once per render
        names = [str(n) for n in scene.mat_names[np.nonzero(frame.sharp)[0][:3]]]
        what = ", ".join(f"'{n}'" for n in names) + (" ..." if frame.sharp.sum() > 3 else "")
        if len(scene.light_type) or len(scene.area_position):
            warnings.append(
                f"mirror/glass materials ({what}): lamps (point, spot, area, sun) "
                "do not appear in their reflections and refractions"
            )
        if "vpl" in light_sets:
            warnings.append(
                f"mirror/glass materials ({what}): indirect light stops at them (no caustics)"
            )
        if frame.alpha is not None:  # (the traced paths see every surface opaque)
            warnings.append(
                f"mirror/glass materials ({what}): transparent and cut-out surfaces are "
                "opaque in their reflections and refractions"
            )
    if frame.visibility is not None and "vpl" in light_sets and not frame.visibility[1].all():
        warnings.append(
            "objects with Shadow visibility off still block indirect light (VPL "
            "particles see every object)"
        )
    if "vpl" in light_sets and moves_geometry(scene):
        warnings.append(
            "motion blur: indirect light (VPLs) is traced in the scene at the shutter's "
            "centre; moving objects are blurred, the light they bounce is not"
        )
    if "vpl" in light_sets:
        # A statistic of the frame, not of a tile: stratified points over the whole crop.
        stats.vpl_clamp_energy_removed = frame_clamp_loss(
            scene,
            light_sets["vpl"],
            forest,
            frame.tracer("diffuse"),  # (every ray goes to a VPL: see render_tile)
            settings.seed,
            settings.epsilon,
            settings.max_cut,
            camera_tracer=frame.tracer("camera"),
        )
        lap("clamp_estimate")
    return frame


def _warm_kernel_pack(forest):
    """Pack the forest for the compiled kernels once, here, rather than racing to do it in the
    first tiles of every thread (the pack fills columns of the forest's node tables in place)."""
    from . import kernels

    if kernels.KERNELS != "numba":
        return
    compiled = kernels.compiled()
    if compiled is not None and compiled.supports(forest):
        compiled.pack_forest(forest)


def _sanitize(values, result: TileResult, name: str) -> np.ndarray:
    """float64 results -> float32 pixels, keeping the numerics promise: NaN/inf (a bug, counted)
    and finite values past float32's range (a huge light 1 mm from a wall: counted, warned)
    become 0."""
    v = np.asarray(values, np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        v32 = v.astype(np.float32)
    bad = ~np.isfinite(v32)
    if bad.any():
        nonfinite = int((~np.isfinite(v)).sum())
        result.nonfinite[name] = result.nonfinite.get(name, 0) + nonfinite
        result.overflow[name] = result.overflow.get(name, 0) + int(bad.sum()) - nonfinite
        v32[bad] = 0.0
    return v32


def render_tile(frame: Frame, tile) -> TileResult:
    """The pixels of one tile (an index into frame.tiles or its (x0, y0, w, h))."""
    if isinstance(tile, (int, np.integer)):
        tile = frame.tiles[int(tile)]
    tx, ty, tw, th = (int(v) for v in tile)
    scene, settings = frame.scene, frame.settings
    # The tracers' counters are per tile (threads share the Embree scenes, not the counts).
    camera_tracer = frame.tracer("camera").view()
    tracer = frame.tracer("shadow").view()
    if "vpl" in frame.light_sets and frame.tracer("diffuse") is not frame.tracer("shadow"):
        # Shadow rays toward VPLs are Cycles' diffuse bounce rays: they see what diffuse rays
        # see (through diffuse-invisible objects, blocked by shadow-invisible ones). (Not with
        # transparent surfaces: their transmittance uses the shadow rays' scene.)
        tracer.indirect = frame.tracer("diffuse")
    if frame.alpha is not None:  # shadow rays carry a transmittance through cut-outs
        tracer = ShadowTransmittance(scene, tracer, frame.alpha, scene.transparent_bounces)
    result = TileResult((tx, ty, tw, th), {})
    lap = _Timer(result.seconds)
    x0c, _, _, y1c = (int(v) for v in scene.crop)
    jj, ii = np.mgrid[ty : ty + th, tx : tx + tw]
    i_px = x0c + ii.ravel()  # Blender pixel coordinates (y from the bottom)
    j_px = y1c - 1 - jj.ravel()
    npx = tw * th
    S = settings.samples
    off = sample_offsets(
        j_px * int(scene.resolution[0]) + i_px,
        S,
        settings.seed,
        settings.filter_type,
        settings.filter_width,
    )
    ns = npx * S  # samples of the tile, pixel-major: sample q = pixel * S + s
    lens = None
    if float(scene.camera_aperture) > 0:  # depth of field: a lens point per sample
        lens = lens_samples(j_px * int(scene.resolution[0]) + i_px, S, settings.seed).reshape(-1, 2)
    camera = steps = None
    if has_motion(scene):  # motion blur: a shutter time per sample (motion.py)
        u_time = time_samples(j_px * int(scene.resolution[0]) + i_px, S, settings.seed)
        times = shutter_times(scene, u_time.ravel(), np.repeat(j_px, S))
        camera = camera_at(scene, times)  # (None: the camera does not move)
        if moves_geometry(scene):
            steps = step_of(scene, times)  # each sample's rays in its step's Embree scene
    origins, dirs, tmax, depth_per_t = generate_rays(
        scene,
        np.repeat(i_px, S) + off[..., 0].ravel() - 0.5,
        np.repeat(j_px, S) + off[..., 1].ravel() - 0.5,
        lens=lens,
        camera=camera,
    )
    views = _StepViews(frame)
    if steps is None:
        prim, t, u, v = camera_tracer.intersect(origins, dirs, tmax)
    else:
        prim, t, u, v = views.intersect(steps, origins, dirs, tmax)
    layers = step_layers = None
    if frame.alpha is not None and steps is not None:  # (per step, in its scenes)
        layers, step_layers = views.layers(steps, origins, dirs, prim, t, u, v)
    elif frame.alpha is not None:  # through holes; layers behind partly transparent hits
        layers = camera_layers(
            scene,
            frame.alpha,
            camera_tracer,
            origins,
            dirs,
            prim,
            t,
            u,
            v,
            int(scene.transparent_bounces),
        )
    hit = np.nonzero(prim >= 0)[0]
    held = None  # samples on a holdout: alpha 0, no light computed
    if frame.visibility is not None and frame.visibility[2].any() and len(hit):
        on_holdout = frame.visibility[2][prim[hit]]
        if on_holdout.any():
            held, hit = hit[on_holdout], hit[~on_holdout]
    if steps is None:
        points = shading_points(scene, hit, prim[hit], u[hit], v[hit], origins[hit], dirs[hit])
    else:
        points = views.shading_points(steps, hit, prim, u, v, origins, dirs)
    lap("camera_rays")
    n_hit = len(hit)
    direct, indirect = np.zeros((n_hit, 3)), np.zeros((n_hit, 3))
    cut_size, bound_ratio = np.zeros(n_hit), np.zeros(n_hit)
    full = np.ones(n_hit, bool)  # samples that get a full lightcut / exact sum
    if frame.sample_cuts == "reconstruction" and S > 1 and steps is None:
        # (Moving geometry: every sample gets a full cut in its step's scene -- the anchors'
        # visibility belongs to another instant.)
        # The anchors: sample 0 of every pixel gets a full cut, and from SECOND_ANCHOR_FROM
        # samples on a second one in another stratum (S // 2).
        full = (hit % S == 0) | ((hit % S == S // 2) & (S >= SECOND_ANCHOR_FROM))
    fp = points.take(np.nonzero(full)[0])
    light_sets = frame.light_sets
    multidim = frame.sample_cuts == "multidimensional" and not multidim_unavailable(frame.forest)
    if steps is not None and not multidim:
        # Moving geometry: the cuts (or exact sums) per time step, each in its own scene.
        istats = views.cuts(steps[hit], fp, direct, indirect, cut_size, bound_ratio)
        result.cut_sizes = cut_size.astype(np.int32)
        if frame.sample_cuts != "per_sample" and settings.integrator == "lightcuts":
            istats["sample_cuts"] = "per_sample"  # (what moving geometry gets: said)
    elif settings.integrator == "exact":
        d, ind, rays = _exact(light_sets, fp, tracer)
        direct[full], indirect[full] = d, ind
        istats = {"shadow_rays": rays}
    elif multidim:
        # One product-graph cut per pixel over its gather points (multidim.py); with moving
        # geometry each gather point's shadow rays in its time step's scenes.
        key = (j_px * int(scene.resolution[0]) + i_px).astype(np.uint64) << np.uint64(31)
        total, ind, cs, br, rays = multidim_tile(
            frame.forest, points, hit // S, key + np.uint64(settings.seed), S, tracer,
            settings.epsilon, frame.max_cut,
            step=None if steps is None else steps[hit],
            tracer_of=lambda k: views.tracer("shadow", k),
            pools=frame.cut_pools,
        )  # fmt: skip
        direct, indirect = total - ind, ind
        cut_size, bound_ratio = cs[hit // S].astype(np.float64), br[hit // S]
        result.cut_sizes = np.asarray(cs[cs > 0], np.int32)
        istats = {"shadow_rays": rays, "kernels": "numba"}
    else:
        ind = np.zeros((len(fp), 3))
        # One thread per tile: the tiles themselves run on the threads (render.py).
        total, cs, br, istats = frame.lightcuts(fp, tracer, ind, keep_cut=not full.all())
        direct[full], indirect[full] = total - ind, ind
        cut_size[full], bound_ratio[full] = cs, br
        result.cut_sizes = np.asarray(cs, np.int32)
        if frame.sample_cuts == "multidimensional":  # this process cannot run them
            istats["sample_cuts"] = "per_sample"
        if not full.all() and frame.forest is not None:  # (no lights: nothing to reuse)
            istats["shadow_rays"] += reconstruct_tile(
                frame.forest,
                points,
                hit,
                full,
                S,
                th,
                tw,
                istats.pop("cut"),
                tracer,
                direct,
                indirect,
                cut_size,
                bound_ratio,
                fp,
                settings,
                frame.max_cut,
                np.asarray(scene.camera_to_world)[:3, 3],
                float(scene.camera_plane[1] - scene.camera_plane[0]) / float(scene.resolution[0]),
                bool(scene.camera_ortho),
                pools=frame.cut_pools,  # (its lone samples' full cuts reuse the tile's buffers)
            )
    result.shadow_rays = int(istats["shadow_rays"])
    result.kernels = istats.get("kernels")  # which cut path ran: "numba" or "numpy"
    # (A process that cannot load the multidimensional kernels -- a cluster worker without
    # numba -- renders its tiles with per-sample cuts, and says so here.)
    result.sample_cuts = istats.pop("sample_cuts", frame.sample_cuts)
    result.hits = n_hit
    lap("cuts" if settings.integrator == "lightcuts" else "exact")
    spec = None
    if frame.sharp is not None and n_hit and steps is None:
        spec = _specular(frame, hit, prim, u, v, origins, dirs, tracer, result)
    elif frame.sharp is not None and n_hit:
        spec = views.specular(steps, hit, prim, u, v, origins, dirs, result)
    if spec is not None:
        lap("specular")
    behind = None
    if step_layers is not None:
        behind = views.behind(step_layers, result, len(prim))
    elif layers is not None:
        behind = _behind(frame, layers, tracer, result, len(prim))
    if behind is not None:
        lap("transparency")

    # Per sample -> per pixel: the filter is importance sampled, so every sample of a pixel
    # weighs 1 / S. Depth is the first sample's (the pixel centre when S = 1).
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
    if frame.textured_emission:
        emission = _emission(scene, points, prim[hit], u[hit], v[hit], dirs[hit], emission)
    comb[hit, :3] = emission + direct + indirect
    comb[hit, 3] = 1.0
    if held is not None:
        comb[held] = 0.0  # a holdout: a hole in the image (Cycles: alpha 0, film or not)
    passes = result.passes
    if spec is not None:  # what the sharp paths bring: lit ends, emitters, the sky
        comb[:, :3] += spec[0] + spec[1] + spec[2]
    if behind is not None:  # what lies behind partly transparent surfaces
        comb[:, :3] += behind[0] + behind[1] + behind[2]
        if scene.film_transparent:  # Film > Transparent: what the rays left through is alpha
            np.subtract.at(comb[:, 3], layers[1][0], layers[1][1])
    per_sample = {"Combined": comb}
    for name, value in (
        ("Normal", points.normal),
        ("Albedo", points.kd),
        ("Direct", direct),
        ("Indirect", indirect),
    ):
        arr = np.zeros((ns, value.shape[1]))
        arr[hit] = value
        per_sample[name] = arr
    if spec is not None:
        per_sample["Direct"] += spec[0]
        per_sample["Indirect"] += spec[1]
    if behind is not None:
        per_sample["Direct"] += behind[0]
        per_sample["Indirect"] += behind[1]
    for name, arr in per_sample.items():
        passes[name] = _sanitize(arr.reshape(npx, S, -1).mean(axis=1), result, name)
    first = hit[hit % S == 0]
    fi = np.nonzero(hit % S == 0)[0]
    px = first // S
    depth = np.full(npx, BACKGROUND_DEPTH)
    depth[px] = scene.camera_clip[0] + t[first] * depth_per_t[first]
    if held is not None:  # a holdout still has a depth (it hides what is behind it)
        hf = held[held % S == 0]
        depth[hf // S] = scene.camera_clip[0] + t[hf] * depth_per_t[hf]
    sizes, bound = np.zeros(npx), np.zeros(npx)
    sizes[px] = cut_size[fi]
    if spec is not None:  # a pixel's cost includes its paths' cuts
        sizes[px] += spec[3][first]
    if behind is not None:
        sizes[px] += behind[3][first]
    # Error Bound: the final largest node bound / the estimate. inf (a pixel lit only by bounds,
    # with a zero estimate) is written as the largest float32: no inf in a pixel.
    bound[px] = np.minimum(bound_ratio[fi], F32_MAX)
    for name, value in (("Depth", depth), ("Cut Size", sizes), ("Error Bound", bound)):
        passes[name] = _sanitize(value[:, None], result, name)
    lap("passes")
    result.embree_seconds += tracer.seconds + camera_tracer.seconds + views.seconds()
    result.embree_rays += tracer.rays + camera_tracer.rays + views.rays()
    return result


class _StepScene:
    """A scene whose vertices and corner normals are a motion-blur step's; every other field
    is the scene's own (for code that reads scene.vertices: transparency's layers and
    shadow transmittance)."""

    def __init__(self, scene, vertices, corner_normals):
        self._scene, self.vertices, self.corner_normals = scene, vertices, corner_normals

    def __getattr__(self, name):
        return getattr(self._scene, name)


class _StepViews:
    """A tile's motion-blur work per time step (motion.py): each sample's rays in the Embree
    scene of its step, with the tile's own counters per scene (RayTracer.view)."""

    def __init__(self, frame: Frame):
        self.frame = frame
        self._views = {}

    def tracer(self, rays, step):
        key = (rays, int(step))
        if key not in self._views:
            view = self.frame.tracer(rays, int(step)).view()
            if rays == "shadow" and self.frame.alpha is not None:  # (through cut-outs)
                view = ShadowTransmittance(
                    self.scene_at(step),
                    view,
                    self.frame.alpha,
                    self.frame.scene.transparent_bounces,
                )
            self._views[key] = view
        return self._views[key]

    def scene_at(self, step):
        """The scene with its geometry at `step` (for code that reads scene.vertices)."""
        return _StepScene(self.frame.scene, *self.frame.step_geometry(step))

    def layers(self, steps, origins, dirs, prim, t, u, v):
        """transparency.camera_layers per step (prim / t / u / v updated in place): the
        layers of all steps (sample indices of the tile) and, per step, (step, its layers)."""
        frame, per = self.frame, []
        for k in np.unique(steps):
            idx = np.nonzero(steps == k)[0]
            pk, tk, uk, vk = prim[idx], t[idx], u[idx], v[idx]
            (s, *rest), (es, ew, ed) = camera_layers(
                self.scene_at(k),
                frame.alpha,
                self.tracer("camera", k),
                origins[idx],
                dirs[idx],
                pk,
                tk,
                uk,
                vk,
                int(frame.scene.transparent_bounces),
            )
            prim[idx], t[idx], u[idx], v[idx] = pk, tk, uk, vk
            per.append((int(k), ((idx[s], *rest), (idx[es], ew, ed))))
        every = tuple(
            tuple(np.concatenate([p[1][g][f] for p in per]) for f in range(len(per[0][1][g])))
            for g in (0, 1)
        )
        return every, per

    def behind(self, per, result, ns):
        """_behind of each step's layers in its scenes, summed."""
        out = None
        for k, layers in per:
            geo = self.frame.step_geometry(k)
            part = _behind(self.frame, layers, self.tracer("shadow", k), result, ns, geo)
            if part is not None:
                out = part if out is None else tuple(a + b for a, b in zip(out, part))
        return out

    def seconds(self):
        return sum(v.seconds for v in self._views.values())

    def rays(self):
        return sum(v.rays for v in self._views.values())

    def intersect(self, steps, origins, dirs, tmax):
        n = len(origins)
        prim, t = np.full(n, -1, np.int64), np.full(n, np.inf)
        u, v = np.zeros(n), np.zeros(n)
        for k in np.unique(steps):
            idx = np.nonzero(steps == k)[0]
            prim[idx], t[idx], u[idx], v[idx] = self.tracer("camera", k).intersect(
                origins[idx], dirs[idx], tmax[idx]
            )
        return prim, t, u, v

    def shading_points(self, steps, hit, prim, u, v, origins, dirs):
        """Shading points of the hits `hit` (sample indices), each on its step's geometry, in
        the order of `hit`."""
        scene, parts = self.frame.scene, []
        sh = steps[hit]
        for k in np.unique(sh):
            i = np.nonzero(sh == k)[0]
            q = hit[i]
            geo = self.frame.step_geometry(k)
            parts.append(
                (i, shading_points(scene, q, prim[q], u[q], v[q], origins[q], dirs[q], geo))
            )
        if not parts:
            return shading_points(scene, hit, prim[hit], u[hit], v[hit], origins[hit], dirs[hit])
        first = parts[0][1]
        out = {}
        for f in first.__dataclass_fields__:
            a = getattr(first, f)
            arr = np.empty((len(hit),) + a.shape[1:], a.dtype)
            for i, p in parts:
                arr[i] = getattr(p, f)
            out[f] = arr
        return type(first)(**out)

    def cuts(self, steps, points, direct, indirect, cut_size, bound_ratio):
        """Full cuts (or exact sums) of every point, grouped by step; fills the arrays in
        place, returns the stats (shadow rays, kernels)."""
        frame, settings = self.frame, self.frame.settings
        stats = {"shadow_rays": 0}
        for k in np.unique(steps):
            idx = np.nonzero(steps == k)[0]
            sub = points.take(idx)
            tracer = self.tracer("shadow", k)
            if settings.integrator == "exact":
                d, ind, rays = _exact(frame.light_sets, sub, tracer)
                direct[idx], indirect[idx] = d, ind
                stats["shadow_rays"] += rays
                continue
            ind = np.zeros((len(idx), 3))
            total, cs, br, st = frame.lightcuts(sub, tracer, ind)
            direct[idx], indirect[idx] = total - ind, ind
            cut_size[idx], bound_ratio[idx] = cs, br
            stats["shadow_rays"] += st["shadow_rays"]
            if st.get("kernels") is not None:
                stats["kernels"] = st["kernels"]
        return stats

    def specular(self, steps, hit, prim, u, v, origins, dirs, result):
        """The sharp paths (_specular) of each step's hits in that step's scenes, summed."""
        out = None
        sh = steps[hit]
        for k in np.unique(sh):
            part = _specular(
                self.frame,
                hit[sh == k],
                prim,
                u,
                v,
                origins,
                dirs,
                self.tracer("shadow", k),
                result,
                step=int(k),
            )
            if part is not None:
                out = part if out is None else tuple(a + b for a, b in zip(out, part))
        return out


def _exact(light_sets, points, tracer):
    """The Exact integrator at `points`: (direct (n, 3), indirect (n, 3) from the VPLs,
    shadow rays)."""
    direct, st = exact_direct(points, {k: s for k, s in light_sets.items() if k != "vpl"}, tracer)
    rays = st["shadow_rays"]
    indirect = np.zeros((len(points), 3))
    if "vpl" in light_sets:
        # (a RayTracer's rays toward VPLs may have their own Embree scene: toward_vpls)
        to_vpls = tracer.toward_vpls() if hasattr(tracer, "toward_vpls") else tracer
        indirect, vs = exact_direct(points, {"vpl": light_sets["vpl"]}, to_vpls)
        rays += vs["shadow_rays"]
    return direct, indirect, rays


def _emission(scene, points, prim, u, v, dirs, emission):
    """Camera hits' emission where a material's is textured (tex_lobe column 4)."""
    from . import textures

    mat = scene.tri_material[prim]
    # (the program's normal is the surface's front side: flip the point's back to it)
    vals, sel = textures.evaluate(
        scene, 4, mat, prim, u, v, points.position, points.normal, incoming=dirs
    )
    if vals is None:
        return emission
    return np.where(sel[:, None], np.maximum(vals, 0.0), emission)


def _behind(frame: Frame, layers, tracer, result, ns, geometry=None):
    """Per-sample (direct, indirect, emitted + background, cut sizes) of the layers behind
    partly transparent camera hits (transparency.camera_layers), or None when there are none.
    A layer's kd / ks are scaled by its throughput, so its cut's threshold stays relative to
    the pixel (as the sharp paths' ends)."""
    (s, p, lu, lv, lo, ld, w), (es, ew, ed) = layers
    if len(s) == 0 and len(es) == 0:
        return None
    scene, settings = frame.scene, frame.settings
    direct, indirect = np.zeros((ns, 3)), np.zeros((ns, 3))
    emitted, cuts = np.zeros((ns, 3)), np.zeros(ns)
    if len(s):
        pts = shading_points(scene, s, p, lu, lv, lo, ld, geometry)
        pts.kd = pts.kd * w[:, None]
        pts.ks = pts.ks * w[:, None]
        em = scene.mat_emission[scene.tri_material[p]]
        if frame.textured_emission:
            em = _emission(scene, pts, p, lu, lv, ld, em)
        for c in range(3):
            emitted[:, c] += np.bincount(s, em[:, c] * w, ns)
        if settings.integrator == "exact":
            d, ind, rays = _exact(frame.light_sets, pts, tracer)
        else:
            ind = np.zeros((len(pts), 3))
            total, cs, _, st = frame.lightcuts(pts, tracer, ind)
            d, rays = total - ind, st["shadow_rays"]
            cuts = np.bincount(s, cs, ns).astype(np.float64)
        for c in range(3):
            direct[:, c] = np.bincount(s, d[:, c], ns)
            indirect[:, c] = np.bincount(s, ind[:, c], ns)
        result.shadow_rays += int(rays)
    if len(es) and not scene.film_transparent:
        bg = np.broadcast_to(scene.world_color, (len(es), 3))
        if scene.world_image.size:
            bg = lookup_environment(scene.world_image, ed)
        for c in range(3):
            emitted[:, c] += np.bincount(es, bg[:, c] * ew, ns)
    return direct, indirect, emitted, cuts


def _specular(frame: Frame, hit, prim, u, v, origins, dirs, tracer, result, step=None):
    """Per-sample (direct, indirect, emitted + sky, cut sizes) of the sharp paths leaving the
    tile's camera hits on sharp materials (specular.py), or None when no hit is on one.
    Reflection / refraction rays see what glossy / transmission rays see (the full Embree
    scene unless some object is invisible to them); their ends' shadow rays use `tracer`."""
    scene, settings = frame.scene, frame.settings
    on = frame.sharp[scene.tri_material[prim[hit]]]
    if not on.any():
        return None
    ns = len(prim)
    idx = hit[on]
    g, t = frame.tracer("glossy", step), frame.tracer("transmission", step)
    paths = {"glossy": g.view()}
    paths["transmission"] = paths["glossy"] if t is g else t.view()  # (one scene: one view)
    ends, owner, (e_idx, e_rgb) = trace_paths(
        scene,
        frame.sharp,
        idx,
        prim[idx],
        u[idx],
        v[idx],
        origins[idx],
        dirs[idx],
        paths,
        None if step is None else frame.step_geometry(step),
    )
    direct, indirect = np.zeros((ns, 3)), np.zeros((ns, 3))
    emitted, cuts = np.zeros((ns, 3)), np.zeros(ns)
    for c in range(3):
        emitted[:, c] = np.bincount(e_idx, e_rgb[:, c], ns)
    if ends is not None:
        if settings.integrator == "exact":
            d, ind, rays = _exact(frame.light_sets, ends, tracer)
        else:
            ind = np.zeros((len(ends), 3))
            total, cs, _, st = frame.lightcuts(ends, tracer, ind)
            d, rays = total - ind, st["shadow_rays"]
            cuts = np.bincount(owner, cs, ns)
        for c in range(3):
            direct[:, c] = np.bincount(owner, d[:, c], ns)
            indirect[:, c] = np.bincount(owner, ind[:, c], ns)
        result.shadow_rays += int(rays)
    views = {id(t): t for t in paths.values()}.values()
    result.embree_seconds += sum(t.seconds for t in views)
    result.embree_rays += sum(t.rays for t in views)
    return direct, indirect, emitted, cuts


class Assembly:
    """The frame's passes, filled as tile results arrive (in any order)."""

    def __init__(self, frame: Frame):
        self.frame = frame
        scene = frame.scene
        w, h = (int(v) for v in scene.crop_size)
        self.width, self.height = w, h
        # float32 from the start: a 7680x4320 frame is 2.9 GB of passes, not 5.8 GB + a copy.
        self.images = {name: np.zeros((w * h, ch), np.float32) for name, ch, _, _ in PASSES}
        self.images["Depth"][:] = BACKGROUND_DEPTH
        if not scene.film_transparent:
            self.images["Combined"][:, :3] = scene.world_color  # (<= RAD_MAX: fits float32)
            self.images["Combined"][:, 3] = 1.0
        self.done = []
        self.seconds = {}
        self.shadow_rays = self.hits = self.embree_rays = 0
        self.embree_seconds = 0.0
        self.kernels = None
        self.methods = set()  # the sample-cut methods the tiles ran
        self.cut_sizes = []
        self.nonfinite = dict.fromkeys(self.images, 0)
        self.overflow = dict.fromkeys(self.images, 0)

    def add(self, result: TileResult):
        tx, ty, tw, th = result.tile
        view = {name: img.reshape(self.height, self.width, -1) for name, img in self.images.items()}
        for name, values in result.passes.items():
            view[name][ty : ty + th, tx : tx + tw] = values.reshape(th, tw, -1)
        self.done.append(result.tile)
        for stage, s in result.seconds.items():
            self.seconds[stage] = self.seconds.get(stage, 0.0) + s
        self.shadow_rays += result.shadow_rays
        self.hits += result.hits
        self.embree_seconds += result.embree_seconds
        self.embree_rays += result.embree_rays
        if result.kernels is not None:
            self.kernels = result.kernels
        if result.sample_cuts:
            self.methods.add(result.sample_cuts)
        if len(result.cut_sizes):
            self.cut_sizes.append(result.cut_sizes)
        for name, k in result.nonfinite.items():
            self.nonfinite[name] += k
        for name, k in result.overflow.items():
            self.overflow[name] += k

    def stats(self, cuts: bool = True) -> dict:
        """The statistics so far (the report's and the stats line's dict); cuts=False leaves
        out the cut-size percentiles (progress calls: they would re-sort every tile's cuts)."""
        frame, fs = self.frame, self.frame.stats
        n = self.width * self.height
        settings = frame.settings
        stats = {
            "seconds": {**fs.seconds, **self.seconds},
            "memory_estimate": fs.memory_estimate,
            "lights": dict(fs.lights),
            "tiles": len(frame.tiles),
            "shadow_rays": self.shadow_rays,
            "samples": settings.samples,
            # the method that ran: the frame's, unless some tile had to fall back
            "sample_cuts": " + ".join(sorted(self.methods)) or frame.sample_cuts,
        }
        stats.update(fs.vpl)
        if fs.trees:
            stats["trees"] = fs.trees
        if self.kernels is not None:
            stats["kernels"] = self.kernels
        stats["shadow_rays_per_pixel"] = self.shadow_rays / max(1, n)
        stats["shadow_rays_per_sample"] = self.shadow_rays / max(1, n * settings.samples)
        if cuts and self.cut_sizes:
            cs = np.concatenate(self.cut_sizes)
            stats["cut_mean"] = float(cs.mean())
            stats["cut_p99"] = float(np.percentile(cs, 99))
            stats["cut_max"] = int(cs.max())
        if fs.vpl_clamp_energy_removed is not None:
            stats["vpl_clamp_energy_removed"] = fs.vpl_clamp_energy_removed
        stats["pixels"] = n
        stats["hits"] = int(self.hits)
        prep = list({id(t): t for t in frame._tracers.values()}.values())
        stats["embree_seconds"] = self.embree_seconds + sum(t.seconds for t in prep)
        stats["embree_rays"] = self.embree_rays + sum(t.rays for t in prep)
        return stats

    def finish(self, cancelled: bool = False) -> RenderOutput:
        """The frame's passes (h, w, channels), statistics and warnings."""
        t0 = time.perf_counter()
        frame, images, n = self.frame, self.images, self.width * self.height
        settings = frame.settings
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
            images["Cut Heatmap"][part] = heatmap(sizes[part], settings.heatmap_scale, lo, hi)[0]
        stats = self.stats()
        stats["heatmap_range"] = {
            "scale": settings.heatmap_scale,
            "min": heat_range[0],
            "max": heat_range[1],
        }
        stats["cancelled"] = cancelled
        if cancelled:
            stats["tiles_done"] = len(self.done)
        # The numerics promise: nothing non-finite reaches a pixel. NaN/inf is a bug to fix at
        # its cause, so it is counted (tests assert 0) as well as kept out of the image; finite
        # values past float32 (a huge light next to a wall) are counted apart and warned about.
        stats["nonfinite_values"] = sum(self.nonfinite.values())
        stats["overflow_values"] = sum(self.overflow.values())
        warnings = list(frame.warnings)
        for name in images:
            if self.overflow[name]:
                warnings.append(
                    f"{self.overflow[name]} pixel values exceeded float32 and were "
                    f"set to 0 in pass {name}"
                )
            if self.nonfinite[name]:
                warnings.append(
                    f"{self.nonfinite[name]} NaN/inf pixel values were set to 0 "
                    f"in pass {name} (a bug: please report the scene)"
                )
        passes = {name: img.reshape(self.height, self.width, -1) for name, img in images.items()}
        stats["seconds"]["passes"] = stats["seconds"].get("passes", 0.0) + (
            time.perf_counter() - t0
        )
        stats["seconds"]["total"] = sum(v for k, v in stats["seconds"].items() if k != "total")
        stats["warnings"] = list(warnings)
        return RenderOutput(passes, stats, warnings)


def assemble(frame: Frame, results) -> RenderOutput:
    """The frame's passes from its tiles' results (any order)."""
    asm = Assembly(frame)
    for r in results:
        asm.add(r)
    return asm.finish(cancelled=len(asm.done) < len(frame.tiles))
