"""Per-light Cast Shadow and diffuse / glossy visibility (core/visibility.py): each is compared
with an independent render that has the same meaning built another way (no blocker, a material
without the closure), for Exact and for lightcuts at eps = 0 (equal to Exact), and the classes
never share a tree."""

from __future__ import annotations

import numpy as np
import pytest

from lightcuts_engine.core.render import RenderSettings, render
from lightcuts_engine.core.scene import NO_DIFFUSE, NO_GLOSSY, NO_SHADOW
from lightcuts_engine.core.scenes import mesh_scene, point, quad, spot, sun, top_camera

FLOOR = quad((0, 0, 0), 8.0)
BLOCKER = quad((0.0, 0.0, 1.0), 0.6)


def scene(parts, lights, flags, kd=0.6, ks=0.0, exponent=20.0, **kw):
    s = mesh_scene(
        parts, lights, camera=top_camera(height=0.9, half_width=0.8), resolution=(20, 20), **kw
    )
    s.mat_diffuse = np.full((1, 3), kd)
    s.mat_specular = np.full((1, 3), ks)
    s.mat_exponent = np.full(1, exponent)
    s.light_flags = np.asarray(flags, np.int8)
    s.validate()
    return s


def image(s, integrator="exact", **kw):
    kw.setdefault("indirect", False)
    kw.setdefault("samples", 1)  # pixel centres: eps 0 cuts equal the exact sum there
    settings = RenderSettings(integrator=integrator, epsilon=0.0, max_cut=0, **kw)
    out = render(s, settings)
    assert out.stats["nonfinite_values"] == 0
    return out.passes["Combined"][..., :3].astype(np.float64), out.stats


LIGHTS = [
    point((0.1, 0.0, 2.0), 10.0),
    spot((-1.0, 0.5, 2.5), (0.3, -0.1, -1.0), 30.0, 0.7, 0.1),
    sun((0.3, 0.2, -1.0), 2.0),
]


@pytest.mark.parametrize("integrator", ["exact", "lightcuts"])
@pytest.mark.parametrize("which", [0, 1, 2])
def test_cast_shadow_off_is_the_render_without_the_blocker(integrator, which):
    lights = [LIGHTS[which]]
    free, _ = image(scene([FLOOR], lights, [0]), integrator)
    shadowed, _ = image(scene([FLOOR, BLOCKER], lights, [0]), integrator)
    no_shadow, _ = image(scene([FLOOR, BLOCKER], lights, [NO_SHADOW]), integrator)
    assert (shadowed < free - 1e-6).any()  # the blocker does cast a shadow ...
    np.testing.assert_allclose(no_shadow, free, rtol=1e-9, atol=1e-12)  # ... unless told not to


@pytest.mark.parametrize("integrator", ["exact", "lightcuts"])
def test_diffuse_and_glossy_visibility_remove_exactly_that_closure(integrator):
    lights = LIGHTS
    parts = [FLOOR, BLOCKER]
    both, _ = image(scene(parts, lights, [0, 0, 0], kd=0.6, ks=0.3), integrator)
    glossy_only, _ = image(scene(parts, lights, [0, 0, 0], kd=0.0, ks=0.3), integrator)
    diffuse_only, _ = image(scene(parts, lights, [0, 0, 0], kd=0.6, ks=0.0), integrator)
    assert glossy_only.max() > 0 and diffuse_only.max() > 0
    no_d, st = image(scene(parts, lights, [NO_DIFFUSE] * 3, kd=0.6, ks=0.3), integrator)
    no_g, _ = image(scene(parts, lights, [NO_GLOSSY] * 3, kd=0.6, ks=0.3), integrator)
    np.testing.assert_allclose(no_d, glossy_only, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(no_g, diffuse_only, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(no_d + no_g, both, rtol=1e-6)  # float32 passes
    assert set(st["lights"]) == {"omni/nodiffuse", "directional/nodiffuse"}
    # Seen by neither: dropped (nothing this renderer shades sees them).
    none, st = image(scene(parts, lights, [NO_DIFFUSE | NO_GLOSSY] * 3, ks=0.3), integrator)
    assert none.max() == 0.0 and st["lights"] == {}


def test_mixed_classes_lightcuts_at_eps_0_equals_exact_and_trees_never_mix():
    rng = np.random.default_rng(3)
    lights = [
        point(tuple(rng.uniform([-2, -2, 0.5], [2, 2, 3])), float(rng.uniform(1, 5)))
        for _ in range(40)
    ] + [LIGHTS[2]]
    flags = rng.choice([0, NO_SHADOW, NO_DIFFUSE, NO_GLOSSY, NO_SHADOW | NO_GLOSSY], len(lights))
    s = scene([FLOOR, BLOCKER], lights, flags, kd=0.5, ks=0.4, exponent=8.0)
    exact, _ = image(s, "exact")
    lc, st = image(s, "lightcuts")
    np.testing.assert_allclose(lc, exact, rtol=1e-9, atol=1e-12)
    assert len(st["lights"]) >= 5 and st["trees"].keys() == st["lights"].keys()
    from lightcuts_engine.core.conversion import direct_light_sets
    from lightcuts_engine.core.forest import build_forest

    sets = direct_light_sets(s, RenderSettings(samples=1))
    forest = build_forest(sets, 10.0)
    for name, ls in sets.items():
        code = np.asarray(s.light_flags)[ls.source]
        assert (code == code[0]).all(), name  # one class per set, so per tree
        assert ls.shadow == (not code[0] & NO_SHADOW) and ls.diffuse == (not code[0] & NO_DIFFUSE)
    assert set(forest.names) == set(sets)
    # Reconstruction cuts (anti-aliasing samples) guess visibility from their anchors' votes,
    # which is exact only without shadow edges: with every light unshadowed they equal Exact.
    s.light_flags = (s.light_flags | NO_SHADOW).astype(np.int8)
    a, st = image(s, "lightcuts", samples=4)
    b, _ = image(s, "exact", samples=4)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert st["shadow_rays"] == 0


def test_indirect_light_follows_diffuse_visibility():
    """VPLs are diffuse reflection of the light: a light diffuse rays do not see leaves none,
    a light glossy rays do not see leaves the same ones."""
    room = [FLOOR, quad((0, 0, 3.0), 8.0, flip=True), quad((2.0, 0, 1.5), 3.0, normal_axis=0)]
    lights = [point((0.0, 0.0, 2.0), 10.0)]
    kw = dict(indirect=True, vpl_count=2000, max_bounces=1, samples=1)
    base, st0 = image(scene(room, lights, [0]), **kw)
    no_g, st1 = image(scene(room, lights, [NO_GLOSSY]), **kw)
    no_d, st2 = image(scene(room, lights, [NO_DIFFUSE]), **kw)
    assert st0["vpls"] == 2000 and st1["vpls"] == 2000
    np.testing.assert_allclose(no_g, base, rtol=1e-9)  # the floor is diffuse: same light
    assert "vpls" not in st2 or st2["vpls"] == 0
    assert no_d.max() == 0.0  # diffuse floor, diffuse-invisible light: nothing at all
