"""Train: (re)train the detector on every object taught so far (COCO of the session), pick the
best epoch on held-back frames, and say how well it does. /config/pretraining is the
application's maker of train.weights=pretrain (optional); /detector/progress holds the epochs so
far. Halting cancels
training between steps. Under TL-F the frozen features of each frame are computed once per
session and reused by the Train phases of the later objects (one feature cache per leaf).

Reads: /detector/model_path, /config/pretraining. Writes: /detector/result, /detector/model_path,
/detector/progress."""

import os

from py_trees.common import Status

from gazeteach.detector import DetectionSet, detector_weights
from gazeteach.failures import Reason
from gazeteach.keys import (
    CONFIG_PRETRAINING,
    DETECTOR_MODEL_PATH,
    DETECTOR_PROGRESS,
    DETECTOR_RESULT,
    SESSION_STORE,
    TEACH_FAILURE,
    TEACH_RECORD,
)
from gazeteach.learner import train_on

from .common import Leaf, WorkerLeaf
from .prompts import say


def train_after_object(job, store, cfg, index, init_from, pretraining=None, cache=None):
    """The detector on every labelled frame so far, into model/after_object_NN (from its last.pt
    when a training of this object was interrupted), on this process (learn.mode sequential).
    ``pretraining``: makes the weights of train.weights=pretrain (the application provides it;
    see detector.detector_weights)."""
    coco = DetectionSet.read_coco(os.path.join(store.dataset, "coco.json"))
    if not coco["annotations"]:
        raise ValueError("there are no labelled frames to train on")
    init_from = init_from if init_from and os.path.exists(init_from) else None
    weights = None if init_from else detector_weights(cfg, pretraining, job=job)
    out = store.path("model", f"after_object_{index + 1:02d}")
    return train_on(job, store.dataset, coco, cfg, out, init_from, weights, cache)


class Train(WorkerLeaf):
    READS = (DETECTOR_MODEL_PATH, CONFIG_PRETRAINING)
    WRITES = (DETECTOR_RESULT, DETECTOR_MODEL_PATH, DETECTOR_PROGRESS)
    PHASE = "Train"
    ERROR_REASON = Reason.TRAIN_ERROR

    def __init__(self, name: str):
        super().__init__(name)
        self._cache = None

    def start(self):
        prev = self.get(DETECTOR_MODEL_PATH) if self.cfg.train.warm_start else None
        if self._cache is None:
            from gazeteach.featcache import FeatureCache

            self._cache = FeatureCache()
        self.start_job(
            train_after_object,
            self.get(SESSION_STORE),
            self.cfg.train,
            self.record()["index"],
            prev,
            self.get(CONFIG_PRETRAINING),
            self._cache,
        )

    def running(self, job):
        self.feedback_message = job.status or "preparing data"
        self.bb.set(DETECTOR_PROGRESS, {"status": job.status, "history": getattr(job, "history", [])})
        self.backend.teacher.progress("Train", job.progress)
        return Status.RUNNING

    def on_error(self, job):
        if isinstance(job.error, MemoryError):  # outside the training loop, which says TRAIN_OUT_OF_MEMORY itself
            return self.fail(
                Reason.TRAIN_OUT_OF_MEMORY,
                f"training ran out of memory ({job.error_text}); try a smaller train.image_size or train.batch_size",
            )
        return super().on_error(job)

    def on_success(self, res):
        self.bb.set(DETECTOR_RESULT, res)
        self.bb.set(DETECTOR_MODEL_PATH, res["model_path"])
        ap50 = res["val"].get("AP50", float("nan"))
        names = ", ".join(c["name"] for c in res["categories"])
        self.backend.teacher.tell(say("can_detect", names=names, ap50=ap50))
        self.feedback_message = f"best epoch {res['best_epoch']}, val AP50 {ap50:.2f}"
        return Status.SUCCESS


class DeferTraining(Leaf):
    """Training failed, but the object is recorded and labelled: it counts as taught. Say so, keep
    the failure in the record (``train_failure``); the next object's Train trains on every object
    so far, this one included. SUCCESS.

    Reads: /teach/failure. Writes: /teach/record."""

    READS = (TEACH_FAILURE,)
    WRITES = (TEACH_RECORD,)

    def update(self):
        f = self.get(TEACH_FAILURE) or {}
        self.update_record(train_failure=f)
        self.backend.teacher.tell(say("train_deferred", why=f.get("message", "training failed")), level="warning")
        self.feedback_message = f"deferred: {f.get('reason')}"
        return Status.SUCCESS
