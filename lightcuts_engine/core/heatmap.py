"""Cut-size heatmap: values -> RGB through a perceptual colour map (viridis-like).

The map is a piecewise-linear interpolation of anchor colours sampled from matplotlib's viridis
(perceptually uniform, readable by colour-blind viewers). Anchors are display (sRGB) colours;
the pass is written scene-linear so that Blender's Standard view transform shows them as drawn.
"""

from __future__ import annotations

import numpy as np

_ANCHORS_SRGB = np.array(
    [
        [0.267, 0.005, 0.329],
        [0.283, 0.141, 0.458],
        [0.254, 0.265, 0.530],
        [0.207, 0.372, 0.553],
        [0.164, 0.471, 0.558],
        [0.128, 0.567, 0.551],
        [0.135, 0.659, 0.518],
        [0.267, 0.749, 0.441],
        [0.478, 0.821, 0.318],
        [0.741, 0.873, 0.150],
        [0.993, 0.906, 0.144],
    ]
)


def _srgb_to_linear(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def colormap(t):
    """t in [0, 1] (clipped) -> linear RGB, shape t.shape + (3,)."""
    t = np.clip(np.nan_to_num(np.asarray(t, np.float64)), 0.0, 1.0)
    x = t * (len(_ANCHORS_SRGB) - 1)
    i = np.minimum(x.astype(np.int64), len(_ANCHORS_SRGB) - 2)
    f = (x - i)[..., None]
    srgb = _ANCHORS_SRGB[i] * (1 - f) + _ANCHORS_SRGB[i + 1] * f
    return _srgb_to_linear(srgb)


def heatmap(values, scale="log", vmin=None, vmax=None):
    """Map cut sizes to colours. Returns (rgb, (vmin, vmax)): the range, written to the render
    stats, is what the ends of the colour map mean. log scale: log(value) between log(vmin) and
    log(vmax); values <= 0 (no cut: background) map to the low end."""
    v = np.asarray(values, np.float64)
    pos = v[v > 0]
    lo = float(vmin if vmin is not None else (pos.min() if len(pos) else 1.0))
    hi = float(vmax if vmax is not None else (pos.max() if len(pos) else 1.0))
    hi = max(hi, lo)
    if scale == "log":
        lo = max(lo, 1.0)
        hi = max(hi, lo)
        num = np.log(np.maximum(v, lo)) - np.log(lo)
        den = np.log(hi) - np.log(lo)
    else:
        num, den = v - lo, hi - lo
    t = num / den if den > 0 else np.zeros_like(v)
    return colormap(t), (lo, hi)
