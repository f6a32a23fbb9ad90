"""The one shading model of the renderer: Lambertian diffuse + a normalised Phong lobe.

    f(wo, wi) * cos = kd / pi * cos_n  +  ks * (e + 2) / (2 pi) * max(0, r . wi)^e * cos_n

with cos_n = max(0, n . wi) and r = reflect(wo, n), the mirror direction of the view direction.

Why Phong and not GGX: a lightcut needs an upper bound of this term over a *box of light
directions*. Both factors are powers of a cosine to a fixed axis (n, and r), and the largest cosine
between a fixed axis and any direction of a box has a closed form (the rotated-box bound, see
bounds.py), so the whole term has a cheap conservative bound. GGX has no such closed form.

Principled BSDF maps onto it in export/materials.py:
    kd = base_color * (1 - metallic) * (1 - F0_dielectric)   (energy left after specular)
    ks = mix(F0_dielectric, base_color, metallic)
    e  = phong_exponent(roughness)
"""

from __future__ import annotations

import numpy as np

# A Phong exponent beyond this is a mirror for every light we can represent; capping it keeps
# max(0, c)^e and its bound finite and the lobe normalisation (e + 2) / (2 pi) below ~1.6e3.
MAX_EXPONENT = 1.0e4


def phong_exponent(roughness):
    """Blender roughness -> Phong exponent.

    Walter et al. 2007: a Beckmann/GGX lobe of width alpha = roughness^2 resembles a Blinn lobe of
    exponent 2/alpha^2 - 2; a Phong lobe (mirror-direction based) is about 4x wider in angle terms,
    hence the / 4. roughness 1 gives e = 0 (a cosine lobe, like diffuse).
    """
    alpha = np.maximum(np.asarray(roughness, np.float64) ** 2, 1e-4)
    return np.clip((2.0 / alpha**2 - 2.0) / 4.0, 0.0, MAX_EXPONENT)


def reflect(wo, n):
    """Mirror of wo about n (both unit, pointing away from the surface)."""
    return 2.0 * np.sum(wo * n, axis=-1, keepdims=True) * n - wo


def bsdf_cos(kd, ks, exponent, n, refl, wi):
    """f(wo, wi) * max(0, n . wi) for arrays of shading points (rows) and light directions.

    kd, ks: (k, 3); exponent: (k,); n, refl (mirror direction), wi: (k, 3) unit vectors;
    leading dimensions broadcast.
    """
    cos_n = np.maximum(np.einsum("...k,...k->...", n, wi), 0.0)
    cos_r = np.maximum(np.einsum("...k,...k->...", refl, wi), 0.0)
    lobe = (exponent + 2.0) / (2.0 * np.pi) * cos_r**exponent
    return (kd / np.pi + ks * lobe[..., None]) * cos_n[..., None]
