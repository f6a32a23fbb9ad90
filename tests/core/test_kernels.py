"""Compiled (numba) cut kernels against the NumPy path, the reference: the same cuts, the same
shadow rays and the same pixels (to 1e-12 relative) on scenes covering every light feature; and
the fallback to NumPy when numba is forced off or cannot load."""

import os
import subprocess
import sys

import numpy as np
import pytest

from lightcuts_engine.core import kernels, lightcuts, surface
from lightcuts_engine.core.pipeline import prepare
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scene import NO_DIFFUSE, NO_GLOSSY, NO_SHADOW
from lightcuts_engine.core.scenes import (
    many_light_scene,
    mesh_scene,
    point,
    quad,
    spot,
    sun,
    top_camera,
    with_area,
)

from .test_spread import spread_scene
from .test_visibility import scene as visibility_scene

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

needs_numba = pytest.mark.skipif(
    kernels.compiled() is None,
    reason=f"numba not importable here ({kernels.reason}): only the NumPy path can run",
)


def _both(s, settings, keep_cut=False):
    """lightcuts_direct on the scene's camera points with each path; the two results."""
    frame = prepare(s, settings)
    tracer, forest = frame.tracer(), frame.forest
    points = surface.camera_points(s, tracer)
    max_cut = settings.max_cut if settings.max_cut > 0 else np.iinfo(np.int64).max
    out = {}
    for path in ("numpy", "numba"):
        ind = np.zeros((len(points), 3))
        rgb, cut, ratio, st = lightcuts.lightcuts_direct(
            points,
            forest,
            tracer,
            settings.epsilon,
            max_cut,
            1,
            indirect_out=ind,
            keep_cut=keep_cut,
            kernels=path,
        )
        assert st["kernels"] == path
        out[path] = (rgb, cut, ratio, st, ind)
    return out, forest


def _assert_same(out):
    a, b = out["numpy"], out["numba"]
    np.testing.assert_array_equal(b[1], a[1])  # cut sizes
    assert b[3]["shadow_rays"] == a[3]["shadow_rays"]
    for k in (0, 4):  # lighting, and its indirect part
        scale = np.abs(a[k]).max(axis=1, keepdims=True)
        assert (np.abs(b[k] - a[k]) <= 1e-12 * scale).all()
    np.testing.assert_allclose(b[2], a[2], rtol=1e-12, atol=0)  # the error-bound ratio pass
    assert np.isfinite(b[0]).all()
    assert a[0].max() > 0


def _visibility_classes():
    """80 lights in four visibility classes (20 each: every class tree has inner nodes, so the
    bounds see the class's closures too) over a glossy floor with a blocker."""
    flags = [NO_SHADOW, NO_DIFFUSE, 0, NO_GLOSSY]
    lights, fl = [], []
    for k in range(80):
        a = 2 * np.pi * k / 80
        p = (1.2 * np.cos(a), 1.2 * np.sin(a), 1.0 + 0.3 * np.sin(5 * a))
        if k % 3 == 0:
            d = -np.asarray(p) / np.linalg.norm(p)
            lights.append(spot(p, d, 2.0, 0.8, 0.1))
        else:
            lights.append(point(p, 1.0))
        fl.append(flags[k % 4])
    return visibility_scene([quad((0, 0, 0), 4.0), quad((0.2, 0.1, 0.5), 0.6)], lights, fl, ks=0.3)


def _soft():
    parts = [quad((0, 0, 0), 6.0), quad((-1.5, 0, 1.0), 3.0)]
    s = mesh_scene(
        parts,
        [
            point((0.3, 0.2, 2.5), 3.0),
            spot((-0.2, 0.1, 2.0), (0, 0, -1.0), 4.0, 0.7, 0.1),
            sun((0.1, 0, -1.0), 1.0),
        ],
        resolution=(24, 24),
    )
    s.light_radius = np.array([0.3, 0.2, 0.0])
    s.light_angle = np.array([0.0, 0.0, np.radians(10.0)])
    return with_area(s, size=(1.0, 1.0))


def _world():
    return mesh_scene(
        [quad((0, 0, 0), 6.0), quad((0.3, 0, 0.8), 1.0)],
        camera=top_camera(4.0, 1.0),
        resolution=(24, 24),
        world_color=np.array([0.4, 0.6, 1.0]),
        world_lighting=True,
    )


def _glossy_points():
    s = many_light_scene(600, kinds=("point", "spot"), res=(32, 24))
    s.mat_specular = np.full_like(s.mat_specular, 0.4)
    s.mat_exponent = np.full_like(s.mat_exponent, 30.0)
    return s


CASES = {
    "point+spot+sun": (lambda: many_light_scene(1500), dict(indirect=False)),
    "glossy point+spot": (_glossy_points, dict(indirect=False)),
    "capped small max_cut": (
        lambda: many_light_scene(800),
        dict(indirect=False, max_cut=12, epsilon=0.001),
    ),
    "eps 0 uncapped": (
        lambda: many_light_scene(200, res=(20, 15)),
        dict(indirect=False, epsilon=0.0, max_cut=0),
    ),
    "area/radius/sun disc": (_soft, dict(indirect=False)),
    "spread area lights": (spread_scene, dict(indirect=False, area_density=200.0)),
    "world (directional)": (_world, dict(indirect=False, world_lights=256)),
    # An open scene: the camera sees surfaces within the clamp radius of unoccluded VPLs.
    "VPLs with clamp": (
        lambda: many_light_scene(100, kinds=("point",), res=(24, 18)),
        dict(indirect=True, vpl_count=3000, vpl_clamp=0.05),
    ),
    "visibility classes": (_visibility_classes, dict(indirect=False)),
}


@needs_numba
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_cut_is_the_numpy_cut(case):
    build, kw = CASES[case]
    out, forest = _both(build(), RenderSettings(threads=1, **kw))
    _assert_same(out)
    if case == "VPLs with clamp":
        assert "vpl" in forest.names and forest.light_sets["vpl"].clamp2 > 0
        assert np.abs(out["numba"][4]).max() > 0  # the indirect part is really there
    if case == "spread area lights":
        assert forest.light_sets["oriented"].spread_tan is not None
    if case == "capped small max_cut":
        assert out["numba"][1].max() == 12  # the cap binds: the quota path ran


@needs_numba
def test_final_cuts_for_reconstruction_are_identical_and_renders_agree():
    s = many_light_scene(800, res=(16, 12))
    out, _ = _both(s, RenderSettings(samples=1, threads=1, indirect=False), keep_cut=True)
    for a, b in zip(out["numpy"][3]["cut"], out["numba"][3]["cut"]):
        np.testing.assert_array_equal(b, a)
    # The whole render with reconstruction cuts (4 samples): same cut sizes and rays, and the
    # float32 passes equal to a float32 rounding.
    runs = {}
    for path in ("numpy", "numba"):
        old = kernels.KERNELS
        kernels.KERNELS = path
        try:
            runs[path] = render(s, RenderSettings(threads=2, indirect=False, samples=4))
        finally:
            kernels.KERNELS = old
        assert runs[path].stats["kernels"] == path
    a, b = runs["numpy"], runs["numba"]
    assert a.stats["shadow_rays"] == b.stats["shadow_rays"]
    np.testing.assert_array_equal(b.passes["Cut Size"], a.passes["Cut Size"])
    np.testing.assert_allclose(b.passes["Combined"], a.passes["Combined"], rtol=1e-6, atol=0)


def test_forcing_numpy_reports_numpy(monkeypatch):
    monkeypatch.setattr(kernels, "KERNELS", "numpy")
    s = many_light_scene(100, res=(8, 6))
    out = render(s, RenderSettings(samples=1, threads=1, indirect=False))
    assert out.stats["kernels"] == "numpy"


def _child(code, env_extra):
    env = {k: v for k, v in os.environ.items() if k != "LIGHTCUTS_KERNELS"}
    env.update(env_extra)
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout.strip().splitlines()[-1]


_RENDER = (
    "import sys\n{pre}\n"
    "from lightcuts_engine.core.scenes import many_light_scene\n"
    "from lightcuts_engine.core.render import RenderSettings, render\n"
    "from lightcuts_engine.core import kernels\n"
    "st = render(many_light_scene(60, res=(6, 4)),\n"
    "            RenderSettings(samples=1, indirect=False)).stats\n"
    "print(st['kernels'], '|', kernels.reason)\n"
)


def test_numba_failing_to_import_falls_back_to_numpy():
    # numba blocked at import (as absent, or refusing a too-new numpy): the render still runs.
    line = _child(_RENDER.format(pre="sys.modules['numba'] = None"), {})
    assert line.startswith("numpy |") and "ModuleNotFoundError" in line


def test_env_var_forces_numpy():
    line = _child(_RENDER.format(pre=""), {"LIGHTCUTS_KERNELS": "numpy"})
    assert line.startswith("numpy |") and "LIGHTCUTS_KERNELS" in line


def test_no_writable_cache_folder_falls_back():
    # No NUMBA_CACHE_DIR and no folder can be created: NumPy, numba never imported (with
    # cache=True and no locator numba would raise).
    pre = (
        "import os; os.environ.pop('NUMBA_CACHE_DIR', None)\n"
        "def _ro(*a, **k):\n    raise OSError('read-only')\n"
        "os.makedirs = _ro"
    )
    line = _child(_RENDER.format(pre=pre), {})
    assert line.startswith("numpy |") and "cache" in line


def test_a_change_to_any_kernel_file_gets_a_fresh_cache_folder(tmp_path, monkeypatch):
    """numba's cache checks only the cached function's own file; multidimkernels and
    reconkernels inline cutkernels' helpers, so a change to cutkernels alone must not reuse
    their cached code: the cache folder is per digest of every kernel file."""
    import shutil
    from pathlib import Path

    core = Path(kernels.__file__).parent
    copy = tmp_path / "core"
    copy.mkdir()
    for f in core.glob("*kernels.py"):
        shutil.copy(f, copy / f.name)
    before = kernels.source_digest(str(copy))
    assert before == kernels.source_digest(str(core))
    with open(copy / "cutkernels.py", "a") as f:
        f.write("\n# a callee changed\n")
    changed = kernels.source_digest(str(copy))
    assert changed != before
    (copy / "notes.py").write_text("# not a kernel file")
    assert kernels.source_digest(str(copy)) == changed
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert Path(kernels._cache_dir()) == tmp_path / "cache" / "lightcuts" / "numba" / before


def test_numba_raising_at_kernel_definition_falls_back():
    # What numba does with cache=True and no usable cache locator: RuntimeError, not ImportError.
    pre = (
        "import types\nfake = types.ModuleType('numba')\n"
        "def njit(**k):\n    raise RuntimeError('cannot cache function: no locator available')\n"
        "fake.njit = njit\nsys.modules['numba'] = fake"
    )
    line = _child(_RENDER.format(pre=pre), {})
    assert line.startswith("numpy |") and "RuntimeError" in line


def _packed_glossy_points():
    """The glossy scene's camera points and forest, packed for the compiled kernels: (module,
    settings, tracer, forest, points, pack, pt_f)."""
    mod = kernels.compiled()
    s = _glossy_points()
    settings = RenderSettings(threads=1, indirect=False)
    frame = prepare(s, settings)
    tracer, forest = frame.tracer(), frame.forest
    points = surface.camera_points(s, tracer)
    return mod, settings, tracer, forest, points, mod.pack_forest(forest), mod.pack_points(points)


@needs_numba
def test_reused_buffers_hold_nothing_over_from_earlier_tiles():
    """cutkernels.Pool hands a thread's tiles the same (uninitialised) entry and work buffers
    one after another. A kernel that read a slot it had not written this tile would see the last
    tile's data: here the buffers are filled with junk (NaN, -1) first, a large tile runs, then
    smaller ones through the same pool, and every tile must equal the same tile cut with fresh
    buffers, bit for bit (and the NumPy path's cut sizes)."""
    mod, settings, tracer, forest, points, pack, pt_f = _packed_glossy_points()
    n = len(points)
    pool = mod.Pool()
    for a in pool.entries(n * 1024):
        a[...] = -1 if a.dtype.kind == "i" else np.nan
    for name, m, tail, dtype in (("nodes", 4096, (), np.int64), ("par_est", 4096, (3,), float)):
        pool.work.get(name, m, tail, dtype)[...] = -1 if dtype is np.int64 else np.nan
    tiles = [np.arange(n), np.arange(0, n // 2), np.arange(n // 3, n)]
    for pidx in tiles:
        args = (forest, pack, pt_f, pidx, tracer, settings.epsilon, settings.max_cut, True)
        fresh = mod.cut_tile(*args)
        reused = mod.cut_tile(*args, pool=pool)
        for x, y in zip(fresh[:4] + fresh[5], reused[:4] + reused[5]):
            np.testing.assert_array_equal(x, y)
        assert fresh[4] == reused[4]
        ref = lightcuts._cut_tile(
            forest, points, pidx, tracer, settings.epsilon, settings.max_cut, points.ray_offset
        )
        np.testing.assert_array_equal(reused[2], ref[2])
        assert reused[4] == ref[4]


@needs_numba
def test_a_refused_entry_reservation_grows_from_the_roots_instead(monkeypatch):
    """The entries' reservation is address space; where it cannot be mapped (`ulimit -v`) the
    cut starts from the roots' entries and grows them: the same cut, bit for bit."""
    mod, settings, tracer, forest, points, pack, pt_f = _packed_glossy_points()
    pidx = np.arange(len(points))
    args = (forest, pack, pt_f, pidx, tracer, settings.epsilon, settings.max_cut, True)
    fresh = mod.cut_tile(*args)
    small = 2 * len(pidx) * len(forest.roots)
    entries, asked = mod.Pool.entries, []

    def refuse_the_reservation(pool, cap):
        asked.append(cap)
        if cap > small:
            raise MemoryError("address space")
        return entries(pool, cap)

    monkeypatch.setattr(mod.Pool, "entries", refuse_the_reservation)
    grown = mod.cut_tile(*args)
    assert asked[0] > small and asked[1] <= small  # refused, then the roots' share
    for x, y in zip(fresh[:4] + fresh[5], grown[:4] + grown[5]):
        np.testing.assert_array_equal(x, y)
    assert fresh[4] == grown[4]


@needs_numba
def test_compiled_cut_same_bytes_at_one_and_two_threads():
    """Each thread has its own buffer pool (lightcuts_direct): the results do not depend on
    which thread cut which tile."""
    s = many_light_scene(1500, res=(48, 36))
    settings = RenderSettings(threads=1, indirect=False)
    frame = prepare(s, settings)
    tracer, forest = frame.tracer(), frame.forest
    points = surface.camera_points(s, tracer)
    runs = [
        lightcuts.lightcuts_direct(
            points, forest, tracer, settings.epsilon, settings.max_cut, t, kernels="numba"
        )
        for t in (1, 2)
    ]
    for a, b in zip(runs[0][:3], runs[1][:3]):
        assert a.tobytes() == b.tobytes()


@needs_numba
def test_compiled_point_pack_is_the_numpy_pack_bit_for_bit():
    """cutkernels.pack_points (compiled, one row at a time) writes exactly what the NumPy column
    version writes, edge cases included: zero and axis-aligned normals (the frame's sign
    branch, the norm-0 flag), negative, infinite and NaN exponents, infinite ks."""
    mod = kernels.compiled()
    rng = np.random.default_rng(3)
    n = 500

    class Points:
        def __len__(self):
            return n

    pts = Points()
    pts.position = rng.normal(size=(n, 3)) * 10
    pts.normal = rng.normal(size=(n, 3))
    pts.normal[:20] = 0.0
    pts.normal[20:40] = [0.0, 0.0, -1.0]
    pts.normal[40:60] = [0.0, 0.0, 1.0]
    pts.geo_normal = rng.normal(size=(n, 3))
    pts.refl = rng.normal(size=(n, 3))
    pts.refl[60:80] = [0.0, -0.0, -1.0]
    pts.kd = rng.uniform(0, 1, (n, 3))
    pts.ks = rng.uniform(0, 1, (n, 3))
    pts.ks[80:90, 1] = np.inf
    pts.ks[90:100] = 0.0
    pts.exponent = rng.uniform(0, 200, n)
    pts.exponent[100:110] = [-1.0, np.inf, np.nan, 0.0, -0.0, 1e308, 5e-324, 2.0, -np.inf, 1.0]
    pts.ray_offset = rng.uniform(0, 1e-4, n)
    a, b = mod.pack_points(pts), mod.pack_points_numpy(pts)
    assert a.shape == b.shape == (n, mod.PT_COLUMNS)
    assert a.tobytes() == b.tobytes()


@needs_numba
def test_compiled_cosine_bounds_are_bounds_cos_bound_at_every_scale():
    """The vectorised cosine-bound loop (cutkernels._cos_bound_jobs) against bounds.cos_bound,
    bit for bit, on boxes from subnormal to 1e308 and with infinite, zero and threshold
    coordinates: the loop marks the boxes outside [2^-100, 2^100] and redoes them one by one
    with the rescaling, the rest it computes without."""
    from lightcuts_engine.core import bounds

    mod = kernels.compiled()
    rng = np.random.default_rng(11)
    n = 20000
    axis = rng.normal(size=(n, 3))
    axis[:500] = 0.0  # no axis: bound 1
    axis[500:1000] = [0.0, 0.0, -1.0]
    scale = 10.0 ** rng.integers(-320, 308, size=(n, 1))
    a, b = rng.normal(size=(n, 3)) * scale, rng.normal(size=(n, 3)) * scale
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    specials = np.array([np.inf, -np.inf, 0.0, -0.0, 5e-324, 2.0**-100, 2.0**100, 1e300])
    for box in (lo, hi):
        pick = rng.integers(0, 40, size=(n, 3))
        box[pick < len(specials)] = specials[pick[pick < len(specials)]]
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    unit, ok = mod.unit_axes(axis)
    big = np.abs(np.c_[lo, hi]).max(axis=1)
    outside = ~((big >= 2.0**-100) & (big <= 2.0**100))
    assert 1000 < outside.sum() < n - 1000  # both kinds of box are covered
    # Emitter jobs (signed, with a slab): slabs at the box's own scale (as a shading point's
    # are), of both signs, and 0, -0, +-inf and NaN among them.
    slab = rng.normal(size=n) * scale[:, 0]
    pick = rng.integers(0, 40, size=n)
    odd = np.array([np.inf, -np.inf, 0.0, -0.0, np.nan])
    slab[pick < len(odd)] = odd[pick[pick < len(odd)]]
    for signed in (False, True):
        flag = ok.astype(float) * (2.0 if signed else 1.0)
        row = slab if signed else np.full(n, np.inf)
        jobs = np.ascontiguousarray(np.vstack([flag[None], unit.T, lo.T, hi.T, row[None]]))
        assert jobs.shape[0] == mod.JOB_COLUMNS
        res = np.full(n, np.nan)
        mod._cos_bound_jobs(n, jobs, res)
        with np.errstate(all="ignore"):  # (infinite boxes: inf - inf inside, as in the kernel)
            ref = bounds.cos_bound(axis, lo, hi, slab if signed else None)
        np.testing.assert_array_equal(res.view(np.int64), ref.view(np.int64))
        assert (res < 0).any() == signed  # negative bounds are the signed jobs' only


def test_lobe_power_shortcuts_are_pow_bit_for_bit():
    """cutkernels._lobe_pow skips libm's pow where it knows the answer (a cosine of exactly 1,
    or +0 with a positive exponent): against numba's own `**` (what the kernels called
    before), bit for bit, on the cosines the bounds produce (0, 1, subnormal, near 1) and on
    exponents that are 0, -0, integers odd and even, huge, infinite or NaN."""
    from numba import njit

    mod = kernels.compiled()
    shortcut = njit(lambda c, e: mod._lobe_pow(c, e))
    plain = njit(lambda c, e: c**e)
    tiny, below_one = 5e-324, np.nextafter(1.0, 0.0)
    cosines = [0.0, -0.0, 1.0, tiny, 1e-300, 0.3, 0.5, below_one, np.nextafter(1.0, 2.0)]
    exps = [0.0, -0.0, 1.0, 2.0, 3.0, 3.358, 19.03, 127.5, 1e300, np.inf, -1.0, -np.inf, np.nan]
    seen = set()
    for c in cosines:
        for e in exps:
            got, ref = shortcut(c, e), plain(c, e)
            assert np.float64(got).view(np.int64) == np.float64(ref).view(np.int64), (c, e)
            seen.add((c == 1.0) + 2 * (c == 0.0 and e > 0.0))
    assert seen == {0, 1, 2}  # both shortcuts and pow were exercised
