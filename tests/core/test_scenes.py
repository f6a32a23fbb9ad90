"""The shared scene builders (core/scenes.py): where the shared data folder is found, what a
missing one says, and the code-organisation rules around them (issue 11, item 4): the core never
imports Blender, and neither the add-on nor the benchmarks import the tests."""

import ast
from pathlib import Path

import pytest

from lightcuts_engine.core import scenes

ROOT = Path(__file__).resolve().parents[2]


def _imports(path):
    """Every module name a file imports (absolute names; relative ones as written, with dots)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append("." * node.level + (node.module or ""))
    return names


def test_the_core_never_imports_blender():
    files = sorted((ROOT / "lightcuts_engine" / "core").glob("*.py"))
    assert any(f.name == "scenes.py" for f in files)
    bad = {f.name: n for f in files for n in _imports(f) if n.split(".")[0] in ("bpy", "bmesh")}
    assert not bad


def test_the_add_on_and_the_benchmarks_never_import_the_tests():
    files = sorted((ROOT / "benchmarks").glob("*.py"))
    files += sorted((ROOT / "lightcuts_engine").rglob("*.py"))
    assert len(files) > 20
    bad = {
        str(f.relative_to(ROOT)): n
        for f in files
        for n in _imports(f)
        if n == "tests" or n.startswith("tests.")
    }
    assert not bad


def _data(folder):
    (folder / "bunny").mkdir(parents=True)
    (folder / "bunny" / "bunny.obj").write_text("v 0 0 0\n")
    return folder / "bunny" / "bunny.obj"


def test_data_path_finds_the_folder_beside_a_checkout_or_a_worktree_or_lightcuts_data(
    tmp_path, monkeypatch
):
    monkeypatch.delenv("LIGHTCUTS_DATA", raising=False)
    beside = _data(tmp_path / "shared" / "data")  # /x/shared/data beside /x/checkout
    monkeypatch.setattr(scenes, "ROOT", tmp_path / "checkout")
    assert scenes.data_path("bunny", "bunny.obj") == beside
    monkeypatch.setattr(scenes, "ROOT", tmp_path / "wt" / "worktree")  # one folder deeper
    assert scenes.data_path("bunny", "bunny.obj") == beside
    monkeypatch.setattr(scenes, "ROOT", tmp_path / "a" / "b" / "too_deep")
    assert not scenes.data_path("bunny", "bunny.obj").exists()
    elsewhere = _data(tmp_path / "elsewhere")
    monkeypatch.setenv("LIGHTCUTS_DATA", str(tmp_path / "elsewhere"))
    assert scenes.data_path("bunny", "bunny.obj") == elsewhere
    monkeypatch.setattr(scenes, "ROOT", tmp_path / "checkout")  # the variable comes first
    assert scenes.data_path("bunny", "bunny.obj") == elsewhere


def test_a_missing_data_folder_is_one_line_naming_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv("LIGHTCUTS_DATA", str(tmp_path))
    monkeypatch.setattr(scenes, "ROOT", tmp_path / "a" / "b")  # no shared/data beside it
    with pytest.raises(FileNotFoundError) as e:
        scenes.bunny_scene(4, (8, 6))
    msg = str(e.value)
    assert "\n" not in msg and str(tmp_path / "bunny" / "bunny.obj") in msg
    assert "LIGHTCUTS_DATA" in msg  # how to point it elsewhere
