"""Procedural object families: each class has a generator whose instances differ in size,
proportion and colour. Instance ``i`` of a class is deterministic (same geometry every run).

Local frame of every model: origin at the centre of the footprint on the table, z up.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from .meshes import Mesh, box, lathe, tube

INSTANCES_PER_CLASS = 6  # >= 4 required (issue 2); SimOMD uses 2 train + 2 test per class


@dataclass
class ObjectModel:
    class_name: str
    instance: int
    visual: list[Mesh]
    colors: list[tuple]
    collision: list[Mesh]  # convex pieces
    mass: float = 0.2
    params: dict = field(default_factory=dict)
    specular: bool = False  # a glossy surface: the D435 model gives no depth return on it (sim/depth.py)

    @property
    def name(self) -> str:
        return f"{self.class_name}_{self.instance}"

    @property
    def points(self) -> np.ndarray:
        return np.concatenate([m.vertices for m in self.visual])

    @property
    def local_aabb(self):
        p = self.points
        return p.min(axis=0), p.max(axis=0)


def _rng(class_name: str, instance: int) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(f"{class_name}:{instance}".encode()))


def _spread(instance: int, rng) -> float:
    """A size parameter in [0, 1] that keeps instances of a class apart from each other."""
    order = [0, 3, 1, 4, 2, 5]
    k = order[instance % len(order)] if instance < len(order) else instance
    return float(np.clip((k + rng.uniform(0.2, 0.8)) / max(INSTANCES_PER_CLASS, k + 1), 0, 1))


def _lerp(a, b, u):
    return a + (b - a) * u


def _color(palette, instance, rng):
    c = np.asarray(palette[instance % len(palette)], float)
    c = np.clip(c + rng.uniform(-0.04, 0.04, 3), 0, 1)
    return (float(c[0]), float(c[1]), float(c[2]), 1.0)


def _mug(i, rng):
    u = _spread(i, rng)
    r = _lerp(0.032, 0.048, u)
    h = _lerp(0.075, 0.11, rng.uniform())
    w = 0.005
    body = lathe([(0, 0), (r, 0), (r, h), (r - w, h), (r - w, 0.008), (0, 0.008)])
    hr = _lerp(0.25, 0.35, rng.uniform()) * h
    th = np.linspace(0, np.pi, 12)
    path = np.stack([r - 0.003 + hr * np.sin(th), np.zeros_like(th), h / 2 + hr * np.cos(th)], 1)
    handle = tube(path, 0.006, 10)
    pal = [(0.8, 0.1, 0.1), (0.95, 0.95, 0.9), (0.1, 0.3, 0.8), (0.1, 0.6, 0.3), (0.9, 0.6, 0.1), (0.4, 0.2, 0.5)]
    col = _color(pal, i, rng)
    return [body, handle], [col, col], [lathe([(0, 0), (r, 0), (r, h), (0, h)], 16), handle], dict(r=r, h=h)


def _bottle(i, rng):
    u = _spread(i, rng)
    r = _lerp(0.024, 0.04, u)
    h = _lerp(0.16, 0.25, rng.uniform())
    rn = _lerp(0.011, 0.015, rng.uniform())
    prof = [
        (0, 0),
        (r, 0),
        (r, 0.62 * h),
        (rn, 0.82 * h),
        (rn, 0.93 * h),
        (rn + 0.002, 0.93 * h),
        (rn + 0.002, h),
        (0, h),
    ]
    pal = [(0.2, 0.6, 0.3), (0.55, 0.75, 0.95), (0.45, 0.25, 0.1), (0.9, 0.9, 0.95), (0.1, 0.1, 0.6), (0.8, 0.3, 0.5)]
    m = lathe(prof, 28)
    return [m], [_color(pal, i, rng)], [m], dict(r=r, h=h)


def _box(i, rng):
    u = _spread(i, rng)
    sx = _lerp(0.06, 0.15, u)
    sy = _lerp(0.45, 0.8, rng.uniform()) * sx
    sz = _lerp(0.04, 0.12, rng.uniform())
    m = box([sx, sy, sz]).transformed(t=[0, 0, sz / 2])
    pal = [(0.9, 0.8, 0.2), (0.7, 0.4, 0.2), (0.2, 0.5, 0.7), (0.85, 0.2, 0.3), (0.3, 0.3, 0.3), (0.6, 0.8, 0.3)]
    return [m], [_color(pal, i, rng)], [m], dict(size=[sx, sy, sz])


def _ball(i, rng):
    u = _spread(i, rng)
    r = _lerp(0.028, 0.06, u)
    th = np.linspace(-np.pi / 2, np.pi / 2, 14)
    prof = [(0 if abs(abs(t) - np.pi / 2) < 1e-9 else r * np.cos(t), r + r * np.sin(t)) for t in th]
    m = lathe(prof, 28)
    pal = [(0.95, 0.5, 0.1), (0.9, 0.9, 0.2), (0.2, 0.7, 0.9), (0.9, 0.2, 0.6), (0.3, 0.8, 0.3), (0.95, 0.95, 0.95)]
    return [m], [_color(pal, i, rng)], [m], dict(r=r)


def _bowl(i, rng):
    u = _spread(i, rng)
    R = _lerp(0.06, 0.095, u)
    d = _lerp(0.4, 0.55, rng.uniform()) * R
    w = 0.005
    n = 8
    th = np.linspace(0, np.pi / 2, n)
    outer = [(0.45 * R + (R - 0.45 * R) * np.sin(t), d * (1 - np.cos(t))) for t in th]
    inner = [(max(0.0, (R - w) * np.sin(t)), w + (d - w) * (1 - np.cos(t))) for t in th[::-1]]
    prof = [(0, 0)] + outer + inner[:-1] + [(0, w)]
    m = lathe(prof, 32)
    hull = lathe([(0, 0)] + outer + [(0, d)], 16)
    pal = [(0.95, 0.95, 0.95), (0.6, 0.3, 0.2), (0.2, 0.4, 0.6), (0.8, 0.7, 0.5), (0.7, 0.1, 0.2), (0.3, 0.6, 0.6)]
    return [m], [_color(pal, i, rng)], [hull], dict(R=R, d=d)


def _banana(i, rng):
    u = _spread(i, rng)
    L = _lerp(0.14, 0.22, u)
    bend = _lerp(0.6, 1.1, rng.uniform())
    rt = _lerp(0.014, 0.02, rng.uniform())
    R = L / bend
    th = np.linspace(-bend / 2, bend / 2, 16)
    path = np.stack([R * np.sin(th), R * (1 - np.cos(th)) - R * (1 - np.cos(bend / 2)) / 2, np.full_like(th, rt)], 1)
    radii = rt * np.sqrt(np.clip(1 - (2 * np.linspace(-1, 1, 16) / 2.2) ** 2, 0.15, 1))
    m = tube(path, radii, 12)
    pieces = [tube(path[k : k + 5], radii[k : k + 5], 8) for k in (0, 4, 8, 11)]
    pal = [
        (0.95, 0.85, 0.2),
        (0.75, 0.85, 0.2),
        (0.9, 0.75, 0.3),
        (0.85, 0.9, 0.35),
        (0.95, 0.7, 0.15),
        (0.8, 0.8, 0.4),
    ]
    return [m], [_color(pal, i, rng)], pieces, dict(L=L, bend=bend)


def _can(i, rng):
    u = _spread(i, rng)
    r = _lerp(0.028, 0.045, u)
    h = _lerp(1.4, 2.6, rng.uniform()) * r
    m = lathe([(0, 0), (r * 0.92, 0), (r, 0.006), (r, h - 0.006), (r * 0.92, h), (0, h)], 28)
    pal = [(0.8, 0.8, 0.85), (0.8, 0.1, 0.1), (0.1, 0.2, 0.7), (0.2, 0.2, 0.2), (0.9, 0.5, 0.0), (0.1, 0.6, 0.6)]
    return [m], [_color(pal, i, rng)], [m], dict(r=r, h=h)


def _vase(i, rng):
    u = _spread(i, rng)
    r = _lerp(0.035, 0.055, u)
    h = _lerp(0.14, 0.22, rng.uniform())
    belly = _lerp(1.1, 1.5, rng.uniform())
    z = np.linspace(0, h, 12)
    rad = r * (0.7 + (belly - 0.7) * np.clip(np.sin(np.pi * z / h), 0, None) ** 1.5) * (1 - 0.35 * (z / h) ** 3)
    prof = [(0, 0)] + list(zip(rad, z)) + [(0, h)]
    m = lathe(prof, 28)
    pal = [(0.3, 0.5, 0.8), (0.7, 0.3, 0.2), (0.9, 0.85, 0.7), (0.2, 0.5, 0.3), (0.6, 0.2, 0.6), (0.15, 0.15, 0.15)]
    return [m], [_color(pal, i, rng)], [m], dict(r=r, h=h)


def _donut(i, rng):
    u = _spread(i, rng)
    R = _lerp(0.035, 0.06, u)
    rt = _lerp(0.3, 0.45, rng.uniform()) * R
    th = np.linspace(0, 2 * np.pi, 25)[:-1]
    path = np.stack([R * np.cos(th), R * np.sin(th), np.full_like(th, rt)], 1)
    path = np.vstack([path, path[:1] + 1e-4])
    m = tube(path, rt, 12)
    hull = lathe([(0, 0), (R + rt, 0), (R + rt, 2 * rt), (0, 2 * rt)], 16)
    pal = [(0.85, 0.55, 0.3), (0.95, 0.6, 0.75), (0.45, 0.25, 0.15), (0.95, 0.9, 0.8), (0.6, 0.4, 0.8), (0.9, 0.7, 0.2)]
    return [m], [_color(pal, i, rng)], [hull], dict(R=R, rt=rt)


def _cone(i, rng):
    u = _spread(i, rng)
    r = _lerp(0.03, 0.05, u)
    h = _lerp(1.8, 3.0, rng.uniform()) * r
    b = r * 1.25
    base = box([2 * b, 2 * b, 0.01]).transformed(t=[0, 0, 0.005])
    body = lathe([(0, 0.01), (r, 0.01), (r * 0.18, h), (0, h)], 24)
    pal = [(1.0, 0.45, 0.0), (0.95, 0.85, 0.1), (0.2, 0.7, 0.2), (0.9, 0.2, 0.2), (0.2, 0.4, 0.9), (0.95, 0.95, 0.95)]
    c = _color(pal, i, rng)
    return [base, body], [c, c], [base, body], dict(r=r, h=h)


FAMILIES = {
    "mug": _mug,
    "bottle": _bottle,
    "box": _box,
    "ball": _ball,
    "bowl": _bowl,
    "banana": _banana,
    "can": _can,
    "vase": _vase,
    "donut": _donut,
    "cone": _cone,
}

# pybullet_data models used as distractors (never taught): file, scale
DISTRACTORS = {
    "duck": ("duck_vhacd.urdf", 0.7),
    "lego": ("lego/lego.urdf", 1.0),
    "jenga": ("jenga/jenga.urdf", 0.8),
    "cube": ("cube_small.urdf", 1.0),
    "teddy": ("teddy_vhacd.urdf", 0.7),
}


def rock(seed: int) -> ObjectModel:
    """An irregular pebble (the convex hull of random points in a random ellipsoid, 4-12 cm) of a
    random colour: an "irrelevant object" for objectness pretraining that is none of the taught
    families' shapes (no lathe profile, box, tube or torus)."""
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(zlib.crc32(f"rock:{seed}".encode()))
    axes = rng.uniform(0.02, 0.06, 3)
    pts = rng.normal(size=(int(rng.integers(10, 24)), 3))
    pts = pts / np.linalg.norm(pts, axis=1, keepdims=True) * rng.uniform(0.6, 1.0, (len(pts), 1)) * axes
    hull = ConvexHull(pts)
    v = pts[hull.vertices]
    remap = {int(o): k for k, o in enumerate(hull.vertices)}
    f = np.array([[remap[int(i)] for i in tri] for tri in hull.simplices], int)
    v = v - [0.0, 0.0, v[:, 2].min()]
    c = v.mean(axis=0)
    flip = np.einsum("ij,ij->i", np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), v[f[:, 0]] - c) < 0
    f[flip] = f[flip][:, ::-1]
    m = Mesh(v, f)
    col = tuple(float(x) for x in rng.uniform(0.05, 0.95, 3)) + (1.0,)
    return ObjectModel("rock", seed, [m], [col], [m], mass=0.1, params={"axes": axes.tolist()})


def _omd():
    from .omd import OMD_FAMILIES

    return OMD_FAMILIES


# the class sets: "simomd", the chunky shapes a depth camera always sees (the default); "omd", OMD's ten
# classes with flat, dark and glossy instances (sim/omd.py)
CLASS_SETS = {"simomd": tuple(FAMILIES), "omd": tuple(_omd())}
ALL_FAMILIES = {**FAMILIES, **_omd()}


def make_object(class_name: str, instance: int) -> ObjectModel:
    if class_name not in ALL_FAMILIES:
        raise KeyError(f"unknown object class {class_name!r}; known classes: {', '.join(sorted(ALL_FAMILIES))}")
    if not 0 <= instance < INSTANCES_PER_CLASS:
        raise KeyError(f"instance {instance} of {class_name!r} does not exist; use 0..{INSTANCES_PER_CLASS - 1}")
    rng = _rng(class_name, instance)
    visual, colors, collision, params = ALL_FAMILIES[class_name](instance, rng)
    specular = bool(params.pop("specular", False))
    return ObjectModel(class_name, instance, visual, colors, collision, params=params, specular=specular)
