"""The built-in demo is the same scene in every process: same arrays, so the same bytes.

Its sphere came from bmesh.ops.create_uvsphere, whose face order changes from run to run (same
faces, another order), so the exported triangle order, and with it a few Normal-pass pixels of
the demo, differed between runs. Only separate processes show it: within one process the order
can repeat."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import hashlib, bpy
from lightcuts_engine import demo
from lightcuts_engine.export import export_scene
demo.build_demo_scene(ring_lights=10)
core, _ = export_scene(bpy.context.evaluated_depsgraph_get())
h = hashlib.sha256()
for name in ("vertices", "triangles", "corner_normals", "tri_material", "light_position"):
    h.update(getattr(core, name).tobytes())
print("DIGEST", h.hexdigest(), len(core.triangles))
"""


def _digest():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=ROOT,
    )
    line = [l for l in proc.stdout.splitlines() if l.startswith("DIGEST")]
    assert line, proc.stdout[-2000:] + proc.stderr[-2000:]
    return line[0]


def test_demo_scene_is_the_same_in_every_process():
    first = _digest()
    assert int(first.split()[2]) > 2000  # the sphere is in it
    assert all(_digest() == first for _ in range(2))
