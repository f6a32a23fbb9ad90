"""The light forest: every light set's tree in one set of flat node arrays.

The cut of a shading point starts from all roots and mixes nodes of every tree (one per light
kind, plus one for the VPLs of indirect light), so the cut machinery wants one node index space.
Node k of tree t becomes node offset[t] + k; a node's representative becomes an index into the
concatenated lights (set offset + local index). Only sets the scene has get a tree.

Memory: the trees are built straight into the forest's node arrays, which are two packed tables
in the compiled cut kernels' layout (cutkernels.py: `node_f` float64 and `node_i` int64, one row
per node, columns below); the Forest's per-field arrays (bmin, rep, ...) and the trees' arrays
are views into them. So a node is stored once, not three times (tree, concatenated forest,
kernel pack: ~1.1 GB at 1M lights before, ~0.45 GB now). The first tree's node and light offsets
are 0, so even its rep/left/right are views; later trees keep their own local-index copies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import kernels as _kernels
from .bounds import back_planes, child_shares, unit_axes
from .lightset import INDIRECT_SETS, SET_NAMES, LightSet
from .lighttree import LightTree, build_tree
from .visibility import base_kind, class_code

# Columns of node_f / node_i: cutkernels.py's layout (its "Column layout" comment). Columns 16-19
# of node_f (the cone axis divided by its norm, and norm > 0) are cutkernels.pack_forest's;
# column 20 is the child share (child_shares) and 21 the back plane of an oriented node's lights
# (bounds.back_planes; -inf for the other nodes), both filled once the trees are built.
NODE_F_COLUMNS = 22
CHILD_SHARE = 20
PLANE = 21
NODE_F = {
    "bmin": slice(0, 3),
    "bmax": slice(3, 6),
    "cone_axis": slice(6, 9),
    "cone_cos": 9,
    "cos_outer_min": 10,
    "intensity": slice(11, 14),
    "spread_tan": 14,
    "spread_norm": 15,
}
NODE_I = {"node_set": 0, "has_spot": 1, "spread_lambert": 2, "rep": 3, "left": 4, "right": 5}
# build_tree's output names for the node_f fields
_TREE_NAME = {"cone_axis": "axis"}
# The Forest fields that are views of node_f / node_i.
_VIEWS = (*NODE_F, "child_share", "plane", "rep", "left", "right")


def _views(node_f, node_i):
    out = {k: node_f[:, c] for k, c in NODE_F.items()}
    out["child_share"] = node_f[:, CHILD_SHARE]
    out["plane"] = node_f[:, PLANE]
    out.update({k: node_i[:, NODE_I[k]] for k in ("rep", "left", "right")})
    return out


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
    child_share: np.ndarray  # (M,) child_shares: a bound of a node's intensity over its parent's
    plane: np.ndarray  # (M,) oriented nodes: their lights' back plane along the axis (-inf: none)
    rep: np.ndarray  # (M,) global light index
    left: np.ndarray  # (M,) global node index, -1 for leaves
    right: np.ndarray
    roots: np.ndarray  # (K,) one per tree
    light_offset: dict  # set name -> first global light index
    build_seconds: float
    node_f: np.ndarray | None = None  # (M, NODE_F_COLUMNS) float64: the fields above, packed
    node_i: np.ndarray | None = None  # (M, 6) int64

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

    def __getstate__(self):
        """Pickled (a Frame shipped to Dask workers) as the packed tables plus what is not a
        view of them: pickle would otherwise write every view as its own copy (~2x the bytes)
        and the copies would no longer share the tables after loading."""
        state = dict(self.__dict__)
        for f in _VIEWS:
            state.pop(f)
        trees, off = {}, 0
        for name in self.names:
            tree = self.trees[name]
            rows = slice(off, off + len(tree))
            d = dict(tree.__dict__)
            shared = [
                f
                for f in _VIEWS + ("has_spot", "spread_lambert")
                if f in d and np.shares_memory(d[f], getattr(self, f)[rows])  # (no child_share)
            ]
            for f in shared:
                d[f] = None
            trees[name] = (d, shared, off)
            off += len(tree)
        state["trees"] = trees
        return state

    def __setstate__(self, state):
        trees = state.pop("trees")
        self.__dict__.update(state)
        self.__dict__.update(_views(self.node_f, self.node_i))
        self.trees = {}
        for name, (d, shared, off) in trees.items():
            tree = LightTree.__new__(LightTree)
            tree.__dict__.update(d)
            rows = slice(off, off + (len(d["light"])))
            for f in shared:
                setattr(tree, f, getattr(self, f)[rows])
            self.trees[name] = tree

    @property
    def indirect_ids(self):
        """Indices (into names) of the sets that carry indirect light."""
        return [k for k, n in enumerate(self.names) if n in INDIRECT_SETS]


def build_forest(
    light_sets: dict, scene_diagonal: float, seed: int = 0, method: str = "fast"
) -> Forest | None:
    """One tree per light set present (None when the scene has no light)."""
    t0 = time.perf_counter()
    # Forest order: by kind (SET_NAMES), then visibility class (visibility.py).
    ordered = [
        n
        for n in sorted(
            (n for n in light_sets if base_kind(n) in SET_NAMES),
            key=lambda n: (SET_NAMES.index(base_kind(n)), class_code(n)),
        )
        if light_sets.get(n) is not None and len(light_sets[n])
    ]
    if not ordered:
        return None
    m = sum(2 * len(light_sets[n]) - 1 for n in ordered)
    node_f = np.empty((m, NODE_F_COLUMNS))
    node_i = np.empty((m, len(NODE_I)), np.int64)
    fields = _views(node_f, node_i)
    fields.update(
        node_set=np.empty(m, np.int8), has_spot=np.empty(m, bool), spread_lambert=np.empty(m, bool)
    )
    trees, roots, light_offset = {}, [], {}
    node_off = light_off = 0
    for k, name in enumerate(ordered):
        lights: LightSet = light_sets[name]
        size = 2 * len(lights) - 1
        rows = slice(node_off, node_off + size)
        out = {
            _TREE_NAME.get(f, f): fields[f][rows]
            for f in (*NODE_F, "has_spot", "spread_lambert", "rep", "left", "right")
        }
        # Seed per set, so adding a sun does not reshuffle the point lights' representatives
        # (the ordinary class keeps the seed it always had).
        set_seed = seed * 7919 + SET_NAMES.index(base_kind(name)) + 4 * class_code(name)
        tree: LightTree = build_tree(
            lights, scene_diagonal=scene_diagonal, seed=set_seed, method=method, out=out
        )
        if node_off or light_off:  # the tree keeps local indices, the forest global ones
            tree.rep, tree.left, tree.right = tree.rep.copy(), tree.left.copy(), tree.right.copy()
            out["rep"] += light_off
            for side in (out["left"], out["right"]):
                side[side >= 0] += node_off
        fields["node_set"][rows] = k
        trees[name] = tree
        light_offset[name] = light_off
        roots.append(tree.root + node_off)
        node_off += size
        light_off += len(lights)
    for f in ("node_set", "has_spot", "spread_lambert"):
        node_i[:, NODE_I[f]] = fields[f]
    fields["child_share"][:] = child_shares(fields["intensity"], fields["left"], fields["right"])
    forest = Forest(
        trees=trees,
        light_sets=light_sets,
        names=tuple(ordered),
        roots=np.array(roots),
        light_offset=light_offset,
        build_seconds=0.0,
        node_f=node_f,
        node_i=node_i,
        **fields,
    )
    _fill_back_planes(forest)
    forest.build_seconds = time.perf_counter() - t0
    return forest


def _fill_back_planes(forest, kernels=None):
    """forest.plane: each inner oriented node's back plane along its cone axis (bounds.
    back_planes), -inf elsewhere. Why: an emitter's bound needs to know where its lights are
    along its axis, which a box says only loosely (a tilted flat emitter's box is thick); with
    it, a shading point behind every light of a cluster gets a bound of 0 instead of a
    refinement down to the leaves (bounds.oriented_bound, cutkernels._bounds). Exact per
    node, over its lights in depth-first order: O(N x depth) products (~0.03 s at 100k VPLs
    compiled). kernels: as build_tree's ("numba" or "numpy"; None: the default path)."""
    forest.plane[:] = -np.inf
    oriented = [k for k, n in enumerate(forest.names) if forest.light_sets[n].kind == "oriented"]
    if not oriented:
        return
    choice = kernels or _kernels.KERNELS
    compiled = _kernels.tree_builder() if choice == "numba" else None
    tin, tout = forest.intervals()
    for k in oriented:
        name = forest.names[k]
        rows = np.nonzero(forest.node_set == k)[0]
        leaf = forest.left[rows] < 0
        leaves, inner = rows[leaf], rows[~leaf]
        unit, ok = unit_axes(forest.cone_axis[inner])
        inner, unit = inner[ok], np.ascontiguousarray(unit[ok])
        if not len(inner):
            continue
        order = leaves[np.argsort(tin[leaves], kind="stable")]
        pos = forest.light_sets[name].position[forest.rep[order] - forest.light_offset[name]]
        lt = tin[order]
        first, last = np.searchsorted(lt, tin[inner]), np.searchsorted(lt, tout[inner])
        if compiled is not None:
            planes = np.empty(len(inner))
            compiled.back_planes(unit, np.ascontiguousarray(pos), first, last, planes)
        else:
            planes = back_planes(unit, pos, first, last)
        forest.plane[inner] = planes
