"""Scenes built directly as core arrays (no Blender), shared by the tests, the benchmarks and
distributed workers: small parts (quads, boxes), lights, the many-light test scene, an
equirectangular sky and the Stanford-bunny benchmark scene.

The bunny and the Cornell box come from the shared data folder (`data_path`): ../shared/data
beside the checkout, or one folder further up when the checkout is a git worktree in a folder of
worktrees; LIGHTCUTS_DATA names another one. Installed as an extension there is no such folder:
`bunny_scene` then says where it looked.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .scene import POINT, RECTANGLE, SPOT, SUN, Scene
from .settings import RenderSettings

ROOT = Path(__file__).resolve().parents[2]


def data_path(*parts):
    """A path in the shared data folder: the first of $LIGHTCUTS_DATA, ../shared/data and
    ../../shared/data (a worktree sits one folder deeper) where it exists, else the first
    candidate's (so a message can say where it was expected)."""
    roots = [Path(os.environ["LIGHTCUTS_DATA"])] if os.environ.get("LIGHTCUTS_DATA") else []
    roots += [d / "shared" / "data" for d in ROOT.parents[:2]]
    found = [r.joinpath(*parts) for r in roots if r.joinpath(*parts).exists()]
    return found[0] if found else roots[0].joinpath(*parts)


# The Cornell box (its Blender scene: lightcuts_engine/scenes.py, cornell_scene); may not exist.
CORNELL = data_path("cornell_box", "CornellBox-Original.obj")


def quad(center, size, normal_axis=2, flip=False):
    """Two triangles of a square of side `size` perpendicular to a coordinate axis."""
    c = np.asarray(center, np.float64)
    a, b = [k for k in range(3) if k != normal_axis]
    h = size / 2.0
    corners = []
    for da, db in ((-h, -h), (h, -h), (h, h), (-h, h)):
        p = c.copy()
        p[a] += da
        p[b] += db
        corners.append(p)
    v = np.array(corners)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    if flip:
        f = f[:, ::-1]
    return v, f


def box(center, size):
    """Closed axis-aligned cube as 12 triangles."""
    c, h = np.asarray(center, float), size / 2
    v = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)]) + c
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    return v, f


def mesh_scene(parts, lights=(), camera=None, resolution=(32, 32), albedo=0.8, **kw):
    """parts: list of (vertices, faces); lights: list of dicts(type, position, direction, color,
    cos_outer, blend_width); camera: dict(to_world, plane, ortho)."""
    verts, faces, obj = [], [], []
    off = 0
    for k, (v, f) in enumerate(parts):
        verts.append(v)
        faces.append(f + off)
        obj.append(np.full(len(f), k))
        off += len(v)
    V = np.concatenate(verts) if verts else np.zeros((0, 3))
    F = (np.concatenate(faces) if faces else np.zeros((0, 3))).astype(np.int32)
    tri = V[F] if len(F) else np.zeros((0, 3, 3))
    ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) if len(F) else np.zeros((0, 3))
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    cn = np.repeat(ng[:, None, :], 3, axis=1).astype(np.float32)
    cam = camera or top_camera()
    n = len(lights)

    def col(key, default, shape=()):
        return np.array([l.get(key, default) for l in lights], np.float64).reshape((n, *shape))

    w, h = resolution
    return Scene(
        vertices=V,
        triangles=F,
        corner_normals=cn,
        tri_material=np.zeros(len(F), np.int32),
        tri_object=(np.concatenate(obj) if obj else np.zeros(0)).astype(np.int32),
        object_names=np.array([f"part{k}" for k in range(len(parts))], "U64"),
        mat_diffuse=np.full((1, 3), albedo),
        mat_specular=np.zeros((1, 3)),
        mat_exponent=np.zeros(1),
        light_type=np.array([l.get("type", POINT) for l in lights], np.int8),
        light_position=col("position", (0, 0, 0), (3,)),
        light_direction=col("direction", (0, 0, -1), (3,)),
        light_color=col("color", (1, 1, 1), (3,)),
        light_spot_cos_outer=col("cos_outer", 0.0),
        light_spot_blend_width=col("blend_width", 0.0),
        light_names=np.array([f"light{k}" for k in range(n)], "U64"),
        camera_to_world=cam["to_world"],
        camera_ortho=cam.get("ortho", False),
        camera_plane=np.asarray(cam["plane"], np.float64),
        camera_clip=np.array(cam.get("clip", (0.01, 1e6))),
        resolution=np.array(resolution, np.int64),
        crop=np.array([0, 0, w, h], np.int64),
        **kw,
    )


def top_camera(height=5.0, half_width=0.5, center=(0.0, 0.0)):
    """A camera at (cx, cy, height) looking straight down -Z (Blender camera default frame)."""
    m = np.eye(4)
    m[:3, 3] = (center[0], center[1], height)
    return dict(to_world=m, plane=(-half_width, half_width, -half_width, half_width))


def point(position, watts_per_sr, **kw):
    return dict(type=POINT, position=position, color=(watts_per_sr,) * 3, **kw)


def spot(position, direction, watts_per_sr, cos_outer, blend_width):
    return dict(
        type=SPOT,
        position=position,
        direction=direction,
        color=(watts_per_sr,) * 3,
        cos_outer=cos_outer,
        blend_width=blend_width,
    )


def sun(direction, irradiance):
    return dict(type=SUN, direction=direction, color=(irradiance,) * 3)


def direct_only(**kw):
    """Render settings for direct light only at pixel centres (1 sample unless asked): what
    most tests of these scenes check against analytic values."""
    kw.setdefault("samples", 1)
    return RenderSettings(indirect=False, **kw)


def with_area(s, shape=RECTANGLE, samples=0, size=(1.0, 0.5), radiance=2.0):
    s.area_position = np.array([[0.0, 0.0, 2.0]])
    s.area_u = np.array([[size[0] / 2, 0, 0]])
    s.area_v = np.array([[0, size[1] / 2, 0]])
    s.area_normal = np.array([[0, 0, -1.0]])
    s.area_shape = np.array([shape], np.int8)
    s.area_radiance = np.full((1, 3), radiance)
    s.area_samples = np.array([samples])
    s.area_names = np.array(["Area"])
    return s


def tilted_area_scene(res=(48, 48), samples=4096, tilt_degrees=50.0):
    """A floor and a cube under one rectangular area light (2 x 2 m, `samples` oriented lights)
    tilted by `tilt_degrees` about the y axis, seen from above. The cube stands behind the
    light, its top inside the box of the light's lights (and the floor around it behind them
    too): there a box alone cannot see that the light is dark (bounds.back_planes)."""
    floor = quad((0.0, 0.0, 0.0), 8.0)
    s = mesh_scene(
        [floor, box((-1.0, 0.0, 0.35), 0.7)], [], camera=top_camera(6.0, 0.45), resolution=res
    )
    with_area(s, samples=samples, size=(2.0, 2.0), radiance=5.0)
    t = np.radians(tilt_degrees)
    c, si = np.cos(t), np.sin(t)
    s.area_position = np.array([[-0.5, 0.0, 1.0]])
    s.area_u = np.array([[c, 0.0, si]])  # half-extents: the rectangle is 2 x 2 m
    s.area_v = np.array([[0.0, 1.0, 0.0]])
    s.area_normal = np.array([[si, 0.0, -c]])
    return s


def many_light_scene(n=1500, kinds=("point", "spot", "sun"), seed=0, res=(40, 30), suns=0):
    """A floor with boxes under a garland of coloured lights plus a few bright key lights (and
    `suns` extra sun lights): many lights of very different importance at each point, like a real
    lighting setup."""
    rng = np.random.default_rng(seed)
    lights = [
        sun((0.3 * k - 0.5, 0.2, -1.0) / np.linalg.norm((0.3 * k - 0.5, 0.2, -1.0)), 0.3)
        for k in range(suns)
    ]
    for k in range(n):
        kind = kinds[k % len(kinds)]
        a = 2 * np.pi * k / n
        p = (3.0 * np.cos(a), 3.0 * np.sin(a), 0.3 + 0.2 * np.sin(7 * a))
        c = tuple(rng.uniform(0.2, 1.0, 3) * 40.0 / n)
        if kind == "point":
            lights.append(dict(point(p, 1.0), color=c))
        elif kind == "spot":
            d = -np.asarray(p) / np.linalg.norm(p)
            lights.append(dict(spot(p, d, 1.0, np.cos(0.6), 0.1), color=c))
        else:
            d = rng.normal(size=3)
            d[2] = -abs(d[2]) - 0.5
            lights.append(dict(sun(d / np.linalg.norm(d), 1.0), color=tuple(np.array(c) * 0.05)))
    lights += [point((-2, -2, 4), 15.0), point((2.5, 1, 3), 6.0)]
    m = np.eye(4)
    ang = np.radians(50)
    m[:3, :3] = [[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]]
    m[:3, 3] = (0, -6, 5)
    cam = dict(to_world=m, plane=(-0.5, 0.5, -0.375, 0.375))
    parts = [quad((0, 0, 0), 12.0), box((0.5, 0.2, 0.5), 1.0), box((-1.2, 0.8, 0.4), 0.8)]
    return mesh_scene(parts, lights, camera=cam, resolution=res)


def sky_image(w, h):
    """Equirectangular sky (rows top-down, row 0 = zenith): a blue gradient, a dim ground and a
    bright warm sun blob 40 degrees up towards -X +Y (the HDRI parity test, benchmarks/trade.py).
    """
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    theta = v[:, None] * np.pi
    phi = (0.5 - u[None, :]) * 2 * np.pi
    d = np.stack(
        [
            np.sin(theta) * np.cos(phi),
            np.sin(theta) * np.sin(phi),
            np.cos(theta) * np.ones_like(phi),
        ],
        axis=-1,
    )
    sky = np.clip(d[..., 2:3], 0, 1) * np.array([0.2, 0.35, 0.8]) + 0.05
    sun = np.array(
        [-np.cos(np.radians(40)) * 0.6, np.cos(np.radians(40)) * 0.8, np.sin(np.radians(40))]
    )
    blob = np.exp((d @ sun - 1.0) / 0.01)[..., None] * np.array([40.0, 30.0, 20.0])
    return np.ascontiguousarray((sky + blob).astype(np.float32))


def read_obj(path):
    """Vertices and fan-triangulated faces of an OBJ file (nothing else: no normals, no UVs)."""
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


def bunny_scene(
    n_lights=1000, resolution=(640, 480), kinds=("point",), seed=0, copies=4, glossy=False
):
    """`copies` bunnies (27,864 triangles each; 4 copies: 111k triangles) on a 6 m floor, lit by
    n_lights lights of the given kinds scattered over a dome above them.

    The Y-up bunny (about 0.15 units tall) is scaled to 1 m and stood on z = 0."""
    path = data_path("bunny", "bunny.obj")
    if not path.exists():
        raise FileNotFoundError(
            f"bunny_scene: {path} not found (the shared data folder; LIGHTCUTS_DATA names another)"
        )
    bv, bf = read_obj(path)
    bv = bv[:, [0, 2, 1]] * np.array([1, -1, 1])  # Y-up -> Z-up (keeps handedness)
    bv -= [bv[:, 0].mean(), bv[:, 1].mean(), bv[:, 2].min()]
    bv *= 1.0 / (bv[:, 2].max())
    bn = _vertex_normals(bv, bf)
    verts, faces, norms, mats = [], [], [], []
    off = 0
    spots = [(-0.8, -0.6), (0.8, -0.6), (-0.8, 0.7), (0.8, 0.7)][:copies]
    for k, (x, y) in enumerate(spots):
        ang = 0.7 * k
        rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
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
        vertices=V,
        triangles=F,
        corner_normals=np.concatenate(norms).astype(np.float32),
        tri_material=np.concatenate(mats).astype(np.int32),
        tri_object=np.zeros(len(F), np.int32),
        object_names=np.array(["bunnies"], "U64"),
        mat_diffuse=np.array([[0.7, 0.7, 0.7], [0.75, 0.55, 0.4], [0.45, 0.6, 0.75]]),
        mat_specular=np.array([[0, 0, 0], [spec] * 3, [spec] * 3]),
        mat_exponent=np.array([0.0, 60.0, 200.0]),
        mat_emission=np.zeros((3, 3)),  # Scene checks one emission row per material
        mat_names=np.array(["floor", "bunny_a", "bunny_b"], "U64"),
        light_type=ltype,
        light_position=pos,
        light_direction=direction,
        light_color=color,
        light_spot_cos_outer=cos_outer,
        light_spot_blend_width=0.2 * (1 - cos_outer),
        light_names=np.array([f"L{i}" for i in range(n_lights)], "U64"),
        camera_to_world=cam,
        camera_plane=np.array([-half, half, -half * h / w, half * h / w]),
        camera_clip=np.array([0.1, 100.0]),
        resolution=np.array([w, h], np.int64),
        crop=np.array([0, 0, w, h], np.int64),
    )
