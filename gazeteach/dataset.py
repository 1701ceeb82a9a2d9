"""Labelled dataset of a session: projection labels per frame and the COCO file of all frames.

Used by the Label leaf and by ``gazeteach label DIR`` (relabel a recorded session).
"""

from __future__ import annotations

import io
import os

import numpy as np

from .config import SALIENCY_METHODS, LabelConfig
from .failures import Reason
from .geometry import Intrinsics, box_iou
from .labels import projection_roi
from .segmentation import mirrored
from .storage import atomic_write_bytes, atomic_write_json, complete_frames, encode_png, load_depth_m, read_json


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
    """object.json with the segmented cloud (base_link), moved by its wrist registration when that
    was applied (cloud.npy itself stays as segmented)."""
    meta = read_json(os.path.join(d, "object.json"))
    meta["cloud"] = np.load(os.path.join(d, "cloud.npy")).astype(float)
    reg = meta.get("wrist_registration") or {}
    if reg.get("applied"):
        meta["cloud"] = meta["cloud"] + np.asarray(reg["t"], float)
    hull = os.path.join(d, "hull.npy")
    if (meta.get("hull") or {}).get("ok") and os.path.exists(hull):
        meta["hull_points"] = np.load(hull).astype(float)
    meta["dir"] = d
    return meta


def wrist_views(d: str, frames) -> list[tuple]:
    """(depth m, T_base_cam, intrinsics) of the recorded ``frames`` of object directory ``d``."""
    K = Intrinsics.from_dict(read_json(os.path.join(d, "camera_info.json")))
    return [
        (
            load_depth_m(os.path.join(d, "depth", f"{i:04d}.png")),
            np.asarray(read_json(os.path.join(d, "pose", f"{i:04d}.json"))["T_base_cam"], float),
            K,
        )
        for i in frames
    ]


def hull_object(d: str, cfg: LabelConfig, fresh: bool = False) -> dict | None:
    """The object carved from all its recorded wrist views (gazeteach/multiview.py), once per object:
    its label points in hull.npy, and in object.json's ``hull`` its box, the views used and the
    seconds, or why it fell back to the per-frame labels (``ok`` false, ``why``). Reused unless
    ``fresh``; None when label.refine is not multiview or there is no frame. The prior is the
    object's box (moved by its wrist registration when that was applied); the table is the one the
    wrist sees around it."""
    from .multiview import carve
    from .registration import wrist_points

    if cfg.refine != "multiview":
        return None
    path = os.path.join(d, "object.json")
    meta = read_json(path)
    if meta.get("hull") and not fresh:
        return meta["hull"]
    frames = complete_frames(d)
    if not frames:
        return None
    mv = cfg.multiview
    pick = [frames[int(k)] for k in np.unique(np.linspace(0, len(frames) - 1, min(mv.max_views, len(frames))).round())]
    views = wrist_views(d, pick)
    reg = meta.get("wrist_registration") or {}
    t = np.asarray(reg["t"], float) if reg.get("applied") else np.zeros(3)
    lo, hi = np.asarray(meta["aabb_min"], float) + t, np.asarray(meta["aabb_max"], float) + t
    _, table_z = wrist_points(views, lo, hi, mv.margin_m, mv.above_table_m)
    hull = carve(views, lo, hi, table_z, mv)
    out = {"ok": hull.fallback is None, **hull.info, "table_z": round(float(table_z), 4)}
    if hull.fallback is None:
        out.update(aabb_min=[float(x) for x in hull.lo], aabb_max=[float(x) for x in hull.hi])
        buf = io.BytesIO()
        np.save(buf, hull.label_points().astype(np.float32))
        atomic_write_bytes(os.path.join(d, "hull.npy"), buf.getvalue())
    else:
        out["why"] = hull.fallback
    meta["hull"] = out
    atomic_write_json(path, meta)
    return out


def consistent_boxes(d: str, cfg: LabelConfig, fresh: bool = False) -> dict | None:
    """Where the carving of object directory ``d`` was refused and its frames have saliency labels
    of their own (label.multiview.boxes): one box fitted to those labels (multiview.carve_boxes),
    and every frame whose own box overlaps the fitted box's projection by less than
    ``box_outlier_iou`` gets that projection instead (its saliency box kept as ``saliency_box``).
    The frames that agree keep their own label. Done once, after the per-frame labels are written;
    the outcome in object.json's ``hull["boxes"]`` (``ok``, the frames replaced, or ``why`` not).
    Returns it, or None when there is nothing to do."""
    from .multiview import carve_boxes

    mv = cfg.multiview
    if cfg.refine != "multiview" or not mv.boxes or cfg.method not in SALIENCY_METHODS:
        return None
    path = os.path.join(d, "object.json")
    meta = read_json(path)
    hull = meta.get("hull")
    if not hull or hull.get("ok") or ("boxes" in hull and not fresh):
        return None  # carved from depth, not tried yet, or done
    K = Intrinsics.from_dict(read_json(os.path.join(d, "camera_info.json")))
    frames = []  # (roi path, its contents, the own saliency label, T_base_cam)
    for i in complete_frames(d):
        try:
            roi_path = os.path.join(d, "roi", f"{i:04d}.json")
            roi = read_json(roi_path)
            T = np.asarray(read_json(os.path.join(d, "pose", f"{i:04d}.json"))["T_base_cam"], float)
        except (OSError, ValueError, KeyError):
            continue  # a frame without labels: no box to fit or replace
        own = [lab for lab in roi.get("labels", []) if lab.get("own") and lab.get("method") in SALIENCY_METHODS]
        if own and "fallback" not in own[0]:  # a box of its own, not the projection it fell back to
            frames.append((roi_path, roi, own[0], T))
    pick = np.unique(np.linspace(0, len(frames) - 1, min(mv.max_views, len(frames))).round().astype(int))
    # a frame replaced by a run this one resumes still votes with its own saliency box: the same fit
    views = [(frames[k][2].get("saliency_box", frames[k][2]["box"]), frames[k][3], K) for k in pick] if frames else []
    reg = meta.get("wrist_registration") or {}
    t = np.asarray(reg["t"], float) if reg.get("applied") else np.zeros(3)
    lo, hi = np.asarray(meta["aabb_min"], float) + t, np.asarray(meta["aabb_max"], float) + t
    fit = carve_boxes(views, lo, hi, float(hull["table_z"]), mv)
    out = {"ok": fit.fallback is None, **fit.info}
    if fit.fallback is not None:
        out["why"] = fit.fallback
    else:
        pts, replaced = fit.label_points(), 0
        for roi_path, roi, lab, T in frames:
            proj, _ = projection_roi(pts, T, K, None, 1)
            own_box = lab.get("saliency_box", lab["box"])
            if proj is not None and box_iou(own_box, proj) < mv.box_outlier_iou:
                lab["saliency_box"], lab["box"], lab["replaced_by_fit"] = own_box, list(proj), True
                atomic_write_json(roi_path, roi)
                replaced += 1
        out.update(frames=len(frames), replaced=replaced)
    meta["hull"] = hull | {"boxes": out}
    atomic_write_json(path, meta)
    return out


def register_object(d: str, cfg: LabelConfig, fresh: bool = False) -> dict | None:
    """The object's wrist registration (gazeteach/registration.py) from its first recorded frames,
    kept in object.json; once made it is reused unless ``fresh``. None when label.register.wrist
    is off or the recording has no frame."""
    from .registration import register_to_wrist

    path = os.path.join(d, "object.json")
    meta = read_json(path)
    if not cfg.register.wrist:
        return None
    if meta.get("wrist_registration") and not fresh:
        return meta["wrist_registration"]
    if meta.get("source", "cloud") != "cloud":  # a gaze box or a lifted 2D box: no surface to move onto the views
        reg = {"applied": False, "why": f"the box came from {meta['source']}, not a segmented surface"}
        meta["wrist_registration"] = reg
        atomic_write_json(path, meta)
        return reg
    frames = complete_frames(d)[: cfg.register.views]
    if not frames:
        return None
    views = wrist_views(d, frames)
    cloud = np.load(os.path.join(d, "cloud.npy")).astype(float)
    reg = register_to_wrist(cloud, views, meta["aabb_min"], meta["aabb_max"], cfg)
    meta["wrist_registration"] = reg
    atomic_write_json(path, meta)
    return reg


def object_key(obj_dir: str) -> str:
    """How a label names its object: <class>/<class>NN, relative to the dataset root."""
    d = os.path.abspath(obj_dir)
    return os.path.relpath(d, os.path.dirname(os.path.dirname(d)))


def label_frame(
    rgb,
    depth,
    T_base_cam,
    K: Intrinsics,
    taught: list[dict],
    own_dir: str,
    cfg: LabelConfig,
    reuse: dict | None = None,
    maps: dict | None = None,
) -> list[dict]:
    """Labels of one frame: one per taught object (``taught`` from load_object) in view.

    An object is in view when its projection label exists (enough unoccluded cloud points in
    the image); projection is also the box of the ``projection`` method. The saliency methods
    box the Otsu foreground of the GA-/DGA-GBVS map started from the object's own gaze points
    seen from this frame. Where that has no box (no gaze point in view, a flat map) the label
    falls back to the projection box and says so (``fallback``), so no frame loses its label.
    ``rgb``: the image or a callable returning it (loaded only when needed). ``reuse``:
    labels already made for this frame, by (object, method), e.g. online during Record. ``maps``:
    filled with the saliency map made for each object's label, by object key."""
    from .labels import gaze_in_view, saliency_roi

    own = os.path.abspath(own_dir)
    labels = []
    for obj in taught:
        diag = float(np.linalg.norm(np.asarray(obj["aabb_max"]) - np.asarray(obj["aabb_min"])))
        pts = obj["cloud"]
        measured = obj.get("source", "cloud") == "cloud"  # proposals: samples of a lifted box, not a surface
        hull = obj.get("hull_points") if cfg.refine == "multiview" else None
        if hull is not None:  # one shape from every view: its projection is the label (gazeteach/multiview.py)
            pts = hull
        elif cfg.mirror_cloud and len(pts) and measured:
            pts = mirrored(pts)
        box, info = projection_roi(pts, T_base_cam, K, depth, cfg.min_visible_points, cfg.occlusion_margin * diag)
        if box is None:
            continue
        key = object_key(obj["dir"])
        lab = {
            "class": obj["class"],
            "object": key,
            "own": os.path.abspath(obj["dir"]) == own,
            "box": list(box),
            "method": "projection" if hull is None else "multiview",
            "visible_points": info["visible"],
        }
        if lab["own"] and depth is not None and measured:  # is the object still where it was segmented?
            from .labels import free_space_fraction

            fs = free_space_fraction(obj["cloud"], T_base_cam, K, depth, cfg.moved_gap_m)
            lab["free_space"] = round(fs, 3)
            if fs > cfg.moved_fraction:
                lab["moved"] = True
        if cfg.method != "projection" and hull is None:
            done = (reuse or {}).get((key, cfg.method))
            if done is not None:
                lab.update(
                    box=done["box"],
                    method=done["method"],
                    **({"fallback": done["fallback"]} if "fallback" in done else {}),
                )
            else:
                if callable(rgb):  # loaded once, for the first object that needs it
                    rgb = rgb()
                gaze = gaze_in_view(obj.get("gaze_points") or [], T_base_cam, K)
                sbox, sinfo = saliency_roi(rgb, gaze, cfg.method, cfg)
                if maps is not None and "map" in sinfo:
                    maps[key] = sinfo["map"]
                if sbox is None:
                    lab["fallback"] = sinfo["reason"]
                else:
                    lab.update(box=[float(x) for x in sbox], method=cfg.method)
        labels.append(lab)
    return labels


def write_saliency(obj_dir: str, index: int, m) -> str | None:
    """The saliency map an object's own label was made from, as ``saliency/NNNN.png`` (8 bits, the
    map's lattice, about 1 kB: what the 3D view shows on the wrist frame); nothing without a map."""
    if m is None:
        return None
    path = os.path.join(obj_dir, "saliency", f"{index:04d}.png")
    atomic_write_bytes(path, encode_png(np.round(255.0 * np.clip(np.asarray(m, float), 0.0, 1.0)).astype(np.uint8)))
    return path


def _reusable(roi_path: str, method: str) -> dict:
    if method == "projection" or not os.path.exists(roi_path):
        return {}
    try:
        roi = read_json(roi_path)
    except (OSError, ValueError):
        return {}
    # a label of that method, or its projection fallback; never a multi-view one (label.refine)
    labels = [l for l in roi.get("labels", []) if l.get("method") == method or "fallback" in l]
    return {(l["object"], method): l for l in labels if roi.get("method") == method}


def label_object_dir(d: str, taught: list[dict], cfg: LabelConfig, fresh: bool = False) -> dict:
    """Write roi/NNNN.json for every complete frame of ``d``: one label per taught object
    (``taught`` from load_object) that is visible in the frame. Saliency labels already in a
    frame's file (written online during Record, or by an earlier Label) are kept unless
    ``fresh``."""
    from .config import LABEL_METHODS
    from .storage import load_rgb

    if cfg.method not in LABEL_METHODS:
        raise ValueError(f"unknown label method {cfg.method!r}; use one of {', '.join(LABEL_METHODS)}")
    K = Intrinsics.from_dict(read_json(os.path.join(d, "camera_info.json")))
    n_frames = n_own = n_fallback = n_moved = 0
    first_moved = None
    own_key = object_key(d)
    for i in complete_frames(d):
        pose = read_json(os.path.join(d, "pose", f"{i:04d}.json"))
        T = np.asarray(pose["T_base_cam"], float)
        depth = load_depth_m(os.path.join(d, "depth", f"{i:04d}.png"))
        roi_path = os.path.join(d, "roi", f"{i:04d}.json")
        reuse = {} if fresh else _reusable(roi_path, cfg.method)
        rgb_path = os.path.join(d, "rgb", f"{i:04d}.png")
        maps = {}
        labels = label_frame(lambda path=rgb_path: load_rgb(path), depth, T, K, taught, d, cfg, reuse, maps)
        write_saliency(d, i, maps.get(own_key))
        atomic_write_json(roi_path, {"method": cfg.method, "labels": labels})
        n_frames += 1
        n_own += any(l["own"] for l in labels)
        n_fallback += sum(1 for l in labels if l["own"] and "fallback" in l)
        if any(l["own"] and l.get("moved") for l in labels):
            n_moved += 1
            first_moved = i if first_moved is None else first_moved
    return {"frames": n_frames, "labelled": n_own, "fallback": n_fallback, "moved": n_moved, "first_moved": first_moved}


def label_dataset(dataset_root: str, cfg: LabelConfig, fresh: bool = False, check=None, progress=None) -> dict:
    """The Label phase on every completely recorded object of ``dataset_root``, in its order: each
    object's wrist registration and multi-view shape (label.refine multiview), then every object's
    frames labelled (each frame holds one label per taught object in view), then, where the carving
    was refused, the saliency boxes made consistent by one fitted box; then the COCO file. Made again
    when ``fresh`` (the settings may have changed), else what a killed run made is reused.
    ``check()`` is called between steps (a job's cancel point), ``progress(share)`` after each
    object's labels. Returns, by object directory relative to the root: its ``labels`` summary
    (label_object_dir's) and its ``registration``, ``hull`` and ``boxes`` outcomes (None when not
    made); and the COCO file's ``images`` and ``annotations`` counts."""
    check = check or (lambda: None)
    dirs = [
        d for d in object_dirs(dataset_root) if read_json(os.path.join(d, "object.json")).get("status") == "complete"
    ]
    out = {os.path.relpath(d, dataset_root): {} for d in dirs}
    for d in dirs:  # where the wrist saw each object, its shape from every view: made once, kept in object.json
        o = out[os.path.relpath(d, dataset_root)]
        o["registration"] = register_object(d, cfg, fresh=fresh)
        check()
        o["hull"] = hull_object(d, cfg, fresh=fresh)
    taught = [load_object(d) for d in dirs]
    for k, t in enumerate(taught):
        check()
        out[os.path.relpath(t["dir"], dataset_root)]["labels"] = label_object_dir(t["dir"], taught, cfg, fresh=fresh)
        if progress is not None:
            progress((k + 1) / len(taught))
    for t in taught:  # where the carving was refused: the saliency boxes made consistent by one fitted box
        check()
        out[os.path.relpath(t["dir"], dataset_root)]["boxes"] = consistent_boxes(t["dir"], cfg, fresh=fresh)
    coco = write_coco(dataset_root)
    return {"objects": out, "images": len(coco["images"]), "annotations": len(coco["annotations"])}


def labels_verdict(own: dict) -> tuple[str, Reason | None, str]:
    """What one object's labels (``label_object_dir``'s summary) come to: ("ok", None, ""), ("warn",
    None, text) when it moved part way through the recording (the later frames are kept but not
    trained on), or ("fail", reason, text) when no frame shows it, or every frame shows empty space
    where it was (it moved before the recording, during all of it, or the body camera is off)."""
    if not own:
        return "ok", None, ""
    total, n = own.get("labelled", 0), own.get("moved", 0)
    if total == 0:
        return "fail", Reason.NO_LABELS, "the object was not visible in any recorded frame"
    if not n:
        return "ok", None, ""
    if n >= total and own.get("first_moved") == 0:  # from the first frame on: never where the robot put it
        return (
            "fail",
            Reason.OBJECT_MOVED,
            f"all {total} recorded frames show empty space where I placed the object: it moved before "
            "the recording, or the body camera's calibration puts it centimetres off. The frames are kept "
            "but not trained on; check the body camera's calibration, then teach it again",
        )
    text = (
        f"the object seems to have moved during the recording: from frame {own['first_moved']}, {n} of "
        f"{total} frames show empty space where it was. Those frames are kept but not trained on"
    )
    if n >= total:
        return "fail", Reason.OBJECT_MOVED, text + "; teach it again without touching it"
    return "warn", None, text


class OnlineLabeller:
    """Saliency labels of the object being recorded, made while the arm moves: ``submit`` hands
    a captured frame to a background thread that writes roi/NNNN.json. The queue is short; a
    frame that finds it full is skipped (the labeller is not keeping up) and left to Label,
    which reuses the labels made here and computes the rest."""

    def __init__(self, obj: dict, cfg: LabelConfig):
        import queue
        import threading

        self.obj, self.cfg = obj, cfg
        self.q = queue.Queue(maxsize=max(1, cfg.online_queue))
        self.done = self.skipped = 0
        self.seconds = 0.0
        self.error: Exception | None = None
        self._t = threading.Thread(target=self._run, name="online-labeller", daemon=True)
        self._t.start()

    def submit(self, index: int, frame) -> bool:
        import queue

        try:
            self.q.put_nowait((index, frame))
            return True
        except queue.Full:
            self.skipped += 1
            return False

    def _run(self):
        import time

        while True:
            item = self.q.get()
            if item is None:
                return
            index, f = item
            t0 = time.perf_counter()
            try:
                maps = {}
                labels = label_frame(
                    f.rgb, f.depth, f.T_base_cam, f.intrinsics, [self.obj], self.obj["dir"], self.cfg, None, maps
                )
                write_saliency(self.obj["dir"], index, maps.get(object_key(self.obj["dir"])))
                atomic_write_json(
                    os.path.join(self.obj["dir"], "roi", f"{index:04d}.json"),
                    {"method": self.cfg.method, "online": True, "labels": labels},
                )
                self.done += 1
            except Exception as e:  # a failed online label is redone by Label; keep the first error
                self.error = self.error or e
            self.seconds += time.perf_counter() - t0

    def close(self, timeout: float = 30.0) -> dict:
        self.q.put(None)
        self._t.join(timeout)
        return {
            "online": self.done,
            "skipped": self.skipped,
            "ms_per_frame": round(1000 * self.seconds / max(1, self.done), 1),
            "error": None if self.error is None else str(self.error),
        }


def build_coco(dataset_root: str, categories: list[str] | None = None) -> dict:
    """COCO dict of every labelled frame under dataset_root; file names relative to it."""
    dirs = object_dirs(dataset_root)
    metas = [read_json(os.path.join(d, "object.json")) for d in dirs]
    keep = [k for k, m in enumerate(metas) if m.get("status") == "complete"]  # not cut or stopped recordings
    dirs, metas = [dirs[k] for k in keep], [metas[k] for k in keep]
    names = list(categories or [])
    for m in metas:
        if m["class"] not in names:
            names.append(m["class"])
    cat_id = {n: k + 1 for k, n in enumerate(names)}
    images, anns = [], []
    for d in dirs:
        K = read_json(os.path.join(d, "camera_info.json"))
        for i in complete_frames(d):
            roi_path = os.path.join(d, "roi", f"{i:04d}.json")
            if not os.path.exists(roi_path):
                continue
            roi = read_json(roi_path)
            if any(lab.get("own") and lab.get("moved") for lab in roi["labels"]):
                continue  # the object had moved: its box would teach the wrong place
            img_id = len(images) + 1
            images.append(
                {
                    "id": img_id,
                    "file_name": os.path.relpath(os.path.join(d, "rgb", f"{i:04d}.png"), dataset_root),
                    "width": K["width"],
                    "height": K["height"],
                    "object_dir": os.path.relpath(d, dataset_root),
                    "frame": i,
                }
            )
            for lab in roi["labels"]:
                x0, y0, x1, y1 = lab["box"]
                anns.append(
                    {
                        "id": len(anns) + 1,
                        "image_id": img_id,
                        "category_id": cat_id[lab["class"]],
                        "bbox": [x0, y0, x1 - x0, y1 - y0],
                        "area": (x1 - x0) * (y1 - y0),
                        "iscrowd": 0,
                        "own": bool(lab.get("own", False)),  # the frame's own object (its crop is chosen on it)
                    }
                )
    return {
        "images": images,
        "annotations": anns,
        "categories": [{"id": cat_id[n], "name": n, "supercategory": "object"} for n in names],
    }


def write_coco(dataset_root: str) -> dict:
    coco = build_coco(dataset_root)
    atomic_write_json(os.path.join(dataset_root, "coco.json"), coco)
    return coco


def validation_stretch(n: int, val_fraction: float) -> range:
    """The validation frames of one sweep of ``n`` frames: one contiguous stretch of
    round(n * val_fraction) frames in its middle. Evenly spaced frames (what the seed did to thin
    its sequences [seed L3490]) sit between training frames a few degrees away and are
    near-duplicates of them; a stretch has training neighbours only at its two ends."""
    k = int(round(n * val_fraction))
    if k <= 0 or n < 2:
        return range(0)
    k = min(k, n - 1)
    start = (n - k) // 2
    return range(start, start + k)


def split_by_object(coco: dict, val_fraction: float):
    """Per object (in recording order), a contiguous stretch of its sweep validates
    (validation_stretch); the rest trains."""
    by_obj: dict[str, list[int]] = {}
    for im in coco["images"]:
        by_obj.setdefault(im["object_dir"], []).append(im["id"])
    train, val = [], []
    for ids in by_obj.values():
        pick = set(validation_stretch(len(ids), val_fraction))
        for k, i in enumerate(ids):
            (val if k in pick else train).append(i)
    return train, val


def thin_learned(coco: dict, ids: list[int], learned: set, stride: int) -> list[int]:
    """``ids`` with only every ``stride``-th frame (in recording order, from the first) of the
    objects in ``learned`` (object_dir names); the other objects keep every frame. Rehearsal for a
    warm-started training: the objects the previous model learned are seen again at equidistant
    frames, as the seed thinned its sequences for its Table C [seed L3490]."""
    if stride <= 1 or not learned:
        return list(ids)
    obj = {im["id"]: im["object_dir"] for im in coco["images"]}
    seen: dict[str, int] = {}
    out = []
    for i in ids:
        d = obj[i]
        if d in learned:
            k = seen.get(d, 0)
            seen[d] = k + 1
            if k % stride:
                continue
        out.append(i)
    return out
