"""The command line: a successful render, and every error case ends in one line and exit 2."""

import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from lightcuts_engine import scenes

ROOT = Path(__file__).resolve().parents[2]


def run_cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "lightcuts_engine", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        env=env,
        timeout=300,
    )


def assert_usage_error(proc, *words):
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def blend_file(tmp_path_factory):
    scenes.plane_cube_scene()
    path = tmp_path_factory.mktemp("blend") / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def test_render_blend_writes_exr_and_png(blend_file, tmp_path):
    out = tmp_path / "out.exr"
    proc = run_cli(
        "render",
        blend_file,
        "-o",
        out,
        "--resolution",
        "40x30",
        "--frame",
        "1",
        "--set",
        "integrator=exact",
        "--set",
        "seed=3",
        "--set",
        "indirect=false",
    )
    assert proc.returncode == 0, proc.stderr
    img = scenes.read_exr(out)
    assert img["Combined"].shape == (30, 40, 4)
    assert {"Depth", "Normal", "Albedo", "Direct"} <= set(img)
    assert out.with_suffix(".png").stat().st_size > 0
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["settings"]["seed"] == 3 and report["settings"]["integrator"] == "exact"
    assert report["pixels"] == 1200 and report["lights"] == {"omni": 1}
    assert {"light_conversion", "exact", "total"} <= set(report["seconds"])
    assert "tiles" in proc.stderr and "ETA" in proc.stderr  # the progress bar
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".lightcuts-")]
    # Never overwrite without --overwrite: the file stays byte-identical.
    before = out.read_bytes()
    proc = run_cli("render", blend_file, "-o", out, "--resolution", "40x30")
    assert_usage_error(proc, "exists", "--overwrite")
    assert out.read_bytes() == before
    proc = run_cli(
        "render",
        blend_file,
        "-o",
        out,
        "--resolution",
        "20x10",
        "--overwrite",
        "--set",
        "vpl_count=500",
    )
    assert proc.returncode == 0, proc.stderr
    assert scenes.read_exr(out)["Combined"].shape == (10, 20, 4)
    # A lightcuts render says which cut path ran (compiled kernels or the NumPy reference).
    kernels = json.loads(out.with_suffix(".json").read_text())["kernels"]
    assert kernels in ("numba", "numpy"), kernels


@pytest.mark.parametrize(
    "case",
    [
        "missing",
        "not_blend",
        "garbage",
        "unknown_setting",
        "bad_value",
        "bad_resolution",
        "no_folder",
        "not_exr",
        "output_is_dir",
    ],
)
def test_cli_errors_are_one_line_and_exit_2(blend_file, tmp_path, case):
    out = tmp_path / "o.exr"
    args = {
        "missing": ("render", tmp_path / "nope.blend", "-o", out),
        "not_blend": ("render", ROOT / "README.md", "-o", out),
        "garbage": ("render", _garbage(tmp_path), "-o", out),
        "unknown_setting": ("render", blend_file, "-o", out, "--set", "bogus=1"),
        "bad_value": ("render", blend_file, "-o", out, "--set", "integrator=nonsense"),
        "bad_resolution": ("render", blend_file, "-o", out, "--resolution", "big"),
        "no_folder": ("render", blend_file, "-o", tmp_path / "no" / "such" / "o.exr"),
        "not_exr": ("render", blend_file, "-o", tmp_path / "o.jpg"),
        "output_is_dir": ("render", blend_file, "-o", _dir(tmp_path)),
    }[case]
    words = {
        "missing": ["no such file"],
        "not_blend": ["not a .blend"],
        "garbage": ["not a Blender file"],
        "unknown_setting": ["unknown setting", "bogus"],
        "bad_value": ["integrator"],
        "bad_resolution": ["WxH"],
        "no_folder": ["does not exist"],
        "not_exr": [".exr"],
        "output_is_dir": ["directory"],
    }[case]
    assert_usage_error(run_cli(*args), *words)
    assert not out.exists()


def test_tree_command_prints_figure_2_and_statistics(tmp_path):
    scenes.empty_scene()
    scenes.add_plane()
    scenes.add_camera()
    for k in range(4):
        scenes.add_light(
            "POINT",
            name=f"P{k}",
            energy=4 * np.pi * (k + 1),
            location=(k, 0, 2),
            color=(1.0, 0.5, 0.25),
        )
    hidden = scenes.add_light("POINT", name="Hidden", energy=1000.0)
    hidden.hide_render = True
    path = tmp_path / "lights.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    proc = run_cli("tree", path, "--depth", "-1")
    assert proc.returncode == 0, proc.stderr
    lines = [l for l in proc.stdout.splitlines() if l.lstrip("| ").startswith(("Cluster", "Leaf"))]
    # 4 lights of intensity (k + 1) * (1, .5, .25) W/sr: root (10, 5, 2.5), 3 clusters, 4 leaves.
    assert lines[0] == "Cluster (10.0, 5.0, 2.5)"
    assert sum(l.lstrip("| ").startswith("Leaf") for l in lines) == 4
    assert sum(l.lstrip("| ").startswith("Cluster") for l in lines) == 3
    assert all(l.startswith("| ") for l in lines[1:])
    assert "omni tree: 4 lights, 7 nodes" in proc.stdout


def test_scene_without_camera_is_a_clear_error(tmp_path):
    scenes.empty_scene()
    scenes.add_plane()
    path = tmp_path / "nocam.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    assert_usage_error(run_cli("render", path, "-o", tmp_path / "o.exr"), "no active camera")


def _garbage(tmp_path):
    p = tmp_path / "garbage.blend"
    p.write_bytes(np.random.default_rng(0).bytes(4096))
    return p


def _dir(tmp_path):
    d = tmp_path / "dir.exr"
    d.mkdir()
    return d
