"""The command line on a Dask cluster: `--workers 2` (a LocalCluster of 2 processes started by
the command) renders an animation (`--frames`) to the same files as a local render, and every
cluster or frame mistake is one line, exit 2.

"The same files": Blender's EXR header carries the stamp's wall clock (Date, RenderTime), which
differs between any two renders; the files are compared byte for byte with those two values
zeroed (outputs.exr_bytes_without), i.e. every pixel bit and every other header field."""

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import bpy
import pytest

from lightcuts_engine import distributed as D
from lightcuts_engine import outputs, scenes
from lightcuts_engine.core import budget

from .test_cli import assert_usage_error, run_cli

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[2]
# 4 tiles of 128 px: both workers get some.
SETTINGS = ("--resolution", "200x150", "--set", "vpl_count=2000", "--set", "seed=5")


def _assert_same_render(a: Path, b: Path):
    """Two renders of one frame (the EXR paths; their JSON reports beside them) are the same:
    first their reports, but for the timings, then the EXR files byte for byte. The reports
    first, so that a failure names what differed: once, in a whole-suite run, both
    byte-identity tests failed with the shadow rays and the VPL clamp estimate differing, and
    nothing in the failure said whether the code, the settings or the VPLs had."""
    ra, rb = (json.loads(p.with_suffix(".json").read_text()) for p in (a, b))
    here = D.source_digest()
    assert ra["sources"] == rb["sources"] == here, (
        "the renders ran other sources than this checkout's: it changed during the run "
        f"({a.name} {ra['sources'][:12]}, {b.name} {rb['sources'][:12]}, now {here[:12]})"
    )

    def steady(r):  # the report without what changes from run to run (times)
        r = {k: v for k, v in r.items() if k not in ("seconds", "embree_seconds")}
        r["trees"] = {k: t["nodes"] for k, t in r["trees"].items()}
        return r

    sa, sb = steady(ra), steady(rb)
    assert sa == sb, {k: (sa.get(k), sb.get(k)) for k in sa | sb if sa.get(k) != sb.get(k)}
    assert outputs.exr_differences(a, b) == []
    assert outputs.exr_bytes_without(a) == outputs.exr_bytes_without(b)


@pytest.fixture(scope="module")
def animated_blend(tmp_path_factory):
    """The plane-and-cube scene with the light moving between frames 1 and 2."""
    scene, _ = scenes.plane_cube_scene()
    light = next(o for o in scene.objects if o.type == "LIGHT")
    for frame, x in ((1, 1.0), (2, -1.5)):
        light.location.x = x
        light.keyframe_insert("location", frame=frame)
    path = tmp_path_factory.mktemp("blend") / "anim.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


@pytest.fixture(scope="module")
def local_frames(animated_blend, tmp_path_factory):
    """Frames 1 and 2 rendered locally (no cluster): local_1.exr, local_2.exr."""
    folder = tmp_path_factory.mktemp("local")
    local = run_cli(
        "render", animated_blend, "-o", folder / "local_#.exr", "--frames", "1-2", *SETTINGS
    )
    assert local.returncode == 0, local.stderr[-3000:]
    return folder


def test_workers_render_the_local_animation_byte_for_byte(animated_blend, local_frames, tmp_path):
    dist = run_cli(
        "render",
        animated_blend,
        "-o",
        tmp_path / "dist_###.exr",
        "--frames",
        "1-2",
        "--workers",
        "2",
        *SETTINGS,
    )
    assert dist.returncode == 0, dist.stderr[-3000:]
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(
        f"dist_{n}.{ext}" for n in ("001", "002") for ext in ("exr", "png", "json")
    )  # no temporaries left
    for f in (1, 2):
        _assert_same_render(local_frames / f"local_{f}.exr", tmp_path / f"dist_{f:03d}.exr")
    # The frames are the animation's: the light moved, and the stamp says which frame.
    assert outputs.exr_bytes_without(tmp_path / "dist_001.exr") != outputs.exr_bytes_without(
        tmp_path / "dist_002.exr"
    )
    assert any(
        "Frame: '001' vs '002'" in d
        for d in outputs.exr_differences(tmp_path / "dist_001.exr", tmp_path / "dist_002.exr")
    )
    assert dist.stdout.count("lightcuts: wrote") == 2
    # Never overwrite: an existing frame stops the run before anything starts.
    before = (tmp_path / "dist_002.exr").read_bytes()
    again = run_cli(
        "render",
        animated_blend,
        "-o",
        tmp_path / "dist_###.exr",
        "--frames",
        "2-3",
        "--workers",
        "2",
        *SETTINGS,
    )
    assert_usage_error(again, "dist_002.exr exists", "--overwrite")
    assert (tmp_path / "dist_002.exr").read_bytes() == before


@pytest.fixture(scope="module")
def scheduler():
    """A scheduler with 2 worker processes, as a farm's would be (started by the test)."""
    import distributed

    from lightcuts_engine import distributed as D
    from lightcuts_engine.core import kernels

    cluster = D.start_local_cluster(2)
    client = distributed.Client(cluster, set_as_default=False)
    client.get_task_stream()  # installs the scheduler's task-stream record
    # Both workers load the cut kernels now, as a farm's would have by its second frame. Why:
    # a worker's first tile also imports numba and loads the kernels (1-3 s), longer than a
    # tile takes, so a worker that has them already can steal the other's queued tiles
    # meanwhile -- the likely cause (not verified) of a whole-suite run that once found all 4
    # tiles of a frame on one worker.
    client.run(kernels.load)
    yield cluster.scheduler_address, client
    client.close()
    cluster.close()


def test_cluster_renders_one_frame_like_the_local_render(
    animated_blend, local_frames, tmp_path, scheduler
):

    address, client = scheduler
    before = {t["key"] for t in client.get_task_stream()}
    dist = run_cli(
        "render",
        animated_blend,
        "-o",
        tmp_path / "dist.exr",
        "--frame",
        "2",
        "--cluster",
        address,
        *SETTINGS,
    )
    assert dist.returncode == 0, dist.stderr[-3000:]
    _assert_same_render(local_frames / "local_2.exr", tmp_path / "dist.exr")
    # The tiles were the cluster's, on both workers. The scheduler's task stream is a record
    # for the dashboard, which may trail the client's results: wait for it to show every tile,
    # and require at least the two workers' share. The tile count follows the samples the
    # render used, which the report records: the .blend's (1 when the session's add-on was
    # registered as the scene was built, else the default 4). From the default alone, a
    # whole-suite run expected 12 tiles where 4 were rendered and waited out the deadline.
    report = json.loads((tmp_path / "dist.json").read_text())
    side = budget.tile_side(report["settings"]["samples"], 128)
    expected = math.ceil(200 / side) * math.ceil(150 / side)
    assert report["tiles"] == expected
    deadline = time.monotonic() + 30  # the scheduler's record may trail the client's results
    while True:
        tiles = [
            t
            for t in client.get_task_stream()
            if str(t["key"]).startswith("lightcuts-tile-") and t["key"] not in before
        ]
        if len(tiles) >= expected or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert 2 <= len(tiles) <= expected
    assert len({t["worker"] for t in tiles}) == 2


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "case",
    [
        "unreachable",
        "not_an_address",
        "both",
        "zero_workers",
        "frames_without_hash",
        "frames_backwards",
        "frames_and_frame",
        "frames_and_save_scene",
    ],
)
def test_cluster_and_frame_mistakes_are_one_line_exit_2(animated_blend, tmp_path, case):
    out = tmp_path / "o_#.exr"
    args = {
        "unreachable": ("--cluster", f"tcp://127.0.0.1:{_free_port()}"),
        "not_an_address": ("--cluster", "farm-head"),
        "both": ("--cluster", "tcp://a:1", "--workers", "2"),
        "zero_workers": ("--workers", "0"),
        "frames_without_hash": ("--frames", "1-2", "-o", tmp_path / "plain.exr"),
        "frames_backwards": ("--frames", "3-1"),
        "frames_and_frame": ("--frames", "1-2", "--frame", "1"),
        "frames_and_save_scene": ("--frames", "1-2", "--save-scene", tmp_path / "s.npz"),
    }[case]
    words = {
        "unreachable": "cannot reach a Dask scheduler",
        "not_an_address": "tcp://HOST:PORT",
        "both": "choose one",
        "zero_workers": "from 1 to",
        "frames_without_hash": "'#'",
        "frames_backwards": "ends before",
        "frames_and_frame": "choose one",
        "frames_and_save_scene": "--save-scene",
    }[case]
    if "-o" not in args:
        args = ("-o", out, *args)
    env = dict(os.environ, PYTHONPATH=str(ROOT), LIGHTCUTS_CLUSTER_TIMEOUT="2")
    proc = subprocess.run(
        [sys.executable, "-m", "lightcuts_engine", "render", str(animated_blend), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    assert_usage_error(proc, words)
    assert not list(tmp_path.iterdir())


def test_without_dask_the_cluster_options_say_what_is_missing(animated_blend, tmp_path):
    """A Python without the distributed package: simulated by a package of that name that
    cannot be imported, first on the path."""
    shim = tmp_path / "shim" / "distributed"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'distributed'\", name='distributed')\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(shim.parent), str(ROOT)]))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "lightcuts_engine",
            "render",
            str(animated_blend),
            "-o",
            str(tmp_path / "o.exr"),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    assert_usage_error(proc, "'distributed'", "not installed")
    assert not (tmp_path / "o.exr").exists()
