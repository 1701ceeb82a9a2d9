"""The learner: trains the detector behind a directory interface, in a process of its own.

A training is one **model directory** (``model/after_object_NN`` of a session):

    in   request.json   the dataset directory, the config (TrainConfig as a dict), the model to
                        warm-start from, the weights TL-F / TL-U start from; and coco.json, the
                        snapshot of the dataset's labels at the request (what this training sees)
    out  progress.json  status text, progress 0..1, the epochs so far (rewritten while it runs)
         epoch_NNN.pt, last.pt, best.pt, metrics.json   (detector.train_detector)
         result.json    written last: the training's result; its presence means the model landed
         error.json     instead of result.json: why it failed (``cancelled`` when it was stopped)

Anything that reads a request and writes these files can stand in for ``Learner`` (a trainer on
a GPU machine, a ROS 2 action server: docs/ros.md). ``python -m gazeteach.learner MODEL_DIR``
runs one request here.

``Learner`` is the supervisor's side: one long-lived spawned process (so its frozen-feature cache
serves every training of the session, as the Train phase's did), given one model directory at a
time over a pipe, stopped between steps through a shared event. Its torch threads are bounded
(learn.threads, 2 by default: on this 2-core machine 1 left the supervisor a core but bought no
shorter session or wait, bench/README.md, teaching).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from dataclasses import asdict

from .config import TrainConfig
from .failures import Reason, TeachingError
from .storage import StorageError, atomic_write_json, read_json

REQUEST, PROGRESS, RESULT, ERROR, SNAPSHOT = "request.json", "progress.json", "result.json", "error.json", "coco.json"
PROGRESS_EVERY_S = 0.5  # s of wall time between two progress.json writes (our choice: the dashboard's refresh)


class LearnerError(RuntimeError):
    """A training that failed (its error.json), or a learner process that died."""


class Cancelled(Exception):
    pass


def plan(coco: dict, cfg: TrainConfig, init_from: str | None) -> dict:
    """What a training on ``coco`` consists of: its training and validation image ids (the
    objects a warm start already learned are rehearsed at every rehearsal_stride-th frame), the
    objects learned before, and its epoch budget."""
    from .dataset import split_by_object, thin_learned

    tr_ids, va_ids = split_by_object(coco, cfg.val_fraction)
    if init_from and not os.path.exists(init_from):
        init_from = None
    learned = set()
    prev_metrics = os.path.join(os.path.dirname(init_from), "metrics.json") if init_from else None
    if prev_metrics and os.path.exists(prev_metrics):
        learned = set(read_json(prev_metrics).get("objects", []))
    tr_ids = thin_learned(coco, tr_ids, learned, cfg.rehearsal_stride)
    return {
        "train_ids": tr_ids,
        "val_ids": va_ids,
        "learned": sorted(learned),
        "init_from": init_from,
        "epochs": cfg.warm_epochs if init_from else cfg.epochs,
    }


def write_request(model_dir: str, dataset: str, cfg: TrainConfig, init_from: str | None, weights: str | None) -> dict:
    """A training request: the snapshot of the dataset's labels now, and what to start from.
    Raises ValueError when there is nothing to train on yet."""
    from .detector import DetectionSet

    coco = DetectionSet.read_coco(os.path.join(dataset, "coco.json"))
    if not coco["annotations"]:
        raise ValueError("there are no labelled frames to train on")
    os.makedirs(model_dir, exist_ok=True)
    for stale in (RESULT, ERROR):  # a request made again (a resumed session) starts over
        if os.path.exists(os.path.join(model_dir, stale)):
            os.remove(os.path.join(model_dir, stale))
    atomic_write_json(os.path.join(model_dir, SNAPSHOT), coco)
    req = {
        "dataset": os.path.abspath(dataset),
        "train": asdict(cfg),
        "init_from": init_from,
        "weights": weights,
        "images": len(coco["images"]),
        "objects": sorted({im["object_dir"] for im in coco["images"]}),
        "classes": [c["name"] for c in coco["categories"]],
    }
    atomic_write_json(os.path.join(model_dir, REQUEST), req)
    return req


def read_request(model_dir: str) -> tuple[dict, dict, TrainConfig]:
    from .detector import DetectionSet

    path = os.path.join(model_dir, REQUEST)
    if not os.path.exists(path):
        raise LearnerError(f"{model_dir} has no {REQUEST}; write one with learner.write_request")
    req = read_json(path)
    coco = DetectionSet.read_coco(os.path.join(model_dir, SNAPSHOT))
    return req, coco, TrainConfig(**{**req["train"], "lr_steps": tuple(req["train"]["lr_steps"])})


def train_on(job, dataset: str, coco: dict, cfg: TrainConfig, out: str, init_from, weights=None, cache=None) -> dict:
    """The detector on the labelled frames of ``coco`` (images under ``dataset``), into ``out``
    (from its last.pt when a training there was interrupted)."""
    from .detector import DetectionSet, train_detector

    p = plan(coco, cfg, init_from)
    side = int(cfg.image_size * 4 / 3)
    train = DetectionSet.from_coco(coco, dataset, p["train_ids"], max_side=side)
    val = DetectionSet.from_coco(coco, dataset, p["val_ids"], max_side=side)
    job.check()
    resume = os.path.exists(os.path.join(out, "last.pt"))  # an interrupted training of this request goes on
    res = train_detector(
        train,
        val,
        coco["categories"],
        cfg,
        out,
        job=job,
        log=lambda s: None,
        init_from=p["init_from"],
        resume=resume,
        weights_path=None if p["init_from"] else weights,
        cache=cache,
    )
    res["categories"] = coco["categories"]
    res["objects"] = sorted({im["object_dir"] for im in coco["images"]})  # what this model has learned
    res["rehearsed"] = {"objects": p["learned"], "stride": cfg.rehearsal_stride, "train_images": len(p["train_ids"])}
    atomic_write_json(os.path.join(out, "metrics.json"), res)
    return res


class _ChildJob:
    """What train_detector reports to, inside the learner: progress into progress.json, the
    supervisor's stop event checked between steps."""

    def __init__(self, model_dir: str, stop, parent: int | None = None):
        self.dir, self.stop, self.parent = model_dir, stop, parent
        self.progress, self.status, self.history = 0.0, "", []
        self._written = 0.0

    def check(self):
        if self.stop is not None and self.stop.is_set():
            raise Cancelled()
        if self.parent is not None and os.getppid() != self.parent:
            # the supervisor is gone (killed: no one closed us): stop at this step, so that a resumed
            # session's learner is the only one training this directory
            raise Cancelled()
        now = time.monotonic()
        if now - self._written >= PROGRESS_EVERY_S:
            self._written = now
            self.write()

    def write(self, **extra):
        try:
            atomic_write_json(
                os.path.join(self.dir, PROGRESS),
                {"status": self.status, "progress": self.progress, "history": self.history, **extra},
            )
        except (StorageError, OSError):
            pass  # progress is a view; the result or the error still says how it ended


def run_request(model_dir: str, stop=None, cache=None, pretraining=None, parent: int | None = None) -> dict:
    """Train the request in ``model_dir``; result.json or error.json says how it ended (and the
    result is returned, an error raised). ``pretraining``: what makes train.weights=pretrain;
    ``parent``: the supervisor's pid (the training stops when it has gone)."""
    job = _ChildJob(model_dir, stop, parent)
    try:
        req, coco, cfg = read_request(model_dir)
        weights = req.get("weights")
        if cfg.transfer != "s" and not req.get("init_from") and weights in (None, "pretrain"):
            from .detector import detector_weights

            weights = detector_weights(cfg, pretraining, job=job)
        res = train_on(job, req["dataset"], coco, cfg, model_dir, req.get("init_from"), weights, cache)
        job.status, job.progress = "done", 1.0
        job.write()
        atomic_write_json(os.path.join(model_dir, RESULT), res)
        return res
    except Cancelled:
        _error(model_dir, Reason.CANCELLED, "the training was stopped (a newer request, or the session ended)")
        raise
    except BaseException as e:
        reason = e.reason if isinstance(e, TeachingError) else Reason.TRAIN_ERROR
        _error(model_dir, reason, "".join(traceback.format_exception_only(type(e), e)).strip())
        raise


def _error(model_dir: str, reason: str, message: str):
    try:
        atomic_write_json(os.path.join(model_dir, ERROR), {"reason": reason, "message": message})
    except (StorageError, OSError):
        pass  # an unwritable model directory: the supervisor sees the process's answer instead


def _serve(conn, stop, threads: int, pretraining):
    """The learner process: one model directory at a time from ``conn``; answers ("done" | "error"
    | "cancelled", text) for each; exits on None or when the pipe closes."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import torch

    torch.set_num_threads(threads)
    from .featcache import FeatureCache

    cache = FeatureCache()
    parent = os.getppid()
    while True:
        try:
            model_dir = conn.recv()
        except (EOFError, OSError):
            return
        if model_dir is None:
            return
        try:
            run_request(model_dir, stop, cache, pretraining, parent)
            conn.send(("done", ""))
        except Cancelled:
            if os.getppid() != parent:
                return
            conn.send(("cancelled", ""))
        except BaseException as e:
            conn.send(("error", "".join(traceback.format_exception_only(type(e), e)).strip()))


class Learner:
    """The supervisor's handle on a learner process (started on the first ``train``). One
    training at a time: ``train`` while one runs is refused (the caller coalesces requests)."""

    def __init__(self, threads: int = 1, pretraining=None):
        self.threads, self.pretraining = threads, pretraining
        self._ctx = mp.get_context("spawn")  # a fresh interpreter: no torch threads or locks inherited
        self.proc = self._conn = self._stop = None
        self.model_dir: str | None = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()

    def _start(self):
        self._stop = self._ctx.Event()
        self._conn, child = self._ctx.Pipe()
        self.proc = self._ctx.Process(
            target=_serve,
            args=(child, self._stop, self.threads, self.pretraining),
            name="gazeteach-learner",
            daemon=True,
        )
        self.proc.start()
        child.close()

    def train(self, model_dir: str):
        if self.model_dir is not None:
            raise LearnerError(f"the learner is training {self.model_dir}; wait for it or stop it first")
        if not self.alive():
            self._start()
        self._stop.clear()
        self.model_dir = model_dir
        self._conn.send(model_dir)

    def stop(self):
        """Ask the running training to stop at its next step (``poll`` then says cancelled)."""
        if self._stop is not None:
            self._stop.set()

    def progress(self) -> dict:
        try:
            return read_json(os.path.join(self.model_dir, PROGRESS)) if self.model_dir else {}
        except (OSError, ValueError):
            return {}

    def poll(self, timeout: float = 0.0) -> tuple[str, str] | None:
        """None while the training runs; then ("done", "") or ("error" | "cancelled" | "died",
        why), once."""
        if self.model_dir is None:
            return None
        try:
            if self._conn.poll(timeout):
                answer = self._conn.recv()
                self.model_dir = None
                return answer
        except (EOFError, OSError):
            pass
        if self.proc.is_alive():
            return None
        self.proc.join(1.0)
        code, self.model_dir = self.proc.exitcode, None
        self.proc = None
        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        return ("died", f"the learner process died ({how}) during the training")

    def close(self, wait: float = 10.0):
        """Stop the training, end the process (killed when it does not end within ``wait`` s)."""
        if self.proc is None:
            return
        self.stop()
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        self.proc.join(wait)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5.0)
        self._conn.close()
        self.proc = self._conn = None
        self.model_dir = None


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m gazeteach.learner",
        description="Run the training request of a model directory (request.json + coco.json) here; "
        "writes progress.json, the checkpoints, metrics.json and result.json (or error.json)",
    )
    p.add_argument("model_dir")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    a = p.parse_args(argv)
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    try:
        res = run_request(a.model_dir)
    except Exception as e:
        print(f"training failed: {e}")
        return 1
    ap50 = res["val"].get("AP50", float("nan"))
    print(f"best epoch {res['best_epoch']}, validation AP50 {ap50:.3f}: {res['model_path']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
