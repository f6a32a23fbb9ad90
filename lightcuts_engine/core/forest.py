"""The light forest: every kind's light tree in one set of flat node arrays.

The cut of a shading point starts from all roots and mixes nodes of every kind, so the cut
machinery wants one node index space. Node k of tree t becomes node offset[t] + k; a node's
representative becomes an index into the concatenated lights (kind offset + local index).
Only kinds the scene has get a tree.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .lightset import KINDS, LightSet
from .lighttree import LightTree, build_tree


@dataclass
class Forest:
    trees: dict  # kind -> LightTree
    light_sets: dict  # kind -> LightSet
    kind: np.ndarray  # (M,) index into KINDS
    bmin: np.ndarray
    bmax: np.ndarray
    cone_axis: np.ndarray
    cone_cos: np.ndarray
    has_spot: np.ndarray
    cos_outer_min: np.ndarray
    intensity: np.ndarray  # (M, 3)
    rep: np.ndarray  # (M,) global light index
    left: np.ndarray  # (M,) global node index, -1 for leaves
    right: np.ndarray
    roots: np.ndarray  # (K,) one per tree
    light_offset: dict  # kind -> first global light index
    build_seconds: float

    def __len__(self):
        return len(self.rep)

    def local_light(self, global_idx, kind):
        return global_idx - self.light_offset[kind]


def build_forest(light_sets: dict, scene_diagonal: float, seed: int = 0,
                 method: str = "fast") -> Forest | None:
    """One tree per kind present (None when the scene has no light)."""
    t0 = time.perf_counter()
    trees, parts = {}, []
    node_off, light_off, light_offset = 0, 0, {}
    for kind in KINDS:
        lights: LightSet | None = light_sets.get(kind)
        if lights is None or len(lights) == 0:
            continue
        # Seed per kind, so adding a sun does not reshuffle the point lights' representatives.
        tree: LightTree = build_tree(lights, scene_diagonal=scene_diagonal,
                                     seed=seed * 7919 + KINDS.index(kind), method=method)
        trees[kind] = tree
        light_offset[kind] = light_off

        def shift(a, off):
            return np.where(a >= 0, a + off, -1)

        parts.append(dict(
            kind=np.full(len(tree), KINDS.index(kind), np.int8), bmin=tree.bmin, bmax=tree.bmax,
            cone_axis=tree.cone_axis, cone_cos=tree.cone_cos, has_spot=tree.has_spot,
            cos_outer_min=tree.cos_outer_min, intensity=tree.intensity,
            rep=tree.rep + light_off, left=shift(tree.left, node_off),
            right=shift(tree.right, node_off), root=tree.root + node_off))
        node_off += len(tree)
        light_off += len(lights)
    if not parts:
        return None
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "root"}
    return Forest(trees=trees, light_sets=light_sets, roots=np.array([p["root"] for p in parts]),
                  light_offset=light_offset, build_seconds=time.perf_counter() - t0, **cat)
