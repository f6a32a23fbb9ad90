"""Untrusted .npz scenes: Scene.load checks every member against the declared SCHEMA (dtype,
shape with symbolic dims, range, index bounds) from the .npy headers before allocating, caps the
decompressed size, and refuses anything else with a one-line ValueError. A hypothesis fuzz test
mutates valid files: each is refused with ValueError or renders finite pixels."""

import dataclasses
import io
import time
import tracemalloc
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lightcuts_engine.core import conversion
from lightcuts_engine.core import scene as scene_mod
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scene import FORMAT_VERSION, SCHEMA, Scene
from lightcuts_engine.core.scenes import (
    box,
    mesh_scene,
    point,
    quad,
    spot,
    sun,
    top_camera,
    with_area,
)


def _scene():
    s = mesh_scene(
        [quad((0, 0, 0), 6.0), box((0.4, 0.2, 0.5), 1.0)],
        [
            point((0.3, 0.2, 2.0), 3.0),
            spot((1, 0, 2), (0, 0, -1.0), 2.0, 0.8, 0.1),
            sun((0.2, 0.1, -1.0), 0.5),
        ],
        camera=top_camera(height=5.0, half_width=0.5),
        resolution=(8, 6),
    )
    s = with_area(s, samples=4)
    s.mat_emission = np.zeros((1, 3))
    s.validate()
    return s


def _arrays(s):
    return {f.name: np.asarray(getattr(s, f.name)) for f in dataclasses.fields(s)}


def _write(path, arrays, version=FORMAT_VERSION):
    members = dict(arrays)
    if version is not None:
        members["format_version"] = np.asarray(version)
    np.savez_compressed(path, **members)
    return path


def _refused(path, *words, **kw):
    with pytest.raises(ValueError) as err:
        Scene.load(path, **kw)
    msg = str(err.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def test_every_scene_field_has_a_schema_entry():
    """Issue 10 adds Scene fields: each needs a declared layout, or load would not check it."""
    names = {f.name for f in dataclasses.fields(Scene)}
    assert names == set(SCHEMA), names ^ set(SCHEMA)


def test_round_trip(tmp_path):
    s = _scene()
    s.save(tmp_path / "s.npz")
    t = Scene.load(tmp_path / "s.npz")
    for f in dataclasses.fields(Scene):
        a, b = np.asarray(getattr(s, f.name)), np.asarray(getattr(t, f.name))
        np.testing.assert_array_equal(a, b, err_msg=f.name)
    r = RenderSettings(samples=1, indirect=False, threads=1)
    np.testing.assert_array_equal(render(s, r).passes["Combined"], render(t, r).passes["Combined"])


def _with(field, value):
    a = _arrays(_scene())
    a[field] = value
    return a


def _set(field, index, value, dtype=None):
    a = _arrays(_scene())
    arr = np.array(a[field], dtype=dtype or a[field].dtype)
    arr[index] = value
    a[field] = arr
    return a


# (id, arrays, words the one-line message must contain) -- the malformed files.
S = _scene()
BAD = [
    ("material index out of range", _set("tri_material", 3, 1), "tri_material[3] = 1"),
    ("material index negative", _set("tri_material", 0, -1), "tri_material[0] = -1"),
    ("triangle index out of range", _set("triangles", (2, 1), len(S.vertices)), "triangles[2, 1]"),
    (
        "float triangle indices",
        _with("triangles", S.triangles.astype(np.float64)),
        "'triangles' must be integers",
    ),
    (
        "NaN triangle index",
        _set("triangles", (0, 0), np.nan, np.float64),
        "'triangles' must be integers",
    ),
    ("short normals", _with("corner_normals", S.corner_normals[:-1]), "'corner_normals' has shape"),
    ("3x3 camera", _with("camera_to_world", np.eye(3)), "'camera_to_world' has shape (3, 3)"),
    ("camera projective row", _set("camera_to_world", (3, 0), 0.5), "last row"),
    ("camera scaled to 0", _with("camera_to_world", np.diag([0.0, 0.0, 0.0, 1.0])), "singular"),
    ("inverted clip", _with("camera_clip", np.array([10.0, 1.0])), "clip end"),
    ("negative clip", _with("camera_clip", np.array([-1.0, 10.0])), "camera_clip[0]"),
    ("zero image plane", _with("camera_plane", np.array([0.5, 0.5, -0.5, 0.5])), "zero width"),
    ("light type 7", _set("light_type", 1, 7), "light 'light1': type 7 is unknown"),
    ("1e300 light", _set("light_color", (0, 1), 1e300), "light 'light0': color = 1e+300"),
    ("1e300 area radiance", _set("area_radiance", (0, 0), 1e300), "radiance = 1e+300"),
    ("1e300 vertex", _set("vertices", (1, 2), 1e300), "vertices[1, 2] = 1e+300"),
    ("tiny spot axis", _set("light_direction", 1, 1e-200), "light 'light1': direction is zero"),
    ("cos outer past 1", _set("light_spot_cos_outer", 1, 2.0), "spot_cos_outer = 2"),
    ("area shape 5", _set("area_shape", 0, 5), "shape = 5"),
    ("negative area samples", _set("area_samples", 0, -3), "samples = -3"),
    ("resolution 0", _with("resolution", np.array([0, 6])), "resolution[0] = 0"),
    ("resolution past Blender", _with("resolution", np.array([70000, 6])), "resolution[0] = 70000"),
    ("crop outside", _with("crop", np.array([0, 0, 9, 6])), "crop region"),
    (
        "light names short",
        _with("light_names", np.array(["a", "b"])),
        "'light_names' has shape (2,), expected (L,) with L = 3",
    ),
    (
        "light arrays disagree",
        _with("light_color", np.ones((2, 3))),
        "'light_color' has shape (2, 3), expected (L, 3) with L = 3",
    ),
    ("3-D vertices", _with("vertices", S.vertices[:, :, None]), "'vertices' has shape"),
    ("names as numbers", _with("mat_names", np.array([1.0])), "'mat_names' must be text"),
    ("bool as array", _with("camera_ortho", np.array([True, False])), "'camera_ortho'"),
    ("bool as float", _with("film_transparent", np.asarray(1.0)), "must be a boolean"),
    ("complex vertices", _with("vertices", S.vertices.astype(complex)), "must be floats"),
    (
        "negative world image",
        _with("world_image", -np.ones((2, 4, 3), np.float32)),
        "world_image[0, 0, 0] = -1",
    ),
    ("huge name", _with("mat_names", np.array(["x" * 5000])), "'mat_names' must be text"),
]


@pytest.mark.parametrize("arrays,words", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_malformed_member_is_refused(tmp_path, arrays, words):
    _refused(_write(tmp_path / "bad.npz", arrays), words)


def test_unknown_missing_or_bad_version(tmp_path):
    a = _arrays(_scene())
    _refused(_write(tmp_path / "v.npz", a, version=7), "scene format 7")
    _refused(_write(tmp_path / "n.npz", a, version=None), "no format_version")
    _refused(_write(tmp_path / "f.npz", a, version=1.5), "format_version must be one integer")
    _refused(_write(tmp_path / "u.npz", dict(a, evil=np.zeros(3))), "unknown member 'evil.npy'")
    (tmp_path / "t.npz").write_bytes(b"not a zip at all")
    _refused(tmp_path / "t.npz", "not a readable scene file")
    _refused(tmp_path / "missing.npz", "not a readable scene file")
    # A missing member takes its default: here the lights' names (shown by index then).
    del a["light_names"]
    assert len(Scene.load(_write(tmp_path / "m.npz", a)).light_names) == 0


def test_pickled_member_is_refused_without_unpickling(tmp_path):
    path = tmp_path / "p.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for key, arr in dict(_arrays(_scene()), format_version=np.asarray(1)).items():
            buf = io.BytesIO()
            if key == "mat_names":
                arr = np.array([object()], dtype=object)  # a pickle inside
            np.save(buf, arr, allow_pickle=True)
            zf.writestr(key + ".npy", buf.getvalue())
    _refused(path, "'mat_names' has an unsupported dtype")


def _raw_npy(shape, dtype="<f8", data=b""):
    """A .npy stream whose header declares `shape` whatever data follows."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": tuple(shape)})
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": dtype, "fortran_order": False, "shape": tuple(shape)}
    )
    assert header
    return buf.getvalue() + data


def _zip_with(path, key, payload, compress=zipfile.ZIP_DEFLATED):
    with zipfile.ZipFile(path, "w", compress) as zf:
        for k, arr in dict(_arrays(_scene()), format_version=np.asarray(1)).items():
            if k == key:
                zf.writestr(k + ".npy", payload)
            else:
                buf = io.BytesIO()
                np.save(buf, arr)
                zf.writestr(k + ".npy", buf.getvalue())
    return path


def test_header_that_lies_is_refused_before_allocating(tmp_path):
    """An 11 KB file declaring 7.45 GiB used to allocate it before reading (MemoryError)."""
    path = _zip_with(
        tmp_path / "lie.npz", "vertices", _raw_npy((333_333_333, 3), data=b"\0" * 8 * 24)
    )
    tracemalloc.start()
    try:
        msg = _refused(path, "'vertices' declares (333333333, 3)", "holds 192")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20, (peak, msg)


def test_decompressed_size_is_capped(tmp_path):
    """A zip of zeros that decompresses to far more than it weighs: refused from the declared
    sizes, before any of it is inflated (time and memory stay small)."""
    n = 4 << 20  # 4M vertices of zeros: 96 MiB inflated, ~100 kB on disk
    payload = _raw_npy((n, 3), data=b"\0" * (24 * n))
    path = _zip_with(tmp_path / "bomb.npz", "vertices", payload)
    assert path.stat().st_size < 1 << 20
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        _refused(path, "decompresses to 96 MiB", "more than the 64 MiB", max_bytes=64 << 20)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20 and time.perf_counter() - t0 < 2.0
    assert scene_mod.MAX_SCENE_BYTES == 1 << 30  # the default cap stated in the README


def test_truncated_and_corrupted_files(tmp_path):
    s = _scene()
    s.save(tmp_path / "ok.npz")
    data = (tmp_path / "ok.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    _refused(tmp_path / "cut.npz", "not a readable scene file")
    # Flip a byte inside a compressed member: zlib or the CRC check catches it.
    path = _zip_with(
        tmp_path / "crc.npz",
        "vertices",
        np.lib.format.header_data_from_array_1_0
        and _raw_npy((len(s.vertices), 3), data=s.vertices.tobytes()),
        compress=zipfile.ZIP_STORED,
    )
    raw = bytearray(path.read_bytes())
    at = raw.find(s.vertices.tobytes()[:16])
    assert at > 0
    raw[at + 3] ^= 0xFF
    path.write_bytes(bytes(raw))
    _refused(path, "not a readable scene file", "CRC")


# ------------------------------------------------------------------------------------ fuzz
SPECIAL_FLOATS = [
    np.nan,
    np.inf,
    -np.inf,
    0.0,
    -0.0,
    -1.0,
    1e-300,
    1e300,
    1e30,
    3e38,
    0.5,
    -1e15,
    7.0,
]
SPECIAL_INTS = [-1, 0, 1, 2, 3, 7, 255, 2**31 - 1, -(2**31), 2**62]


@st.composite
def mutations(draw):
    keys = list(SCHEMA)
    out = []
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(keys))
        how = draw(st.sampled_from(["value", "value", "value", "dtype", "shape", "drop"]))
        out.append(
            (
                key,
                how,
                draw(st.integers(0, 2**31)),
                draw(st.sampled_from(SPECIAL_FLOATS)),
                draw(st.sampled_from(SPECIAL_INTS)),
                draw(st.sampled_from(["<f4", "<i4", "<i8", "|b1", "<U3", "<f2", "|u1"])),
                draw(st.sampled_from(["shorter", "longer", "flat", "extra_axis"])),
            )
        )
    return out


def _mutate(arrays, plan):
    a = dict(arrays)
    for key, how, pick, fval, ival, dtype, shape in plan:
        if key not in a:
            continue
        arr = np.array(a[key])
        if how == "drop":
            del a[key]
            continue
        if how == "dtype":
            try:
                with np.errstate(all="ignore"):  # (NaN to int: the mutation wants garbage)
                    arr = arr.astype(dtype)
            except (ValueError, TypeError, OverflowError):
                continue
        elif how == "shape":
            if shape == "shorter" and arr.ndim and len(arr):
                arr = arr[:-1]
            elif shape == "longer" and arr.ndim:
                arr = np.concatenate(
                    [arr, arr[-1:] if len(arr) else np.zeros((1,) + arr.shape[1:], arr.dtype)]
                )
            elif shape == "flat":
                arr = arr.ravel()
            else:
                arr = arr[..., None]
        elif arr.size and arr.dtype.kind in "fiub":
            flat = arr.reshape(-1).copy()
            i = pick % flat.size
            if arr.dtype.kind == "f":
                with np.errstate(over="ignore"):  # (3e38 into a float16 member: inf, wanted)
                    flat[i] = fval
            elif arr.dtype.kind == "b":
                flat[i] = not flat[i]
            else:
                flat = flat.astype(np.int64)
                flat[i] = ival
            arr = flat.reshape(arr.shape)
        a[key] = arr
    return a


# Small light counts whatever the file asks (an area of 1e30 m², a Samples of 2^31 - 1): the
# render must stay finite, not take a minute per example. (The caps themselves: test_budget.)
FUZZ = RenderSettings(samples=1, indirect=False, threads=1, area_min_samples=1, area_density=0.0)
FUZZ_AREA_CAP = 64
BASE = _arrays(_scene())


@settings(
    max_examples=300,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(plan=mutations(), flips=st.lists(st.integers(0, 10**9), max_size=3))
def test_fuzzed_file_is_refused_or_renders_finite(tmp_path, plan, flips):
    path = tmp_path / "fuzz.npz"
    _write(path, _mutate(BASE, plan))
    if flips:  # and a few flipped bytes of the file itself
        raw = bytearray(path.read_bytes())
        for f in flips:
            raw[f % len(raw)] ^= 1 + f % 255
        path.write_bytes(bytes(raw))
    try:
        s = Scene.load(path)
    except ValueError as e:
        assert "\n" not in str(e)
        return
    w, h = s.crop_size
    if w * h > 64:  # a mutated resolution + crop: render a corner, in bounded time
        x0, y0 = int(s.crop[0]), int(s.crop[1])
        s = dataclasses.replace(s, crop=np.array([x0, y0, x0 + min(w, 8), y0 + min(h, 6)]))
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(conversion, "MAX_AREA_SAMPLES", FUZZ_AREA_CAP)
            out = render(s, FUZZ)
    except ValueError as e:  # e.g. the memory estimate
        assert "\n" not in str(e)
        return
    assert out.stats["nonfinite_values"] == 0, plan
    for name, img in out.passes.items():
        assert np.isfinite(img).all(), (name, plan)


def test_names_with_control_characters_give_one_line_errors():
    """A light named with a newline (a damaged file, or a script) must not turn the one-line
    refusal that names it into two lines."""
    s = Scene()
    s.light_type = np.zeros(1, np.int8)
    s.light_position, s.light_direction = np.zeros((1, 3)), np.array([[0, 0, -1.0]])
    s.light_color = np.array([[-1.0, 0, 0]])  # refused: negative power
    s.light_spot_cos_outer = s.light_spot_blend_width = s.light_angle = np.zeros(1)
    s.light_names = np.array(["bad\nname\t1"], "U64")
    with pytest.raises(ValueError) as e:
        s.validate()
    assert "\n" not in str(e.value) and "bad?name?1" in str(e.value), str(e.value)
