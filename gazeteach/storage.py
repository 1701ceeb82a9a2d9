"""The session directory: atomic writes, the per-object frame layout, a background frame writer.

Layout (like the original's ``<class>/<class>NN/{rgb,depth,roi,tf}``, ARCHITECTURE.md "Data"):

    DIR/manifest.json                      session: config, backend, objects, state
    DIR/status.jsonl                       one line per tick (tree statuses)
    DIR/dataset/<class>/<class>NN/
        object.json                        class, boxes, gaze, segmentation summary
        cloud.npy                          segmented cloud (base_link, metres)
        camera_info.json                   wrist camera intrinsics
        rgb/NNNN.png  depth/NNNN.png       colour; depth as 16-bit PNG in millimetres (0 = none)
        pose/NNNN.json                     T_base_cam at the frame's stamp; written last = frame complete
        roi/NNNN.json                      label (x0, y0, x1, y1) and how it was made
        saliency/NNNN.png                  the saliency map of a saliency label (8 bits, the map's lattice)
        gt/NNNN.json                       simulator ground truth (sim only; used for reports)
    DIR/dataset/coco.json                  every labelled frame, COCO format
    DIR/model/                             checkpoints, best.pt, metrics.json
    DIR/report.json
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import shutil
import threading

import numpy as np

from .names import safe_dirname


class StorageError(Exception):
    pass


_write_check = None


def set_write_check(fn):
    """``fn(path, n_bytes)`` runs before every write and may raise OSError (the simulation's
    full-disk fault, sim/faults.py); None removes it."""
    global _write_check
    _write_check = fn


def atomic_write_bytes(path: str, data: bytes):
    """Temp file in the same directory, fsync, rename: a reader sees the old file or the new one."""
    d = os.path.dirname(path) or "."
    os.makedirs(d, exist_ok=True)
    tmp = os.path.join(d, f".{os.path.basename(path)}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        if _write_check is not None:
            _write_check(path, len(data))
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise StorageError(f"could not write {path}: {e.strerror or e}; free disk space or choose another --out") from e


def atomic_write_json(path: str, obj):
    atomic_write_bytes(path, (json.dumps(obj, indent=1, default=_json_default) + "\n").encode())


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_json(path: str):
    with open(path) as fh:
        return json.load(fh)


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    arr = img[:, :, ::-1] if img.ndim == 3 else img
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(arr))
    if not ok:
        raise StorageError("PNG encoding failed")
    return buf.tobytes()


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    d = np.nan_to_num(np.asarray(depth, float), nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.round(d * 1000.0), 0, 65535).astype(np.uint16)


def load_rgb(path: str) -> np.ndarray:
    import cv2

    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise StorageError(f"cannot read image {path}")
    return img[:, :, ::-1].copy()


def load_depth_m(path: str) -> np.ndarray:
    import cv2

    d = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if d is None:
        raise StorageError(f"cannot read depth {path}")
    return d.astype(np.float32) / 1000.0


class Session:
    def __init__(self, root: str, overwrite: bool = False, resume: bool = False):
        """A new session directory; ``resume``: open an existing one as it is (nothing deleted)."""
        self.root = os.path.abspath(root)
        if resume:
            if not os.path.exists(os.path.join(self.root, "manifest.json")):
                raise StorageError(f"{self.root} is not a gazeteach session (no manifest.json); nothing to resume")
        elif os.path.exists(self.root) and os.listdir(self.root):
            if not overwrite:
                raise StorageError(
                    f"{self.root} exists and is not empty; pass --overwrite to replace it or choose another --out"
                )
            if not os.path.exists(os.path.join(self.root, "manifest.json")):
                raise StorageError(f"{self.root} is not a gazeteach session (no manifest.json); refusing to delete it")
            shutil.rmtree(self.root)
        os.makedirs(self.root, exist_ok=True)
        self.dataset = os.path.join(self.root, "dataset")
        os.makedirs(self.dataset, exist_ok=True)

    def path(self, *parts) -> str:
        return os.path.join(self.root, *parts)

    def new_object_dir(self, class_name: str) -> str:
        """``dataset/<class>/<class>NN``, the next free NN (a new one for every taught object)."""
        slug = safe_dirname(class_name)
        base = os.path.join(self.dataset, slug)
        os.makedirs(base, exist_ok=True)
        for k in range(1000):
            d = os.path.join(base, f"{slug}{k:02d}")
            try:
                os.makedirs(d)
                for sub in ("rgb", "depth", "pose", "roi", "gt"):
                    os.makedirs(os.path.join(d, sub))
                return d
            except FileExistsError:
                continue
        raise StorageError(f"too many objects of class {class_name!r}")


def complete_frames(obj_dir: str) -> list[int]:
    """Indices of frames whose files are all there (the pose file is written last)."""
    out = []
    pose_dir = os.path.join(obj_dir, "pose")
    if not os.path.isdir(pose_dir):
        return out
    for f in sorted(os.listdir(pose_dir)):
        if f.endswith(".json") and not f.startswith("."):
            i = int(f[:-5])
            if all(os.path.exists(os.path.join(obj_dir, s, f"{i:04d}.png")) for s in ("rgb", "depth")):
                out.append(i)
    return out


def verify_frames(obj_dir: str) -> dict:
    """Every frame of an object checked against the checksums in its pose file (written last):
    ``complete`` (all files there, checksums match), ``corrupt`` (a file differs from what was
    written, or a pose file cannot be read), ``partial`` (files of a frame whose pose file was never
    written: the write was interrupted; not part of the recording)."""
    out = {"complete": [], "corrupt": [], "partial": []}
    poses = set()
    pose_dir = os.path.join(obj_dir, "pose")
    for f in sorted(os.listdir(pose_dir)) if os.path.isdir(pose_dir) else []:
        if not f.endswith(".json") or f.startswith(".") or not f[:-5].isdigit():
            continue
        i = int(f[:-5])
        poses.add(i)
        try:
            sums = read_json(os.path.join(pose_dir, f)).get("sha256")
            ok = True
            for sub in ("rgb", "depth"):
                with open(os.path.join(obj_dir, sub, f"{i:04d}.png"), "rb") as fh:
                    if sums is not None and hashlib.sha256(fh.read()).hexdigest() != sums[sub]:
                        ok = False
        except (OSError, ValueError, TypeError, KeyError, AttributeError):  # unreadable or not what was written
            ok = False
        out["complete" if ok else "corrupt"].append(i)
    for sub in ("rgb", "depth"):
        d = os.path.join(obj_dir, sub)
        for f in os.listdir(d) if os.path.isdir(d) else []:
            if f.endswith(".png") and not f.startswith(".") and f[:-4].isdigit() and int(f[:-4]) not in poses:
                out["partial"].append(int(f[:-4]))
    out["partial"] = sorted(set(out["partial"]))
    return out


def frame_digests(session_root: str) -> dict:
    """{(object dir relative to the session, "rgb" | "depth", frame): SHA-256 of the file} for every
    complete frame of a session: what a resume must leave as it was."""
    import glob

    out = {}
    for d in glob.glob(os.path.join(session_root, "dataset", "*", "*")):
        for i in complete_frames(d):
            for sub in ("rgb", "depth"):
                with open(os.path.join(d, sub, f"{i:04d}.png"), "rb") as fh:
                    out[(os.path.relpath(d, session_root), sub, i)] = hashlib.sha256(fh.read()).hexdigest()
    return out


class FrameWriter:
    """Writes recorded frames on a background thread (PNG encoding is slower than a tick).

    ``put`` never blocks the tick for long (bounded queue); ``close`` writes what is queued;
    a write error is kept and re-raised by ``check``/``close`` so Record can fail with it.
    """

    def __init__(self, obj_dir: str, max_queue: int = 64, written: int = 0):
        self.dir = obj_dir
        self.q: queue.Queue = queue.Queue(maxsize=max_queue)
        self.error: Exception | None = None
        self.written = written  # frames already in obj_dir (a resumed recording)
        self._t = threading.Thread(target=self._run, name="frame-writer", daemon=True)
        self._t.start()

    def put(self, index: int, frame, meta: dict):
        self.check()
        self.q.put((index, frame, meta))

    def _run(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is not None:
                continue
            index, frame, meta = item
            try:
                self._write(index, frame, meta)
                self.written += 1
            except Exception as e:  # kept, reported by check()
                self.error = e

    def _write(self, i: int, frame, meta: dict):
        name = f"{i:04d}"
        rgb, depth = encode_png(frame.rgb), encode_png(depth_to_mm(frame.depth))
        atomic_write_bytes(os.path.join(self.dir, "rgb", name + ".png"), rgb)
        atomic_write_bytes(os.path.join(self.dir, "depth", name + ".png"), depth)
        meta = {**meta, "sha256": {"rgb": hashlib.sha256(rgb).hexdigest(), "depth": hashlib.sha256(depth).hexdigest()}}
        if "gt_boxes" in frame.extras:
            atomic_write_json(
                os.path.join(self.dir, "gt", name + ".json"),
                {"boxes": frame.extras["gt_boxes"], "pixels": frame.extras.get("gt_pixels", {})},
            )
        atomic_write_json(
            os.path.join(self.dir, "pose", name + ".json"),
            {"stamp": frame.stamp, "frame_id": frame.frame_id, "T_base_cam": frame.T_base_cam, **meta},
        )

    def check(self):
        if self.error is not None:
            raise self.error

    def close(self, timeout: float = 60.0):
        self.q.put(None)
        self._t.join(timeout)
        self.check()
