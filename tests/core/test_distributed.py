"""Tiles on a Dask cluster (lightcuts_engine/distributed.py), bpy-free: a LocalCluster of 2
processes renders the same bytes as local threads, survives a worker killed mid-render, stops
when asked; the command line's argument rules (frames, output names, scheduler addresses) and
the EXR comparison that ignores only the stamp's clock fields."""

import os
import signal
import threading

import numpy as np
import pytest

from lightcuts_engine import distributed as D
from lightcuts_engine import outputs
from lightcuts_engine.core.scenes import many_light_scene

# --- arguments -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, frames",
    [
        ("1-3", [1, 2, 3]),
        ("7", [7]),
        ("1-2,5,9-10", [1, 2, 5, 9, 10]),
        (" 3 - 4 ", [3, 4]),
        ("-2-1", [-2, -1, 0, 1]),
        ("-5--4", [-5, -4]),
        ("10,2", [10, 2]),
    ],
)
def test_frames_parse(text, frames):
    assert D.parse_frames(text) == frames


@pytest.mark.parametrize(
    "text, words",
    [
        ("", "expected"),
        ("a-b", "expected"),
        ("1-", "expected"),
        ("1-2-3", "expected"),
        ("5-1", "ends before"),
        ("1-3,2", "twice"),
        ("1,1", "twice"),
        ("0-2000000", "outside"),
        ("1-100001", "more than"),
        ("1.5", "expected"),
    ],
)
def test_frames_refused_in_one_line(text, words):
    with pytest.raises(D.ClusterError) as e:
        D.parse_frames(text)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_frame_names_follow_blenders_hash_rule(tmp_path):
    p = tmp_path / "shot_##_v#.exr"
    assert D.frame_path(p, 7) == tmp_path / "shot_##_v7.exr"  # the last run of '#'
    assert D.frame_path(tmp_path / "o_####.exr", 7).name == "o_0007.exr"
    assert D.frame_path(tmp_path / "o_##.exr", 12345).name == "o_12345.exr"  # not cut
    assert D.frame_path(tmp_path / "o_####.exr", -7).name == "o_-007.exr"
    with pytest.raises(D.ClusterError, match="needs '#'"):
        D.frame_path(tmp_path / "out.exr", 1)
    with pytest.raises(D.ClusterError, match="needs '#'"):  # a '#' in a folder does not count
        D.frame_path(tmp_path / "a#" / "out.exr", 1)


@pytest.mark.parametrize(
    "text, address",
    [
        ("tcp://farm:8786", "tcp://farm:8786"),
        ("10.0.0.5:8786", "tcp://10.0.0.5:8786"),
        ("TLS://head.local:9000", "tls://head.local:9000"),
        ("tcp://[::1]:8786", "tcp://[::1]:8786"),
    ],
)
def test_scheduler_addresses(text, address):
    assert D.check_address(text) == address


@pytest.mark.parametrize(
    "text",
    [
        "farm",
        "tcp://farm",
        "http://farm:8786",
        "tcp://farm:0",
        "tcp://farm:70000",
        "tcp://:8786",
        "tcp://a b:1",
    ],
)
def test_bad_scheduler_addresses(text):
    with pytest.raises(D.ClusterError, match="tcp://HOST:PORT"):
        D.check_address(text)


@pytest.mark.parametrize("text", ["0", "-1", "two", "257", "1.5"])
def test_bad_worker_counts(text):
    with pytest.raises(D.ClusterError, match="from 1 to"):
        D.check_workers(text)


def test_exr_comparison_ignores_only_the_clock_fields(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    pixels = np.arange(12, dtype=np.float32).reshape(3, 4)

    def write(name, date, values, frame="001"):
        header = {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            "Date": date,
            "RenderTime": "00:01.00",
            "Frame": frame,
        }
        path = tmp_path / name
        OpenEXR.File(header, {"R": values}).write(str(path))
        return path

    a = write("a.exr", "2026/01/01 10:00:00", pixels)
    b = write("b.exr", "2026/12/31 23:59:59", pixels)
    assert a.read_bytes() != b.read_bytes()
    assert outputs.exr_bytes_without(a) == outputs.exr_bytes_without(b)
    assert outputs.exr_differences(a, b) == []
    c = write("c.exr", "2026/01/01 10:00:00", pixels + np.float32(1e-6) * (pixels == 5))
    assert outputs.exr_bytes_without(a) != outputs.exr_bytes_without(c)
    assert outputs.exr_differences(a, c) == ["part 0 channel R: 1 values differ"]
    d = write("d.exr", "2026/01/01 10:00:00", pixels, frame="002")  # not a clock field
    assert outputs.exr_bytes_without(a) != outputs.exr_bytes_without(d)


# --- on a LocalCluster of 2 processes -------------------------------------------------------------


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = D.start_local_cluster(2)
    c = distributed.Client(cluster, set_as_default=False)
    yield c
    c.close()
    cluster.close()


def _render(scene, settings, **kw):
    from lightcuts_engine.core.render import render

    return render(scene, settings, tile_size=16, **kw)


def _assert_same_bytes(a, b):
    assert set(a.passes) == set(b.passes)
    for name in a.passes:
        assert a.passes[name].tobytes() == b.passes[name].tobytes(), name
    assert a.stats["shadow_rays"] == b.stats["shadow_rays"]


def test_cluster_render_is_the_local_render_byte_for_byte(client):
    from distributed import get_task_stream

    from lightcuts_engine.core.render import RenderSettings

    scene = many_light_scene(300, res=(48, 32))
    settings = RenderSettings(samples=1, vpl_count=1000, threads=2)  # direct + indirect, lightcuts
    local = _render(scene, settings)
    with get_task_stream(client) as ts:
        remote = _render(scene, settings, run_tiles=D.dask_tiles(client))
    _assert_same_bytes(local, remote)
    ran = [t for t in ts.data if str(t["key"]).startswith("lightcuts-tile-")]
    assert len(ran) == remote.stats["tiles"] == 6
    assert len({t["worker"] for t in ran}) == 2  # both workers rendered tiles
    # The workers imported the core and rendered without Blender.
    facts = client.run(D.worker_facts)
    assert len(facts) == 2 and not any(f["bpy"] for f in facts.values())
    assert D.check_workers_match(client) == 2


def test_stop_cancels_the_tiles_not_yet_done(client):
    from lightcuts_engine.core.pipeline import prepare
    from lightcuts_engine.core.render import RenderSettings

    scene = many_light_scene(300, res=(48, 32))
    settings = RenderSettings(samples=1, integrator="exact", vpl_count=600)
    # The hook itself ends once should_stop() says so (not only when its consumer stops).
    frame = prepare(scene, settings, tile_size=16)
    got = []
    for result in D.dask_tiles(client)(frame, frame.tiles, lambda: len(got) >= 2):
        got.append(result)
    assert 2 <= len(got) < len(frame.tiles) == 6
    # Through render(): the finished tiles are kept, the render says it was cancelled.
    seen = []
    out = _render(
        scene,
        settings,
        run_tiles=D.dask_tiles(client),
        on_tile=lambda *a: seen.append(a[0]),
        should_stop=lambda: len(seen) >= 2,
    )
    assert out.stats["cancelled"] and 2 <= out.stats["tiles_done"] < 6
    # Nothing of either is left on the cluster (not running, not held).
    for _ in range(50):
        left = [k for keys in client.processing().values() for k in keys] + [
            k for k in client.who_has() if str(k).startswith("lightcuts-")
        ]
        if not left:
            break
        threading.Event().wait(0.1)
    assert not left


def test_workers_with_other_sources_are_refused(client, monkeypatch):
    monkeypatch.setattr(D, "source_digest", lambda root=None: "another checkout")
    with pytest.raises(D.ClusterError, match="other lightcuts_engine core sources"):
        D.check_workers_match(client)


# (Last in the file: the other tests need no restarted worker.)
def test_a_worker_killed_mid_render_has_its_tiles_rerun(client):
    from lightcuts_engine.core.render import RenderSettings

    scene = many_light_scene(300, res=(48, 32))
    # Exact sums: slow enough tiles that the kill lands while tiles are running.
    settings = RenderSettings(samples=1, integrator="exact", vpl_count=600)
    local = _render(scene, settings)
    pids = client.run(os.getpid)
    killed = {}

    def should_stop():  # called after each tile result: after the first, kill a busy worker
        if not killed:
            busy = {
                w: keys
                for w, keys in client.processing().items()
                if any(str(k).startswith("lightcuts-tile-") for k in keys)
            }
            victim = min(busy)
            killed.update(worker=victim, keys=busy[victim])
            os.kill(pids[victim], signal.SIGKILL)
        return False

    remote = _render(scene, settings, run_tiles=D.dask_tiles(client), should_stop=should_stop)
    assert killed["keys"]  # it was computing (or holding) tiles when it died
    assert killed["worker"] not in client.scheduler_info()["workers"]
    _assert_same_bytes(local, remote)
    assert not remote.stats["cancelled"]
