"""Memory is estimated before it is allocated: hard ranges on the settings, and budget.check()
refusing, in one line naming the setting or object, a render that cannot fit."""

import dataclasses
import os
import tracemalloc

import numpy as np
import pytest

from lightcuts_engine.core import budget, conversion
from lightcuts_engine.core import pipeline as render_mod
from lightcuts_engine.core.pipeline import render_warnings
from lightcuts_engine.core.render import RANGES, RenderSettings, render
from lightcuts_engine.core.scene import SPOT
from lightcuts_engine.core.scenes import mesh_scene, point, quad, with_area

GIB = 1 << 30


@pytest.mark.parametrize(
    "name,value",
    [
        ("vpl_count", 2147483647),
        ("world_lights", 2e9),
        ("samples", 2e9),
        ("samples", 0),
        ("emission_lights", 10**8),
        ("max_bounces", 1000),
        ("area_min_samples", 2**31 - 1),
        ("sun_samples", 10**9),
        ("epsilon", float("nan")),
        ("filter_width", 1e9),
        ("area_density", 1e300),
        ("threads", -1),
    ],
)
def test_settings_outside_their_hard_range_are_refused(name, value):
    with pytest.raises(ValueError, match=f"^{name} must be"):
        RenderSettings(**{name: value})


def test_every_range_holds_its_default():
    d = RenderSettings(samples=1)
    for name, (lo, hi) in RANGES.items():
        assert lo <= getattr(d, name) <= hi, name


def _scene(res=(32, 32)):
    return mesh_scene([quad((0, 0, 0), 6.0)], [point((0, 0, 2), 1.0)], resolution=res)


def _refused_before_allocating(monkeypatch, scene, settings, *words, available=4 * GIB):
    """render() raises ResourceLimitError (a ValueError) with one line containing `words`, and
    allocates (nearly) nothing first."""
    monkeypatch.setattr(budget, "available_memory", lambda: available)

    def went_on(*args, **kw):  # the render's first allocation: it must not get there
        raise AssertionError("the render went on to allocate")

    monkeypatch.setattr(render_mod, "RayTracer", went_on)
    tracemalloc.start()
    try:
        with pytest.raises(budget.ResourceLimitError) as err:
            render(scene, settings)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(err.value)
    assert isinstance(err.value, ValueError) and "\n" not in msg
    for w in words:
        assert w in msg, msg
    assert peak < 64 << 20, (peak, msg)
    return msg


def test_huge_resolution_is_refused(monkeypatch):
    s = _scene((20000, 20000))
    msg = _refused_before_allocating(
        monkeypatch,
        s,
        RenderSettings(samples=1),
        "resolution 20000x20000",
        "32.8 GiB",
        "4.0 GiB available",
    )
    assert msg.startswith("not enough memory: ")


def test_vpl_count_at_its_hard_maximum_is_refused_when_it_does_not_fit(monkeypatch):
    s = _scene()
    _refused_before_allocating(
        monkeypatch,
        s,
        RenderSettings(samples=1, vpl_count=10_000_000),
        "vpl_count=10000000 needs ~14.0 GiB",
        available=2 * GIB,
    )


def test_an_area_lights_own_samples_are_capped_with_a_warning(monkeypatch):
    """A .blend can hold Samples = 2^31 - 1 (it asked for 128 GiB): capped to MAX_AREA_SAMPLES
    with a warning naming the light, and the estimate counts the capped value -- which is then
    refused by name where even that does not fit."""
    s = with_area(_scene(), samples=1)
    s.area_names = np.array(["Panel"])
    s.area_samples = np.array([2**31 - 1])
    assert conversion.area_light_counts(s, 64.0, 16).tolist() == [conversion.MAX_AREA_SAMPLES]
    assert render_warnings(s, RenderSettings(samples=1)) == [
        f"light 'Panel': Samples 2147483647 capped to {conversion.MAX_AREA_SAMPLES}"
    ]
    est = budget.estimate(s, RenderSettings(samples=1, indirect=False))
    assert (
        est.parts["area light 'Panel' Samples=2147483647"]
        == conversion.MAX_AREA_SAMPLES * budget.LIGHT_BYTES
    )
    mib = conversion.MAX_AREA_SAMPLES * budget.LIGHT_BYTES / 2**20
    _refused_before_allocating(
        monkeypatch,
        s,
        RenderSettings(samples=1, indirect=False),
        f"area light 'Panel' Samples=2147483647 needs ~{mib:.1f} MiB",
        available=512 << 20,
    )


def test_large_samples_shrink_the_tiles():
    """The per-tile working set grows with pixels x samples: more samples, smaller tiles, so
    samples=4096 stays within the same bound as samples=1 (bounded chunks, not a refusal)."""
    assert [budget.tile_side(s, 128) for s in (1, 2, 4, 16, 64, 4096)] == [128, 90, 64, 32, 16, 2]
    big = _scene((256, 256))
    one = budget.estimate(big, RenderSettings(samples=1))
    many = budget.estimate(big, RenderSettings(samples=4096))
    # (a reconstructed sample holds its 6 voters' cuts: at most 6x a full cut's pairs; the
    # compiled reconstruction holds a batch of them, far less)
    assert many.parts["samples=4096"] <= 6 * one.parts["samples=1"]
    real = budget.kernels.KERNELS
    try:  # the NumPy reconstruction holds every pair of the tile at once
        budget.kernels.KERNELS = "numpy"
        one = budget.estimate(big, RenderSettings(samples=1))
        many = budget.estimate(big, RenderSettings(samples=4096))
        assert one.parts["samples=1"] < many.parts["samples=4096"] <= 6 * one.parts["samples=1"]
    finally:
        budget.kernels.KERNELS = real
    s = _scene((40, 40))
    out = render(
        dataclasses.replace(s, resolution=np.array([40, 40]), crop=np.array([0, 0, 40, 40])),
        RenderSettings(samples=16, indirect=False, threads=1),
    )
    assert out.stats["tiles"] == 4  # 32 x 32 tiles over 40 x 40


def test_render_reports_its_estimate_and_fits():
    out = render(_scene(), RenderSettings(samples=1, vpl_count=300, threads=1))
    est = budget.estimate(_scene(), RenderSettings(samples=1, vpl_count=300, threads=1))
    assert out.stats["memory_estimate"] == est.total > 0
    assert budget.available_memory() is None or budget.available_memory() > 0


def test_light_bytes_cover_the_light_set_and_the_forest_build(monkeypatch):
    """LIGHT_BYTES against what conversion and build_forest really allocate (tracemalloc; the
    NumPy builder, whose window temporaries are the larger and all traced): at least the peak,
    at most 1.5x it."""
    from lightcuts_engine.core import kernels
    from lightcuts_engine.core.forest import build_forest

    monkeypatch.setattr(kernels, "KERNELS", "numpy")
    rng = np.random.default_rng(1)
    n = 20000
    s = mesh_scene(
        [quad((0, 0, 0), 6.0)],
        [point(tuple(p), 1.0) for p in rng.uniform(-2, 2, (n, 3)) + [0, 0, 3]],
        resolution=(8, 8),
    )
    s.light_type[::2] = SPOT  # spots: the cone term and the 6-D Morton key
    tracemalloc.start()
    try:
        sets = conversion.direct_light_sets(s, RenderSettings(samples=1, indirect=False))
        forest = build_forest(sets, 10.0, 0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(forest) == 2 * n - 1
    per_light = peak / n
    assert per_light <= budget.LIGHT_BYTES <= 1.5 * per_light, per_light


def test_the_compiled_kernels_forest_copy_is_counted(monkeypatch):
    """With the compiled kernels, the forest is packed (cutkernels.pack_forest): the node tables
    are the forest's own, and the estimate counts at least what the pack adds to them."""
    from lightcuts_engine.core import kernels
    from lightcuts_engine.core.forest import build_forest

    mod = kernels.compiled()
    if mod is None:
        pytest.skip(f"numba kernels unavailable: {kernels.reason}")
    rng = np.random.default_rng(0)
    lights = [point(tuple(p), 1.0) for p in rng.uniform(-2, 2, (500, 3)) + [0, 0, 3]]
    s = mesh_scene([quad((0, 0, 0), 6.0)], lights, resolution=(8, 8))
    settings = RenderSettings(samples=1, indirect=False, threads=1)
    monkeypatch.setattr(kernels, "KERNELS", "numba")
    part = budget.estimate(s, settings).parts["compiled kernels' forest copy"]
    sets = conversion.direct_light_sets(s, settings)
    lo, hi = s.bounds
    forest = build_forest(sets, float(np.linalg.norm(hi - lo)), 0)
    pack = mod.pack_forest(forest)
    assert pack[0] is forest.node_f and pack[1] is forest.node_i  # no copy of the nodes
    packed = sum(a.nbytes for a in pack[2:])
    assert packed <= part <= 1.5 * packed, (packed, part)
    monkeypatch.setattr(kernels, "KERNELS", "numpy")
    assert "compiled kernels' forest copy" not in budget.estimate(s, settings).parts


def test_reconstruction_constants_match_the_pipeline_and_the_kernels():
    """The estimate's copies of the anchor rule and the compiled batch size are the real ones
    (an estimate on stale constants over- or under-counts every anti-aliased render)."""
    from lightcuts_engine.core import pipeline, reconkernels

    assert budget.SECOND_ANCHOR_FROM == pipeline.SECOND_ANCHOR_FROM
    assert budget.RECON_BATCH_PAIRS == reconkernels.PAIRS_PER_BATCH


_UNDER_LIMIT = """
import resource, sys
from lightcuts_engine.core import kernels, scenes
from lightcuts_engine.core.budget import ResourceLimitError, estimate
from lightcuts_engine.core.render import render
from lightcuts_engine.core.settings import RenderSettings
kernels.load()
scene = scenes.many_light_scene(n=3000, res=(64, 64))
settings = RenderSettings(samples=1, indirect=False, threads=1)
vm = next(int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmSize:"))
limit = vm + estimate(scene, settings).total + int(sys.argv[1]) * 2**20
resource.setrlimit(resource.RLIMIT_AS, (limit, resource.RLIM_INFINITY))
try:
    out = render(scene, settings)
except ResourceLimitError as e:
    print("refused:", e)
else:
    print("rendered", float(out.passes["Combined"].sum()) > 0)
"""


@pytest.mark.parametrize("slack_mib, outcome", [(8, "refused"), (400, "rendered True")])
def test_an_address_space_limit_refuses_in_one_line_or_renders(tmp_path, slack_mib, outcome):
    """`ulimit -v` a little above the estimate: refused before Embree maps its threads (it
    segfaulted there, in a fresh process, with 8 MiB to spare); with room, the render runs."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    script = tmp_path / "limited.py"
    script.write_text(_UNDER_LIMIT)
    run = subprocess.run(
        [sys.executable, str(script), str(slack_mib)],
        capture_output=True,
        text=True,
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().startswith(outcome), run.stdout


def test_multidimensional_cuts_buffers_fit_their_share_of_the_estimate():
    """What a thread keeps for multidimensional cuts (multidim_tile's pooled buffers: pairs,
    gather trees, rounds), after rendering every tile, is within the estimate's share for them
    (its tile part minus the per-sample part). Real cuts: 10k lights over the bunnies, whose
    product cuts grow with the samples (the former 60 B x 400 pairs a pixel fell 1.7-2.5x short
    at each of these sample counts)."""
    from lightcuts_engine.core import multidim
    from lightcuts_engine.core.scenes import bunny_scene

    if multidim.unavailable_reason(None) or multidim._module()[0] is None:
        pytest.skip("multidimensional kernels unavailable")
    scene = bunny_scene(10_000, (128, 128), kinds=("point", "spot"))
    for s in (1, 4, 16):
        st = RenderSettings(samples=s, indirect=False, threads=1, sample_cuts="multidimensional")
        frame = render_mod.prepare(scene, st)
        for t in range(len(frame.tiles)):
            render_mod.render_tile(frame, t)
        (pool,) = frame.cut_pools.values()
        kept = sum(a.nbytes for a in pool.work.buf.values())
        side = budget.tile_side(s, 128)
        tile_samples = min(side * side, 128 * 128) * s
        share = budget.estimate(scene, st).parts[f"samples={s}"]
        share -= tile_samples * budget.SAMPLE_BYTES
        assert kept <= share, (s, kept, share)
