"""Instant recognition: what the robot can find as soon as an object is labelled, before any
training.

A **bank** of ImageNet features: the labelled box of every ``stride``-th frame of each taught
object, cropped with a margin, resized, and pooled by the EfficientNet-Lite0 classifier's body
(gazeteach/backbone.py: the same ImageNet weights the detector starts from), L2-normalised.
Recognition takes class-agnostic box **proposals** (OpenCV's selective search, fast mode, on the
image), pools each the same way, and scores each class by the mean cosine similarity of the
proposal to its ``k`` nearest bank crops of that class; the best class wins, a proposal below
``unknown_below`` is "unknown" (not reported), and class-wise NMS keeps the best box per object.

Choices, measured once by hand on a quick-scenario session's labelled frames (mug, ball) against its
16 views of unseen instances (bench teaching reports ``proto_map50`` of every session):
- proposals: selective search, because the alternative the issue names, the sim-objectness
  pretrained RPN, exists only after the sim pretraining (minutes, cached) that train.transfer s
  sessions never make; selective search needs nothing learned. 300 proposals at 96 px crops gave
  unseen mAP50 0.908 (mAP 0.749); 100 at 64 px 0.884 (0.569).
- nearest crops (k = 3) rather than one mean prototype per class: an object looks different from
  each side of the sweep; a class mean blurs them (our choice, not measured against it).
"""

from __future__ import annotations

import io
import os
import threading
from dataclasses import dataclass

import numpy as np

from .storage import atomic_write_bytes

MIN_FRAMES = 10  # labelled frames of an object below which it is not in the bank yet (the bound)


class PrototypeError(ValueError):
    pass


@dataclass
class ProtoConfig:
    stride: int = 3  # every n-th labelled frame of an object into the bank (~45 of a 3 Hz sweep's 135)
    crop_px: int = 96  # side the crops are resized to (96: mAP50 0.908 against 0.884 at 64, above)
    margin: float = 0.1  # the box widened by this share of its size on each side (our choice)
    proposals: int = 300  # selective search boxes scored per image (above)
    min_box_px: int = 12  # proposals narrower or lower than this are dropped (the smallest labels are ~20 px)
    k: int = 3  # nearest bank crops per class a proposal is scored against
    # cosine similarity under which a proposal is unknown: a mug bank scored other views of the mug 0.88-0.93, views
    # of untaught ball, box, banana instances and the distractors beside them at most 0.41 (measured)
    unknown_below: float = 0.5
    nms_iou: float = 0.3  # class-wise NMS of the scored proposals (our choice)
    max_detections: int = 10


_NET = {}
_NET_LOCK = threading.Lock()


def _net():
    """The ImageNet classifier whose pooled features the bank holds, built once per process
    (``warm_up`` builds it at the start of a session, so the first bank does not wait). The lock:
    the bank's job thread and a detect call may both ask first."""
    with _NET_LOCK:
        if "m" not in _NET:
            from .backbone import classifier

            _NET["m"] = classifier("lite0")
        return _NET["m"]


def warm_up():
    """Build the network now (at a session's setup), so the first bank does not wait for it."""
    _net()


def _crop(img: np.ndarray, box, margin: float) -> np.ndarray:
    x0, y0, x1, y1 = [float(v) for v in box]
    w, h = x1 - x0, y1 - y0
    x0, y0 = max(0, int(x0 - margin * w)), max(0, int(y0 - margin * h))
    x1, y1 = min(img.shape[1], int(np.ceil(x1 + margin * w))), min(img.shape[0], int(np.ceil(y1 + margin * h)))
    return img[y0 : max(y1, y0 + 1), x0 : max(x1, x0 + 1)]


def _xyxy(key) -> list:
    x, y, w, h = key[1:5]
    return [x, y, x + w, y + h]


def features(img: np.ndarray, boxes, cfg: ProtoConfig, batch: int = 64) -> np.ndarray:
    """(N, 1280) L2-normalised pooled features of the ``boxes`` of ``img`` (RGB uint8)."""
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    return features_of_crops([_crop(img, b, cfg.margin) for b in boxes], cfg, batch)


def features_of_crops(crops: list, cfg: ProtoConfig, batch: int = 64) -> np.ndarray:
    import cv2
    import torch

    from .backbone import MEAN, STD

    if not len(crops):
        return np.zeros((0, 1280), np.float32)
    s = cfg.crop_px
    crops = [cv2.resize(c, (s, s), interpolation=cv2.INTER_AREA) for c in crops]
    out = []
    m = _net()
    with torch.no_grad():
        for i in range(0, len(crops), batch):
            x = torch.from_numpy(np.stack(crops[i : i + batch]).astype(np.float32) / 255.0).permute(0, 3, 1, 2)
            x = (x - MEAN[0]) / STD[0]
            f = m.forward_head(m.forward_features(x), pre_logits=True)
            out.append(torch.nn.functional.normalize(f, dim=1).numpy())
    return np.concatenate(out).astype(np.float32)


def build_bank(coco: dict, dataset: str, cfg: ProtoConfig, job=None, cache: dict | None = None) -> dict:
    """The bank of the labelled frames of ``coco`` (the frame's own object's box; every
    ``stride``-th frame of each object). Objects with fewer than MIN_FRAMES labelled frames are
    left out and named in ``too_few``. ``cache``: features by (file, box) from an earlier bank of
    the session, so each object's crops are pooled once."""
    cache = {} if cache is None else cache
    from .storage import load_rgb

    own = {}
    for a in coco["annotations"]:
        if a.get("own", True):
            own[a["image_id"]] = a
    by_obj: dict[str, list] = {}
    for im in coco["images"]:
        if im["id"] in own:
            by_obj.setdefault(im["object_dir"], []).append(im)
    names = {c["id"]: c["name"] for c in coco["categories"]}
    feats, labels, objects, too_few = [], [], [], []
    for obj, ims in by_obj.items():
        if len(ims) < MIN_FRAMES:
            too_few.append({"object": obj, "frames": len(ims)})
            continue
        picked = ims[:: cfg.stride]
        keys = []
        for im in picked:
            x, y, w, h = own[im["id"]]["bbox"]
            keys.append((im["file_name"], x, y, w, h, cfg.crop_px, cfg.margin))
        todo = [(im, k) for im, k in zip(picked, keys) if k not in cache]
        for i in range(0, len(todo), 16):  # pooled in batches; the job can stop between them
            if job is not None:
                job.check()
            chunk = todo[i : i + 16]
            crops = [_crop(load_rgb(os.path.join(dataset, im["file_name"])), _xyxy(k), cfg.margin) for im, k in chunk]
            f = features_of_crops(crops, cfg)
            for (_, k), v in zip(chunk, f):
                cache[k] = v
        feats += [cache[k] for k in keys]
        labels += [own[im["id"]]["category_id"] for im in picked]
        objects.append(obj)
    return {
        "features": np.array(feats, np.float32).reshape(-1, 1280),
        "labels": np.array(labels, np.int64),
        "categories": [{"id": k, "name": n} for k, n in names.items() if k in set(labels)],
        "objects": objects,
        "too_few": too_few,
    }


def save_bank(path: str, bank: dict, cfg: ProtoConfig) -> str:
    import json

    buf = io.BytesIO()
    meta = {k: bank[k] for k in ("categories", "objects", "too_few")} | {"config": cfg.__dict__}
    np.savez(buf, features=bank["features"], labels=bank["labels"], meta=np.array(json.dumps(meta)))
    atomic_write_bytes(path, buf.getvalue())  # complete or absent: a reader never loads half a bank
    return path


class PrototypeRecogniser:
    """Detections from a saved bank: ``predict(images)`` as detector.predict gives them."""

    def __init__(self, path: str):
        import json

        with np.load(path) as z:
            self.features, self.labels = z["features"], z["labels"]
            meta = json.loads(str(z["meta"]))
        self.categories, self.objects, self.too_few = meta["categories"], meta["objects"], meta["too_few"]
        self.cfg = ProtoConfig(**meta["config"])
        if not len(self.labels):
            raise PrototypeError(
                f"{path} holds no object yet (each needs {MIN_FRAMES} labelled frames; "
                f"too few: {', '.join(t['object'] for t in self.too_few) or 'none'})"
            )
        self.classes = np.unique(self.labels)

    def describe(self) -> str:
        names = ", ".join(c["name"] for c in self.categories)
        msg = f"I can recognise {names} from what you showed me"
        if len(self.classes) == 1:
            msg += " (one class: anything else that looks like it is taken for it, or is unknown)"
        if self.too_few:
            msg += "; not yet " + ", ".join(f"{t['object']} ({t['frames']} frames)" for t in self.too_few)
        return msg

    def proposals(self, img: np.ndarray) -> np.ndarray:
        import cv2

        cv2.setNumThreads(1)
        ss = cv2.ximgproc.segmentation.createSelectiveSearchSegmentation()
        ss.setBaseImage(np.ascontiguousarray(img[:, :, ::-1]))
        ss.switchToSelectiveSearchFast()
        r = ss.process()[: self.cfg.proposals]
        bx = np.array([[x, y, x + w, y + h] for x, y, w, h in r], np.float32).reshape(-1, 4)
        wh = bx[:, 2:] - bx[:, :2]
        keep = (wh.min(1) >= self.cfg.min_box_px) & (wh[:, 0] < 0.9 * img.shape[1]) & (wh[:, 1] < 0.9 * img.shape[0])
        return bx[keep]

    def class_scores(self, f: np.ndarray) -> np.ndarray:
        """(rows, classes): each feature row's mean cosine to each class's k nearest bank crops."""
        sim = f @ self.features.T
        return np.stack([np.sort(sim[:, self.labels == c], axis=1)[:, -self.cfg.k :].mean(1) for c in self.classes], 1)

    def score(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per feature row: (best class id, its score)."""
        per = self.class_scores(f)
        return self.classes[per.argmax(1)], per.max(1)

    def predict(self, images, score_threshold: float | None = None) -> list[dict]:
        import torch
        import torchvision

        t = self.cfg.unknown_below if score_threshold is None else max(score_threshold, self.cfg.unknown_below)
        out = []
        for img in images:
            bx = self.proposals(img)
            lab, sc = self.score(features(img, bx, self.cfg)) if len(bx) else (np.zeros(0, int), np.zeros(0))
            keep = sc >= t
            bx, lab, sc = bx[keep], lab[keep], sc[keep].astype(np.float32)
            if len(bx):
                k = torchvision.ops.batched_nms(
                    torch.from_numpy(bx), torch.from_numpy(sc), torch.from_numpy(lab), self.cfg.nms_iou
                )
                k = k.numpy()[: self.cfg.max_detections]
                bx, lab, sc = bx[k], lab[k], sc[k]
            out.append({"boxes": bx.reshape(-1, 4), "labels": np.asarray(lab, np.int64), "scores": sc})
        return out


def rescore(recogniser: PrototypeRecogniser, images, detections: list[dict]) -> list[dict]:
    """A trained detector's detections re-scored by the bank (a second stage): each box's score
    becomes the geometric mean of the detector's score and the bank's score for the box's class
    (mean cosine to its k nearest crops, 0 below zero). bench teaching measures whether it helps
    (``rescored_map50``); redetection uses it where learn.rescore says so (``load_recogniser``)."""
    out = []
    for img, d in zip(images, detections):
        bx = np.asarray(d["boxes"], np.float32).reshape(-1, 4)
        if not len(bx):
            out.append(d)
            continue
        per = recogniser.class_scores(features(img, bx, recogniser.cfg))
        col = {int(c): k for k, c in enumerate(recogniser.classes)}
        lab = np.asarray(d["labels"], np.int64)
        p = np.array([per[i, col[int(c)]] if int(c) in col else 0.0 for i, c in enumerate(lab)], np.float32)
        sc = np.sqrt(np.asarray(d["scores"], np.float32) * np.clip(p, 0.0, 1.0))
        out.append({"boxes": bx, "labels": lab, "scores": sc.astype(np.float32)})
    return out


def load_recogniser(path: str, rescore_with: str | None = None):
    """What ``path`` holds, as (predict(images, score_threshold) -> detections, categories): a
    trained detector (.pt) or a prototype bank (.npz). ``rescore_with`` (a bank, for a detector):
    the detector's boxes re-scored by it (``rescore``); the score threshold then applies to the
    detector's own scores, before the second stage."""
    if path.endswith(".npz"):
        r = PrototypeRecogniser(path)
        return r.predict, r.categories
    from .detector import load_model, predict

    model, meta = load_model(path)
    bank = PrototypeRecogniser(rescore_with) if rescore_with else None

    def run(images, score_threshold=0.05):
        det = predict(model, images, score_threshold=score_threshold)
        return rescore(bank, images, det) if bank is not None else det

    return run, meta["categories"]


def newest_bank(session_dir: str) -> str | None:
    """The session's newest prototype bank (model/prototypes/after_object_NN.npz), or None."""
    root = os.path.join(session_dir, "model", "prototypes")
    banks = sorted(x for x in os.listdir(root) if x.endswith(".npz")) if os.path.isdir(root) else []
    return os.path.join(root, banks[-1]) if banks else None


def best_model(session_dir: str) -> str | None:
    """The best model a session has now: its newest trained detector that landed (result.json, or
    the metrics.json a training in the dialogue writes last), else its newest prototype bank."""
    root = os.path.join(session_dir, "model")
    if not os.path.isdir(root):
        return None
    for d in sorted((x for x in os.listdir(root) if x.startswith("after_object_")), reverse=True):
        p = os.path.join(root, d)
        done = os.path.exists(os.path.join(p, "result.json")) or os.path.exists(os.path.join(p, "metrics.json"))
        if done and os.path.exists(os.path.join(p, "best.pt")):
            return os.path.join(p, "best.pt")
    return newest_bank(session_dir)
