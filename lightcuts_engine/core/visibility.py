"""Per-light shadow and ray visibility, as Cycles renders them, by separate light sets.

Cycles' light properties (Blender's names): Cast Shadow (`Light.use_shadow`) off -> no shadow
rays for the light; the object's ray visibility `visible_diffuse` / `visible_glossy` off -> the
light's direct light skips the diffuse / glossy closures of the BSDF at every shading point
(Cycles' SHADER_EXCLUDE_DIFFUSE / _GLOSSY on the light sample). Transmission and volume
visibility do not concern this renderer (it has neither).

A light set carries one class (LightSet.shadow / diffuse / glossy), and the converted lights are
split by class into sets named `<kind>` (the ordinary class, as before) or `<kind>/<tags>`
(e.g. `omni/noshadow`, `oriented/nodiffuse`). Each set gets its own tree, so a cluster never mixes
shadowed and unshadowed lights or lights seen by different closures, and bounds and estimates
use the class's material (kd or ks zeroed) and skip shadow rays exactly where its lights do.

Indirect light (VPLs, vpl.py) is diffuse reflection of the light at the particle's first hit, so
a light that diffuse rays do not see emits no particles (Cycles: it lights no diffuse surface,
hence nothing bounces); glossy visibility does not change them. Particles of a light without
shadows are still traced with occlusion -- documented approximation (Cycles lights the backs of
occluders too, and their bounce light).
"""

from __future__ import annotations

import numpy as np

from .scene import NO_DIFFUSE, NO_GLOSSY, NO_SHADOW

_TAGS = ((NO_SHADOW, "noshadow"), (NO_DIFFUSE, "nodiffuse"), (NO_GLOSSY, "noglossy"))
ALL = NO_SHADOW | NO_DIFFUSE | NO_GLOSSY


def set_name(kind: str, code: int) -> str:
    tags = [t for bit, t in _TAGS if code & bit]
    return kind if not tags else f"{kind}/{','.join(tags)}"


def base_kind(name: str) -> str:
    return name.split("/", 1)[0]


def class_code(name: str) -> int:
    """The flag bits of a set name (0 for a plain kind)."""
    tags = name.split("/", 1)[1].split(",") if "/" in name else []
    return sum(bit for bit, t in _TAGS if t in tags)


def split_by_class(kind: str, lights) -> dict:
    """{set name: LightSet} for one kind's lights by the per-light `flags` they carry (None: all
    ordinary). Lights seen by neither diffuse nor glossy rays are dropped: they light nothing
    this renderer shades."""
    if lights is None or len(lights) == 0:
        return {}
    flags = lights.flags
    if flags is None or not np.any(flags):
        lights.flags = None
        return {kind: lights}
    flags = np.asarray(flags, np.int64) & ALL
    out = {}
    for code in np.unique(flags):
        code = int(code)
        if code & NO_DIFFUSE and code & NO_GLOSSY:
            continue
        sub = lights.subset(np.nonzero(flags == code)[0])
        sub.flags = None
        sub.shadow = not code & NO_SHADOW
        sub.diffuse = not code & NO_DIFFUSE
        sub.glossy = not code & NO_GLOSSY
        out[set_name(kind, code)] = sub
    return out
