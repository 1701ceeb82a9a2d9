"""Redetection leaves: Detect runs the trained detector on the body camera's frame (the one the
fixations were mapped onto); Name picks the detection the person is looking at and says its
class."""

import numpy as np
from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import (
    DETECT_DETECTIONS,
    DETECT_NAMED,
    DETECTOR_MODEL_PATH,
    DETECTOR_PROTOTYPES,
    TEACH_FIXATIONS,
    TEACH_GAZE_FRAME,
)

from .common import Leaf, WorkerLeaf
from .prompts import say

_MODELS: dict = {}  # model path -> (model, meta), loaded once per process


# The detector runs on a window of the body image around the fixations: from the body camera
# (~1 m away, 640 px) the objects are 3-5x smaller than in the wrist views it was trained on; a
# 192 x 144 window scaled to the detector's input brings them back to within the 1-2x zoom-out
# of the training augmentation (our choice).
CROP = (192, 144)


def crop_window(shape, centre, size=CROP):
    h, w = shape[:2]
    cw, ch = min(size[0], w), min(size[1], h)
    x0 = int(np.clip(round(centre[0] - cw / 2), 0, w - cw))
    y0 = int(np.clip(round(centre[1] - ch / 2), 0, h - ch))
    return x0, y0, x0 + cw, y0 + ch


def _detect(job, model_path, bank, rgb, window, score_threshold):
    from gazeteach.prototypes import load_recogniser

    key = (model_path, bank)
    if key not in _MODELS:  # a trained detector (.pt), re-scored by a bank or not, or the prototype recogniser (.npz)
        _MODELS[key] = load_recogniser(model_path, rescore_with=bank)
    predict, categories = _MODELS[key]
    job.check()
    x0, y0, x1, y1 = window
    p = predict([np.ascontiguousarray(rgb[y0:y1, x0:x1])], score_threshold=score_threshold)[0]
    names = {c["id"]: c["name"] for c in categories}
    return [
        {
            "box": [float(b[0] + x0), float(b[1] + y0), float(b[2] + x0), float(b[3] + y0)],
            "class": names.get(int(l), str(int(l))),
            "score": float(s),
        }
        for b, l, s in zip(p["boxes"], p["labels"], p["scores"])
    ]


def fixation_pixels(frame, fixations) -> np.ndarray:
    from gazeteach.labels import gaze_in_view

    pts = [f.point for f in (fixations or []) if f.point is not None]
    if not pts:
        return np.zeros((0, 2))
    return gaze_in_view(np.array(pts).reshape(-1, 3), frame.T_base_cam, frame.intrinsics)[:, :2]


def pick_looked_at(detections: list[dict], gaze_px: np.ndarray, margin_px: float = 4.0):
    """The detection holding most fixation pixels (ties: the higher score), or None when no
    detection holds any."""
    best, best_key = None, (0, 0.0)
    g = np.asarray(gaze_px, float).reshape(-1, 2)
    for d in detections:
        x0, y0, x1, y1 = d["box"]
        n = int(
            np.sum(
                (g[:, 0] >= x0 - margin_px)
                & (g[:, 0] <= x1 + margin_px)
                & (g[:, 1] >= y0 - margin_px)
                & (g[:, 1] <= y1 + margin_px)
            )
        )
        if n and (n, d["score"]) > best_key:
            best, best_key = {**d, "fixations_inside": n}, (n, d["score"])
    return best


class Detect(WorkerLeaf):
    """The trained detector on a window of the body frame around the fixations; its boxes
    re-scored by the newest prototype bank where there is one and learn.rescore is on.

    Reads: /teach/gaze_frame, /detector/model_path, /detector/prototypes, /teach/fixations.
    Writes: /detect/detections."""

    READS = (TEACH_GAZE_FRAME, DETECTOR_MODEL_PATH, DETECTOR_PROTOTYPES, TEACH_FIXATIONS)
    WRITES = (DETECT_DETECTIONS,)
    ERROR_REASON = Reason.DETECTOR_ERROR

    def start(self):
        frame, path = self.get(TEACH_GAZE_FRAME), self.get(DETECTOR_MODEL_PATH)
        if not path:
            return self.fail(Reason.NO_MODEL, "no trained detector; teach an object first (or pass --model)")
        if frame is None:
            return self.fail(Reason.NO_FRAME, "no body camera frame to detect in; look at the object")
        g = fixation_pixels(frame, self.get(TEACH_FIXATIONS))
        centre = np.median(g, axis=0) if len(g) else (frame.intrinsics.width / 2, frame.intrinsics.height / 2)
        self.window = crop_window(frame.rgb.shape, centre)
        bank = self.get(DETECTOR_PROTOTYPES) if self.cfg.learn.rescore and path.endswith(".pt") else None
        self.start_job(_detect, path, bank, frame.rgb, self.window, self.cfg.train.score_threshold)

    def on_success(self, dets):
        self.bb.set(DETECT_DETECTIONS, dets)
        self.feedback_message = f"{len(dets)} detections"
        return Status.SUCCESS


class Name(Leaf):
    """The detection holding the fixations, said to the person.

    Reads: /detect/detections, /teach/fixations, /teach/gaze_frame. Writes: /detect/named."""

    READS = (DETECT_DETECTIONS, TEACH_FIXATIONS, TEACH_GAZE_FRAME)
    WRITES = (DETECT_NAMED,)
    MIN_SCORE = 0.3  # detections below this are not named (our choice; COCO evaluation keeps >= 0.05)

    def update(self):
        dets = [d for d in (self.get(DETECT_DETECTIONS) or []) if d["score"] >= self.MIN_SCORE]
        g = fixation_pixels(self.get(TEACH_GAZE_FRAME), self.get(TEACH_FIXATIONS))
        best = pick_looked_at(dets, g)
        if best is None:
            return self.fail(
                Reason.NOT_RECOGNISED,
                f"I do not recognise what you are looking at ({len(dets)} detections, "
                "none where you look); look at it again",
            )
        self.bb.set(DETECT_NAMED, best)
        self.backend.teacher.tell(say("that_is", name=best["class"], score=best["score"]))
        self.feedback_message = f"{best['class']} ({best['score']:.2f})"
        return Status.SUCCESS
