"""Lightcuts scaling benchmark: cut size, render time, speed-up over Exact, error, Embree share.

    python -m benchmarks.lightcuts_scaling                  # N = 1k 10k 100k 1M at 640x480
    python -m benchmarks.lightcuts_scaling --quick          # N = 1k 10k at 160x120 (smoke run)
    python -m benchmarks.lightcuts_scaling --sizes 1000 100000 --kinds point,spot,sun

Scene: core/scenes.py bunny_scene (4 Stanford bunnies, 111k triangles, on a floor) lit by
N lights of --kinds (default a mix of omni point and spot lights) on a dome. Each N runs in a
fresh subprocess (the script re-invokes itself with --one N) so its peak RSS is its own.

Per N, measured in that subprocess:
- the full render, render(scene, RenderSettings()) at the resolution (direct light only: with
  a core that has VPL indirect light, RenderSettings(indirect=False) unless --indirect): wall time,
  tree build time
  (stats['seconds']['light_trees']), mean / p99 cut size, shadow rays per pixel;
- P = --exact-pixels random camera-ray hits (fixed seed) become shading points. Exact cost grows
  as points x N, so Exact runs on the first k = min(P, --exact-budget // N) of them; lightcuts
  (same forest, same tracer) is timed on exactly those k points with the default thread count
  (RenderSettings().thread_count) and with 1 thread. Speed-ups reported:
    raw        = exact seconds / lightcuts seconds (lightcuts on T threads, Exact on 1 thread:
                 exact_direct is single-threaded by construction),
    per-thread = exact seconds / (lightcuts seconds x T)   (the brief's normalisation),
    1-thread   = exact seconds / lightcuts seconds with threads=1 (measured, not normalised);
  relative error |L_lc - L_ex| / L_ex in Rec. 709 luminance over points with L_ex > 0: mean,
  p99 and the share above 2%;
- wall / Embree: lightcuts is run on all P points (T threads and 1 thread); a third, untimed run
  records every shadow-ray batch passed to RayTracer.occluded, and the batches are replayed,
  one call per batch of the same size, single-threaded, through a fresh RayTracer. Reported:
  wall(T threads) / replay and wall(1 thread) / replay;
- peak RSS (ru_maxrss) of the subprocess.

Prints one row per N, the PASS/FAIL lines of the targets and the whole table in Markdown; writes
--out (JSON) and a PNG plot next to it (cut size vs N, render time vs N, log-log).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.plotting import panel, write_png  # noqa: E402
from lightcuts_engine.core.camera import generate_rays  # noqa: E402
from lightcuts_engine.core.conversion import (  # noqa: E402
    LUMINANCE,  # noqa: E402
    direct_light_sets,  # noqa: E402
)
from lightcuts_engine.core.exact import exact_direct  # noqa: E402
from lightcuts_engine.core.forest import build_forest  # noqa: E402
from lightcuts_engine.core.lightcuts import lightcuts_direct  # noqa: E402
from lightcuts_engine.core.raytracer import _FAR, RayTracer, _f32  # noqa: E402
from lightcuts_engine.core.render import RenderSettings, render  # noqa: E402
from lightcuts_engine.core.scenes import bunny_scene  # noqa: E402
from lightcuts_engine.core.surface import shading_points  # noqa: E402

DEFAULT_OUT = os.path.join(HERE, "results", "lightcuts_scaling.json")
QUICK_OUT = os.path.join(HERE, "results", "lightcuts_scaling_quick.json")
PIXEL_SEED = 12345
ERR_THRESHOLD = 0.02

# Targets
CUT_FRACTION_TARGET = 0.005  # mean cut <= 0.5% of N at N = 100k
CUT_GROWTH_TARGET = 2.0  # 10x lights -> <= 2x mean cut
SPEEDUP_TARGET = 100.0  # at N = 100k
EMBREE_RATIO_TARGET = 3.0  # wall / Embree-only time


def log(*a):
    print(*a, file=sys.stderr, flush=True)


class CapturingTracer(RayTracer):
    """Benchmark-only RayTracer that keeps a float32 copy of every occluded() batch."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.batches = []

    def occluded(self, origins, directions, dists):
        if len(origins):
            self.batches.append(
                (
                    _f32(origins).copy(),
                    _f32(directions).copy(),
                    _f32(np.minimum(dists, _FAR)).copy(),
                )
            )
        return super().occluded(origins, directions, dists)


def _lum(rgb):
    return np.asarray(rgb) @ LUMINANCE


def bench_settings(args):
    """RenderSettings() for direct lighting from the N lights: where the core has VPL indirect
    light (RenderSettings.indirect), it is switched off unless --indirect, so the full render
    measures the same thing as the Exact / speed-up / Embree sections (direct only)."""
    if "indirect" in RenderSettings.names() and not args.indirect:
        return RenderSettings(indirect=False)
    return RenderSettings()


def _timed_lightcuts(points, forest, tracer, settings, threads):
    s0, r0 = tracer.seconds, tracer.rays
    max_cut = settings.max_cut if settings.max_cut > 0 else np.iinfo(np.int64).max
    t0 = time.perf_counter()
    rgb, cut, _, st = lightcuts_direct(points, forest, tracer, settings.epsilon, max_cut, threads)
    wall = time.perf_counter() - t0
    return (
        rgb,
        cut,
        {
            "seconds": wall,
            "threads": threads,
            "embree_seconds": tracer.seconds - s0,
            "rays": tracer.rays - r0,
            "shadow_rays": st["shadow_rays"],
        },
    )


def run_one(n, args):
    """Everything for one N; returns a JSON-able dict (run in its own process)."""
    res = (
        args.resolution if n < args.large_threshold else (args.large_resolution or args.resolution)
    )
    kinds = tuple(args.kinds)
    settings = bench_settings(args)
    threads = settings.thread_count
    row = {
        "n": n,
        "resolution": list(res),
        "kinds": list(kinds),
        "threads": threads,
        "epsilon": settings.epsilon,
        "max_cut": settings.max_cut,
    }
    t0 = time.perf_counter()
    scene = bunny_scene(n, tuple(res), kinds=kinds, seed=args.seed)
    row["scene_seconds"] = time.perf_counter() - t0
    log(f"[N={n:,}] scene {row['scene_seconds']:.1f} s; rendering {res[0]}x{res[1]} ...")

    # ---- full render
    t0 = time.perf_counter()
    out = render(scene, settings)
    row["render_seconds"] = time.perf_counter() - t0
    st = out.stats
    row.update(
        tree_seconds=st["seconds"]["light_trees"],
        cut_mean=st["cut_mean"],
        cut_p99=st["cut_p99"],
        cut_max=st["cut_max"],
        cut_percent=100.0 * st["cut_mean"] / n,
        shadow_rays=st["shadow_rays"],
        shadow_rays_per_pixel=st["shadow_rays_per_pixel"],
        hits=st["hits"],
        pixels=st["pixels"],
        render_stage_seconds=st["seconds"],
        render_embree_seconds=st["embree_seconds"],
        render_embree_rays=st["embree_rays"],
        trees=st.get("trees"),
        lights=st.get("lights"),
        nonfinite_values=st["nonfinite_values"],
    )
    del out
    log(
        f"[N={n:,}] render {row['render_seconds']:.1f} s (trees {row['tree_seconds']:.2f} s, "
        f"cut {row['cut_mean']:.0f}/{row['cut_p99']:.0f})"
    )

    # ---- shading-point subset (same pipeline as render())
    tracer = RayTracer(scene.vertices, scene.triangles)
    origins, dirs, tmax, _ = generate_rays(scene)
    prim, _, u, v = tracer.intersect(origins, dirs, tmax)
    hit = np.nonzero(prim >= 0)[0]
    rng = np.random.default_rng(PIXEL_SEED)
    sel = rng.choice(hit, size=min(args.exact_pixels, len(hit)), replace=False)
    points = shading_points(scene, sel, prim[sel], u[sel], v[sel], origins[sel], dirs[sel])
    light_sets = direct_light_sets(scene, settings)
    lo, hi = scene.bounds
    forest = build_forest(light_sets, float(np.linalg.norm(hi - lo)), settings.seed)
    k = int(min(len(points), max(1, args.exact_budget // n)))
    ex_points = points.take(np.arange(k))
    row["subset_points"] = len(points)
    row["exact_points"] = k

    # ---- Exact vs lightcuts on the same k points
    log(f"[N={n:,}] exact on {k} points ({k * n:.2g} pairs) ...")
    s0 = tracer.seconds
    t0 = time.perf_counter()
    ex_rgb, ex_st = exact_direct(ex_points, light_sets, tracer)
    ex_sec = time.perf_counter() - t0
    row["exact"] = {
        "seconds": ex_sec,
        "points": k,
        "shadow_rays": ex_st["shadow_rays"],
        "embree_seconds": tracer.seconds - s0,
        "threads": 1,
    }
    lc_rgb, lc_cut, lc_t = _timed_lightcuts(ex_points, forest, tracer, settings, threads)
    _, _, lc_1 = _timed_lightcuts(ex_points, forest, tracer, settings, 1)
    row["lightcuts_on_exact_points"] = {
        "threads_T": lc_t,
        "threads_1": lc_1,
        "cut_mean": float(lc_cut.mean()),
    }
    row["speedup_raw"] = ex_sec / lc_t["seconds"]
    row["speedup_per_thread"] = ex_sec / (lc_t["seconds"] * threads)
    row["speedup_1thread"] = ex_sec / lc_1["seconds"]
    l_ex, l_lc = _lum(ex_rgb), _lum(lc_rgb)
    lit = l_ex > 0
    rel = np.abs(l_lc[lit] - l_ex[lit]) / l_ex[lit]
    row["error"] = {
        "points_lit": int(lit.sum()),
        "mean": float(rel.mean()) if len(rel) else float("nan"),
        "p99": float(np.percentile(rel, 99)) if len(rel) else float("nan"),
        "max": float(rel.max()) if len(rel) else float("nan"),
        "share_over_2pct": float((rel > ERR_THRESHOLD).mean()) if len(rel) else 0.0,
        "unlit_points_where_lightcuts_nonzero": int((l_lc[~lit] != 0).sum()),
    }
    log(
        f"[N={n:,}] exact {ex_sec:.1f} s, lightcuts {lc_t['seconds']:.3f} s "
        f"({threads} thr) / {lc_1['seconds']:.3f} s (1 thr)"
    )

    # ---- wall / Embree-only on all P points
    if k == len(points):
        wall_t, wall_1 = lc_t, lc_1
    else:
        _, _, wall_t = _timed_lightcuts(points, forest, tracer, settings, threads)
        _, _, wall_1 = _timed_lightcuts(points, forest, tracer, settings, 1)
    cap = CapturingTracer(scene.vertices, scene.triangles)
    _timed_lightcuts(points, forest, cap, settings, 1)  # untimed: records the batches
    batches = cap.batches
    del cap
    fresh = RayTracer(scene.vertices, scene.triangles)
    fresh.occluded(*(b[:1] for b in batches[0]))  # warm-up: BVH commit out of the timing
    replay, blocked = 0.0, 0
    for o, d, t in batches:
        t0 = time.perf_counter()
        blocked += int(fresh.occluded(o, d, t).sum())
        replay += time.perf_counter() - t0
    n_rays = sum(len(b[0]) for b in batches)
    row["embree"] = {
        "points": len(points),
        "rays": n_rays,
        "batches": len(batches),
        "mean_batch": n_rays / max(1, len(batches)),
        "blocked_share": blocked / max(1, n_rays),
        "replay_seconds": replay,
        "replay_threads": 1,
        "lightcuts_T": wall_t,
        "lightcuts_1": wall_1,
        "ratio_raw": wall_t["seconds"] / replay,
        "ratio_1thread": wall_1["seconds"] / replay,
        "rays_match": n_rays == wall_1["shadow_rays"],
    }
    del batches
    row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


# ---------------------------------------------------------------------------- table
COLUMNS = [
    ("N", lambda r: f"{r['n']:,}"),
    ("res", lambda r: f"{r['resolution'][0]}x{r['resolution'][1]}"),
    ("tree s", lambda r: f"{r['tree_seconds']:.3f}"),
    ("cut mean", lambda r: f"{r['cut_mean']:.1f}"),
    ("cut p99", lambda r: f"{r['cut_p99']:.0f}"),
    ("cut % N", lambda r: f"{r['cut_percent']:.3g}"),
    ("render s", lambda r: f"{r['render_seconds']:.1f}"),
    ("rays/px", lambda r: f"{r['shadow_rays_per_pixel']:.1f}"),
    ("exact pts", lambda r: f"{r['exact_points']}"),
    ("exact s", lambda r: f"{r['exact']['seconds']:.2f}"),
    (
        "LC s (T thr)",
        lambda r: f"{r['lightcuts_on_exact_points']['threads_T']['seconds']:.3f} ({r['threads']})",
    ),
    ("speed-up raw", lambda r: f"{r['speedup_raw']:.0f}x"),
    ("speed-up /thread", lambda r: f"{r['speedup_per_thread']:.0f}x"),
    ("speed-up 1-thr", lambda r: f"{r['speedup_1thread']:.0f}x"),
    ("err mean", lambda r: f"{100 * r['error']['mean']:.2f}%"),
    ("err p99", lambda r: f"{100 * r['error']['p99']:.2f}%"),
    ("err>2%", lambda r: f"{100 * r['error']['share_over_2pct']:.1f}%"),
    ("wall/Embree raw", lambda r: f"{r['embree']['ratio_raw']:.1f}"),
    ("wall/Embree 1-thr", lambda r: f"{r['embree']['ratio_1thread']:.1f}"),
    ("peak RSS MB", lambda r: f"{r['peak_rss_mb']:.0f}"),
]


def text_row(r, widths):
    return "  ".join(f(r).rjust(w) for (_, f), w in zip(COLUMNS, widths))


def markdown(rows):
    lines = [
        "| " + " | ".join(c for c, _ in COLUMNS) + " |",
        "|" + "|".join("---:" for _ in COLUMNS) + "|",
    ]
    lines += ["| " + " | ".join(f(r) for _, f in COLUMNS) + " |" for r in rows]
    return "\n".join(lines)


def targets(rows):
    """[(name, value text, PASS/FAIL/n/a)]"""
    out = []
    by_n = {r["n"]: r for r in rows}
    r = by_n.get(100_000)
    if r:
        out.append(
            (
                f"mean cut <= {100 * CUT_FRACTION_TARGET:.1f}% of N at N=100k",
                f"{r['cut_percent']:.3f}% ({r['cut_mean']:.0f} lights)",
                "PASS" if r["cut_percent"] <= 100 * CUT_FRACTION_TARGET else "FAIL",
            )
        )
    else:
        out.append(
            (
                f"mean cut <= {100 * CUT_FRACTION_TARGET:.1f}% of N at N=100k",
                "N=100k not run",
                "n/a",
            )
        )
    pairs = [(a, b) for a, b in zip(rows, rows[1:]) if b["n"] == 10 * a["n"]]
    if pairs:
        growth = [b["cut_mean"] / a["cut_mean"] for a, b in pairs]
        txt = ", ".join(
            f"{a['n']:,}->{b['n']:,}: x{g:.2f} (p99 x{b['cut_p99'] / a['cut_p99']:.2f})"
            for (a, b), g in zip(pairs, growth)
        )
        out.append(
            (
                f"10x lights -> <= {CUT_GROWTH_TARGET:.0f}x mean cut (every 10x step)",
                txt,
                "PASS" if max(growth) <= CUT_GROWTH_TARGET else "FAIL",
            )
        )
    else:
        out.append(("10x lights -> <= 2x mean cut", "no 10x pair of sizes", "n/a"))
    for key, label in (
        ("speedup_raw", f"raw: lightcuts {rows[0]['threads']} threads vs Exact 1 thread"),
        ("speedup_per_thread", "per-thread: Exact / (lightcuts x threads)"),
        ("speedup_1thread", "1-thread: Exact / lightcuts(threads=1), measured"),
    ):
        if r:
            out.append(
                (
                    f"speed-up >= {SPEEDUP_TARGET:.0f}x at N=100k, {label}",
                    f"{r[key]:.1f}x on {r['exact_points']} points",
                    "PASS" if r[key] >= SPEEDUP_TARGET else "FAIL",
                )
            )
        else:
            out.append(
                (f"speed-up >= {SPEEDUP_TARGET:.0f}x at N=100k, {label}", "N=100k not run", "n/a")
            )
    for key, label in (
        ("ratio_1thread", "lightcuts 1 thread vs Embree replay 1 thread"),
        ("ratio_raw", f"raw: lightcuts {rows[0]['threads']} threads vs Embree replay 1 thread"),
    ):
        vals = [x["embree"][key] for x in rows]
        txt = ", ".join(f"{x['n']:,}: {v:.1f}" for x, v in zip(rows, vals))
        out.append(
            (
                f"wall/Embree <= {EMBREE_RATIO_TARGET:.0f} at every N, {label}",
                txt,
                "PASS" if max(vals) <= EMBREE_RATIO_TARGET else "FAIL",
            )
        )
    return out


def plot(rows, path):
    W, H = 520, 380
    img = np.full((H, 2 * W, 3), 255, np.uint8)
    ns = [r["n"] for r in rows]
    blue, red, grey, green = (31, 90, 200), (210, 50, 40), (120, 120, 120), (30, 150, 60)
    panel(
        img,
        0,
        0,
        W,
        H,
        ns,
        [
            ([r["cut_mean"] for r in rows], blue, False, "CUT MEAN"),
            ([r["cut_p99"] for r in rows], red, False, "CUT P99"),
            ([0.005 * n for n in ns], grey, True, "0.5% N"),
        ],
        "CUT SIZE",
    )
    panel(
        img,
        W,
        0,
        W,
        H,
        ns,
        [
            ([r["render_seconds"] for r in rows], blue, False, "RENDER S"),
            ([r["tree_seconds"] for r in rows], green, False, "TREE S"),
        ],
        "SECONDS",
    )
    write_png(path, img)


# ---------------------------------------------------------------------------- driver
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--sizes", default="1000,10000,100000,1000000", help="comma-separated light counts"
    )
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument(
        "--large-resolution",
        default=None,
        help="resolution for N >= --large-threshold (default: --resolution)",
    )
    ap.add_argument("--large-threshold", type=int, default=1_000_000)
    ap.add_argument("--exact-pixels", type=int, default=2000)
    ap.add_argument(
        "--exact-budget",
        type=float,
        default=2e8,
        help="Exact runs on min(exact-pixels, budget // N) points",
    )
    ap.add_argument("--kinds", default="point,spot", help="comma-separated: point, spot, sun")
    ap.add_argument("--seed", type=int, default=0, help="scene seed")
    ap.add_argument("--out", default=None, help=f"JSON path (default {DEFAULT_OUT})")
    ap.add_argument(
        "--indirect",
        action="store_true",
        help="full render with the core's default indirect (VPL) light on; the "
        "Exact / speed-up / Embree sections stay direct-only",
    )
    ap.add_argument("--quick", action="store_true", help="sizes 1000,10000 at 160x120")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes, args.resolution = "1000,10000", "160x120"
    args.size_list = sorted(int(float(s)) for s in str(args.sizes).split(",") if s.strip())
    args.kinds = [k.strip() for k in str(args.kinds).split(",") if k.strip()]
    bad = [k for k in args.kinds if k not in ("point", "spot", "sun")]
    if bad:
        ap.error(f"unknown light kind(s) {bad}: use point, spot, sun")

    def res(s):
        w, h = (int(v) for v in s.lower().split("x"))
        return [w, h]

    args.resolution = res(args.resolution)
    args.large_resolution = res(args.large_resolution) if args.large_resolution else None
    args.exact_budget = int(args.exact_budget)
    if args.out is None:
        args.out = QUICK_OUT if args.quick else DEFAULT_OUT
    return args, argv


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    args, _ = parse_args(argv)
    if args.one is not None:
        print(json.dumps(run_one(args.one, args)))
        return
    t_start = time.perf_counter()
    child_args = [
        "--sizes",
        ",".join(map(str, args.size_list)),
        "--resolution",
        "x".join(map(str, args.resolution)),
        "--large-threshold",
        str(args.large_threshold),
        "--exact-pixels",
        str(args.exact_pixels),
        "--exact-budget",
        str(args.exact_budget),
        "--kinds",
        ",".join(args.kinds),
        "--seed",
        str(args.seed),
    ]
    if args.indirect:
        child_args.append("--indirect")
    if args.large_resolution:
        child_args += ["--large-resolution", "x".join(map(str, args.large_resolution))]
    try:
        import importlib.metadata as md

        embreex_version = md.version("embreex")
    except Exception:  # noqa: BLE001
        embreex_version = "?"
    result = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "embreex": embreex_version,
            "platform": platform.platform(),
            "processor": platform.processor(),
            "loadavg_at_start": list(os.getloadavg()),
        },
        "command": [sys.executable, "-m", "benchmarks.lightcuts_scaling"] + list(argv),
        "settings": {
            "sizes": args.size_list,
            "resolution": args.resolution,
            "large_resolution": args.large_resolution,
            "large_threshold": args.large_threshold,
            "exact_pixels": args.exact_pixels,
            "exact_budget": args.exact_budget,
            "kinds": args.kinds,
            "seed": args.seed,
            "pixel_seed": PIXEL_SEED,
            "indirect": args.indirect,
            "render_settings": {
                k: getattr(bench_settings(args), k) for k in RenderSettings.names()
            },
        },
        "notes": {
            "speedup_raw": "exact seconds / lightcuts seconds; lightcuts on `threads` "
            "threads, Exact single-threaded (by construction)",
            "speedup_per_thread": "exact seconds / (lightcuts seconds x threads)",
            "speedup_1thread": "exact seconds / lightcuts seconds with threads=1",
            "embree.ratio_raw": "lightcuts wall (threads) on the subset / single-threaded "
            "Embree replay of the same shadow-ray batches",
            "embree.ratio_1thread": "lightcuts wall (threads=1) / the same replay",
            "error": "|L_lc - L_ex| / L_ex, Rec. 709 luminance, points with L_ex > 0",
            "peak_rss_mb": "ru_maxrss of the per-N subprocess",
        },
        "rows": [],
    }
    widths = [max(len(c), 10) for c, _ in COLUMNS]
    print("  ".join(c.rjust(w) for (c, _), w in zip(COLUMNS, widths)), flush=True)
    for n in args.size_list:
        cmd = [sys.executable, "-m", "benchmarks.lightcuts_scaling", "--one", str(n)] + child_args
        env = dict(os.environ)
        env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
        if proc.returncode != 0:
            print(f"N={n:,}: subprocess failed (exit {proc.returncode})", flush=True)
            result["rows"].append({"n": n, "failed": proc.returncode})
            continue
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["process_seconds"] = time.perf_counter() - t0
        result["rows"].append(row)
        print(text_row(row, widths), flush=True)
    rows = [r for r in result["rows"] if "failed" not in r]
    result["total_seconds"] = time.perf_counter() - t_start
    if rows:
        result["targets"] = [{"target": a, "value": b, "result": c} for a, b, c in targets(rows)]
        print()
        for a, b, c in targets(rows):
            print(f"{c:4s}  {a}: {b}")
        result["markdown"] = markdown(rows)
        print()
        print(result["markdown"])
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    png = os.path.splitext(args.out)[0] + ".png"
    if rows:
        plot(rows, png)
    print(f"\ntotal {result['total_seconds']:.0f} s; wrote {args.out} and {png}")


if __name__ == "__main__":
    main()
