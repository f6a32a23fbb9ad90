"""The light forest: every light set's tree in one set of flat node arrays.

The cut of a shading point starts from all roots and mixes nodes of every tree (one per light
kind, plus one for the VPLs of indirect light), so the cut machinery wants one node index space.
Node k of tree t becomes node offset[t] + k; a node's representative becomes an index into the
concatenated lights (set offset + local index). Only sets the scene has get a tree.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .lightset import INDIRECT_SETS, SET_NAMES, LightSet
from .lighttree import LightTree, build_tree
from .visibility import base_kind, class_code


@dataclass
class Forest:
    trees: dict  # set name -> LightTree
    light_sets: dict  # set name -> LightSet
    names: tuple  # set names in forest order; node_set indexes it
    node_set: np.ndarray  # (M,) index into names
    bmin: np.ndarray
    bmax: np.ndarray
    cone_axis: np.ndarray
    cone_cos: np.ndarray
    has_spot: np.ndarray
    cos_outer_min: np.ndarray
    intensity: np.ndarray  # (M, 3)
    spread_lambert: np.ndarray  # (M,) spread terms of oriented nodes (lighttree.py)
    spread_tan: np.ndarray
    spread_norm: np.ndarray
    rep: np.ndarray  # (M,) global light index
    left: np.ndarray  # (M,) global node index, -1 for leaves
    right: np.ndarray
    roots: np.ndarray  # (K,) one per tree
    light_offset: dict  # set name -> first global light index
    build_seconds: float

    def __len__(self):
        return len(self.rep)

    def intervals(self):
        """DFS intervals (tin, tout) of every node: u is an ancestor of v (or v itself) iff
        tin[u] <= tin[v] < tout[u]. Computed once, one vectorised step per tree level (children
        are created before their parents, so levels come from the roots down)."""
        if getattr(self, "_intervals", None) is None:
            m = len(self.rep)
            depth = np.full(m, -1, np.int64)
            level, d, levels = self.roots.copy(), 0, []
            while len(level):
                depth[level] = d
                levels.append(level)
                inner = level[self.left[level] >= 0]
                level = np.concatenate([self.left[inner], self.right[inner]])
                d += 1
            size = np.ones(m, np.int64)
            for level in reversed(levels):
                inner = level[self.left[level] >= 0]
                size[inner] = 1 + size[self.left[inner]] + size[self.right[inner]]
            tin = np.zeros(m, np.int64)
            offsets = np.concatenate([[0], np.cumsum(size[self.roots])[:-1]])
            tin[self.roots] = offsets
            for level in levels:
                inner = level[self.left[level] >= 0]
                tin[self.left[inner]] = tin[inner] + 1
                tin[self.right[inner]] = tin[inner] + 1 + size[self.left[inner]]
            self._intervals = (tin, tin + size)
        return self._intervals

    @property
    def indirect_ids(self):
        """Indices (into names) of the sets that carry indirect light."""
        return [k for k, n in enumerate(self.names) if n in INDIRECT_SETS]


def _or(value, default):
    return default if value is None else value


def build_forest(light_sets: dict, scene_diagonal: float, seed: int = 0,
                 method: str = "fast") -> Forest | None:
    """One tree per light set present (None when the scene has no light)."""
    t0 = time.perf_counter()
    trees, parts, names = {}, [], []
    node_off, light_off, light_offset = 0, 0, {}
    # Forest order: by kind (SET_NAMES), then visibility class (visibility.py).
    ordered = sorted((n for n in light_sets if base_kind(n) in SET_NAMES),
                     key=lambda n: (SET_NAMES.index(base_kind(n)), class_code(n)))
    for name in ordered:
        lights: LightSet | None = light_sets.get(name)
        if lights is None or len(lights) == 0:
            continue
        # Seed per set, so adding a sun does not reshuffle the point lights' representatives
        # (the ordinary class keeps the seed it always had).
        set_seed = seed * 7919 + SET_NAMES.index(base_kind(name)) + 4 * class_code(name)
        tree: LightTree = build_tree(lights, scene_diagonal=scene_diagonal, seed=set_seed,
                                     method=method)
        trees[name] = tree
        light_offset[name] = light_off

        def shift(a, off):
            return np.where(a >= 0, a + off, -1)

        parts.append(dict(
            node_set=np.full(len(tree), len(names), np.int8), bmin=tree.bmin, bmax=tree.bmax,
            cone_axis=tree.cone_axis, cone_cos=tree.cone_cos, has_spot=tree.has_spot,
            cos_outer_min=tree.cos_outer_min, intensity=tree.intensity,
            spread_lambert=_or(tree.spread_lambert, np.ones(len(tree), bool)),
            spread_tan=_or(tree.spread_tan, np.zeros(len(tree))),
            spread_norm=_or(tree.spread_norm, np.zeros(len(tree))),
            rep=tree.rep + light_off, left=shift(tree.left, node_off),
            right=shift(tree.right, node_off), root=tree.root + node_off))
        names.append(name)
        node_off += len(tree)
        light_off += len(lights)
    if not parts:
        return None
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "root"}
    return Forest(trees=trees, light_sets=light_sets, names=tuple(names),
                  roots=np.array([p["root"] for p in parts]),
                  light_offset=light_offset, build_seconds=time.perf_counter() - t0, **cat)
