"""Detector pretraining (``gazeteach pretrain``), the sim's stand-in for the seed's detector
pretraining on COCO without the classes to be taught [seed L3362-3364]: scenes of irrelevant
objects only (pybullet_data's duck, lego, jenga, cube, teddy, and procedural pebbles of random
colour, objects.rock; never a taught class), rendered from wrist-camera-like viewpoints, every
object one class-agnostic box ("object"), trained with the colour augmentation of Train.

It is a stage on top of the ImageNet backbone: the model's EfficientNet-Lite body keeps its
ImageNet weights (frozen, train.transfer=s) and the FPN, RPN and box head learn objectness on
these scenes. TL-F and TL-U then start from it (train.weights=pretrain).

The weights are cached under ``$GAZETEACH_CACHE`` (default ~/.cache/gazeteach) by a hash of
everything that shapes them: the settings below, the training settings, the source of the
modules that make the scenes, the objects and the detector (this file, objects.py, meshes.py,
world.py, every module of gazeteach/detector/, gazeteach/backbone.py), the distractor list with the
pybullet_data files it names, and the ImageNet weights file.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile

import numpy as np

from gazeteach.storage import atomic_write_bytes

from .objects import DISTRACTORS, rock

SCENES, VIEWS_PER_SCENE, EPOCHS = 80, 4, 12  # 320 images
ROCK_SHARE = 0.6  # of the objects in a pretraining scene (the rest: distractors)
HUE, GRAYSCALE = 0.5, 0.3  # colour augmentation while pretraining (train.hue_jitter / grayscale)
# One class-agnostic "object" class. Each kind its own class (duck, jenga, ..., rock; as COCO has its own
# classes) gave SimOMD 10-class test AP50 0.236 against 0.286 for one class (same frames, measured): not used.


def cache_dir() -> str:
    return os.environ.get("GAZETEACH_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "gazeteach"))


def views_around(world, names, rng, n: int, min_pixels: int = 150, el_deg=(30, 65), dist=(1.3, 2.2)):
    """n wrist-camera views, each looking at one of ``names`` from a random elevation / azimuth /
    distance; returns images and, per image, {name: box} of the objects visible by min_pixels."""
    from gazeteach.geometry import look_at

    spec = world.cfg.wrist_camera
    uid = {nm: world.objects[nm].uid for nm in names}
    images, boxes = [], []
    for k in range(n):
        nm = names[k % len(names)]
        lo, hi = world.object_aabb(nm)
        c = (lo + hi) / 2
        diag = float(np.linalg.norm(hi - lo))
        el, az = np.radians(rng.uniform(*el_deg)), rng.uniform(0, 2 * np.pi)
        r = rng.uniform(*dist) * max(0.125, diag)
        eye = c + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        rgb, _, seg = world.render(look_at(eye, c + rng.normal(0, 0.01, 3)), spec)
        b = {}
        for n2, u in uid.items():
            m = seg == u
            if m.sum() >= min_pixels:
                rows, cols = np.nonzero(m)
                b[n2] = [float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)]
        images.append(rgb)
        boxes.append(b)
    return images, boxes


def render_pretrain_set(scenes: int = SCENES, views: int = VIEWS_PER_SCENE, seed: int = 0):
    from gazeteach.detector import DetectionSet

    from .world import SimWorld

    rng = np.random.default_rng(seed + 77)
    kinds = sorted(DISTRACTORS)
    imgs, boxes, labels = [], [], []
    for _s in range(scenes):
        w = SimWorld()
        try:
            names = []
            for k in range(int(rng.integers(2, 5))):
                nm = f"d{k}"
                xy, yaw = [float(rng.uniform(0.35, 0.8)), float(rng.uniform(-0.35, 0.35))], float(rng.uniform(-3, 3))
                if rng.uniform() < ROCK_SHARE:
                    w.add_object(nm, "rock", 0, xy, yaw, model=rock(int(rng.integers(1 << 30))))
                else:
                    w.add_distractor(nm, kinds[int(rng.integers(len(kinds)))], xy, yaw)
                names.append(nm)
            w.settle(0.5)
            im, bx = views_around(w, names, rng, views)
        finally:
            w.close()
        for i, b in zip(im, bx):
            imgs.append(i)
            boxes.append(np.array(list(b.values()), np.float32).reshape(-1, 4))
            labels.append(np.ones(len(b), np.int64))
    return DetectionSet(imgs, boxes, labels)


def _pretrain_config(model: str, image_size: int, epochs: int, seed: int):
    from gazeteach.config import TrainConfig

    return TrainConfig(
        model=model,
        image_size=image_size,
        epochs=epochs,
        seed=seed,
        hue_jitter=HUE,
        grayscale=GRAYSCALE,
        transfer="s",
        weights="",
    )


def _file_digest(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def weights_key(model: str, image_size: int, scenes: int, epochs: int, seed: int) -> str:
    """The cache key: every setting and every file that shapes the pretrained weights."""
    from dataclasses import asdict

    import pybullet_data

    import gazeteach.backbone
    import gazeteach.detector

    from . import meshes, objects, world

    detector_dir = os.path.dirname(gazeteach.detector.__file__)  # the package: every module of it
    files = [
        __file__,
        objects.__file__,
        meshes.__file__,
        world.__file__,
        *sorted(os.path.join(detector_dir, f) for f in os.listdir(detector_dir) if f.endswith(".py")),
        gazeteach.backbone.__file__,
    ]
    files += [os.path.join(pybullet_data.getDataPath(), f) for f, _ in sorted(DISTRACTORS.values())]
    if "_lite0" in model:
        files.append(gazeteach.backbone.weights_file("lite0"))
    blob = json.dumps(
        {
            "model": model,
            "image_size": image_size,
            "scenes": scenes,
            "views": VIEWS_PER_SCENE,
            "epochs": epochs,
            "seed": seed,
            "rocks": ROCK_SHARE,
            "distractors": DISTRACTORS,
            "train": asdict(_pretrain_config(model, image_size, epochs, seed)),
            "files": {os.path.basename(f): _file_digest(f) for f in files},
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def weights_path(model: str, image_size: int, scenes: int = SCENES, epochs: int = EPOCHS, seed: int = 0) -> str:
    return os.path.join(
        cache_dir(), "pretrain", f"{model}-{image_size}-{weights_key(model, image_size, scenes, epochs, seed)}.pt"
    )


def pretrained_weights(
    model: str,
    image_size: int,
    scenes: int = SCENES,
    epochs: int = EPOCHS,
    seed: int = 0,
    log=lambda s: None,
    progress=None,
    job=None,
) -> str:
    """The path of the cached pretrained weights for this model, made first when missing (``job``:
    a worker job whose halt stops the pretraining; nothing is cached then)."""
    from gazeteach.detector import DetectionSet, train_detector

    path = weights_path(model, image_size, scenes, epochs, seed)
    if os.path.exists(path):
        return path
    log(
        f"pretraining the detector on {scenes} sim scenes of irrelevant objects ({epochs} epochs; once, then cached "
        f"in {path})"
    )
    ds = render_pretrain_set(scenes, VIEWS_PER_SCENE, seed)
    n_val = max(1, len(ds) // 10)
    val = DetectionSet(ds.images[:n_val], ds.boxes[:n_val], ds.labels[:n_val])
    train = DetectionSet(ds.images[n_val:], ds.boxes[n_val:], ds.labels[n_val:])
    cfg = _pretrain_config(model, image_size, epochs, seed)
    tmp = tempfile.mkdtemp(prefix="gazeteach-pretrain-")
    try:
        res = train_detector(
            train,
            val,
            [{"id": 1, "name": "object"}],
            cfg,
            tmp,
            log=log,
            progress=progress,
            job=_PretrainJob(job) if job is not None else None,
        )
        with open(res["model_path"], "rb") as fh:
            atomic_write_bytes(path, fh.read())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


class _PretrainJob:
    """What the Train leaf's job sees while the pretraining runs inside it: halting still works,
    and the status says "pretraining" (progress and loss curve stay the Train phase's own)."""

    def __init__(self, job):
        self._job = job

    def check(self):
        self._job.check()

    def __setattr__(self, name, value):
        if name == "_job":
            object.__setattr__(self, name, value)
        elif name == "status":
            self._job.status = f"pretraining (first use, cached afterwards): {value}"
