"""Blackbody temperature -> linear Rec.709 RGB of luminance 1 (Blender's light temperature colour).

Planck's law integrated against the CIE 1931 2-degree observer (Wyman, Sloan & Shirley 2013
multi-lobe Gaussian fit of the colour-matching functions), converted XYZ -> linear Rec.709
(Blender's default scene-linear space) and normalised to unit luminance, as Blender does, so the
temperature changes the colour of a light but not its brightness.
"""

from __future__ import annotations

import numpy as np

from ..core.conversion import LUMINANCE

_LAMBDA = np.arange(380.0, 781.0, 1.0)  # nm


def _g(x, mu, s1, s2):
    s = np.where(x < mu, s1, s2)
    return np.exp(-0.5 * ((x - mu) / s) ** 2)


def _cmf(lam):
    x = (
        1.056 * _g(lam, 599.8, 37.9, 31.0)
        + 0.362 * _g(lam, 442.0, 16.0, 26.7)
        - 0.065 * _g(lam, 501.1, 20.4, 26.2)
    )
    y = 0.821 * _g(lam, 568.8, 46.9, 40.5) + 0.286 * _g(lam, 530.9, 16.3, 31.1)
    z = 1.217 * _g(lam, 437.0, 11.8, 36.0) + 0.681 * _g(lam, 459.0, 26.0, 13.8)
    return np.stack([x, y, z], axis=-1)


_XYZ_TO_REC709 = np.array(
    [
        [3.2404542, -1.5371385, -0.4985314],
        [-0.9692660, 1.8760108, 0.0415560],
        [0.0556434, -0.2040259, 1.0572252],
    ]
)


def blackbody_rgb(temperature: float) -> np.ndarray:
    t = float(np.clip(temperature, 800.0, 20000.0))
    lam_m = _LAMBDA * 1e-9
    planck = 1.0 / (lam_m**5 * (np.exp(1.4387769e-2 / (lam_m * t)) - 1.0))
    xyz = (_cmf(_LAMBDA) * planck[:, None]).sum(axis=0)
    rgb = np.maximum(_XYZ_TO_REC709 @ xyz, 0.0)
    return rgb / float(LUMINANCE @ rgb)
