"""Held-out views of the taught objects, for measuring the trained detector against the sim's
ground truth: virtual wrist-camera views from elevations and distances the Record sweep does not
use (30-35 deg and 55-65 deg, random azimuths), with every other object still on the table."""
from __future__ import annotations

import numpy as np

from gazeteach.geometry import look_at

from .world import SimWorld


def heldout_views(world: SimWorld, taught: list[tuple[str, str]], category_ids: dict[str, int],
                  views_per_object: int, seed: int = 0, min_pixels: int = 150):
    """``taught``: (scene object name, class name). Returns (images, boxes, labels) lists; every
    taught object visible in a view by >= min_pixels pixels is a ground-truth box."""
    rng = np.random.default_rng(seed + 1000)
    spec = world.cfg.wrist_camera
    uid = {name: world.objects[name].uid for name, _ in taught}
    cls = dict(taught)
    images, boxes, labels = [], [], []
    for name, _ in taught:
        lo, hi = world.object_aabb(name)
        c = (lo + hi) / 2
        diag = float(np.linalg.norm(hi - lo))
        for k in range(views_per_object):
            el = np.radians(rng.uniform(30, 35) if k % 2 == 0 else rng.uniform(55, 65))
            az = rng.uniform(0, 2 * np.pi)
            r = rng.uniform(1.3, 2.0) * max(0.125, diag)
            eye = c + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            target = c + rng.normal(0, 0.01, 3)
            rgb, depth, seg = world.render(look_at(eye, target), spec)
            b, l = [], []
            for n2, u in uid.items():
                m = seg == u
                if m.sum() >= min_pixels:
                    rows, cols = np.nonzero(m)
                    b.append([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
                    l.append(category_ids[cls[n2]])
            images.append(rgb)
            boxes.append(np.array(b, np.float32).reshape(-1, 4))
            labels.append(np.array(l, np.int64))
    return images, boxes, labels
