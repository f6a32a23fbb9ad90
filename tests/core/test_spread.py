"""Area-light spread (core/spread.py): Cycles' soft-box attenuation, its power, its bound in the
oriented tree (property-tested like test_bounds.py, against every light of random clusters and of
built trees), and lightcuts at eps = 0 equal to Exact with spread lights in the scene."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lightcuts_engine.core import bounds as B
from lightcuts_engine.core import spread as S
from lightcuts_engine.core.conversion import area_lights, fibonacci_sphere
from lightcuts_engine.core.forest import build_forest
from lightcuts_engine.core.lightset import NO_CONE, LightSet
from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scenes import mesh_scene, quad

from .test_bounds import (
    BASE,
    BOX,
    CONE,
    SEED,
    SETTINGS,
    WHERE,
    K,
    assert_leq,
    base_axis,
    directions_about,
    light_positions,
    shading_positions,
    unit,
)


def cycles_att(theta, spread):
    """Cycles' formula, written out independently: max(0, (tan a - tan theta) N), a = spread/2,
    N = 1/(tan a - a), or 3/a^3 for a <= 0.05."""
    a = spread / 2.0
    n = 1.0 / (np.tan(a) - a) if a > 0.05 else 3.0 / a**3
    return np.maximum((np.tan(a) - np.tan(theta)) * n, 0.0) * (theta < np.pi / 2)


def one_light(spread):
    t, n = S.spread_parameters(np.array([spread]))
    return LightSet(
        "oriented",
        np.zeros((1, 3)),
        np.array([[0.0, 0.0, -1.0]]),
        np.ones((1, 3)),
        np.full(1, NO_CONE),
        np.zeros(1),
        np.zeros(1, np.int64),
        spread_tan=t,
        spread_norm=n,
    )


@pytest.mark.parametrize("deg", [4.0, 30.0, 90.0, 150.0, 180.0])
def test_falloff_is_cycles_attenuation_and_keeps_the_power(deg):
    spread = np.radians(deg)
    ls = one_light(spread)
    # Directions on the unit sphere around the light: falloff x d^2 is the intensity profile.
    d = fibonacci_sphere(400_000, np.random.default_rng(0))
    fall, _, _ = ls.falloff(np.zeros(len(d), np.int64), d)
    theta = np.arccos(np.clip(-d[:, 2], -1, 1))
    expect = np.cos(theta) * np.clip(np.cos(theta) > 0, 0, 1)
    if deg < 180:
        expect = expect * cycles_att(theta, spread)
    np.testing.assert_allclose(fall, expect, rtol=1e-9, atol=1e-12)
    # The power of a cosine emitter of unit intensity is pi, whatever the spread (Cycles'
    # normalisation; its Taylor form below a = 0.05 gives ~0.1% more).
    power = fall.mean() * 4 * np.pi
    assert abs(power / np.pi - 1.0) < 2e-3
    assert fall.max() > (10.0 if deg <= 30 else 0.99)  # narrow spreads are bright on axis


def test_spread_of_180_degrees_is_the_plain_cosine_emitter():
    t, n = S.spread_parameters(np.array([np.pi, np.radians(179.0)]))
    assert np.isinf(t[0]) and n[0] == 0.0 and np.isfinite(t[1])


SPREAD = st.sampled_from(["one", "random", "narrow", "mixed", "lambert"])


def random_spreads(rng, m, mode):
    if mode == "one":
        return np.full(m, rng.uniform(np.radians(1), np.radians(179)))
    if mode == "narrow":  # includes Cycles' Taylor branch (a < 0.05 rad)
        return rng.uniform(np.radians(1), np.radians(10), m)
    s = rng.uniform(np.radians(1), np.pi, m)
    if mode in ("mixed", "lambert"):
        s[rng.integers(2, size=m).astype(bool)] = np.pi
        if mode == "lambert":
            s[0] = np.pi
    return s


def spread_set(pos, normals, spreads, intensity):
    t, n = S.spread_parameters(spreads)
    m = len(pos)
    return LightSet(
        "oriented",
        pos,
        normals,
        intensity,
        np.full(m, NO_CONE),
        np.zeros(m),
        np.arange(m),
        spread_tan=t,
        spread_norm=n,
    )


def true_falloff(lights, pts):
    li, pi = np.tile(np.arange(len(lights)), len(pts)), np.repeat(np.arange(len(pts)), len(lights))
    fall, _, _ = lights.falloff(li, pts[pi])
    return fall.reshape(len(pts), len(lights))


@SETTINGS
@given(SEED, st.integers(1, 20), BOX, WHERE, CONE, BASE, SPREAD)
def test_spread_cluster_bound(seed, m, box, where, cone, base_mode, spread_mode):
    rng = np.random.default_rng(seed)
    pos = light_positions(rng, m, box)
    m = len(pos)
    pts = shading_positions(rng, pos, where)
    normals = directions_about(rng, base_axis(rng, base_mode, pts[0] - pos.mean(0)), m, cone)
    lights = spread_set(
        pos, normals, random_spreads(rng, m, spread_mode), rng.uniform(0, 10, (m, 3))
    )
    axis, cos_beta = B.bounding_cone(normals)
    lam, t, n = S.leaf_terms(lights.spread_tan, lights.spread_norm)
    terms = (np.full(K, lam.any()), np.full(K, t.max()), np.full(K, n.max()))
    lo, hi = np.broadcast_to(pos.min(0), (K, 3)), np.broadcast_to(pos.max(0), (K, 3))
    gb = B.oriented_bound(pts, lo, hi, np.broadcast_to(axis, (K, 3)), np.full(K, cos_beta), terms)
    assert not np.isnan(gb).any() and (gb >= 0).all()
    assert np.isfinite(gb[B.distance2_min(pts, lo, hi) > 0]).all()
    assert_leq(true_falloff(lights, pts), gb[:, None], "spread falloff")


@SETTINGS
@given(SEED, st.integers(2, 40), SPREAD, st.sampled_from(["fast", "greedy"]))
def test_every_node_of_a_built_tree_bounds_its_lights(seed, m, spread_mode, method):
    """The tree's merged spread terms (max / any) bound every light under every node."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (m, 3))
    normals = directions_about(
        rng, unit(rng.normal(size=3)), m, ["narrow", "wide", "hemi"][seed % 3]
    )
    lights = spread_set(
        pos, normals, random_spreads(rng, m, spread_mode), rng.uniform(0, 10, (m, 3))
    )
    forest = build_forest({"oriented": lights}, 3.0, seed=seed % 7, method=method)
    tin, tout = forest.intervals()
    leaf = np.nonzero(forest.left < 0)[0]
    pts = rng.uniform(-3, 3, (K, 3))
    true = true_falloff(lights, pts)  # (K, m)
    nodes = np.arange(len(forest))
    for node in nodes[forest.left >= 0]:
        under = leaf[(tin[leaf] >= tin[node]) & (tin[leaf] < tout[node])]
        lights_under = forest.rep[under]  # a leaf's representative is its light
        args = [
            np.broadcast_to(a, (K,) + np.shape(a))
            for a in (forest.bmin[node], forest.bmax[node], forest.cone_axis[node])
        ]
        gb = B.oriented_bound(
            pts,
            args[0],
            args[1],
            args[2],
            np.full(K, forest.cone_cos[node]),
            (
                np.full(K, forest.spread_lambert[node]),
                np.full(K, forest.spread_tan[node]),
                np.full(K, forest.spread_norm[node]),
            ),
        )
        assert_leq(true[:, lights_under], gb[:, None], f"node {node}")


def test_the_bound_is_tight_for_one_light_and_zero_outside_its_cone():
    ls = spread_set(
        np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]), np.array([np.radians(30)]), np.ones((1, 3))
    )
    lam, t, n = S.leaf_terms(ls.spread_tan, ls.spread_norm)
    theta = np.radians([0.0, 5.0, 10.0, 14.9, 15.1, 40.0])
    pts = np.stack([np.sin(theta), np.zeros(6), -np.cos(theta)], axis=1) * 2.0
    gb = B.oriented_bound(
        pts,
        np.zeros((6, 3)),
        np.zeros((6, 3)),
        np.tile([0.0, 0, -1], (6, 1)),
        np.ones(6),
        (np.full(6, lam[0]), np.full(6, t[0]), np.full(6, n[0])),
    )
    true = true_falloff(ls, pts)[:, 0]
    np.testing.assert_allclose(gb, true, rtol=1e-8, atol=1e-15)
    assert gb[-2] == 0.0 and gb[-1] == 0.0 and gb[0] > 10 * 0.25


def spread_scene(samples=0):
    """A floor, a blocker and three area lights: spread 30 deg (tilted), 90 deg, 180 deg."""
    s = mesh_scene([quad((0, 0, 0), 8.0), quad((0.3, 0.2, 0.6), 0.5)], [], resolution=(24, 24))
    s.camera_plane = np.array([-0.5, 0.5, -0.5, 0.5])
    tilt = np.radians(25.0)
    s.area_position = np.array([[-0.8, 0.0, 1.5], [0.8, 0.3, 1.2], [0.0, -0.9, 1.8]])
    s.area_u = np.array([[0.3, 0, 0], [0.2, 0, 0], [0.25, 0, 0]])
    s.area_v = np.array([[0, 0.2, 0], [0, 0.3, 0], [0, 0.25, 0]])
    s.area_normal = np.array([[np.sin(tilt), 0, -np.cos(tilt)], [0, 0, -1.0], [0, 0, -1.0]])
    s.area_shape = np.array([0, 1, 0], np.int8)
    s.area_radiance = np.array([[4.0, 3.0, 2.0], [1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])
    s.area_samples = np.full(3, samples)
    s.area_spread = np.radians([30.0, 90.0, 180.0])
    s.area_flags = np.zeros(3, np.int8)
    s.area_names = np.array(["A30", "A90", "A180"])
    s.validate()
    return s


def test_lightcuts_at_eps_0_equals_exact_with_spread_lights():
    s = spread_scene()
    kw = dict(indirect=False, area_density=200.0, samples=1)
    exact = render(s, RenderSettings(integrator="exact", **kw)).passes["Combined"]
    lc = render(s, RenderSettings(epsilon=0.0, max_cut=0, **kw))
    np.testing.assert_allclose(lc.passes["Combined"], exact, rtol=1e-6, atol=1e-9)
    assert exact[..., 0].max() > 0
    # ... and at the default eps the bound prunes (cuts far below the light count) accurately.
    lc2 = render(s, RenderSettings(**kw))
    lit = exact[..., :3].mean(-1) > 1e-3 * exact[..., :3].mean(-1).max()
    err = np.abs(lc2.passes["Combined"][..., :3].mean(-1) - exact[..., :3].mean(-1))[lit]
    assert (err / exact[..., :3].mean(-1)[lit]).mean() < 0.01
    assert lc2.stats["cut_mean"] < 0.5 * sum(lc2.stats["lights"].values())


def test_spread_narrows_the_light_on_the_floor():
    """The 30 deg light lights a spot around its axis and nothing far off it; spread changes
    where the power goes, not how much (all of it lands on the 8 m floor here)."""
    s = spread_scene(samples=256)
    s.area_radiance[1:] = 0.0
    ls = area_lights(s)
    # A 121 x 121 grid (was 161: 4.4 s of page faults for the lights x points temporaries,
    # now 0.8 s): the flux sum is still exact to 4 digits, 26 points fall near the axis.
    n = 121
    pts = np.stack(np.meshgrid(np.linspace(-4, 4, n), np.linspace(-4, 4, n)), -1).reshape(-1, 2)
    p = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
    li = np.repeat(np.arange(len(ls)), len(p))
    e = ls.incident(li, np.tile(p, (len(ls), 1)))[0][:, 0].reshape(len(ls), -1)
    # Irradiance (radiant x cosine at the floor) integrated over the floor = the power reaching
    # it; the light's power is pi L A.
    d = ls.position[:, None, :] - p[None]
    irr = (e * d[..., 2] / np.linalg.norm(d, axis=-1)).sum(0)
    flux = irr.sum() * (8.0 / (n - 1)) ** 2
    power = np.pi * 4.0 * (0.6 * 0.4)
    assert abs(flux / power - 1) < 0.03
    axis_hit = s.area_position[0] + s.area_normal[0] * (1.5 / np.cos(np.radians(25)))
    near = np.linalg.norm(pts - axis_hit[:2], axis=1) < 0.2
    far = np.linalg.norm(pts - axis_hit[:2], axis=1) > 1.5
    assert irr[near].min() > 0 and irr[far].max() == 0.0
