"""Light trees: the binary cluster hierarchy a lightcut is cut from (Walter et al. 2005, sec. 4.1).

One tree per light kind (lightset.KINDS). Every node is a cluster of lights; a node stores what the
cut needs to bound and estimate the cluster:

- `bmin, bmax`: box of the light positions (for "directional" lights: box of their direction
  vectors, which is what the directional bound uses);
- `cone_axis, cone_cos`: a cone bounding the lights' `direction` vectors (oriented: emitter normals,
  omni: spot axes, directional: travel directions). cone_cos = -1 means the whole sphere: that is
  what a node gets as soon as one light under it has no direction (an omni light without spot,
  cos_outer == NO_CONE, whatever its direction vector), so for such nodes the cone is simply
  irrelevant;
- `has_spot`: True iff every light under the node is a spot (cos_outer > NO_CONE), and
  `cos_outer_min` the widest spot cone under it, so a spot bound can use both cones;
- `intensity`: summed RGB; `rep`: the representative light (index into the LightSet);
- `spread_lambert, spread_tan, spread_norm` (oriented lights with a spread, spread.py): whether
  any light under the node has no spread, and the largest tan(half-angle) and normalisation of
  those that have one -- what bounds.oriented_bound needs to bound the spread attenuation.

Layout: nodes 0..N-1 are the leaves, node k being light k; internal nodes N..2N-2 follow in
creation order, so a child's id is always smaller than its parent's and the root is 2N-2.

Scalar intensity. The build metric and the representative choice both need a scalar cluster
intensity: we use the plain sum of the RGB channels (not luminance). It is colour-neutral, it is
non-zero whenever any channel is, and it is exactly additive over clusters.

Representatives. A merge takes one child's representative, the left one with probability
I_left / (I_left + I_right), drawn from numpy.random.default_rng(seed): the same lights and seed
give bit-identical arrays. Two zero-intensity children (0/0) always give the left child's.

Build metric (Walter 2005): I_C (alpha_C^2 + c^2 (1 - cos beta_C)^2), alpha_C the diagonal of the
merged box, beta_C the half-angle of the merged cone, c the scene diagonal for oriented lights and 0
for the other kinds. Two builders:

- method="greedy": the exact greedy agglomerative clustering (always merge the globally cheapest
  pair; ties: lowest slot), O(N^2) time, O(N) memory: the quality oracle, for N up to ~20k.
  Exact ties are not balanced here: all-coincident lights give a caterpillar of depth N - 1.
- method="fast": locally-ordered agglomerative clustering in the style of PLOC (Meister & Bittner
  2018), itself the windowed form of Walter et al. 2008's locally-ordered clustering. The lights
  are sorted once along a Morton curve (of their positions; directional: of their directions;
  oriented: a 6-D key of position and normal); each round every cluster finds its cheapest
  partner among its `window` neighbours on each side in that order, all mutual best pairs merge
  at once and the merged cluster takes the lower one's place (no re-sort). The pair
  order used (metric, then offset distance, then a parity rule, then position) is a strict total
  order, so its minimum pair is always mutual and each round merges at least one pair; the parity
  rule makes exact ties (coincident or zero-intensity lights) pair up as (0,1), (2,3), ... instead
  of forming a chain. If a round still merges fewer than 1/64 of the clusters (a chain of
  ever-growing gaps), the leftover clusters are also merged with their Morton-order neighbour, so
  the number of rounds stays O(log N).

N = 0 raises ValueError: callers build only kinds that have lights (conversion.direct_light_sets).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels as _kernels
from .conversion import tangent_frame
from .lightset import NO_CONE, LightSet
from .spread import leaf_terms

METHODS = ("fast", "greedy")
DEFAULT_WINDOW = 8
# A fast-builder round that merges fewer than this fraction of the clusters gets forced merges.
MIN_MERGE_FRACTION = 1.0 / 64.0
# Padding (radians) on every merged cone, so rounding can never leave a direction outside it.
CONE_PAD = 1e-12
# Fewer lights than this build with the NumPy loops by default (a few ms; no numba import).
COMPILED_MIN_LIGHTS = 4096


# The per-node arrays of a LightTree (what two trees must share to be the same tree).
NODE_FIELDS = (
    "bmin",
    "bmax",
    "cone_axis",
    "cone_cos",
    "has_spot",
    "cos_outer_min",
    "intensity",
    "rep",
    "left",
    "right",
    "light",
    "spread_lambert",
    "spread_tan",
    "spread_norm",
)


@dataclass
class LightTree:
    kind: str
    bmin: np.ndarray  # (M, 3) box of positions (directional: of direction vectors)
    bmax: np.ndarray  # (M, 3)
    cone_axis: np.ndarray  # (M, 3) unit axis of the cone bounding `direction`
    cone_cos: np.ndarray  # (M,) cosine of its half-angle; -1: whole sphere
    has_spot: np.ndarray  # (M,) bool: every light under the node is a spot
    cos_outer_min: np.ndarray  # (M,) min cos_outer under the node (NO_CONE if any non-spot)
    intensity: np.ndarray  # (M, 3) summed RGB
    rep: np.ndarray  # (M,) int64 representative light index
    left: np.ndarray  # (M,) int64 child node, -1 for leaves
    right: np.ndarray  # (M,) int64
    light: np.ndarray  # (M,) int64 light index of a leaf, -1 for internal nodes
    root: int
    build_seconds: float = 0.0
    method: str = "fast"
    scene_diagonal: float = 1.0  # the c of the metric for oriented trees (unused otherwise)
    seed: int = 0
    build_info: dict = field(default_factory=dict)  # builder figures (fast: rounds, forced_rounds)
    # Spread terms (see the module doc); None: no light has a spread (build_tree always sets them).
    spread_lambert: np.ndarray | None = None  # (M,) bool: some light under it has no spread
    spread_tan: np.ndarray | None = None  # (M,) max tan(spread / 2) of its spread lights (0: none)
    spread_norm: np.ndarray | None = None  # (M,) max normalisation of its spread lights (0: none)

    def __len__(self):
        return len(self.rep)

    @property
    def n_lights(self) -> int:
        return (len(self.rep) + 1) // 2

    @property
    def is_leaf(self) -> np.ndarray:
        return self.left < 0

    def depth(self) -> np.ndarray:
        """(M,) depth of every node, the root's being 0 (one vectorised step per tree level)."""
        depth = np.zeros(len(self.rep), np.int64)
        level, d = np.array([self.root]), 0
        while len(level):
            depth[level] = d
            level = level[self.left[level] >= 0]
            level = np.concatenate([self.left[level], self.right[level]])
            d += 1
        return depth

    def metric(self) -> np.ndarray:
        """(M,) the build metric of every node (0 for leaves of a point or a single direction)."""
        c = self.scene_diagonal if self.kind == "oriented" else 0.0
        ext = self.bmax - self.bmin
        s = np.sum(ext * ext, axis=1)
        if c > 0.0:
            s = s + c * c * (1.0 - self.cone_cos) ** 2
        return self.intensity.sum(axis=1) * s

    def cost(self) -> float:
        """Sum of the metric over internal nodes: the quality figure greedy and fast compare on."""
        return float(self.metric()[self.left >= 0].sum())


def tree_stats(tree: LightTree) -> dict:
    depth = tree.depth()
    leaf = tree.left < 0
    return {
        "kind": tree.kind,
        "method": tree.method,
        "nodes": int(len(tree)),
        "leaves": int(leaf.sum()),
        "depth_max": int(depth.max()),
        "depth_mean": float(depth[leaf].mean()),
        "build_seconds": float(tree.build_seconds),
        "cost": tree.cost(),
    }


def dump_tree(tree: LightTree, max_depth: int | None = None) -> str:
    """The tree printed as in Figure 2 of "Lightcuts in PBRT": one `Cluster (r, g, b)` or
    `Leaf (r, g, b)` line per node, one decimal, `| ` per level, left child first. A cluster at
    depth max_depth is printed without its children."""
    lines = []
    stack = [(tree.root, 0)]
    while stack:
        node, d = stack.pop()
        r, g, b = tree.intensity[node]
        leaf = tree.left[node] < 0
        lines.append(f"{'| ' * d}{'Leaf' if leaf else 'Cluster'} ({r:.1f}, {g:.1f}, {b:.1f})")
        if not leaf and (max_depth is None or d < max_depth):
            stack.append((int(tree.right[node]), d + 1))
            stack.append((int(tree.left[node]), d + 1))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- geometry
def _angle(a, b):
    """Angle between unit vectors stored as (3, ...) arrays, accurate near 0 and pi."""
    cr = np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    return np.arctan2(np.sqrt(np.sum(cr * cr, axis=0)), np.sum(a * b, axis=0))


def _merged_cos(cone_a, cone_b):
    """Cosine of the metric's beta for merging two clusters, from their cone terms
    ((CONE_ROWS, ...) arrays, see _cone_terms): beta = min(pi, max(th_a, th_b, h + d / 2)),
    h = (th_a + th_b) / 2, d the angle between the axes. Only +, -, *, sqrt, min and max --
    operations every IEEE machine and the compiled builder (treekernels.py) round alike, where
    NumPy's arccos does not (SIMD vs libm differ in the last bit) -- so both builders pick the
    same pairs: cos(d / 2) = sqrt((1 + dot) / 2), then the angle-sum formulas."""
    dot = np.clip(cone_a[0] * cone_b[0] + cone_a[1] * cone_b[1] + cone_a[2] * cone_b[2], -1.0, 1.0)
    cd = np.sqrt((1.0 + dot) * 0.5)
    sd = np.sqrt((1.0 - dot) * 0.5)
    ch = cone_a[3] * cone_b[3] - cone_a[4] * cone_b[4]  # cos h (h in [0, pi])
    sh = cone_a[4] * cone_b[3] + cone_a[3] * cone_b[4]  # sin h
    ct = ch * cd - sh * sd  # cos(h + d / 2)
    st = sh * cd + ch * sd  # its sine: < 0 past pi (h + d / 2 <= 3 pi / 2)
    ct = np.where(st < 0.0, -1.0, ct)
    return np.minimum(ct, np.minimum(cone_a[5], cone_b[5]))


def _cone_union(ax_a, th_a, ax_b, th_b):
    """Bounding cone of two cones (as pbrt-v4's DirectionCone Union), arrays (3, n) and (n,).
    The core's one cone union (bounds.py has none; the compiled kernels only read the cones).

    The new axis w is a's axis rotated towards b's by th_o - th_a; the half-angle is then
    recomputed as max(angle(w, a) + th_a, angle(w, b) + th_b), which bounds both cones by the
    triangle inequality whatever rounding did to w (also for near-(anti)parallel axes)."""
    dot = np.sum(ax_a * ax_b, axis=0)
    th_d = _angle(ax_a, ax_b)
    a_holds = th_d + th_b <= th_a
    b_holds = ~a_holds & (th_d + th_a <= th_b)
    th_o = (th_a + th_d + th_b) * 0.5
    u = ax_b - dot * ax_a  # direction from a towards b, in their plane
    un = np.sqrt(np.sum(u * u, axis=0))
    planar = un > 1e-9
    u = u / np.where(planar, un, 1.0)
    # (anti)parallel axes have no such plane: any direction perpendicular to a will do
    flat = np.nonzero(~planar)[0]
    if len(flat):
        u[:, flat] = tangent_frame(ax_a[:, flat].T)[0].T
    th_r = th_o - th_a
    w = np.cos(th_r) * ax_a + np.sin(th_r) * u
    wn = np.sqrt(np.sum(w * w, axis=0))
    full = (th_o >= np.pi) | (wn < 0.5)
    w = w / np.where(full, 1.0, wn)
    th_w = np.maximum(_angle(w, ax_a) + th_a, _angle(w, ax_b) + th_b)
    th_w = np.minimum(th_w + CONE_PAD, np.pi)
    th = np.where(a_holds, th_a, np.where(b_holds, th_b, np.where(full, np.pi, th_w)))
    ax = np.where(a_holds | full, ax_a, np.where(b_holds, ax_b, w))
    return ax, th


def _pair_metric(lo_a, hi_a, w_a, lo_b, hi_b, w_b, c2, cone_a=None, cone_b=None):
    """Metric of merging clusters a and b; (3, ...) box arrays and (CONE_ROWS, ...) cone terms,
    broadcasting. treekernels._metric is this, operation for operation."""
    s = None
    for d in range(3):  # one axis at a time: small temporaries
        e = np.maximum(hi_a[d], hi_b[d])
        e -= np.minimum(lo_a[d], lo_b[d])
        e *= e
        if s is None:
            s = e
        else:
            s += e
    if c2 > 0.0:
        # A cluster of point lights only (omni trees with spots; row 6 = 1): two such clusters
        # merge without a cone term, a point light with a spot costs the whole sphere (it
        # spreads the spot's power in every direction of the estimate).
        free_a, free_b = cone_a[6] > 0.5, cone_b[6] > 0.5
        t = 1.0 - _merged_cos(cone_a, cone_b)
        t = np.where(free_a & free_b, 0.0, np.where(free_a | free_b, 2.0, t))
        s += c2 * t * t
    return (w_a + w_b) * s


# ---------------------------------------------------------------------------------- morton
def _spread3(x):
    """Insert two zero bits between the low 21 bits of uint64 x."""
    x = x & np.uint64(0x1FFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


def _quantise(p, bits):
    """(N, D) points -> (N, D) uint64 grid coordinates on 2^bits cells, one scale for all axes."""
    lo = p.min(axis=0)
    ext = float((p.max(axis=0) - lo).max())
    scale = (2**bits - 1) / ext if ext > 0.0 else 0.0
    return np.clip((p - lo) * scale, 0, 2**bits - 1).astype(np.uint64)


def _morton_order(points, normals=None):
    """Light order along a Morton curve: 3-D on points (21 bits a coordinate), or 6-D on points
    and normals (10 bits each; positions scaled to a unit extent and normals left in [-1, 1], as
    the metric weighs a cone by the scene diagonal). Stable: coincident lights keep index order.
    treekernels.morton_key computes the same codes in one compiled loop."""
    if normals is None:
        src, bits = points, 21
    else:
        ext = float((points.max(axis=0) - points.min(axis=0)).max())
        src, bits = np.concatenate([points / (ext if ext > 0 else 1.0), normals], axis=1), 10
    q = _quantise(src, bits)
    if normals is None:
        code = (
            _spread3(q[:, 0])
            | (_spread3(q[:, 1]) << np.uint64(1))
            | (_spread3(q[:, 2]) << np.uint64(2))
        )
    else:
        code = np.zeros(len(points), np.uint64)
        for bit in range(10):
            for d in range(6):
                code |= ((q[:, d] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(6 * bit + d)
    return np.argsort(code, kind="stable")


# ---------------------------------------------------------------------------------- builders
# The output fields build_tree can write into caller-owned arrays (forest.py's packed layout).
OUT_FIELDS = (
    "bmin",
    "bmax",
    "axis",
    "intensity",
    "cone_cos",
    "cos_outer_min",
    "spread_tan",
    "spread_norm",
    "rep",
    "left",
    "right",
    "has_spot",
    "spread_lambert",
)


class _Nodes:
    """The output arrays, filled leaf-first, then merge by merge. `out`: arrays (views) of
    2N - 1 rows for some of OUT_FIELDS to fill instead of allocating them."""

    def __init__(self, lights: LightSet, points, axis, theta, rng, out=None):
        n = len(lights)
        m = 2 * n - 1
        out = out or {}
        self.rng = rng

        def array(name, shape, dtype=np.float64):
            a = out.get(name)
            if a is None:
                return np.empty(shape, dtype)
            if a.shape != shape or a.dtype != dtype:
                raise ValueError(f"build_tree: out[{name!r}] must be {dtype.__name__} {shape}")
            return a

        self.out_cone_cos = out.get("cone_cos")
        self.bmin = array("bmin", (m, 3))
        self.bmax = array("bmax", (m, 3))
        self.bmin[:n] = points
        self.bmax[:n] = points
        self.axis = array("axis", (m, 3))
        for d in range(3):
            self.axis[:n, d] = axis[d]
        self.theta = np.empty(m)
        self.theta[:n] = theta
        self.intensity = array("intensity", (m, 3))
        self.intensity[:n] = lights.intensity
        self.spread_lambert = array("spread_lambert", (m,), np.bool_)
        self.spread_tan = array("spread_tan", (m,))
        self.spread_norm = array("spread_norm", (m,))
        if lights.spread_tan is not None:
            (self.spread_lambert[:n], self.spread_tan[:n], self.spread_norm[:n]) = leaf_terms(
                lights.spread_tan, lights.spread_norm
            )
        else:
            self.spread_lambert[:n], self.spread_tan[:n], self.spread_norm[:n] = True, 0.0, 0.0
        inten = self.intensity[:n]
        self.weight = np.empty(m)
        self.weight[:n] = inten[:, 0] + inten[:, 1] + inten[:, 2]  # (a 3-long axis-1 sum: slow)
        cos_outer = np.asarray(lights.cos_outer, np.float64)
        self.has_spot = array("has_spot", (m,), np.bool_)
        self.has_spot[:n] = cos_outer > NO_CONE
        self.any_spot = np.empty(m, bool)
        self.any_spot[:n] = self.has_spot[:n]
        self.cos_outer_min = array("cos_outer_min", (m,))
        self.cos_outer_min[:n] = cos_outer
        self.rep = array("rep", (m,), np.int64)
        self.rep[:n] = np.arange(n)
        self.left = array("left", (m,), np.int64)
        self.right = array("right", (m,), np.int64)
        self.left[:n] = -1
        self.right[:n] = -1
        self.light = np.empty(m, np.int64)
        self.light[:n] = np.arange(n)
        self.light[n:] = -1
        self.next = n

    def merge(self, left, right, bmin=None, bmax=None, wl=None, wr=None):
        """Create nodes merging nodes left[k] and right[k]; returns their ids. The merged boxes
        ((3, k) arrays) and the children's weights may be passed in when the caller has them."""
        k = len(left)
        new = np.arange(self.next, self.next + k)
        self.next += k
        self.left[new] = left
        self.right[new] = right
        if bmin is None:
            bmin = np.minimum(self.bmin[left], self.bmin[right]).T
            bmax = np.maximum(self.bmax[left], self.bmax[right]).T
        self.bmin[new] = bmin.T
        self.bmax[new] = bmax.T
        self.intensity[new] = self.intensity[left] + self.intensity[right]
        self.spread_lambert[new] = self.spread_lambert[left] | self.spread_lambert[right]
        self.spread_tan[new] = np.maximum(self.spread_tan[left], self.spread_tan[right])
        self.spread_norm[new] = np.maximum(self.spread_norm[left], self.spread_norm[right])
        if wl is None:
            wl, wr = self.weight[left], self.weight[right]
        tot = wl + wr
        self.weight[new] = tot
        u = self.rng.random(k)
        pick_left = np.where(tot > 0.0, u * tot < wl, True)
        self.rep[new] = np.where(pick_left, self.rep[left], self.rep[right])
        self.has_spot[new] = self.has_spot[left] & self.has_spot[right]
        self.any_spot[new] = self.any_spot[left] | self.any_spot[right]
        self.cos_outer_min[new] = np.minimum(self.cos_outer_min[left], self.cos_outer_min[right])
        # A child with the whole sphere makes the union the whole sphere: only the rest need work.
        th_l, th_r = self.theta[left], self.theta[right]
        bounded = np.nonzero((th_l < np.pi) & (th_r < np.pi))[0]
        self.theta[new] = np.pi
        self.axis[new] = self.axis[left]
        if len(bounded):
            self.cone_union(new[bounded])
        return new

    def cone_union(self, new):
        """Cones of the merged nodes `new` from their children's (both bounded)."""
        lb, rb = self.left[new], self.right[new]
        ax, th = _cone_union(self.axis[lb].T, self.theta[lb], self.axis[rb].T, self.theta[rb])
        self.axis[new] = ax.T
        self.theta[new] = th


def _leaf_cones(lights: LightSet):
    """Unit axes (3, N) and half-angles (N,) of the leaves. No direction (a zero vector, or an
    omni light without spot, whatever its direction vector says) -> whole sphere."""
    d = np.asarray(lights.direction, np.float64)
    d0, d1, d2 = d[:, 0], d[:, 1], d[:, 2]  # column by column: (N, 3) row reductions are slow
    n = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    ok = n > 0.0
    if lights.kind == "omni":
        ok &= np.asarray(lights.cos_outer) > NO_CONE
    den = np.where(ok, n, 1.0)
    axis = np.empty((3, len(d)))
    for k, (col, default) in enumerate(((d0, 0.0), (d1, 0.0), (d2, 1.0))):
        axis[k] = np.where(ok, col / den, default)
    theta = np.where(ok, 0.0, np.pi)
    return axis, theta


# Rows of the cone terms the metric reads (_cone_terms): unit axis 0-2, cos(th / 2) 3,
# sin(th / 2) 4, cos th 5, 1.0 for a cluster of point lights only in an omni tree 6.
CONE_ROWS = 7
_HALF_PI_COS = float(np.cos(0.5 * np.pi))  # cos(pi / 2) = 6.1e-17 in floating point


def _cone_terms(nodes: _Nodes, idx):
    """(CONE_ROWS, len(idx)) cone terms of nodes idx for the metric (_merged_cos). The one place
    that takes a cosine of a half-angle: both builders call it, so they see the same bits."""
    th = nodes.theta[idx]
    out = np.empty((CONE_ROWS, len(idx)))
    ax = nodes.axis[idx]
    for d in range(3):  # (a transposed (k, 3) -> (3, k) assignment is 10x slower)
        out[d] = ax[:, d]
    # Leaves (0) and whole spheres (pi) are most nodes: their terms are constants.
    out[3], out[4], out[5] = 1.0, 0.0, 1.0
    full = th >= np.pi
    out[3, full], out[4, full], out[5, full] = _HALF_PI_COS, 1.0, -1.0
    mid = np.nonzero((th > 0.0) & ~full)[0]
    if len(mid):
        out[3, mid] = np.cos(0.5 * th[mid])
        out[4, mid] = np.sin(0.5 * th[mid])
        out[5, mid] = np.cos(th[mid])
    out[6] = 0.0
    if nodes.kind == "omni":  # oriented and directional clusters always have a cone
        out[6] = ~nodes.any_spot[idx]
    return out


def _pairs(best_p):
    """The round's merges from each cluster's best partner: all mutual pairs (first < second,
    ascending), plus -- when they are fewer than MIN_MERGE_FRACTION of the clusters -- the
    non-mutual clusters paired with their next non-mutual neighbour. Returns (first, second,
    forced)."""
    k = len(best_p)
    ar = np.arange(k)
    mutual = best_p[best_p] == ar
    first = np.nonzero(mutual & (ar < best_p))[0]
    second = best_p[first]
    forced = len(first) < MIN_MERGE_FRACTION * k
    if forced:
        rest = np.nonzero(~mutual)[0]
        pairs = len(rest) // 2
        first = np.concatenate([first, rest[0 : 2 * pairs : 2]])
        second = np.concatenate([second, rest[1 : 2 * pairs : 2]])
        o = np.argsort(first)
        first, second = first[o], second[o]
    return first, second, forced


def _build_fast(nodes: _Nodes, points, c2, window, normals_in_key):
    n = len(points)
    order = _morton_order(points, nodes.axis[:n] if normals_in_key else None)
    node = order  # node id at each position of the ordered cluster list
    lo = np.ascontiguousarray(points[order].T)
    hi = lo.copy()
    w = nodes.weight[order]
    cone = _cone_terms(nodes, order) if c2 > 0.0 else None
    del order
    rounds = forced = 0
    while len(node) > 1:
        k = len(node)
        rounds += 1
        ar = np.arange(k)
        even = ar % 2 == 0
        best_m = np.full(k, np.inf)
        best_p = np.full(k, -1, np.int64)
        for j in range(1, min(window, k - 1) + 1):
            a, b = slice(0, k - j), slice(j, k)
            m = _pair_metric(
                lo[:, a],
                hi[:, a],
                w[a],
                lo[:, b],
                hi[:, b],
                w[b],
                c2,
                *((cone[:, a], cone[:, b]) if c2 > 0.0 else ()),
            )
            # element e + j, partner e: nearer candidates (already seen) win ties.
            bm, bp = best_m[b], best_p[b]
            upd = m < bm
            np.copyto(bm, m, where=upd)
            np.copyto(bp, ar[a], where=upd)
            # element e, partner e + j: on a tie with partner e - j (same distance), the pair
            # whose lower position is even wins; both even or both odd: the lower (e - j).
            fm, fp = best_m[a], best_p[a]
            upd = m < fm
            if j % 2 == 1:
                tie = m == fm
                if tie.any():
                    upd |= tie & (fp == ar[a] - j) & even[a]
            np.copyto(fm, m, where=upd)
            np.copyto(fp, ar[b], where=upd)
        del best_m, ar, even
        first, second, was_forced = _pairs(best_p)
        forced += was_forced
        lo_new = np.minimum(lo[:, first], lo[:, second])
        hi_new = np.maximum(hi[:, first], hi[:, second])
        del best_p
        new = nodes.merge(node[first], node[second], lo_new, hi_new, w[first], w[second])
        node[first] = new
        lo[:, first] = lo_new
        hi[:, first] = hi_new
        w[first] = nodes.weight[new]
        if c2 > 0.0:
            cone[:, first] = _cone_terms(nodes, new)
        keep = np.ones(k, bool)
        keep[second] = False
        node, lo, hi, w = node[keep], lo[:, keep], hi[:, keep], w[keep]
        if c2 > 0.0:
            cone = cone[:, keep]
    return {"rounds": rounds, "forced_rounds": forced}


def _build_fast_compiled(nodes: _Nodes, points, c2, window, normals_in_key, tk):
    """_build_fast with its loops in numba (treekernels.py): the same Morton order, rounds,
    pairs, merges and random draws (drawn here, per round, from the same generator), and the
    cone unions and cone terms from the same NumPy functions -- so the same tree bytes."""
    n = len(points)
    normals = nodes.axis[:n] if normals_in_key else np.zeros((0, 3))
    node = tk.argsort_codes(tk.morton_key(points, normals, 10 if normals_in_key else 21))
    lo, hi, w = np.empty((3, n)), np.empty((3, n)), np.empty(n)
    cone = np.empty((CONE_ROWS, n if c2 > 0.0 else 0))
    tk.leaf_clusters(
        node,
        points,
        nodes.weight,
        nodes.axis,
        nodes.theta,
        nodes.any_spot,
        nodes.kind == "omni",
        _HALF_PI_COS,
        lo,
        hi,
        w,
        cone,
    )
    best_p = np.empty(n, np.int64)
    rounds = forced = 0
    k = n
    while k > 1:
        rounds += 1
        tk.best_partners(lo, hi, w, cone, c2, int(window), k, best_p)
        first, second, was_forced = _pairs(best_p[:k])
        forced += was_forced
        u = nodes.rng.random(len(first))
        new0 = nodes.next
        bounded = tk.merge(
            first,
            second,
            u,
            node,
            lo,
            hi,
            w,
            new0,
            nodes.bmin,
            nodes.bmax,
            nodes.intensity,
            nodes.weight,
            nodes.rep,
            nodes.left,
            nodes.right,
            nodes.has_spot,
            nodes.any_spot,
            nodes.cos_outer_min,
            nodes.spread_lambert,
            nodes.spread_tan,
            nodes.spread_norm,
            nodes.theta,
            nodes.axis,
        )
        nodes.next += len(first)
        new = np.arange(new0, nodes.next)
        if len(bounded):
            _cone_union_compiled(nodes, new[bounded], tk)
        if c2 > 0.0:
            cone[:, first] = _cone_terms(nodes, new)
        k = tk.compact(second, node, lo, hi, w, cone, k)
    return {"rounds": rounds, "forced_rounds": forced}


def _cone_union_compiled(nodes: _Nodes, new, tk):
    """_Nodes.cone_union(new) with the arithmetic in numba and NumPy's arctan2, cos and sin in
    between (treekernels.union_stage*): the same bits."""
    k = len(new)
    y, x = np.empty(k), np.empty(k)
    tk.union_stage1(new, nodes.left, nodes.right, nodes.axis, y, x)
    th_d = np.arctan2(y, x)
    u, th_r = np.empty((3, k)), np.empty(k)
    tk.union_stage2(new, nodes.left, nodes.right, nodes.axis, nodes.theta, x, th_d, u, th_r)
    w, full = np.empty((3, k)), np.empty(k, np.bool_)
    y2, x2, y3, x3 = np.empty(k), np.empty(k), np.empty(k), np.empty(k)
    tk.union_stage3(
        new,
        nodes.left,
        nodes.right,
        nodes.axis,
        nodes.theta,
        th_d,
        u,
        np.cos(th_r),
        np.sin(th_r),
        w,
        full,
        y2,
        x2,
        y3,
        x3,
    )
    tk.union_stage4(
        new,
        nodes.left,
        nodes.right,
        nodes.axis,
        nodes.theta,
        th_d,
        w,
        full,
        np.arctan2(y2, x2),
        np.arctan2(y3, x3),
        CONE_PAD,
    )


def _build_greedy(nodes: _Nodes, points, c2):
    """Exact greedy clustering. Slot s holds one live cluster; each keeps its cheapest partner.
    The metric only grows under merging, so after merging a and b into slot a only clusters whose
    partner was a or b need a full rescan; all others just compare against the new cluster."""
    n = len(points)
    lo = np.ascontiguousarray(points.T)
    hi = lo.copy()
    w = nodes.weight[:n].copy()
    cone = _cone_terms(nodes, np.arange(n))
    node = np.arange(n)
    live = np.ones(n, bool)

    def rows(idx):
        """Cheapest live partner (metric, slot) of each slot in idx, in chunks of ~1M pairs."""
        bm = np.empty(len(idx))
        bp = np.empty(len(idx), np.int64)
        step = max(1, (1 << 20) // n)
        for s in range(0, len(idx), step):
            r = idx[s : s + step]
            m = _pair_metric(
                lo[:, r, None],
                hi[:, r, None],
                w[r, None],
                lo[:, None, :],
                hi[:, None, :],
                w[None, :],
                c2,
                cone[:, r, None],
                cone[:, None, :],
            )
            m[:, ~live] = np.inf
            m[np.arange(len(r)), r] = np.inf
            bp[s : s + step] = np.argmin(m, axis=1)
            bm[s : s + step] = m[np.arange(len(r)), bp[s : s + step]]
        return bm, bp

    best_m, best_p = rows(np.arange(n))
    for count in range(n, 1, -1):  # count: live clusters before this merge
        if 2 * count < len(live) and len(live) > 64:  # drop dead slots (order kept: same result)
            keep = np.nonzero(live)[0]
            slot = np.full(len(live), -1, np.int64)
            slot[keep] = np.arange(len(keep))
            lo, hi, cone = lo[:, keep], hi[:, keep], cone[:, keep]
            w, node = w[keep], node[keep]
            best_m, best_p = best_m[keep], slot[best_p[keep]]
            live = np.ones(len(keep), bool)
            n = len(keep)
        i = int(np.argmin(best_m))
        j = int(best_p[i])
        a, b = min(i, j), max(i, j)
        new = int(nodes.merge(node[[a]], node[[b]])[0])
        node[a] = new
        live[b] = False
        best_m[b] = np.inf
        lo[:, a] = nodes.bmin[new]
        hi[:, a] = nodes.bmax[new]
        w[a] = nodes.weight[new]
        cone[:, a] = _cone_terms(nodes, np.array([new]))[:, 0]
        if count == 2:
            break
        row = _pair_metric(
            lo[:, a, None], hi[:, a, None], w[a], lo, hi, w, c2, cone[:, a, None], cone
        )
        row[~live] = np.inf
        row[a] = np.inf
        stale = live & ((best_p == a) | (best_p == b))
        stale[a] = False
        # With the box term alone the metric is exactly monotone under merging and this never
        # fires; the cone term's rounding could make the merged cluster someone's new best.
        better = (row < best_m) & ~stale
        best_m[better] = row[better]
        best_p[better] = a
        p = int(np.argmin(row))
        best_m[a], best_p[a] = row[p], p
        s = np.nonzero(stale)[0]
        if len(s):
            best_m[s], best_p[s] = rows(s)


def _compiled_builder(n, choice):
    """The compiled builder's module, or None for the NumPy loops (forced, too few lights for
    the compiled loops to matter, or numba unavailable: kernels.py says why)."""
    if choice is None:
        if n < COMPILED_MIN_LIGHTS:
            return None
        choice = _kernels.KERNELS
    if choice not in ("numba", "numpy"):
        raise ValueError(f"build_tree: kernels must be 'numba' or 'numpy', not {choice!r}")
    return _kernels.tree_builder() if choice == "numba" else None


def build_tree(
    lights: LightSet,
    scene_diagonal: float = 1.0,
    seed: int = 0,
    method: str = "fast",
    window: int = DEFAULT_WINDOW,
    kernels: str | None = None,
    out: dict | None = None,
) -> LightTree:
    """Build the light tree of one LightSet (see the module doc for the metric and methods).

    scene_diagonal is the metric's c for oriented lights (ignored for the other kinds); window is
    the fast builder's neighbourhood on each side of a cluster in Morton order. kernels: "numba"
    or "numpy" for the fast builder's loops (None: kernels.KERNELS, and NumPy below
    COMPILED_MIN_LIGHTS lights); both give the same tree bytes. out: arrays for some of
    OUT_FIELDS (2N - 1 rows, views allowed) the tree's fields are written into (forest.py)."""
    t0 = time.perf_counter()
    n = len(lights)
    if n == 0:
        raise ValueError("build_tree: empty light set (build trees only for kinds present)")
    if method not in METHODS:
        raise ValueError(f"build_tree: method must be one of {METHODS}, not {method!r}")
    if window < 1:
        raise ValueError("build_tree: window must be >= 1")
    inten = np.asarray(lights.intensity, np.float64)
    if not np.isfinite(inten).all() or (inten < 0.0).any():
        raise ValueError("build_tree: light intensities must be finite and non-negative")
    src = lights.direction if lights.kind == "directional" else lights.position
    points = np.asarray(src, np.float64).reshape(n, 3)
    if not np.isfinite(points).all() or not np.isfinite(lights.direction).all():
        raise ValueError("build_tree: light positions and directions must be finite")
    axis, theta = _leaf_cones(lights)
    nodes = _Nodes(lights, points, axis, theta, np.random.default_rng(seed), out)
    nodes.kind = lights.kind
    # The cone term: oriented lights (emitter normals) and omni trees with spots (spot axes).
    spots = lights.kind == "omni" and bool(nodes.has_spot[:n].any())
    c2 = float(scene_diagonal) ** 2 if lights.kind == "oriented" or spots else 0.0
    info = {}
    if n > 1:
        if method == "fast":
            tk = _compiled_builder(n, kernels)
            key6 = lights.kind == "oriented" or spots
            if tk is None:
                info = _build_fast(nodes, points, c2, int(window), key6)
            else:
                info = _build_fast_compiled(nodes, points, c2, int(window), key6, tk)
            info["window"] = int(window)
            info["kernels"] = "numpy" if tk is None else "numba"
        else:
            _build_greedy(nodes, points, c2)
    cone_cos = np.cos(nodes.theta)
    cone_cos[nodes.theta >= np.pi] = -1.0
    if nodes.out_cone_cos is not None:
        nodes.out_cone_cos[:] = cone_cos
        cone_cos = nodes.out_cone_cos
    return LightTree(
        kind=lights.kind,
        bmin=nodes.bmin,
        bmax=nodes.bmax,
        cone_axis=nodes.axis,
        cone_cos=cone_cos,
        has_spot=nodes.has_spot,
        cos_outer_min=nodes.cos_outer_min,
        intensity=nodes.intensity,
        spread_lambert=nodes.spread_lambert,
        spread_tan=nodes.spread_tan,
        spread_norm=nodes.spread_norm,
        rep=nodes.rep,
        left=nodes.left,
        right=nodes.right,
        light=nodes.light,
        root=2 * n - 2,
        build_seconds=time.perf_counter() - t0,
        method=method,
        scene_diagonal=float(scene_diagonal),
        seed=seed,
        build_info=info,
    )
