"""Command line: `python -m lightcuts_engine render [scene.blend] -o out.exr ...`.

Runs the add-on inside the `bpy` module. Every user mistake ends in one line on stderr and exit
code 2; files are written to a temporary name first and moved into place, so an existing file is
never half-overwritten (and never overwritten at all without --overwrite).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

EXIT_USAGE = 2
EXIT_FAILED = 1


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def _parser():
    p = argparse.ArgumentParser(prog="python -m lightcuts_engine",
                                description="Lightcuts for Blender, from the command line.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a .blend file (or the built-in demo) to EXR + PNG")
    r.add_argument("blend", nargs="?", help=".blend file; omitted: the built-in demo scene")
    r.add_argument("-o", "--output", required=True, help="multilayer EXR to write (*.exr); a PNG "
                   "preview of Combined is written next to it")
    r.add_argument("--frame", type=int, help="frame to render")
    r.add_argument("--resolution", help="WxH, overrides the scene's resolution (and 100%%)")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set a Lightcuts setting (scene.lightcuts.NAME), repeatable")
    r.add_argument("--overwrite", action="store_true", help="replace existing output files")
    r.add_argument("--save-scene", metavar="NPZ", help="also save the exported core scene")
    t = sub.add_parser("tree", help="build the light trees of a .blend file (or the demo) and "
                       "print them (Figure 2 format) with statistics")
    t.add_argument("blend", nargs="?", help=".blend file; omitted: the built-in demo scene")
    t.add_argument("--depth", type=int, default=3, help="levels to print (default 3; -1: all)")
    t.add_argument("--frame", type=int, help="frame to export")
    t.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set a Lightcuts setting (seed matters: it picks representatives)")
    return p


def _check_output(path: Path, overwrite: bool) -> None:
    if path.is_dir():
        raise CliError(f"{path} is a directory")
    if path.exists() and not overwrite:
        raise CliError(f"{path} exists (use --overwrite to replace it)")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise CliError(f"output folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise CliError(f"output folder {parent} is not writable")


def _check_blend(blend: str) -> Path:
    path = Path(blend)
    if path.suffix.lower() != ".blend":
        raise CliError(f"{blend}: not a .blend file")
    if not path.is_file():
        raise CliError(f"{blend}: no such file")
    try:
        with open(path, "rb") as f:
            head = f.read(7)
    except OSError as e:
        raise CliError(f"{blend}: cannot read ({e.strerror})") from None
    # Blender files start with "BLENDER" (or a compression magic: gzip / zstd).
    if not (head == b"BLENDER" or head[:2] == b"\x1f\x8b" or head[:4] == b"\x28\xb5\x2f\xfd"):
        raise CliError(f"{blend}: not a Blender file")
    return path.resolve()


def _parse_resolution(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CliError(f"--resolution {text}: expected WxH, e.g. 640x480") from None
    if not (0 < w <= 65536 and 0 < h <= 65536):
        raise CliError(f"--resolution {text}: out of range")
    return w, h


def apply_settings(settings, assignments) -> None:
    """name=value strings onto the scene.lightcuts PropertyGroup, typed by its RNA."""
    props = {p.identifier: p for p in settings.bl_rna.properties if p.identifier != "rna_type"}
    for item in assignments:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in props:
            known = ", ".join(sorted(props))
            raise CliError(f"--set {item}: unknown setting '{name}' (known: {known})")
        prop = props[name]
        try:
            if prop.type == "ENUM":
                ids = [e.identifier for e in prop.enum_items]
                value = text.strip().upper()
                if value not in ids:
                    raise ValueError(f"one of {', '.join(ids)}")
            elif prop.type == "BOOLEAN":
                low = text.strip().lower()
                if low not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                    raise ValueError("true or false")
                value = low in ("1", "true", "yes", "on")
            elif prop.type == "INT":
                value = int(text)
            elif prop.type == "FLOAT":
                value = float(text)
            else:
                value = text
            if prop.type in ("INT", "FLOAT") and not (prop.hard_min <= value <= prop.hard_max):
                raise ValueError(f"between {prop.hard_min} and {prop.hard_max}")
        except ValueError as e:
            raise CliError(f"--set {item}: expected {e}" if str(e) and not str(e).startswith(
                "invalid") else f"--set {item}: not a valid {prop.type.lower()}") from None
        setattr(settings, name, value)


def _open_scene(args):
    """bpy, the scene to work on (the .blend's or the demo's), with the add-on registered and
    the --set/--frame options applied. The caller must call unregister()."""
    blend = _check_blend(args.blend) if args.blend else None
    try:
        import bpy
    except ImportError:
        raise CliError("the bpy module is not installed (see README: tools/run_tests.sh "
                       "and tools/render_demo.sh create an environment with it)") from None

    from . import demo, register, unregister
    from .engine import LightcutsRenderEngine

    if blend is not None:
        try:
            bpy.ops.wm.open_mainfile(filepath=str(blend), load_ui=False)
        except RuntimeError as e:
            raise CliError(f"{args.blend}: cannot open ({str(e).strip().splitlines()[-1]})") \
                from None
        scene = bpy.context.scene
    else:
        scene = demo.build_demo_scene()
    register()
    try:
        scene.render.engine = LightcutsRenderEngine.bl_idname
        apply_settings(scene.lightcuts, args.set)
        if args.frame is not None:
            scene.frame_set(args.frame)
        if scene.camera is None:
            raise CliError(f"scene '{scene.name}' has no active camera")
    except BaseException:
        unregister()
        raise
    return bpy, scene


def _render(args) -> int:
    out = Path(args.output)
    if out.suffix.lower() != ".exr":
        raise CliError(f"{args.output}: output must be an .exr file")
    png = out.with_suffix(".png")
    report = out.with_suffix(".json")
    for path in (out, png, report):
        _check_output(path, args.overwrite)
    resolution = _parse_resolution(args.resolution) if args.resolution else None
    bpy, scene = _open_scene(args)
    from . import unregister

    try:
        if resolution:
            scene.render.resolution_x, scene.render.resolution_y = resolution
            scene.render.resolution_percentage = 100
        return _render_files(bpy, scene, out, png, report, args)
    finally:
        unregister()


def _tree(args) -> int:
    """Export through a render (the render depsgraph: what the render sees), build the trees,
    print statistics and the Figure-2 dump."""
    bpy, scene = _open_scene(args)
    from . import unregister
    from .core.forest import build_forest
    from .core.lighttree import dump_tree, tree_stats
    from .core.conversion import direct_light_sets
    from .engine import LightcutsRenderEngine
    from .properties import render_settings

    try:
        # Nothing is rendered: keep Blender's buffers tiny (the lights do not depend on it).
        scene.render.resolution_x = scene.render.resolution_y = 4
        scene.render.resolution_percentage = 100
        LightcutsRenderEngine.export_only = True
        LightcutsRenderEngine.last_scene = LightcutsRenderEngine.last_error = None
        try:
            bpy.ops.render.render(scene=scene.name)
        finally:
            LightcutsRenderEngine.export_only = False
        core = LightcutsRenderEngine.last_scene
        if core is None:
            raise CliError(LightcutsRenderEngine.last_error or "export failed")
        # The render's direct light sets (area, emissive, world and sun-disc lights too; the
        # VPL tree depends on tracing and is left out of the dump).
        settings = render_settings(scene.lightcuts, scene.render)
        sets = direct_light_sets(core, settings)
        lo, hi = core.bounds
        forest = build_forest(sets, float(np.linalg.norm(hi - lo)), settings.seed)
    finally:
        unregister()
    if forest is None:
        print("lightcuts: the scene has no lights (with non-zero power): no tree")
        return 0
    depth = None if args.depth < 0 else args.depth
    for kind, tree in forest.trees.items():
        st = tree_stats(tree)
        print(f"{kind} tree: {st['leaves']} lights, {st['nodes']} nodes, depth {st['depth_max']} "
              f"(mean leaf depth {st['depth_mean']:.1f}), built in {st['build_seconds']:.3f} s")
        print(dump_tree(tree, depth))
    return 0


class ProgressBar:
    """One self-rewriting line on stderr: tiles done, elapsed time and an ETA."""

    def __init__(self, stream=sys.stderr, width=30):
        self.stream, self.width = stream, width
        self.interactive = stream.isatty()

    def __call__(self, done, total, seconds):
        eta = seconds / done * (total - done) if done else 0.0
        filled = int(self.width * done / total)
        bar = "#" * filled + "." * (self.width - filled)
        line = (f"lightcuts: [{bar}] {done}/{total} tiles, {seconds:.1f} s, "
                f"ETA {eta:.1f} s")
        # A terminal gets one line rewritten in place; a log gets every 10% as its own line.
        if self.interactive:
            self.stream.write("\r" + line + ("\n" if done == total else ""))
        elif done == total or done % max(1, total // 10) == 0:
            self.stream.write(line + "\n")
        self.stream.flush()


def _render_files(bpy, scene, out: Path, png: Path, report: Path, args) -> int:
    from .engine import LightcutsRenderEngine

    settings = scene.render.image_settings
    if bpy.app.version >= (5, 0, 0):
        settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    scene.render.use_file_extension = False
    fd, tmp_exr = tempfile.mkstemp(prefix=".lightcuts-", suffix=".exr", dir=out.parent or ".")
    os.close(fd)
    tmp_png = tmp_exr[:-4] + ".png"
    try:
        scene.render.filepath = tmp_exr
        LightcutsRenderEngine.last_stats = LightcutsRenderEngine.last_error = None
        LightcutsRenderEngine.progress = ProgressBar()
        try:
            bpy.ops.render.render(write_still=True, scene=scene.name)
        except RuntimeError as e:
            if LightcutsRenderEngine.last_error is None:
                raise CliError(f"render failed: {str(e).strip().splitlines()[-1]}") from None
        stats = LightcutsRenderEngine.last_stats
        if stats is None:
            raise CliError(LightcutsRenderEngine.last_error or "render failed")
        if args.save_scene:
            LightcutsRenderEngine.last_scene.save(args.save_scene)
        # The PNG preview goes through the scene's view transform (save_render applies it).
        if bpy.app.version >= (5, 0, 0):
            settings.media_type = "IMAGE"
        settings.file_format = "PNG"
        settings.color_depth = "8"
        bpy.data.images["Render Result"].save_render(tmp_png, scene=scene)
        tmp_json = tmp_exr[:-4] + ".json"
        with open(tmp_json, "w") as f:
            json.dump(LightcutsRenderEngine.last_report, f, indent=2)
        os.replace(tmp_exr, out)
        os.replace(tmp_png, png)
        os.replace(tmp_json, report)
    finally:
        LightcutsRenderEngine.progress = None
        for tmp in (tmp_exr, tmp_png, tmp_exr[:-4] + ".json"):
            if os.path.exists(tmp):
                os.unlink(tmp)
    secs = stats["seconds"]["total"]
    print(f"lightcuts: wrote {out}, {png} and {report.name} ({stats['pixels']} pixels, "
          f"{secs:.2f} s, Embree {stats['embree_seconds']:.2f} s)")
    for w in stats.get("warnings", []):
        print(f"lightcuts: warning: {w}")
    return 0


def main(argv=None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse already printed its one-line usage error
        return EXIT_USAGE if e.code else 0
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "tree":
            return _tree(args)
    except CliError as e:
        print(f"lightcuts: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("lightcuts: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # an internal bug: still one line, unless debugging
        if os.environ.get("LIGHTCUTS_DEBUG"):
            raise
        print(f"lightcuts: internal error: {type(e).__name__}: {e} "
              "(set LIGHTCUTS_DEBUG=1 for a traceback)", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_USAGE
