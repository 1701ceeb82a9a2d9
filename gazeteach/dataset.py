"""Labelled dataset of a session: projection labels per frame and the COCO file of all frames.

Used by the Label leaf and by ``gazeteach label DIR`` (relabel a recorded session).
"""
from __future__ import annotations

import io
import os

import numpy as np

from .config import LabelConfig
from .geometry import Intrinsics
from .labels import projection_roi
from .segmentation import mirrored
from .storage import atomic_write_bytes, atomic_write_json, complete_frames, load_depth_m, read_json


def object_dirs(dataset_root: str) -> list[str]:
    """Every recorded object directory (dataset/<class>/<class>NN with an object.json), in
    teaching order."""
    out = []
    if not os.path.isdir(dataset_root):
        return out
    for c in sorted(os.listdir(dataset_root)):
        cdir = os.path.join(dataset_root, c)
        if not os.path.isdir(cdir):
            continue
        for o in sorted(os.listdir(cdir)):
            d = os.path.join(cdir, o)
            if os.path.exists(os.path.join(d, "object.json")):
                out.append(d)
    return sorted(out, key=lambda d: read_json(os.path.join(d, "object.json")).get("order", 0))


def save_cloud(path: str, points: np.ndarray):
    buf = io.BytesIO()
    np.save(buf, np.asarray(points, np.float32))
    atomic_write_bytes(path, buf.getvalue())


def load_object(d: str) -> dict:
    meta = read_json(os.path.join(d, "object.json"))
    meta["cloud"] = np.load(os.path.join(d, "cloud.npy")).astype(float)
    meta["dir"] = d
    return meta


def label_object_dir(d: str, taught: list[dict], cfg: LabelConfig) -> dict:
    """Write roi/NNNN.json for every complete frame of ``d``: one projection label per taught
    object (``taught`` from load_object) that is visible in the frame."""
    if cfg.method != "projection":
        raise ValueError(f"label method {cfg.method!r} is not available yet; use 'projection'")
    K = Intrinsics.from_dict(read_json(os.path.join(d, "camera_info.json")))
    own = os.path.abspath(d)
    n_frames = n_own = 0
    for i in complete_frames(d):
        pose = read_json(os.path.join(d, "pose", f"{i:04d}.json"))
        T = np.asarray(pose["T_base_cam"], float)
        depth = load_depth_m(os.path.join(d, "depth", f"{i:04d}.png"))
        labels = []
        for obj in taught:
            diag = float(np.linalg.norm(np.asarray(obj["aabb_max"]) - np.asarray(obj["aabb_min"])))
            pts = obj["cloud"]
            if cfg.complete_hidden_side and len(pts):
                pts = mirrored(pts, cfg.top_band_m)
            box, info = projection_roi(pts, T, K, depth, cfg.min_visible_points, cfg.occlusion_margin * diag)
            if box is not None:
                labels.append({"class": obj["class"], "object": os.path.relpath(obj["dir"], os.path.dirname(os.path.dirname(own))),
                               "own": os.path.abspath(obj["dir"]) == own, "box": list(box), "visible_points": info["visible"]})
        atomic_write_json(os.path.join(d, "roi", f"{i:04d}.json"), {"method": "projection", "labels": labels})
        n_frames += 1
        n_own += any(l["own"] for l in labels)
    return {"frames": n_frames, "labelled": n_own}


def build_coco(dataset_root: str, categories: list[str] | None = None) -> dict:
    """COCO dict of every labelled frame under dataset_root; file names relative to it."""
    dirs = object_dirs(dataset_root)
    metas = [read_json(os.path.join(d, "object.json")) for d in dirs]
    names = list(categories or [])
    for m in metas:
        if m["class"] not in names:
            names.append(m["class"])
    cat_id = {n: k + 1 for k, n in enumerate(names)}
    images, anns = [], []
    for d, m in zip(dirs, metas):
        K = read_json(os.path.join(d, "camera_info.json"))
        for i in complete_frames(d):
            roi_path = os.path.join(d, "roi", f"{i:04d}.json")
            if not os.path.exists(roi_path):
                continue
            roi = read_json(roi_path)
            img_id = len(images) + 1
            images.append({"id": img_id, "file_name": os.path.relpath(os.path.join(d, "rgb", f"{i:04d}.png"), dataset_root),
                           "width": K["width"], "height": K["height"], "object_dir": os.path.relpath(d, dataset_root),
                           "frame": i})
            for lab in roi["labels"]:
                x0, y0, x1, y1 = lab["box"]
                anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": cat_id[lab["class"]],
                             "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0})
    return {"images": images, "annotations": anns,
            "categories": [{"id": cat_id[n], "name": n, "supercategory": "object"} for n in names]}


def write_coco(dataset_root: str) -> dict:
    coco = build_coco(dataset_root)
    atomic_write_json(os.path.join(dataset_root, "coco.json"), coco)
    return coco


def split_by_object(coco: dict, val_fraction: float):
    """Evenly spaced validation frames from every object's sequence (the seed thinned its
    sequences the same way [seed L3490]); the rest trains."""
    by_obj: dict[str, list[int]] = {}
    for im in coco["images"]:
        by_obj.setdefault(im["object_dir"], []).append(im["id"])
    train, val = [], []
    for ids in by_obj.values():
        n_val = int(round(len(ids) * val_fraction))
        pick = set(np.linspace(0, len(ids) - 1, n_val + 2)[1:-1].round().astype(int).tolist()) if n_val else set()
        for k, i in enumerate(ids):
            (val if k in pick else train).append(i)
    return train, val
