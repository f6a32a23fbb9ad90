"""Peak memory of the demo render against the core's estimate (core/budget.py).

    python -m benchmarks.memory                          # 16x12 (baseline), 320x240, 640x480
    python -m benchmarks.memory --sizes 16x12 1920x1080  # one size per CLI run

Each size is one CLI run (`python -m lightcuts_engine render`, the demo scene at defaults) under
/usr/bin/time -v; its "Maximum resident set size" is the measured peak. The exported scene
(--save-scene) and the render report's settings give budget.estimate() for the same render.
The smallest size is the baseline (bpy, the add-on, the scene: everything but the render's
per-pixel and per-light memory), so

    predicted peak = baseline peak + estimate(size) - estimate(baseline size)
                     + Blender's own float32 render result (22 channels) per pixel

and the table shows it against the measurement. Writes benchmarks/results/memory.json.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from lightcuts_engine.core import budget  # noqa: E402
from lightcuts_engine.core.render import RenderSettings  # noqa: E402
from lightcuts_engine.core.scene import Scene  # noqa: E402

# Blender keeps the render result (every pass, float32) for the whole frame.
BLENDER_PIXEL_BYTES = budget.PASS_BYTES_PER_PIXEL


def run(size: str, tmp: str) -> dict:
    out = os.path.join(tmp, f"m{size}.exr")
    npz = os.path.join(tmp, f"m{size}.npz")
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "lightcuts_engine", "render", "-o", out,
           "--resolution", size, "--overwrite", "--save-scene", npz]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    peak = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)[1]) * 1024
    wall = re.search(r"Elapsed \(wall clock\) time.*: (\S+)", proc.stderr)[1]
    report = json.load(open(os.path.splitext(out)[0] + ".json"))
    names = set(RenderSettings.names())
    used = {k: (v.lower() if isinstance(v, str) else v)
            for k, v in report.get("settings", {}).items() if k in names}
    settings = RenderSettings(**used)
    est = budget.estimate(Scene.load(npz), settings)
    w, h = (int(v) for v in size.split("x"))
    return dict(size=size, pixels=w * h, peak=peak, wall=wall, estimate=est.total,
                parts=est.parts, lights=report.get("stats", report).get("lights"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", default=["16x12", "320x240", "640x480"])
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            rows.append(run(size, tmp))
            print(f"{size}: peak {rows[-1]['peak'] / 2**20:.0f} MiB, wall {rows[-1]['wall']}",
                  flush=True)
    base = rows[0]
    print(f"\n| size | measured peak RSS | predicted | predicted / measured | core estimate |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        pred = (base["peak"] + r["estimate"] - base["estimate"]
                + (r["pixels"] - base["pixels"]) * BLENDER_PIXEL_BYTES)
        r["predicted"] = pred
        print(f"| {r['size']} | {r['peak'] / 2**20:.0f} MiB | {pred / 2**20:.0f} MiB | "
              f"{pred / r['peak']:.2f} | {r['estimate'] / 2**20:.0f} MiB |")
    for size in ("1920x1080", "7680x4320"):
        w, h = (int(v) for v in size.split("x"))
        r = rows[-1]
        px = r["parts"]
        res_key = next(k for k in px if k.startswith("resolution "))
        pred = (base["peak"] + r["estimate"] - base["estimate"]
                + (w * h - r["pixels"]) * (budget.PASS_BYTES_PER_PIXEL + BLENDER_PIXEL_BYTES)
                + (r["pixels"] - base["pixels"]) * BLENDER_PIXEL_BYTES)
        print(f"model for {size} at defaults: ~{pred / 2**30:.2f} GiB "
              f"(from {r['size']}: its {res_key} part grows with the pixels)")
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "memory.json"), "w") as f:
        json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
