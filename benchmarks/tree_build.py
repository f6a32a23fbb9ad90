"""Light-tree build benchmark: fast-builder time against N, and fast/greedy metric cost.

    python benchmarks/tree_build.py                       # omni, N = 1k 10k 100k 1M
    python benchmarks/tree_build.py --sizes 1000 100000 --kinds omni oriented

Random lights, uniform in the unit cube, random RGB intensity (oriented: random normals,
scene diagonal sqrt(3)). Prints one line per (kind, N) with the best of --repeat builds and the
growth ratio t(N) / t(previous N) next to the N log N ratio, then the fast/greedy cost ratio for
the sizes in --greedy-sizes, and writes everything to benchmarks/results/tree_build.json.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tracemalloc

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from lightcuts_engine.core.lightset import NO_CONE, LightSet  # noqa: E402
from lightcuts_engine.core.lighttree import DEFAULT_WINDOW, build_tree, tree_stats  # noqa: E402


def random_lights(kind: str, n: int, seed: int = 0) -> LightSet:
    r = np.random.default_rng(seed)
    pos = r.random((n, 3))
    inten = r.random((n, 3))
    if kind == "oriented":
        d = r.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    else:
        d = np.zeros((n, 3))
    return LightSet(kind, pos, d, inten, np.full(n, NO_CONE), np.zeros(n), np.arange(n))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000, 1_000_000])
    ap.add_argument("--kinds", nargs="+", default=["omni"], choices=["omni", "oriented"])
    ap.add_argument("--greedy-sizes", type=int, nargs="*", default=[1_000, 10_000])
    ap.add_argument("--window", type=int, default=DEFAULT_WINDOW)
    ap.add_argument("--repeat", type=int, default=2, help="builds per size (best is kept)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "tree_build.json"))
    args = ap.parse_args(argv)
    diag = math.sqrt(3.0)
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "numpy": np.__version__},
              "window": args.window, "fast": [], "greedy": []}

    for kind in args.kinds:
        prev = None
        for n in sorted(args.sizes):
            lights = random_lights(kind, n)
            times = []
            for _ in range(args.repeat):
                tree = build_tree(lights, scene_diagonal=diag, window=args.window)
                times.append(tree.build_seconds)
            best = min(times)
            stats = tree_stats(tree)
            row = {"kind": kind, "n": n, "seconds": best, "all_seconds": times,
                   "rounds": tree.build_info.get("rounds", 0),
                   "forced_rounds": tree.build_info.get("forced_rounds", 0),
                   "depth_max": stats["depth_max"], "depth_mean": stats["depth_mean"],
                   "cost": stats["cost"]}
            growth = ""
            if prev is not None:
                row["growth"] = best / prev[1]
                row["nlogn_growth"] = (n * math.log(n)) / (prev[0] * math.log(prev[0]))
                growth = f"  growth x{row['growth']:.1f} (N log N: x{row['nlogn_growth']:.1f})"
            if n == max(args.sizes):  # peak traced memory of one extra build, largest N only
                tracemalloc.start()
                build_tree(lights, scene_diagonal=diag, window=args.window)
                row["peak_traced_mb"] = tracemalloc.get_traced_memory()[1] / 2 ** 20
                tracemalloc.stop()
                growth += f"  peak {row['peak_traced_mb']:.0f} MB"
            print(f"fast   {kind:8s} N={n:>9,d}  {best:8.3f} s  rounds {row['rounds']:3d}  "
                  f"depth {row['depth_max']:3d}/{row['depth_mean']:.1f}{growth}", flush=True)
            result["fast"].append(row)
            prev = (n, best)

        for n in args.greedy_sizes:
            lights = random_lights(kind, n)
            fast = build_tree(lights, scene_diagonal=diag, window=args.window)
            greedy = build_tree(lights, scene_diagonal=diag, method="greedy")
            row = {"kind": kind, "n": n, "greedy_seconds": greedy.build_seconds,
                   "fast_seconds": fast.build_seconds, "fast_cost": fast.cost(),
                   "greedy_cost": greedy.cost(), "cost_ratio": fast.cost() / greedy.cost()}
            print(f"greedy {kind:8s} N={n:>9,d}  {greedy.build_seconds:8.3f} s  "
                  f"cost fast/greedy = {row['cost_ratio']:.4f}", flush=True)
            result["greedy"].append(row)

    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
