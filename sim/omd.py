"""OMD's ten classes as procedural families (the seed's Object Multiperspective Dataset, IROS'23
[seed L3620-3660]): fork, frisbee, gamepad, hole puncher, knife, scissors, shuttlecock, stapler,
table tennis ball and toothbrush.

These are the objects a depth camera struggles with, and the reason the seed's last system boxed
objects by gaze alone:
- **flat**: knife, fork, toothbrush and scissors lie flat, 0.2-1.6 cm high;
- **dark**: black gamepads, staplers and hole punchers (the D435 model gives no return on them);
- **glossy**: stainless cutlery and a chrome stapler (``specular``: no depth return either).

Sizes are real ones (our measurements of common products and the sports' rules: a table tennis
ball is 40 mm (ITTF), a shuttlecock 62-70 mm across its skirt and 85-95 mm long (BWF Laws §2), a
frisbee 27 cm across (WFDF's 175 g disc)). Instances differ in shape and colour, as OMD's do;
instance ``i`` is deterministic. Local frame as in objects.py: footprint centre on the table, z up.
"""

from __future__ import annotations

import numpy as np

from .meshes import box, lathe, tube

STEEL = (0.72, 0.73, 0.75)
BLACK = (0.04, 0.04, 0.045)


def _lerp(a, b, u):
    return a + (b - a) * u


def _col(c, rng):
    c = np.clip(np.asarray(c, float) + rng.uniform(-0.03, 0.03, 3), 0, 1)
    return (float(c[0]), float(c[1]), float(c[2]), 1.0)


def _bar(x0, x1, w, z0, z1, y=0.0):
    """A box from x0 to x1 along x, ``w`` wide, from height z0 to z1."""
    return box([x1 - x0, w, z1 - z0]).transformed(t=[(x0 + x1) / 2, y, (z0 + z1) / 2])


def _centred(parts):
    """Move the parts so that their footprint's centre is at the origin and they stand on z = 0."""
    v = np.concatenate([m.vertices for m in parts])
    lo, hi = v.min(axis=0), v.max(axis=0)
    t = [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]]
    return [m.transformed(t=t) for m in parts]


def _fork(i, rng):
    metal = i % 2 == 0  # stainless (glossy) or a coloured plastic picnic fork
    L_h, w_h = _lerp(0.09, 0.115, rng.uniform()), _lerp(0.012, 0.02, rng.uniform())
    t_h = _lerp(0.004, 0.009, rng.uniform()) if metal else _lerp(0.006, 0.01, rng.uniform())
    L_t, w = _lerp(0.045, 0.06, rng.uniform()), _lerp(0.022, 0.028, rng.uniform())
    tines = 4 if i != 3 else 3
    parts = [_bar(0, L_h, w_h, 0, t_h), _bar(L_h, L_h + 0.025, w * 0.8, 0, 0.003)]  # handle, neck
    tw = w / (2 * tines - 1)
    for k in range(tines):
        y = -w / 2 + tw / 2 + 2 * k * tw
        parts.append(_bar(L_h + 0.025, L_h + 0.025 + L_t, tw, 0, 0.003, y))
    parts = _centred(parts)
    c = _col(STEEL if metal else [(0.9, 0.9, 0.9), (0.2, 0.4, 0.8), (0.1, 0.6, 0.3), (0.9, 0.3, 0.2)][i % 4], rng)
    return parts, [c] * len(parts), parts, dict(length=L_h + 0.025 + L_t, specular=metal)


def _knife(i, rng):
    metal = i % 2 == 0  # all stainless, or a steel blade in a dark or coloured plastic handle
    L_h, w_h = _lerp(0.09, 0.11, rng.uniform()), _lerp(0.015, 0.021, rng.uniform())
    t_h = _lerp(0.006, 0.012, rng.uniform()) if metal else _lerp(0.012, 0.016, rng.uniform())
    L_b, w_b = _lerp(0.09, 0.12, rng.uniform()), _lerp(0.016, 0.024, rng.uniform())
    parts = _centred([_bar(0, L_h, w_h, 0, t_h), _bar(L_h, L_h + L_b, w_b, 0, 0.002)])
    handle = STEEL if metal else [BLACK, (0.55, 0.3, 0.15), BLACK, (0.8, 0.1, 0.1)][i % 4]
    cols = [_col(handle, rng), _col(STEEL, rng)]
    return parts, cols, parts, dict(length=L_h + L_b, specular=metal)


def _toothbrush(i, rng):
    L, w = _lerp(0.165, 0.19, rng.uniform()), _lerp(0.01, 0.014, rng.uniform())
    t = _lerp(0.008, 0.012, rng.uniform())
    head = _lerp(0.022, 0.03, rng.uniform())
    bristle = _lerp(0.01, 0.013, rng.uniform())
    parts = _centred([_bar(0, L, w, 0, t), _bar(L - head, L, w * 0.95, t, t + bristle)])
    pal = [(0.1, 0.4, 0.9), (0.9, 0.2, 0.5), (0.2, 0.7, 0.3), (0.95, 0.95, 0.95)]
    cols = [_col(pal[i % 4], rng), _col((0.95, 0.95, 0.97) if i % 4 != 3 else (0.2, 0.6, 0.9), rng)]
    return parts, cols, parts, dict(length=L, height=t + bristle)


def _frisbee(i, rng):
    R = _lerp(0.125, 0.137, rng.uniform()) if i != 3 else 0.1  # a 20 cm mini disc as the odd one
    h = _lerp(0.025, 0.034, rng.uniform())
    w = 0.002
    prof = [(0, h), (0.8 * R, 0.95 * h), (R, 0.7 * h), (R, 0.0), (R - w, 0.0), (R - w, 0.7 * h - w), (0, h - w)]
    m = lathe(prof[::-1], 40)
    hull = lathe([(0, 0), (R, 0), (R, 0.7 * h), (0.8 * R, 0.95 * h), (0, h)], 20)
    pal = [(0.95, 0.95, 0.95), (0.95, 0.5, 0.05), BLACK, (0.2, 0.7, 0.9)]
    return [m], [_col(pal[i % 4], rng)], [hull], dict(R=R, h=h)


def _gamepad(i, rng):
    W, D, H = _lerp(0.1, 0.11, rng.uniform()), _lerp(0.05, 0.06, rng.uniform()), _lerp(0.026, 0.034, rng.uniform())
    grip = _lerp(0.035, 0.045, rng.uniform())
    body = box([W, D, H]).transformed(t=[0, 0, H / 2])
    grips = [
        lathe([(0, 0), (grip / 2, 0), (grip / 2, H), (0, H)], 16).transformed(t=[s * W / 2, -D / 4, 0]) for s in (-1, 1)
    ]
    sticks = [
        lathe([(0, H), (0.009, H), (0.009, H + 0.008), (0, H + 0.008)], 12).transformed(t=[s * W / 5, -D / 6, 0])
        for s in (-1, 1)
    ]
    parts = [body, *grips, *sticks]
    pal = [BLACK, (0.92, 0.92, 0.93), BLACK, (0.3, 0.3, 0.32)]
    c = _col(pal[i % 4], rng)
    return parts, [c, c, c, _col(BLACK, rng), _col(BLACK, rng)], [body, *grips], dict(width=W + grip)


def _hole_puncher(i, rng):
    L, W = _lerp(0.11, 0.14, rng.uniform()), _lerp(0.04, 0.05, rng.uniform())
    base_h = _lerp(0.012, 0.018, rng.uniform())
    top = _lerp(0.05, 0.07, rng.uniform())
    base = _bar(0, L, W, 0, base_h)
    heads = [
        lathe([(0, base_h), (0.008, base_h), (0.008, top - 0.012), (0, top - 0.012)], 12).transformed(
            t=[0.03, s * W / 4, 0]
        )
        for s in (-1, 1)
    ]
    lever = _bar(0.01, L, W * 0.9, top - 0.014, top)
    parts = _centred([base, *heads, lever])
    pal = [BLACK, (0.6, 0.62, 0.65), (0.1, 0.3, 0.7), (0.8, 0.1, 0.1)]
    c = _col(pal[i % 4], rng)
    return parts, [c, _col(STEEL, rng), _col(STEEL, rng), c], parts, dict(length=L, height=top)


def _scissors(i, rng):
    L_b = _lerp(0.075, 0.11, rng.uniform())
    a = np.radians(_lerp(6, 14, rng.uniform()))  # opening between the blades
    blades = []
    for s in (-1, 1):
        b = box([L_b, 0.012, 0.002]).transformed(t=[L_b / 2, 0, 0.006])
        R = np.array([[np.cos(s * a / 2), -np.sin(s * a / 2), 0], [np.sin(s * a / 2), np.cos(s * a / 2), 0], [0, 0, 1]])
        blades.append(b.transformed(R=R))
    ring_r = _lerp(0.014, 0.018, rng.uniform())
    th = np.linspace(0, 2 * np.pi, 17)
    rings = []
    for s in (-1, 1):
        c = np.array([-ring_r - 0.006, s * (ring_r * 0.9), 0.005])
        path = np.stack([c[0] + ring_r * np.cos(th), c[1] + ring_r * np.sin(th), np.full_like(th, c[2])], 1)
        rings.append(tube(path, 0.005, 8))
    parts = _centred([*blades, *rings])
    pal = [BLACK, (0.1, 0.4, 0.85), (0.9, 0.45, 0.1), (0.85, 0.15, 0.25)]
    handle = _col(pal[i % 4], rng)
    # collision: each part's convex hull (pybullet's), a ring's is its disc
    return parts, [_col(STEEL, rng)] * 2 + [handle] * 2, parts, dict(length=L_b + 2 * ring_r)


def _shuttlecock(i, rng):
    r_cork = 0.013
    L = _lerp(0.085, 0.095, rng.uniform())
    R = _lerp(0.031, 0.035, rng.uniform())
    cork = lathe(
        [(0, 0)]
        + [(r_cork * np.sin(t), r_cork * (1 - np.cos(t))) for t in np.linspace(0.2, np.pi / 2, 6)]
        + [(r_cork, r_cork + 0.008), (0, r_cork + 0.008)],
        20,
    )
    z0 = r_cork + 0.006
    w = 0.0015
    skirt = lathe([(r_cork * 0.9, z0), (R, L), (R - w, L), (r_cork * 0.9 - w, z0 + w)], 28)
    hull = lathe([(0, 0), (r_cork, 0.005), (R, L), (0, L)], 16)
    feather = [(0.97, 0.97, 0.95), (0.97, 0.97, 0.95), (0.95, 0.85, 0.2), (0.97, 0.97, 0.95)][i % 4]
    base = [(0.85, 0.75, 0.55), (0.1, 0.3, 0.8), (0.85, 0.75, 0.55), (0.8, 0.1, 0.1)][i % 4]
    return [cork, skirt], [_col(base, rng), _col(feather, rng)], [hull], dict(L=L, R=R)


def _stapler(i, rng):
    L, W = _lerp(0.13, 0.18, rng.uniform()), _lerp(0.035, 0.045, rng.uniform())
    base = _bar(0, L, W, 0, 0.01)
    hinge = _bar(0, 0.025, W * 0.8, 0.01, 0.035)
    top_h = _lerp(0.045, 0.06, rng.uniform())
    arm = _bar(0.005, L * 0.95, W * 0.85, top_h - 0.022, top_h)
    parts = _centred([base, hinge, arm])
    chrome = i == 2  # a chrome stapler: glossy
    pal = [BLACK, (0.8, 0.1, 0.1), STEEL, (0.15, 0.3, 0.7)]
    c = _col(pal[i % 4], rng)
    return parts, [_col(BLACK, rng), c, c], parts, dict(length=L, height=top_h, specular=chrome)


def _table_tennis_ball(i, rng):
    r = 0.02 if i != 3 else 0.019  # 40 mm (ITTF since 2000); the old 38 mm ball as the odd one
    th = np.linspace(-np.pi / 2, np.pi / 2, 12)
    prof = [(0 if abs(abs(t) - np.pi / 2) < 1e-9 else r * np.cos(t), r + r * np.sin(t)) for t in th]
    m = lathe(prof, 24)
    pal = [(0.97, 0.97, 0.97), (1.0, 0.5, 0.05), (0.97, 0.97, 0.97), (1.0, 0.85, 0.1)]
    return [m], [_col(pal[i % 4], rng)], [m], dict(r=r)


OMD_FAMILIES = {
    "fork": _fork,
    "frisbee": _frisbee,
    "gamepad": _gamepad,
    "hole_puncher": _hole_puncher,
    "knife": _knife,
    "scissors": _scissors,
    "shuttlecock": _shuttlecock,
    "stapler": _stapler,
    "table_tennis_ball": _table_tennis_ball,
    "toothbrush": _toothbrush,
}
FLAT = ("fork", "knife", "scissors", "toothbrush")  # lie flat, <= 2 cm high
