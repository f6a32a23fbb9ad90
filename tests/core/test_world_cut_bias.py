"""The lightcut estimate of a constant world has no offset, only the representatives' draw
(issue #10.3: "the constant world through lightcuts is +1.0% image mean off where EXACT over the
same lights is 0.08% off").

Measured: on a floor under a constant world (2048 Fibonacci lights, eps 2%) seed 0 is +1.4% off
the exact sum over the same lights, but every floor pixel shares one cut structure and the same
representatives, so that error does not average out over the image; over 300 tree seeds with the
same lights the mean is +0.1% +- 0.1% and the spread 1.6% (a per-cluster 2% bound summed over
~100 clusters). So the "offset" is seed 0's draw, not a bias of the cut step. This test holds the
estimate unbiased over representative draws (a cut step that adds an offset fails it).
"""

import numpy as np

from lightcuts_engine.core import lightcuts as lc
from lightcuts_engine.core.conversion import direct_light_sets
from lightcuts_engine.core.forest import build_forest
from lightcuts_engine.core.raytracer import RayTracer
from lightcuts_engine.core.render import RenderSettings
from lightcuts_engine.core.scenes import mesh_scene, quad, top_camera
from lightcuts_engine.core.surface import camera_points


def test_constant_world_lightcut_is_unbiased_over_representative_draws():
    scene = mesh_scene(
        [quad((0, 0, 0), 20.0)],
        camera=top_camera(5.0, 0.6),
        resolution=(1, 1),
        world_color=np.ones(3),
        world_lighting=True,
    )
    tracer = RayTracer(scene.vertices, scene.triangles)
    points = camera_points(scene, tracer)
    lights = direct_light_sets(scene, RenderSettings(samples=1, seed=0, indirect=False))
    exact = 0.8  # albedo x radiance: the lights' quadrature of the cosine is exact here
    err = []
    for seed in range(96):
        forest = build_forest(lights, 30.0, seed)  # same lights, new representatives
        rgb, _, _, _ = lc.lightcuts_direct(points, forest, tracer, 0.02, 1000, 1)
        err.append(rgb[0, 0] / exact - 1.0)
    err = np.array(err)
    sem = err.std() / np.sqrt(len(err))
    # Each draw is off by up to ~eps (that is the algorithm); their mean is not.
    assert 0.003 < err.std() < 0.03, err.std()
    assert abs(err.mean()) < max(3.5 * sem, 0.002), (err.mean(), sem)
