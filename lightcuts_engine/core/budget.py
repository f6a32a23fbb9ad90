"""Peak memory of a render, estimated from the scene and settings before anything is allocated.

A setting that asks for too much (`vpl_count=2147483647`, `samples=2e9`, a 20000x20000 frame, an
area light whose own Samples is 2^31-1) used to allocate 12-128 GiB and crash. `check()` refuses
such a render with one line naming the biggest consumer, its estimate and the memory available.

The model is a sum of parts, each (count x bytes per item), the per-item costs measured with
/usr/bin/time-style peak RSS on this code (README, "Memory"): light sets and trees per light,
VPL tracing per VPL, the per-tile working set per camera sample (the reconstruction cuts' pairs
per sample dominate when samples > 1), Embree per triangle, and the float32 passes per pixel.
Work that is already chunked (the Exact integrator's light x point blocks, the heatmap) costs a
fixed working set.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from . import kernels
from .scene import SUN, Scene

# Bytes per item (measured, rounded up; see the module docstring).
PASS_BYTES_PER_PIXEL = 4 * 22  # nine float32 passes, 22 channels
# A converted light: its light set (96 B) + its two nodes in the forest's packed tables
# (forest.py: 2 x 216 B, + the tree's leaf index and flags: 439 B measured when a node was
# 208 B) + the build's temporaries at their peak (the NumPy builder's window search: 846 B in
# all, measured with tracemalloc; the compiled builder needs less). tests/core/test_budget.py
# measures it.
LIGHT_BYTES = 900
# What the compiled kernels pack on top of the forest (cutkernels.pack_forest): the node tables
# are the forest's own (forest.py builds them in the kernels' layout), so only the per-light
# table, 10 float64 + the set index: 88 B, rounded up.
KERNEL_LIGHT_BYTES = 100
VPL_BYTES = 1500  # a VPL: particle batches, the VPL light set and tree
TRIANGLE_BYTES = 200  # Embree's BVH and its float32 copies
WORLD_PIXEL_BYTES = 64  # importance sampling an environment image
SAMPLE_BYTES = 2000  # a camera sample in a tile: rays, hits, shading point, per-sample passes
PAIR_BYTES = 60  # a (sample, cluster) pair of a cut (the wavefront, the kept anchor cuts)
# A gather point of multidimensional cuts: its packed row (cutkernels.pack_points, 45 float64),
# two gather-tree nodes (multidimkernels.GF/GI_COLUMNS), its light and the permutation.
GATHER_BYTES = 1000
# A pair of a multidimensional cut, as a thread keeps them (multidim.multidim_tile's buffers):
# 89 B of entry and live copy (int64 indices), the rounds' arrays and the buffers' growth room.
# A pixel's product cut grows with its gather points: TYPICAL_CUT x (1 + samples // 2) pairs,
# up to max_cut. Measured on the bunnies with 10k point and spot lights at 128x128, 1 thread
# (tests/core/test_budget.py): the buffers kept, 690 / 288 / 85 MB at 1 / 4 / 16 samples, are
# 105 / 70 / 83 B per budgeted pair (the former 60 B x TYPICAL_CUT: 1.7-2.5x short).
MULTIDIM_PAIR_BYTES = 130
# The Exact integrator's (lights x points) blocks of PAIRS_PER_BATCH pairs.
EXACT_WORKING_BYTES = 300 << 20
# The estimate assumes cuts of at most this many clusters on average (measured means 60-320;
# max_cut caps it below). A reconstructed sample holds the pairs of its 6 voters' cuts.
TYPICAL_CUT = 400
VOTERS = 6
# Reconstruction pairs the compiled path holds at once (reconkernels.PAIRS_PER_BATCH; a test
# keeps the two equal), and the sample count from which a pixel has two anchors
# (pipeline.SECOND_ANCHOR_FROM, likewise).
RECON_BATCH_PAIRS = 1 << 15
SECOND_ANCHOR_FROM = 8
# What a thread's pool keeps of the compiled reconstruction from tile to tile
# (reconkernels.anchor_cuts): per anchor pair its DFS-ordered copy (node, DFS entry, grouping:
# 3 x 8 B, visibility 1 B) with the buffers' 1.5x growth room; per tree node one mark (8 B).
POOLED_ANCHOR_PAIR_BYTES = 38
POOLED_NODE_BYTES = 8
# Samples per render tile: larger S shrinks the tile (render.tile_side) so this holds.
SAMPLES_PER_TILE = 128 * 128


# Address space a render maps beyond what it keeps resident, counted against RLIMIT_AS
# (`ulimit -v`) only: Embree's first scene maps ~128 MiB (its threads and arenas) and its first
# trace ~68 more (measured, VmSize). Without it a limit just above the estimate let the render
# start and Embree then crashed the process (segfault in rtcore_scene, measured at +8 MiB).
ADDRESS_SPACE_RESERVE = 256 * 2**20


class ResourceLimitError(ValueError):
    """The render would not fit in memory. One line: what asks for it, the estimate, what is
    available. A ValueError: the engine and CLI report it as bad input (exit 2)."""


class Estimate(NamedTuple):
    total: int
    parts: dict  # label -> bytes, the label names the setting or object responsible


def available_memory() -> int | None:
    """Bytes this process may still allocate: the least of the system's available memory, the
    cgroup's limit and the address-space rlimit; None where none of these can be read."""
    limits = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except OSError:
        try:
            limits.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            cap = f.read().strip()
        if cap != "max":
            with open("/sys/fs/cgroup/memory.current") as f:
                limits.append(int(cap) - int(f.read()))
    except (OSError, ValueError):
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/status") as f:
                vm = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmSize:"))
            limits.append(soft - vm - ADDRESS_SPACE_RESERVE)
    except (ImportError, OSError, ValueError, StopIteration):
        pass
    return max(0, min(limits)) if limits else None


def tile_side(samples: int, tile_size: int) -> int:
    """Side of the render tiles: tile_size, shrunk so a tile holds at most SAMPLES_PER_TILE
    camera samples (the per-tile working set grows with samples x pixels)."""
    side = int(np.sqrt(SAMPLES_PER_TILE / max(1, samples)))
    return max(1, min(tile_size, side))


def light_counts(scene: Scene, settings) -> dict:
    """Lights a render converts, by label, without converting any (counts only)."""
    from .conversion import (
        area_light_counts,
        emission_point_count,
        radius_counts,
        radius_light_indices,
        sun_disc_counts,
    )

    counts = {}
    spacing = np.radians(settings.soft_spacing)
    not_sun = int((scene.light_type != SUN).sum())
    if not_sun:
        counts[f"{not_sun} point/spot lights"] = not_sun
        soft = radius_light_indices(scene)
        if len(soft):  # each becomes many (conversion.radius_lights)
            counts[f"{not_sun} point/spot lights"] += int(
                radius_counts(scene, soft, spacing).sum()
            ) - len(soft)
    suns = (scene.light_type == SUN) & (scene.light_color.max(axis=1, initial=0) > 0)
    if suns.any():
        counts[f"sun_samples={settings.sun_samples}"] = int(
            sun_disc_counts(scene, np.nonzero(suns)[0], settings.sun_samples, spacing).sum()
        )
    if len(scene.area_position):
        per_light = area_light_counts(
            scene, settings.area_density, settings.area_min_samples, spacing
        )
        live = scene.area_radiance.max(axis=1) > 0
        per_light = np.where(live, per_light, 0)
        if per_light.sum():
            big = int(np.argmax(per_light))
            name = scene.area_names[big] if big < len(scene.area_names) else str(big)
            own = int(scene.area_samples[big])
            label = (
                f"area light '{name}' Samples={own}"
                if own > 0 and per_light[big] * 2 >= per_light.sum()
                else f"area lights (area_density={settings.area_density:g}, "
                f"area_min_samples={settings.area_min_samples})"
            )
            counts[label] = int(per_light.sum())
    if settings.emission_lights and len(scene.triangles):
        if (scene.mat_emission.max(axis=1, initial=0) > 0).any():
            points = emission_point_count(scene, settings.emission_lights, spacing)
            if points:  # two lights a point, more than the budget where soft_spacing asks
                counts[f"emission_lights={settings.emission_lights}"] = 2 * points
    if scene.world_lighting and settings.world_lights:
        counts[f"world_lights={settings.world_lights}"] = settings.world_lights
    return counts


def estimate(scene: Scene, settings, tile_size: int = 128) -> Estimate:
    """Peak bytes the render of `scene` with `settings` allocates beyond the scene itself."""
    parts = {}
    w, h = scene.crop_size
    parts[f"resolution {w}x{h}"] = w * h * PASS_BYTES_PER_PIXEL
    lights = light_counts(scene, settings)
    for label, n in lights.items():
        parts[label] = n * LIGHT_BYTES
    n_lights = sum(lights.values())
    vpls = 0
    if (
        settings.indirect
        and settings.max_bounces > 0
        and settings.vpl_count > 0
        and len(scene.triangles)
        and n_lights
    ):
        vpls = settings.vpl_count
        parts[f"vpl_count={vpls}"] = vpls * VPL_BYTES
    if len(scene.triangles):
        parts[f"{len(scene.triangles)} triangles"] = len(scene.triangles) * TRIANGLE_BYTES
        # Ray kinds some object is invisible to get an Embree scene of their own (pipeline.Frame
        # .tracer): one more BVH over what they see (an upper bound: some may never be built).
        vis = scene.triangle_visibility()
        for kind, k in (
            ("camera", 0),
            ("shadow", 1),
            ("diffuse", 3),
            ("glossy", 4),
            ("transmission", 5),
        ):
            if vis is not None and not vis[k].all():
                parts[f"{kind} rays' Embree scene"] = int(vis[k].sum()) * TRIANGLE_BYTES
    if len(scene.motion_times) and len(scene.motion_vertex_index):
        # Motion blur (motion.py): the still triangles' Embree scene once, the moving ones' per
        # time step, and the row maps of the patched step geometry.
        k, tm = len(scene.motion_times), len(scene.motion_triangles)
        parts[f"motion blur, {k} time steps"] = (
            (len(scene.triangles) - tm) * TRIANGLE_BYTES
            + k * (tm * TRIANGLE_BYTES + len(scene.motion_vertex_index) * 24)
            + 8 * (len(scene.vertices) + len(scene.triangles))
        )
    if scene.world_image.size and scene.world_lighting:
        ih, iw = scene.world_image.shape[:2]
        parts[f"world image {iw}x{ih}"] = ih * iw * WORLD_PIXEL_BYTES
    if scene.tex_pixels.size or scene.tri_uv.size or scene.tri_color.size:
        # Texture data stays in the scene (its own bytes), and the evaluator's registers for
        # a tile: ~a dozen (n, 3) float64 arrays per material at once.
        parts["textures"] = (
            scene.tex_pixels.nbytes
            + scene.tri_uv.nbytes
            + scene.tri_color.nbytes
            + 12 * 24 * 128 * 128
        )
    if settings.integrator == "lightcuts" and kernels.KERNELS == "numba" and n_lights + vpls:
        parts["compiled kernels' forest copy"] = (n_lights + vpls) * KERNEL_LIGHT_BYTES
    s = settings.samples
    side = tile_side(s, tile_size)
    tile_px = min(side * side, w * h)
    tile_samples = tile_px * s
    per_tile = tile_samples * SAMPLE_BYTES
    nodes = 2 * (n_lights + vpls)
    cut = min(settings.max_cut or nodes, nodes, TYPICAL_CUT)
    if settings.integrator == "exact":
        per_tile += EXACT_WORKING_BYTES
    elif s > 1 and settings.sample_cuts == "reconstruction":
        # Anchors (full cuts, kept for the votes): one per pixel, two from SECOND_ANCHOR_FROM
        # samples (pipeline.render_tile). The other samples' pairs: all at once on the NumPy
        # path, in batches of reconkernels.PAIRS_PER_BATCH (x the voters) on the compiled one.
        anchors = min(tile_samples, (2 if s >= SECOND_ANCHOR_FROM else 1) * tile_px)
        rest = (tile_samples - anchors) * VOTERS * cut
        if kernels.KERNELS == "numba" and kernels.compiled() is not None:
            rest = min(rest, RECON_BATCH_PAIRS * VOTERS)
            per_tile += anchors * cut * POOLED_ANCHOR_PAIR_BYTES + nodes * POOLED_NODE_BYTES
        per_tile += (anchors * cut + rest) * PAIR_BYTES
    elif settings.sample_cuts == "multidimensional":
        # One cut per pixel (pairs of gather and light clusters), the gather trees per sample.
        md_cut = min(settings.max_cut or nodes, nodes, TYPICAL_CUT * (1 + s // 2))
        per_tile += tile_samples * GATHER_BYTES + tile_px * md_cut * MULTIDIM_PAIR_BYTES
    else:
        per_tile += tile_samples * cut * PAIR_BYTES
    # Tiles run concurrently, one per thread (render.local_tiles): each has its working set.
    n_tiles = -(-w // side) * -(-h // side)
    parts[f"samples={s}"] = per_tile * max(1, min(settings.thread_count, n_tiles))
    return Estimate(int(sum(parts.values())), parts)


def _gib(n: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n / 2**20:.2f} MiB"


def check(scene: Scene, settings, tile_size: int = 128, available: int | None = None) -> Estimate:
    """The estimate, or ResourceLimitError when it exceeds the memory available (default:
    available_memory(); no check where that is unknown)."""
    est = estimate(scene, settings, tile_size)
    if available is None:
        available = available_memory()
    if available is not None and est.total > available:
        label, part = max(est.parts.items(), key=lambda kv: kv[1])
        raise ResourceLimitError(
            f"not enough memory: {label} needs ~{_gib(part)} (the render ~{_gib(est.total)}), "
            f"{_gib(available)} available"
        )
    return est
