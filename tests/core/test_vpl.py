"""VPL tracing (no Blender): the particles' flux is shared between lights as their power says,
whatever the order of the lights and the number of deposits per particle (issue 10, item 1)."""
import numpy as np
import pytest

from lightcuts_engine.core import conversion, raytracer, vpl
from lightcuts_engine.core.conversion import LUMINANCE
from lightcuts_engine.core.render import RenderSettings

from .builders import mesh_scene, point
from .test_lightcuts import box


def _two_rooms(albedo=0.8):
    """Two identical closed rooms 4 m apart along x, one equal point light in each (listed room 0
    first): by symmetry each room holds exactly half of the indirect light."""
    rooms = [box((-2.0, 0, 0), 2.0), box((2.0, 0, 0), 2.0)]
    lights = [point((-2.0 + 0.1, 0.2, -0.3), 10.0), point((2.0 + 0.1, 0.2, -0.3), 10.0)]
    return mesh_scene(rooms, lights, albedo=albedo)


def _vpls(s, count, bounces, seed=0, clamp=0.0):
    tr = raytracer.RayTracer(s.vertices, s.triangles)
    sets = conversion.direct_light_sets(s, RenderSettings())
    return vpl.trace_vpls(s, sets, tr, count, bounces, clamp, seed)


@pytest.mark.parametrize("bounces", [1, 2, 3, 4])
def test_two_rooms_share_the_vpl_flux_equally(bounces):
    vp, st = _vpls(_two_rooms(), 20_000, bounces)
    assert len(vp) == 20_000 and st["vpls"] == 20_000
    flux = vp.intensity @ LUMINANCE
    share = flux[vp.position[:, 0] < 0].sum() / flux.sum()
    print(f"two rooms, {bounces} bounce(s): room 0 share {share:.4f}")
    assert share == pytest.approx(0.5, abs=0.01)
    # And the total is the furnace answer (rho + ... + rho^B of the power, RR noise aside).
    phi = 2 * 4 * np.pi * 10.0
    expected = sum(0.8 ** k for k in range(1, bounces + 1))
    assert (vp.intensity.mean(axis=1) * np.pi).sum() / phi == pytest.approx(expected, rel=0.02)


def test_vpls_are_exact_in_count_and_deterministic():
    s = _two_rooms()
    for count in (1, 7, 300, 4321):
        a, _ = _vpls(s, count, 3, seed=4)
        b, _ = _vpls(s, count, 3, seed=4)
        assert len(a) == count
        for f in ("position", "direction", "intensity"):
            assert getattr(a, f).tobytes() == getattr(b, f).tobytes()
    c, _ = _vpls(s, 4321, 3, seed=5)
    assert c.position.tobytes() != a.position.tobytes()
    assert np.isfinite(a.intensity).all() and (a.intensity >= 0).all()
