"""Light-tree build benchmark: fast-builder time against N, compiled (numba) vs NumPy loops, and
the fast/greedy metric cost.

    python -m benchmarks.tree_build                          # point, mixed; N = 10k 100k 1M
    python -m benchmarks.tree_build --sizes 1000 100000 --kinds point oriented --paths numba

Random lights, uniform in the unit cube, random RGB intensity. Kinds: `point` (omni, no spot),
`mixed` (omni, every second light a spot: random axis, 35 deg cone -- the cone term and the 6-D
Morton key), `oriented` (random normals). Scene diagonal sqrt(3). Prints one line per (kind, N,
path) with the best of --repeat builds (wall and CPU seconds: the machine is shared, CPU time is
the steadier figure), the NumPy / numba ratio of the same run, whether both paths built the same
tree bytes, and the fast/greedy cost ratio for --greedy-sizes; writes
benchmarks/results/tree_build.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from lightcuts_engine.core import kernels  # noqa: E402
from lightcuts_engine.core.forest import build_forest  # noqa: E402
from lightcuts_engine.core.lightset import NO_CONE, LightSet  # noqa: E402
from lightcuts_engine.core.lighttree import (  # noqa: E402
    DEFAULT_WINDOW,
    NODE_FIELDS,
    build_tree,
    tree_stats,
)


def random_lights(kind: str, n: int, seed: int = 0) -> LightSet:
    r = np.random.default_rng(seed)
    pos = r.random((n, 3))
    inten = r.random((n, 3))
    cos_outer = np.full(n, NO_CONE)
    d = np.zeros((n, 3))
    if kind in ("oriented", "mixed"):
        d = r.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    if kind == "mixed":
        cos_outer[1::2] = np.cos(np.radians(35.0))
        d[0::2] = 0.0
    set_kind = "oriented" if kind == "oriented" else "omni"
    return LightSet(
        set_kind, pos, d, inten, cos_outer, np.where(cos_outer > NO_CONE, 0.05, 0.0), np.arange(n)
    )


def timed(lights, diag, window, path, repeat):
    walls, cpus, tree = [], [], None
    for _ in range(repeat):
        del tree
        c0 = time.process_time()
        if path == "forest":  # as a render builds it: into the forest's packed node tables
            tree = build_forest({lights.kind: lights}, diag).trees[lights.kind]
        else:
            tree = build_tree(lights, scene_diagonal=diag, window=window, kernels=path)
        cpus.append(time.process_time() - c0)
        walls.append(tree.build_seconds)
    return tree, walls, cpus


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument(
        "--kinds", nargs="+", default=["point", "mixed"], choices=["point", "mixed", "oriented"]
    )
    ap.add_argument(
        "--paths",
        nargs="+",
        default=["numba", "numpy"],
        choices=["numba", "numpy", "forest"],
        help="forest: build_forest's default path (numba where it loads), into the "
        "forest's packed tables, as a render does",
    )
    ap.add_argument("--greedy-sizes", type=int, nargs="*", default=[1_000])
    ap.add_argument("--window", type=int, default=DEFAULT_WINDOW)
    ap.add_argument("--repeat", type=int, default=2, help="builds per size (best is kept)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "tree_build.json"))
    args = ap.parse_args(argv)
    diag = math.sqrt(3.0)
    paths = list(args.paths)
    if "numba" in paths:
        t0 = time.perf_counter()
        if kernels.tree_builder() is None:
            print(f"numba unavailable ({kernels.reason}): NumPy only")
            paths.remove("numba")
        else:  # import numba, load (or compile) the kernels: not part of any build below
            build_tree(random_lights("mixed", 5000), kernels="numba")
            print(f"numba import + kernel load/compile: {time.perf_counter() - t0:.2f} s")
    result = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "load": os.getloadavg(),
        },
        "window": args.window,
        "fast": [],
        "greedy": [],
    }
    for kind in args.kinds:
        for n in sorted(args.sizes):
            lights = random_lights(kind, n)
            trees = {}
            for path in paths:
                tree, walls, cpus = timed(lights, diag, args.window, path, args.repeat)
                stats = tree_stats(tree)
                row = {
                    "kind": kind,
                    "n": n,
                    "path": path,
                    "seconds": min(walls),
                    "cpu_seconds": min(cpus),
                    "all_seconds": walls,
                    "all_cpu_seconds": cpus,
                    "rounds": tree.build_info.get("rounds", 0),
                    "forced_rounds": tree.build_info.get("forced_rounds", 0),
                    "depth_max": stats["depth_max"],
                    "depth_mean": stats["depth_mean"],
                    "cost": stats["cost"],
                }
                trees[path] = tree
                extra = ""
                if path in ("numpy", "forest") and "numba" in trees:
                    a, b = trees["numba"], tree
                    fast = next(
                        r
                        for r in result["fast"]
                        if r["kind"] == kind and r["n"] == n and r["path"] == "numba"
                    )
                    row["over_numba"] = row["seconds"] / fast["seconds"]
                    row["over_numba_cpu"] = row["cpu_seconds"] / fast["cpu_seconds"]
                    row["same_tree"] = all(
                        getattr(a, f).tobytes() == getattr(b, f).tobytes() for f in NODE_FIELDS
                    )
                    extra = (
                        f"  {path}/numba x{row['over_numba']:.2f} wall, "
                        f"x{row['over_numba_cpu']:.2f} cpu, "
                        f"same tree: {row['same_tree']}"
                    )
                print(
                    f"fast  {kind:8s} N={n:>9,d} {path:6s} {row['seconds']:7.3f} s "
                    f"(cpu {row['cpu_seconds']:6.3f} s)  rounds {row['rounds']:3d}  "
                    f"depth {row['depth_max']:3d}/{row['depth_mean']:.1f}{extra}",
                    flush=True,
                )
                result["fast"].append(row)
            del trees
        for n in args.greedy_sizes:
            lights = random_lights(kind, n)
            fast = build_tree(lights, scene_diagonal=diag, window=args.window)
            greedy = build_tree(lights, scene_diagonal=diag, method="greedy")
            row = {
                "kind": kind,
                "n": n,
                "greedy_seconds": greedy.build_seconds,
                "fast_seconds": fast.build_seconds,
                "fast_cost": fast.cost(),
                "greedy_cost": greedy.cost(),
                "cost_ratio": fast.cost() / greedy.cost(),
            }
            print(
                f"greedy {kind:8s} N={n:>9,d}  {greedy.build_seconds:8.3f} s  "
                f"cost fast/greedy = {row['cost_ratio']:.4f}",
                flush=True,
            )
            result["greedy"].append(row)
    result["machine"]["load_after"] = os.getloadavg()
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
