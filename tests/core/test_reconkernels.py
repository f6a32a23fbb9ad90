"""Compiled reconstruction cuts (core/reconkernels.py) against the NumPy path, the reference:
the same voters, the same shadow rays and the same sample values (to 1e-12 relative), inside
real renders on scenes covering every light feature, and for hand-made voter sets; results
independent of the thread count; the fallback when numba is forced off."""

import numpy as np
import pytest

from lightcuts_engine.core import conversion, kernels, lightcuts, pipeline
from lightcuts_engine.core import reconstruction as rc
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import many_light_scene

from .test_kernels import CASES, needs_numba
from .test_lightcuts import _setup

LUM = conversion.LUMINANCE


def _close(b, a):
    """Per sample: |b - a| <= 1e-12 x the sample's largest channel (a: the NumPy result)."""
    scale = np.abs(a).max(axis=1, keepdims=True)
    return bool((np.abs(b - a) <= 1e-12 * scale).all())


def _render_both(monkeypatch, scene, settings):
    """Render once; inside, every tile's reconstruction runs on both paths from the same anchors
    (the tile's full cuts), and both results are kept. Returns the per-tile records."""
    tiles, voters = [], {}
    orig_tile = rc.reconstruct_tile

    def capture(name, fn):
        def run(*a, **k):
            out = fn(*a, **k)
            voters[name] = out.copy()
            return out

        return run

    monkeypatch.setattr(rc, "_select_voters", capture("numpy", rc._select_voters))

    def both(
        forest, points, hit, full, S, th, tw, anchor_cut, tracer, direct, indirect, *rest, **kw
    ):
        rk = rc.compiled(forest, "numba")
        assert rk is not None
        monkeypatch.setattr(rk, "select_voters", capture("numba", rk.select_voters))
        res = {}
        for path in ("numpy", "numba"):
            d, i = direct.copy(), indirect.copy()
            rays = orig_tile(
                forest,
                points,
                hit,
                full,
                S,
                th,
                tw,
                anchor_cut,
                tracer,
                d,
                i,
                *rest,
                kernels=path,
                **kw,
            )
            res[path] = (d, i, rays, voters.pop(path))
        tiles.append((res, ~full))
        direct[:], indirect[:] = res["numba"][0], res["numba"][1]
        return res["numba"][2]

    monkeypatch.setattr(pipeline, "reconstruct_tile", both)
    out = render(scene, settings)
    assert tiles and out.stats["nonfinite_values"] == 0
    return tiles, out


@needs_numba
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_reconstruction_is_the_numpy_reconstruction(monkeypatch, case):
    build, kw = CASES[case]
    samples = 16 if case == "point+spot+sun" else 4
    tiles, out = _render_both(
        monkeypatch, build(), RenderSettings(threads=1, samples=samples, **kw)
    )
    rays = settled = 0
    for res, rest in tiles:
        a, b = res["numpy"], res["numba"]
        np.testing.assert_array_equal(b[3], a[3])  # voters, after the similarity filter
        assert b[2] == a[2]  # shadow rays
        assert _close(b[0][rest], a[0][rest]) and _close(b[1][rest], a[1][rest])
        assert (a[3] >= 0).any(axis=1).mean() > 0.5  # most samples were reconstructed
        rays += a[2]
        settled += rest.sum()
    assert max(float((r["numba"][0] @ LUM).max()) for r, _ in tiles) > 0
    # Both halves of the work ran: some clusters traced (the votes disagreed or were too few),
    # most settled by votes (a refinement has at least cut_mean clusters per sample).
    print(f"{case}: {rays} rays for {settled} samples, anchor cut mean {out.stats['cut_mean']}")
    assert 0 < rays < 0.5 * settled * out.stats["cut_mean"]
    if case == "VPLs with clamp":
        assert max(np.abs(r["numba"][1]).max() for r, _ in tiles) > 0  # indirect is there


def _anchors(n_lights=400, n_anchor=40, seed=0):
    s = many_light_scene(n_lights, ("point", "spot"), res=(24, 18), suns=1)
    tr, pts, _, forest = _setup(s)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pts), n_anchor + 60, replace=False)
    anchors, samples = pts.take(pick[:n_anchor]), pts.take(pick[n_anchor:])
    _, _, _, st = lightcuts.lightcuts_direct(anchors, forest, tr, 0.02, 1000, keep_cut=True)
    return tr, forest, samples, st["cut"], rng


@needs_numba
@pytest.mark.parametrize("min_votes", [1, 2, 3])
def test_any_voter_sets_give_the_numpy_result(min_votes):
    """Hand-made voters: missing ones (-1), a voter twice, runs of samples with the same
    voters and without; anchors that disagree (random anchors over a shadowed scene)."""
    tr, forest, samples, cut, rng = _anchors()
    k = len(samples)
    voters = rng.integers(-1, 40, (k, 6))
    voters[::7, 3] = voters[::7, 0]  # the same anchor twice
    voters[10:20] = voters[10]  # a run sharing one refinement
    voters[voters[:, 0] < 0, 0] = 5
    base = voters[:, 0]
    res = {
        path: rc.reconstruct(
            forest,
            samples,
            base,
            voters,
            cut,
            tr,
            samples.ray_offset,
            min_votes=min_votes,
            kernels=path,
        )
        for path in ("numpy", "numba")
    }
    a, b = res["numpy"], res["numba"]
    assert b[2] == a[2] and a[2] > 0
    assert _close(b[0], a[0]) and _close(b[1], a[1])
    assert (a[0] @ LUM > 0).mean() > 0.5


@needs_numba
def test_thread_count_changes_no_bit():
    tr, forest, samples, cut, rng = _anchors(n_anchor=40)
    big = samples.take(np.repeat(np.arange(len(samples)), 12))  # > 2 chunks of samples
    voters = rng.integers(-1, 40, (len(big), 6))
    voters[:, 0] = rng.integers(0, 40, len(big))
    out = [
        rc.reconstruct(
            forest, big, voters[:, 0], voters, cut, tr, big.ray_offset, kernels="numba", threads=t
        )
        for t in (1, 2, 3)
    ]
    for o in out[1:]:
        assert o[0].tobytes() == out[0][0].tobytes() and o[2] == out[0][2]


def test_forced_numpy_runs_the_numpy_reconstruction(monkeypatch):
    monkeypatch.setattr(kernels, "KERNELS", "numpy")
    called = []
    monkeypatch.setattr(
        rc, "_select_voters", lambda *a, **k: called.append(1) or _orig_select(*a, **k)
    )
    s = many_light_scene(60, res=(8, 6))
    out = render(s, RenderSettings(threads=1, indirect=False, samples=4))
    assert out.stats["kernels"] == "numpy" and called
    assert rc.compiled(None) is None


_orig_select = rc._select_voters
