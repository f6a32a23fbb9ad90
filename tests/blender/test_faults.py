"""Faults (issue 9, items 1, 2, 4): exceptions and signals inside a render, a full disk,
concurrent renders, damaged .blend files and bpy 4.2's exit-time crash. Every test runs the real
command line (or a plain bpy render) in a subprocess: the failure mode is a crash or an exit
code. Faults are injected inside the real render by tests/blender/faultinject/sitecustomize.py.
"""

import json
import os
import resource
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import bpy
import numpy as np
import pytest

from lightcuts_engine import scenes

ROOT = Path(__file__).resolve().parents[2]
FAULTS = Path(__file__).resolve().parent / "faultinject"
FAST = ("--resolution", "32x24", "--set", "indirect=false")


def cli_cmd(*args):
    return [sys.executable, "-m", "lightcuts_engine", *map(str, args)]


def cli_env(fault=None, marker=None):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(FAULTS)]))
    env.pop("LIGHTCUTS_DEBUG", None)
    if fault:
        env["LIGHTCUTS_TEST_FAULT"] = fault
    if marker:
        env["LIGHTCUTS_TEST_MARKER"] = str(marker)
    return env


def run_cli(*args, fault=None, preexec_fn=None, timeout=300, env_extra=None):
    return subprocess.run(
        cli_cmd(*args),
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=dict(cli_env(fault), **(env_extra or {})),
        timeout=timeout,
        preexec_fn=preexec_fn,
    )


def error_lines(proc):
    """stderr without the progress bar and Blender's own chatter."""
    return [
        l
        for l in proc.stderr.splitlines()
        if l.strip() and "tiles," not in l and "Traceback" not in l or "Traceback" in l
    ]


def one_line(proc, code, *words):
    assert proc.returncode == code, (proc.returncode, proc.stdout[-1500:], proc.stderr[-3000:])
    lines = [
        l
        for l in error_lines(proc)
        if l.startswith("lightcuts: ")
        and "tiles," not in l
        and not l.startswith("lightcuts: warning")
    ]
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def temps_in(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith(".lightcuts-"))


@pytest.fixture(scope="module")
def blend_file(tmp_path_factory):
    scenes.plane_cube_scene()
    path = tmp_path_factory.mktemp("blend") / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


@pytest.fixture(scope="module")
def good_render(blend_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("good") / "out.exr"
    proc = run_cli("render", blend_file, "-o", out, *FAST)
    assert proc.returncode == 0, proc.stderr
    return {p.suffix: p.read_bytes() for p in out.parent.iterdir()}


@pytest.fixture
def good_output(good_render, tmp_path):
    """A previous good render (copied in): its bytes must survive every failed attempt."""
    out = tmp_path / "out.exr"
    saved = {}
    for suffix, data in good_render.items():
        out.with_suffix(suffix).write_bytes(data)
        saved[out.with_suffix(suffix)] = data
    assert len(saved) == 3
    return out, saved


def assert_intact(saved):
    for path, data in saved.items():
        assert path.read_bytes() == data, f"{path} changed"


# --- 1. the engine never lets an exception crash Blender -------------------------------------

ENGINE_SCRIPT = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    import bpy
    import lightcuts_engine
    import lightcuts_engine.engine as engine
    from lightcuts_engine import scenes, session

    scene = scenes.empty_scene()
    mat = scenes.diffuse_material()
    scenes.add_plane(material=mat, size=40.0)
    scenes.add_light("SUN", energy=3.0, rotation=(0.3, 0.2, 0.0))
    scenes.add_camera()
    lightcuts_engine.register()
    scene.render.engine = "LIGHTCUTS"
    scene.render.resolution_x, scene.render.resolution_y = 300, 24  # 3 tiles of 128 px
    scene.lightcuts.indirect = False
    scene.lightcuts.samples = 1  # (registered after empty_scene: set here) 3 tiles of 128 px
    original = engine.render
    # Headless, nothing shows the growing image: no display copies (issue 9, item 9). Every
    # pass copy into Blender goes through _rect_flat: count them.
    copies = []
    rect_flat = engine._rect_flat
    engine._rect_flat = lambda *a: copies.append(1) or rect_flat(*a)
    scenes.set_exr_output(scene, {out!r} + "clean.exr")
    with session.requested() as run:
        bpy.ops.render.render(write_still=True)
    engine._rect_flat = rect_flat
    print("DISPLAY " + json.dumps({{"background": bpy.app.background, "copies": len(copies),
                                    "tiles": run.stats["tiles"]}}), flush=True)
    for exc in {excs!r}:
        def faulty(core_scene, settings, on_tile=None, should_stop=None, **kw):
            def hooked(done, total, *a):
                on_tile(done, total, *a)
                if done == 1:
                    raise getattr(__builtins__, exc)("injected")
            return original(core_scene, settings, on_tile=hooked, should_stop=should_stop,
                            **kw)

        engine.render = faulty
        scenes.set_exr_output(scene, {out!r} + exc + ".exr")
        with session.requested() as run:
            try:
                bpy.ops.render.render(write_still=True)
            except RuntimeError as e:
                pass  # the operator fails with the engine's report: fine, Blender lives
        print("RESULT " + json.dumps({{"exc": exc, "kind": run.error_kind,
                                       "error": run.error}}), flush=True)
    lightcuts_engine.unregister()
""")

EXCEPTIONS = {
    "MemoryError": "internal",
    "ZeroDivisionError": "internal",
    "ValueError": "input",
    "KeyboardInterrupt": "interrupted",
}


def test_engine_catches_everything_raised_in_a_render(tmp_path):
    """A plain bpy render (as `blender -b` on a farm): each exception is reported, Blender lives
    on (and renders again); an interrupt keeps the finished tile like Esc does."""
    script = tmp_path / "render.py"
    script.write_text(
        ENGINE_SCRIPT.format(root=str(ROOT), out=str(tmp_path / "r-"), excs=list(EXCEPTIONS))
    )
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    results = [
        json.loads(l[len("RESULT ") :]) for l in proc.stdout.splitlines() if l.startswith("RESULT ")
    ]
    assert [r["exc"] for r in results] == list(EXCEPTIONS)
    display = next(
        json.loads(l[len("DISPLAY ") :])
        for l in proc.stdout.splitlines()
        if l.startswith("DISPLAY ")
    )
    from lightcuts_engine.core.render import PASSES

    assert display == {"background": True, "copies": len(PASSES), "tiles": 3}  # the final ones
    clean = scenes.read_exr(tmp_path / "r-clean.exr")["Direct"]
    assert (clean.sum(axis=-1) > 0).mean() > 0.9  # every tile rendered, via foreach_set
    for r in results:
        assert r["kind"] == EXCEPTIONS[r["exc"]], r
        if r["kind"] != "interrupted":
            assert "injected" in r["error"] and "\n" not in r["error"], r
    # Esc semantics: tile 1 (x < 128) rendered, tile 3 (x >= 256) left as background.
    direct = scenes.read_exr(tmp_path / "r-KeyboardInterrupt.exr")["Direct"]
    assert direct.shape == (24, 300, 3)
    assert (direct[:, :128].sum(axis=-1) > 0).mean() > 0.9
    assert not direct[:, 256:].any()


# --- 1. exit codes of the command line ------------------------------------------------------


@pytest.mark.parametrize(
    "fault, code, words",
    [
        ("raise:MemoryError", 1, ["internal error", "MemoryError", "traceback in"]),
        ("raise:ValueError", 2, ["error: injected ValueError"]),
        ("segv:render", 1, ["internal error", "SIGSEGV", "details in"]),
    ],
)
def test_cli_exit_codes_and_one_line(good_output, fault, code, words):
    out, saved = good_output
    proc = run_cli("render", "-o", out, "--overwrite", *FAST, fault=fault)
    line = one_line(proc, code, *words)
    assert_intact(saved)
    assert temps_in(out.parent) == []
    if code == 1:  # the named log file holds the traceback (or the crash's Python stack)
        log = Path(line.rsplit(" in ", 1)[1].rstrip(")"))
        text = log.read_text()
        assert ("Traceback" in text) if "raise" in fault else ("Segmentation fault" in text)
        log.unlink()


@pytest.mark.parametrize(
    "sig, code, when", [(signal.SIGINT, 130, "rendering"), (signal.SIGTERM, 143, "written")]
)
def test_signals_exit_130_143_and_leave_no_temp_files(good_output, tmp_path, sig, code, when):
    out, saved = good_output
    marker = tmp_path / "marker"
    fault = "pause:1" if when == "rendering" else "pause:written"
    proc = subprocess.Popen(
        cli_cmd("render", "-o", out, "--overwrite", *FAST),
        cwd=ROOT,
        env=cli_env(fault, marker),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(marker, proc)
    if when == "written":  # the temporary EXR exists now
        assert any(n.endswith(".exr") for n in temps_in(out.parent))
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    assert temps_in(out.parent) == []
    assert_intact(saved)


def test_killed_supervisor_still_removes_temp_files(good_output, tmp_path):
    """kill -9 of the command line: the Blender process gets SIGTERM from the kernel and cleans
    up after itself."""
    out, saved = good_output
    marker = tmp_path / "marker"
    proc = subprocess.Popen(
        cli_cmd("render", "-o", out, "--overwrite", *FAST),
        cwd=ROOT,
        env=cli_env("pause:written", marker),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _wait_for(marker, proc)
    child = int(marker.read_text())
    assert temps_in(out.parent)
    proc.kill()
    proc.wait()
    deadline = time.time() + 60
    while _alive(child) and time.time() < deadline:
        time.sleep(0.1)
    assert not _alive(child)
    assert temps_in(out.parent) == []
    assert_intact(saved)


def test_stale_temp_files_of_dead_processes_are_removed_and_never_output(blend_file, tmp_path):
    host = "".join(c if c.isalnum() else "_" for c in socket.gethostname())[:32]
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".lightcuts-{host}-{dead.pid}-0123456789ab.exr"
    live = tmp_path / f".lightcuts-{host}-{os.getpid()}-0123456789ab.exr"
    other_host = tmp_path / f".lightcuts-otherhost-{dead.pid}-0123456789ab.exr"
    for p in (stale, live, other_host):
        p.write_bytes(b"partial")
    out = tmp_path / "out.exr"
    proc = run_cli("render", blend_file, "-o", out, *FAST)
    assert proc.returncode == 0, proc.stderr
    assert not stale.exists() and live.exists() and other_host.exists()
    assert scenes.read_exr(out)["Combined"].shape == (24, 32, 4)


def _wait_for(marker, proc, timeout=120):
    deadline = time.time() + timeout
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()[1][-3000:] if proc.stderr else ""
        assert time.time() < deadline, "the fault never fired"
        time.sleep(0.05)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is gone for our purpose (its parent, the killed CLI, cannot reap it).
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


# --- 1/4. bpy 4.2's exit-time crash is absorbed --------------------------------------------


def test_crash_at_exit_after_verified_outputs_is_exit_0(blend_file, tmp_path):
    out = tmp_path / "out.exr"
    proc = run_cli("render", blend_file, "-o", out, *FAST, fault="segv:exit")
    assert proc.returncode == 0, proc.stderr
    assert scenes.read_exr(out)["Combined"].shape == (24, 32, 4)


def test_blocked_scripted_driver_renders_with_exit_0(tmp_path):
    """The real case: bpy 4.2 crashes at interpreter exit after rendering a file with a
    blocked scripted driver (exit 139 before the supervisor)."""
    scenes.empty_scene()
    mat = scenes.diffuse_material()
    scenes.add_plane(material=mat)
    cube = scenes.add_cube(material=mat, location=(0, 0, 0.5))
    scenes.add_light("POINT", energy=500.0, location=(1, -1, 3))
    scenes.add_camera()
    fc = cube.driver_add("location", 2)
    fc.driver.type = "SCRIPTED"
    fc.driver.expression = "max([0.5, 0.25])"  # Python, not a simple expression: blocked
    path = tmp_path / "driver.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    out = tmp_path / "out.exr"
    proc = run_cli("render", path, "-o", out, *FAST)
    assert proc.returncode == 0, proc.stderr
    assert scenes.read_exr(out)["Combined"].shape == (24, 32, 4)


# --- 2. output never lost or half-written -------------------------------------------------


def _file_size_limit(limit):
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        # Python ignores SIGXFSZ itself; say so anyway: the write must fail with EFBIG.
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return apply


def test_failed_exr_write_is_exit_1_and_keeps_the_old_output(good_output):
    """A file-size limit (as a full disk would) cuts Blender's EXR short; Blender still says
    'Saved'. The check finds it: exit 1, one line, the previous output byte-identical."""
    out, saved = good_output
    proc = run_cli(
        "render",
        "-o",
        out,
        "--overwrite",
        "--resolution",
        "64x48",
        "--set",
        "indirect=false",
        preexec_fn=_file_size_limit(16384),
    )
    one_line(proc, 1, "EXR", "damaged", "nothing was replaced")
    assert_intact(saved)
    assert temps_in(out.parent) == []


def test_concurrent_renders_never_replace_each_other(blend_file, tmp_path):
    """Two renders to one -o, both past the up-front check, finishing together: one wins, the
    other says so and exits 1 — the winner's files stay whole and consistent."""
    out = tmp_path / "out.exr"
    procs, markers = [], []
    for k, res in enumerate(("32x24", "40x30")):
        marker = tmp_path / f"marker{k}"
        markers.append(marker)
        procs.append(
            subprocess.Popen(
                cli_cmd(
                    "render", blend_file, "-o", out, "--resolution", res, "--set", "indirect=false"
                ),
                cwd=ROOT,
                env=cli_env("gate", marker),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
    for marker, proc in zip(markers, procs):
        _wait_for(marker, proc)
    for marker in markers:
        Path(str(marker) + ".go").touch()
    results = [(p.wait(timeout=120), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 1], results
    loser = next(err for code, err in results if code == 1)
    assert "appeared while rendering" in loser and "nothing was replaced" in loser
    winner = [32, 40][[code for code, _ in results].index(0)]
    assert scenes.read_exr(out)["Combined"].shape[1] == winner
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["resolution"][0] == winner if "resolution" in report else True
    assert temps_in(tmp_path) == []


def test_save_scene_follows_the_output_rules_before_rendering(blend_file, tmp_path):
    npz = tmp_path / "scene.npz"
    npz.write_bytes(b"keep me")
    out = tmp_path / "out.exr"
    proc = run_cli("render", blend_file, "-o", out, *FAST, "--save-scene", npz)
    one_line(proc, 2, "scene.npz", "exists", "--overwrite")
    assert "tiles" not in proc.stderr  # refused before the render, not after
    assert npz.read_bytes() == b"keep me" and not out.exists()
    proc = run_cli(
        "render",
        blend_file,
        "-o",
        out,
        *FAST,
        "--save-scene",
        tmp_path / "no" / "such" / "scene.npz",
    )
    one_line(proc, 2, "does not exist")
    assert "tiles" not in proc.stderr and not out.exists()
    proc = run_cli("render", blend_file, "-o", out, *FAST, "--save-scene", npz, "--overwrite")
    assert proc.returncode == 0, proc.stderr
    with np.load(npz) as data:
        assert "vertices" in data and "format_version" in data


def test_outputs_honour_the_umask(blend_file, tmp_path, umask=0o027):
    out = tmp_path / "out.exr"
    npz = tmp_path / "scene.npz"
    proc = run_cli(
        "render",
        blend_file,
        "-o",
        out,
        *FAST,
        "--save-scene",
        npz,
        preexec_fn=lambda: os.umask(umask),
    )
    assert proc.returncode == 0, proc.stderr
    for path in (out, out.with_suffix(".png"), out.with_suffix(".json"), npz):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path


# --- 4. damaged .blend files ------------------------------------------------------------------


def test_damaged_blend_files_give_one_line_never_a_crash(tmp_path):
    """Copies of a real .blend (the demo, saved here) with 1-64 random bytes flipped. Each must
    render (exit 0) or be refused in one line (exit 2); some of them crash Blender's reader in
    the child (on 4.2 while reading, on 5.3 while its scene data is read), and the test insists
    that it met at least one such crash, or it would prove nothing."""
    sys.path.insert(0, str(ROOT))
    from lightcuts_engine import demo

    demo.build_demo_scene()
    src = tmp_path / "demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src), copy=True, compress=False)
    data = src.read_bytes()
    assert data[:7] == b"BLENDER"
    # Damage only the data blocks, before the DNA1 block that describes them: 5.3 checks the
    # DNA and would refuse most copies in one clean line, which tests nothing new. Copies are
    # made (fixed seed) until one of them crashed Blender, at least MIN_COPIES.
    rng = np.random.default_rng(0)
    end = data.rfind(b"DNA1")
    assert end > 0
    crashed, outcomes = 0, []
    for k in range(MAX_COPIES):
        if crashed and k >= MIN_COPIES:
            break
        buf = bytearray(data)
        for pos in rng.integers(12, end, int(rng.integers(1, 65))):
            buf[pos] ^= int(rng.integers(1, 256))
        path = tmp_path / f"damaged{k}.blend"
        path.write_bytes(bytes(buf))
        out = tmp_path / f"o{k}.exr"
        proc = run_cli(
            "render",
            path,
            "-o",
            out,
            *FAST,
            timeout=120,
            env_extra={"LIGHTCUTS_READ_TIMEOUT": "30"},
        )
        outcomes.append((k, proc.returncode, proc.stderr[-300:]))
        assert proc.returncode in (0, 2), outcomes[-1]
        if proc.returncode == 2:
            line = one_line(proc, 2, str(path))
            crashed += line.endswith("damaged or not a .blend file")
        path.unlink()
    assert crashed >= 1, outcomes


# With seed 0 the first crash comes within the first 8 copies on 4.2 and 5.3 (measured; it
# depends on the demo's bytes, hence the search up to MAX_COPIES rather than a fixed copy).
MIN_COPIES, MAX_COPIES = 3, 24
