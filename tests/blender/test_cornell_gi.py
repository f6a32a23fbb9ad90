"""The Cornell box (../shared/data/cornell_box) with full global illumination vs Cycles in the
same bpy, at the same bounce count (issue 10, item 1: the VPLs' flux must not depend on the order
of the lights; the box's emissive quad lists its front lights before its back lights)."""

import os

import pytest

from lightcuts_engine.scenes import CORNELL, compare, cornell_scene

from .test_light_parity import _run

pytestmark = pytest.mark.cycles

# Cycles samples per pixel at 32x32 (LC_CORNELL_SPP to measure the reference's own noise).
SPP = int(os.environ.get("LC_CORNELL_SPP", "2048"))


@pytest.mark.skipif(not CORNELL.exists(), reason="shared/data/cornell_box is not beside the repo")
@pytest.mark.parametrize("bounces", [1, 2, 3])
def test_cornell_box_global_illumination_matches_cycles(addon, tmp_path, bounces):
    """Full GI with the same bounce count as Cycles, 32x32. Tolerances: 2% image mean, 5% mean
    relative difference on 4x4 bins (see the README for the measured figures)."""
    scene = cornell_scene()
    ours, ref = _run(scene, tmp_path, samples=SPP, bounces=bounces)
    per_pixel, on_bins = compare(ours, ref, k=4)
    mean_ours, mean_ref = ours[..., :3].mean(), ref[..., :3].mean()
    print(
        f"cornell {bounces} bounce(s): image mean {mean_ours:.4f} vs Cycles {mean_ref:.4f} "
        f"({100 * (mean_ours / mean_ref - 1):+.1f}%), mean relative difference "
        f"{100 * per_pixel:.1f}% per pixel, {100 * on_bins:.1f}% on 4x4 bins"
    )
    assert mean_ref > 0.01 and (ref[..., :3].mean(axis=-1) > 0).mean() > 0.5  # the box is lit
    assert abs(mean_ours - mean_ref) <= 0.02 * mean_ref
    assert on_bins <= 0.05
