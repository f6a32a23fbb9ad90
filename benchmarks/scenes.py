"""Benchmark scenes as core arrays (no Blender): Stanford bunnies on a floor, many lights.

The bunny comes from ../shared/data/bunny (see its README for provenance); it is read with a
small OBJ reader (vertices and triangular faces only).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lightcuts_engine.core.scene import POINT, SPOT, SUN, Scene

# ../shared/data next to the checkout (/work/main -> /work/shared; a worktree /work/wt/x -> also
# /work/shared: the first parent that has it).
DATA = next((p / "shared" / "data" for p in Path(__file__).resolve().parents[2:4]
             if (p / "shared" / "data").is_dir()),
            Path(__file__).resolve().parents[2] / "shared" / "data")


def read_obj(path):
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append(line.split()[1:4])
            elif line.startswith("f "):
                idx = [int(t.split("/")[0]) for t in line.split()[1:]]
                for k in range(1, len(idx) - 1):  # fan-triangulate polygons
                    f.append((idx[0], idx[k], idx[k + 1]))
    v = np.array(v, np.float64)
    f = np.array(f, np.int64)
    f = np.where(f < 0, f + len(v), f - 1)
    return v, f


def _vertex_normals(v, f):
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)
    return vn


def bunny_scene(n_lights=1000, resolution=(640, 480), kinds=("point",), seed=0, copies=4,
                glossy=False):
    """`copies` bunnies (27,864 triangles each; 4 copies: 111k triangles) on a 6 m floor, lit by
    n_lights lights of the given kinds scattered over a dome above them.

    The Y-up bunny (about 0.15 units tall) is scaled to 1 m and stood on z = 0."""
    bv, bf = read_obj(DATA / "bunny" / "bunny.obj")
    bv = bv[:, [0, 2, 1]] * np.array([1, -1, 1])  # Y-up -> Z-up (keeps handedness)
    bv -= [bv[:, 0].mean(), bv[:, 1].mean(), bv[:, 2].min()]
    bv *= 1.0 / (bv[:, 2].max())
    bn = _vertex_normals(bv, bf)
    verts, faces, norms, mats = [], [], [], []
    off = 0
    spots = [(-0.8, -0.6), (0.8, -0.6), (-0.8, 0.7), (0.8, 0.7)][:copies]
    for k, (x, y) in enumerate(spots):
        ang = 0.7 * k
        rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0],
                        [0, 0, 1]])
        verts.append(bv @ rot.T + [x, y, 0])
        faces.append(bf + off)
        norms.append((bn @ rot.T)[bf])
        mats.append(np.full(len(bf), 1 + (k % 2)))
        off += len(bv)
    fv = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0.0]])
    verts.append(fv)
    faces.append(np.array([[0, 1, 2], [0, 2, 3]]) + off)
    norms.append(np.tile([0, 0, 1.0], (2, 3, 1)))
    mats.append(np.zeros(2, np.int64))
    V = np.concatenate(verts)
    F = np.concatenate(faces).astype(np.int32)
    rng = np.random.default_rng(seed)
    types = {"point": POINT, "spot": SPOT, "sun": SUN}
    ltype = np.array([types[kinds[i % len(kinds)]] for i in range(n_lights)], np.int8)
    # Lights on a dome of radius 2.5..3.5 m, above z = 0.5, total power ~ fixed as N grows.
    d = rng.normal(size=(n_lights, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.3
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pos = d * rng.uniform(2.5, 3.5, (n_lights, 1))
    color = rng.uniform(0.3, 1.0, (n_lights, 3)) * (4000.0 / n_lights) / (4 * np.pi)
    direction = -d
    cos_outer = np.full(n_lights, np.cos(np.radians(35)))
    color[ltype == SUN] *= 4 * np.pi * 0.01
    spec = 0.25 if glossy else 0.0
    cam = np.eye(4)
    a = np.radians(62)
    cam[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    cam[:3, 3] = (0, -4.6, 2.6)
    w, h = resolution
    half = 0.5 * 36 / 35  # 35 mm lens, 36 mm sensor across the width
    return Scene(
        vertices=V, triangles=F, corner_normals=np.concatenate(norms).astype(np.float32),
        tri_material=np.concatenate(mats).astype(np.int32),
        tri_object=np.zeros(len(F), np.int32), object_names=np.array(["bunnies"], "U64"),
        mat_diffuse=np.array([[0.7, 0.7, 0.7], [0.75, 0.55, 0.4], [0.45, 0.6, 0.75]]),
        mat_specular=np.array([[0, 0, 0], [spec] * 3, [spec] * 3]),
        mat_exponent=np.array([0.0, 60.0, 200.0]),
        mat_emission=np.zeros((3, 3)),  # Scene checks one emission row per material
        mat_names=np.array(["floor", "bunny_a", "bunny_b"], "U64"),
        light_type=ltype, light_position=pos, light_direction=direction, light_color=color,
        light_spot_cos_outer=cos_outer, light_spot_blend_width=0.2 * (1 - cos_outer),
        light_names=np.array([f"L{i}" for i in range(n_lights)], "U64"),
        camera_to_world=cam, camera_plane=np.array([-half, half, -half * h / w, half * h / w]),
        camera_clip=np.array([0.1, 100.0]), resolution=np.array([w, h], np.int64),
        crop=np.array([0, 0, w, h], np.int64))
