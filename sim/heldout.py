"""Views for measuring the trained detector against the sim's ground truth.

- instance_views of unseen_instances: other instances of the taught classes, never on the table
  while teaching, as the seed's test set [seed L3798]. This is the session report's mAP.
- heldout_views: other views of the taught objects themselves (elevations and distances the
  Record sweep does not use: 30-35 deg and 55-65 deg, random azimuths), with every other object
  still on the table; reported apart, as what it is."""

from __future__ import annotations

import numpy as np

from gazeteach.geometry import look_at

from .world import SimWorld


def heldout_views(
    world: SimWorld,
    taught: list[tuple[str, str]],
    category_ids: dict[str, int],
    views_per_object: int,
    seed: int = 0,
    min_pixels: int = 150,
):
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


def unseen_instances(scene: list[tuple[str, int]], classes: list[str], per_class: int = 2) -> list[tuple[str, int]]:
    """For each class in ``classes``, the first ``per_class`` instances that are not on the
    table in ``scene`` ((class, instance) of every procedural object there, taught or not): the
    seed's test set holds other instances of the taught classes [seed L3798]."""
    from .objects import INSTANCES_PER_CLASS

    seen = set(scene)
    out = []
    for cls in classes:
        free = [i for i in range(INSTANCES_PER_CLASS) if (cls, i) not in seen]
        out += [(cls, i) for i in free[:per_class]]
    return out


def instance_views(instances: list[tuple[str, int]], category_of: dict[str, int], views: int, seed: int = 0):
    """Wrist-camera views of each (class, instance), alone on the table with one distractor, from
    random elevations (25-70 deg) and distances; ground truth from the instance mask (>= 150
    pixels). Returns (images, boxes, labels) lists; ``category_of``: class -> category id."""
    from .pretrain import views_around

    rng = np.random.default_rng(seed + 99)
    imgs, boxes, labels = [], [], []
    for cls, inst in instances:
        w = SimWorld()
        try:
            b = np.radians(rng.uniform(-30, 30))
            r = rng.uniform(0.42, 0.65)
            w.add_object("target", cls, inst, [r * np.cos(b), r * np.sin(b)], float(rng.uniform(-np.pi, np.pi)))
            w.add_distractor(
                "other",
                ["duck", "lego", "jenga", "cube", "teddy"][int(rng.integers(5))],
                [r * np.cos(b) + 0.18, r * np.sin(b) + float(rng.choice([-0.15, 0.15]))],
                0.0,
            )
            w.settle(0.5)
            ims, bxs = views_around(w, ["target"], rng, views, el_deg=(25, 70), dist=(1.2, 2.6))
        finally:
            w.close()
        for im, bx in zip(ims, bxs):
            imgs.append(im)
            boxes.append(
                np.array([bx["target"]], np.float32).reshape(-1, 4) if "target" in bx else np.zeros((0, 4), np.float32)
            )
            labels.append(np.array([category_of[cls]] if "target" in bx else [], np.int64))
    return imgs, boxes, labels
