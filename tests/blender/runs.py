"""Renders through Blender whose outcome a test reads: the session request of the render."""
from __future__ import annotations

import bpy

from lightcuts_engine import session

from . import scenes


def render_run(scene, path, engine="LIGHTCUTS", expect_failure=False):
    """Render `scene` to the multilayer EXR `path` inside a session request; return
    (images or None, the request: scene, stats, report, warnings, error...). With
    expect_failure the operator's RuntimeError is swallowed and images is None."""
    scene.render.engine = engine
    scenes.set_exr_output(scene, path)
    with session.requested() as run:
        try:
            bpy.ops.render.render(write_still=True)
        except RuntimeError:
            if not expect_failure:
                raise
            return None, run
    return scenes.read_exr(path), run


def export_run(scene):
    """The core Scene (and request) of a Blender scene: a render that stops after the export."""
    scene.render.engine = "LIGHTCUTS"
    with session.requested(export_only=True) as run:
        bpy.ops.render.render(scene=scene.name)
    if run.scene is None:
        raise RuntimeError(f"export failed: {run.error}")
    return run.scene, run
