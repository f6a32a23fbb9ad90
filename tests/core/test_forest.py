"""The forest (core/forest.py): trees built straight into its packed node tables.

Reference: each set's tree built on its own by build_tree (same seed) and concatenated with
shifted indices by this test -- what build_forest did before it packed the nodes.
"""

from __future__ import annotations

import numpy as np
import pytest

from lightcuts_engine.core import forest as forest_mod
from lightcuts_engine.core.forest import NODE_F, NODE_I, build_forest
from lightcuts_engine.core.lightset import SET_NAMES
from lightcuts_engine.core.lighttree import NODE_FIELDS, build_tree

from .test_lighttree import make_lights


def _sets():
    vpl = make_lights("oriented", 150, 3)
    return {
        "directional": make_lights("directional", 40, 2),
        "omni": make_lights("spot", 300, 1),
        "vpl": vpl,
        "oriented": make_lights("oriented", 90, 4),
        "empty": None,
    }


def test_forest_is_its_trees_concatenated_and_packed():
    sets = _sets()
    f = build_forest(sets, 6.0, seed=5)
    assert f.names == ("omni", "oriented", "directional", "vpl")
    node_off = light_off = 0
    for k, name in enumerate(f.names):
        ref = build_tree(
            sets[name], scene_diagonal=6.0, seed=5 * 7919 + SET_NAMES.index(name), method="fast"
        )
        tree = f.trees[name]
        for field in NODE_FIELDS:  # the forest's tree: the standalone tree, local indices
            assert np.array_equal(getattr(tree, field), getattr(ref, field)), (name, field)
        rows = slice(node_off, node_off + len(ref))
        for field in (
            "bmin",
            "bmax",
            "cone_axis",
            "cone_cos",
            "cos_outer_min",
            "intensity",
            "has_spot",
            "spread_lambert",
            "spread_tan",
            "spread_norm",
        ):
            assert np.array_equal(getattr(f, field)[rows], getattr(ref, field)), (name, field)
        assert np.array_equal(f.rep[rows], ref.rep + light_off)
        for side in ("left", "right"):
            local = getattr(ref, side)
            assert np.array_equal(
                getattr(f, side)[rows], np.where(local >= 0, local + node_off, -1)
            ), (name, side)
        assert (f.node_set[rows] == k).all() and f.roots[k] == ref.root + node_off
        assert f.light_offset[name] == light_off
        node_off += len(ref)
        light_off += len(sets[name])
    assert len(f) == node_off
    # one copy: the fields are views of the packed tables, which hold the same values
    for field, col in NODE_F.items():
        assert np.shares_memory(getattr(f, field), f.node_f), field
        assert np.array_equal(f.node_f[:, col], getattr(f, field)), field
    for field, col in NODE_I.items():
        assert np.array_equal(f.node_i[:, col], getattr(f, field).astype(np.int64)), field
    assert np.shares_memory(f.trees["omni"].bmin, f.node_f)  # the trees' arrays too


@pytest.mark.parametrize("path", ["numpy", "numba"])
def test_back_planes_of_oriented_nodes_lie_below_each_of_their_lights(path):
    """forest.plane: for every inner node of an oriented tree (VPLs, area and mesh lights),
    below unit_axis . x of every light under it, and within 16 eps |x|_1 of the lowest; -inf
    for the other kinds and for leaves. The compiled kernel and the NumPy loop give the same
    bits."""
    from lightcuts_engine.core import bounds, kernels

    if path == "numba" and kernels.tree_builder() is None:
        pytest.skip(f"numba kernels unavailable: {kernels.reason}")
    sets = _sets()
    f = build_forest(sets, 6.0, seed=5)
    planes = f.plane.copy()
    forest_mod._fill_back_planes(f, kernels=path)
    assert f.plane.tobytes() == planes.tobytes()  # the default path's, bit for bit
    tin, tout = f.intervals()
    checked = 0
    for k, name in enumerate(f.names):
        rows = np.nonzero(f.node_set == k)[0]
        oriented = f.light_sets[name].kind == "oriented"
        for nd in rows:
            if not oriented or f.left[nd] < 0:
                assert f.plane[nd] == -np.inf
                continue
            leaves = rows[(f.left[rows] < 0) & (tin[rows] >= tin[nd]) & (tin[rows] < tout[nd])]
            x = f.light_sets[name].position[f.rep[leaves] - f.light_offset[name]]
            unit, _ = bounds.unit_axes(f.cone_axis[nd][None])
            d = x.astype(np.longdouble) @ unit[0].astype(np.longdouble)
            assert f.plane[nd] < d.min()
            assert d.min() - f.plane[nd] <= 16 * bounds.EPS * np.abs(x).sum(axis=1).max()
            checked += 1
    assert checked == (150 - 1) + (90 - 1)


def test_no_lights_no_forest():
    assert build_forest({"omni": None}, 1.0) is None
    assert build_forest({}, 1.0) is None


def test_kernel_pack_reuses_the_node_tables():
    from lightcuts_engine.core import kernels

    mod = kernels.compiled()
    if mod is None:
        pytest.skip(f"numba kernels unavailable: {kernels.reason}")
    f = build_forest(_sets(), 6.0)
    node_f, node_i, light_f, light_set, set_f = mod.pack_forest(f)
    assert node_f is f.node_f and node_i is f.node_i
    unit, ok = mod.unit_axes(np.ascontiguousarray(f.cone_axis))
    assert np.array_equal(node_f[:, 16:19], unit) and np.array_equal(node_f[:, 19], ok)
    assert forest_mod.NODE_F_COLUMNS == node_f.shape[1] == 22


def test_pickled_forest_keeps_one_copy_of_the_nodes():
    """A Frame goes to Dask workers pickled: the forest must arrive equal, with its fields and
    its trees' fields still views of the packed tables, and be pickled about once, not twice."""
    import pickle

    f = build_forest(_sets(), 6.0, seed=2)
    blob = pickle.dumps(f)
    g = pickle.loads(blob)
    # default pickling (every view its own copy) of the same attributes: 2.05x measured
    plain = len(pickle.dumps(dict(f.__dict__)))
    assert len(blob) < 0.6 * plain, (len(blob), plain)
    for field in (*NODE_F, *NODE_I, "roots"):
        assert np.array_equal(getattr(g, field), getattr(f, field)), field
    for field in NODE_F:
        assert np.shares_memory(getattr(g, field), g.node_f), field
    assert g.names == f.names and g.light_offset == f.light_offset
    for name in f.names:
        for field in NODE_FIELDS:
            assert np.array_equal(getattr(g.trees[name], field), getattr(f.trees[name], field))
        assert g.trees[name].root == f.trees[name].root
    assert np.shares_memory(g.trees["omni"].bmin, g.node_f)
    assert np.shares_memory(g.trees["vpl"].cone_cos, g.node_f)
    assert not np.shares_memory(g.trees["vpl"].left, g.node_i)  # local indices: its own
    assert np.array_equal(g.intervals()[0], f.intervals()[0])
