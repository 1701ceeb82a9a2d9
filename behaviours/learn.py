"""Learning beside the dialogue (learn.mode background): Hand To Learner after Label, Learn In
Background beside the whole dialogue (a Parallel at the root), Await Training at its end.

Learn In Background is the one writer of the detector's keys. It takes the newest request,
trains it in the learner process (gazeteach/learner.py) and, when the training ends, swaps the
new model in on the blackboard (a path to a complete best.pt: result.json is written after it,
so nothing reads a half-written model). Requests that come while a training runs are coalesced
(learn.coalesce): ``finish`` lets it finish, then trains once more on everything; ``restart``
stops it at its next step and trains on everything at once.

Lockstep (tree.lockstep): a training lands at a modelled time on the simulated clock,
``learn.overhead_s + learn.s_per_image_epoch * images * epochs`` after it started; when it has
not finished by then, the world waits for it (``lockstep_jobs``, read by the tick loop), so what
the dialogue sees, and when, depends on the seeds alone. Free-running and real-time: a model lands
when its training ends.
"""

from __future__ import annotations

import math
import os
import time

from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import (
    CONFIG_PRETRAINING,
    DETECTOR_MODEL_PATH,
    DETECTOR_PROGRESS,
    DETECTOR_PROTOTYPES,
    DETECTOR_RESULT,
    LEARNER_AWAITED,
    LEARNER_REQUESTS,
    LEARNER_STATE,
    SESSION_RESUME,
    SESSION_STORE,
    TEACH_RECORD,
)
from gazeteach.learner import ERROR, REQUEST, RESULT, Learner, LearnerError, plan, read_request, write_request
from gazeteach.storage import StorageError, atomic_write_json, read_json
from gazeteach.worker import Cancelled, Job

from .common import Leaf
from .prompts import say

LEARNER_LOG = "learner.json"  # model/learner.json: every training of the session, how it ended


def model_dir(store, index: int) -> str:
    return store.path("model", f"after_object_{index + 1:02d}")


class HandToLearner(Leaf):
    """The labelled object goes to the learner: a training request (a snapshot of the dataset's
    labels, the training settings) in model/after_object_NN, and its index on /learner/requests.
    SUCCESS at once; FAILURE when there is nothing to train on or the request cannot be written
    (Defer Training then says so).

    Reads: /learner/requests. Writes: /learner/requests, /teach/record."""

    READS = (LEARNER_REQUESTS,)
    WRITES = (LEARNER_REQUESTS, TEACH_RECORD)

    def update(self):
        store, rec = self.get(SESSION_STORE), self.record()
        d = model_dir(store, rec["index"])
        try:
            req = write_request(d, store.dataset, self.cfg.train, None, None)
        except (ValueError, StorageError, OSError) as e:
            return self.fail(Reason.TRAIN_REQUEST, f"could not hand the object to the learner: {e}")
        self.bb.set(LEARNER_REQUESTS, list(self.get(LEARNER_REQUESTS) or []) + [rec["index"]])
        # handed over: how its training went is the learner's log (report)
        learn = {"requested": d, "t": round(self.now(), 3), "images": req["images"]}
        self.update_record(learn=learn, phases={"Train": "BACKGROUND"})
        self.feedback_message = f"{req['images']} labelled frames of {len(req['objects'])} objects to the learner"
        return Status.SUCCESS


def _supervise(job, learner: Learner, d: str):
    """The learner's answer for model directory ``d`` (a Job: the tick thread never waits on it)."""
    t0 = time.monotonic()
    learner.train(d)
    stopped = False
    while True:
        answer = learner.poll(0.2)
        if answer is not None:
            break
        if job.cancelled and not stopped:
            learner.stop()
            stopped = True
        p = learner.progress()
        job.status, job.progress = p.get("status", job.status), p.get("progress", job.progress)
        job.history = p.get("history", [])
    kind, why = answer
    job.wall_s = round(time.monotonic() - t0, 2)  # the training's wall time (the report; lockstep's model is learn.*)
    if kind == "done":
        return read_json(os.path.join(d, RESULT))
    if kind == "cancelled":
        raise Cancelled()
    if kind == "died":
        raise LearnerError(why)
    err = os.path.join(d, ERROR)
    raise LearnerError(read_json(err)["message"] if os.path.exists(err) else why)


class LearnInBackground(Leaf):
    """Beside the dialogue for the whole session: RUNNING. Trains the newest request, lands each
    model when its training ends (lockstep: at its modelled time), tells the person what it can
    detect now, and keeps the log of trainings (/learner/state, model/learner.json). A training
    that fails or a learner that dies never stops the dialogue: the person is told once, the
    objects stay taught, and the next request starts a new learner.

    Reads: /learner/requests, /config/pretraining, /session/resume. Writes: /learner/state,
    /detector/result, /detector/model_path, /detector/progress."""

    READS = (LEARNER_REQUESTS, CONFIG_PRETRAINING, SESSION_RESUME)
    WRITES = (LEARNER_STATE, DETECTOR_RESULT, DETECTOR_MODEL_PATH, DETECTOR_PROGRESS)

    def __init__(self, name: str):
        super().__init__(name)
        self.learner: Learner | None = None
        self.job: Job | None = None
        self.current: dict | None = None  # the running training: dir, index, t, due
        self.pending: dict | None = None  # the newest request not started yet
        self.handled = 0  # requests on /learner/requests taken so far
        self.trainings: list[dict] = []
        self._told_failure = False
        self._resumed = False

    # the tick loop's lockstep
    def lockstep_jobs(self, now: float) -> list:
        if self.job is None or self.job.done or self.current is None:
            return []
        due = self.current.get("due")
        return [self.job] if self.current.get("stopping") or (due is not None and now >= due) else []

    def live(self):
        """While the world waits for the training: its progress on the blackboard and the dashboard."""
        self._publish()

    def idle_until(self) -> float | None:
        """For the tick loop's fast-forward (lockstep): the simulated time at which this leaf acts next
        (its training's landing; inf when idle), None when it acts at the next tick."""
        if self.pending is not None or self.handled < len(self.get(LEARNER_REQUESTS) or []):
            return None
        if self.current is None:
            return math.inf
        due = self.current.get("due")
        return None if due is None or self.current.get("stopping") else due

    @property
    def lockstep(self) -> bool:
        return bool(self.cfg.tree.lockstep)

    def on_initialise(self):
        if not self._resumed:
            self._resumed = True
            self._resume()

    def _resume(self):
        """A resumed session: the trainings so far from model/learner.json, and a training the kill
        cut (a request without result or error) goes on from its last epoch."""
        if self.get(SESSION_RESUME) is None:
            return
        store = self.get(SESSION_STORE)
        path = store.path("model", LEARNER_LOG)
        if os.path.exists(path):
            self.trainings = read_json(path).get("trainings", [])
        self.handled = len(self.get(LEARNER_REQUESTS) or [])
        root = store.path("model")
        dirs = sorted(x for x in os.listdir(root) if x.startswith("after_object_")) if os.path.isdir(root) else []
        for x in reversed(dirs):
            d = os.path.join(root, x)
            if os.path.exists(os.path.join(d, RESULT)):
                break
            err = os.path.join(d, ERROR)
            # stopped by the kill, or by the end of the session: it goes on; one that failed is not retried
            if os.path.exists(os.path.join(d, REQUEST)) and (
                not os.path.exists(err) or read_json(err).get("reason") == Reason.CANCELLED
            ):
                self.pending = {"dir": d, "index": int(x.rsplit("_", 1)[1]) - 1, "resumed": True}
                break

    def _take_requests(self):
        reqs = list(self.get(LEARNER_REQUESTS) or [])
        store = self.get(SESSION_STORE)
        for index in reqs[self.handled :]:
            if self.pending is not None:  # a newer request trains on everything the older one had
                self._log(self.pending, "coalesced", f"superseded by the request after object {index + 1}")
            self.pending = {"dir": model_dir(store, index), "index": index}
        self.handled = len(reqs)

    def _start(self, req: dict):
        d = req["dir"]
        init_from = self.get(DETECTOR_MODEL_PATH) if self.cfg.train.warm_start else None
        try:
            r, coco, cfg = read_request(d)
            if req.get("resumed") and os.path.exists(os.path.join(d, "last.pt")):
                init_from = r.get("init_from")  # a cut training goes on from where it was, as it started
            r["init_from"] = init_from
            atomic_write_json(os.path.join(d, REQUEST), r)
            if os.path.exists(os.path.join(d, ERROR)):
                os.remove(os.path.join(d, ERROR))
            p = plan(coco, cfg, init_from)
        except (LearnerError, ValueError, StorageError, OSError) as e:
            self._failed(req, Reason.TRAIN_REQUEST, f"the training request in {d} cannot be read: {e}")
            return
        done = 0
        prog = os.path.join(d, "progress.json")
        if os.path.exists(os.path.join(d, "last.pt")) and os.path.exists(prog):
            done = len(read_json(prog).get("history", []))  # a resumed training's epochs so far
        left = max(0, p["epochs"] - done)
        lc = self.cfg.learn
        model_s = lc.overhead_s + lc.s_per_image_epoch * len(p["train_ids"]) * left
        if self.learner is None:
            self.learner = Learner(threads=lc.threads, pretraining=self.get(CONFIG_PRETRAINING))
        self.current = {
            **req,
            "t": self.now(),
            "due": self.now() + model_s if self.lockstep else None,
            "images": len(p["train_ids"]),
            "epochs": left,
        }
        self.job = Job(f"learn:{os.path.basename(d)}", _supervise, self.learner, d).start()

    def _log(self, req: dict, outcome: str, why: str = "", extra: dict | None = None):
        row = {
            "model_dir": os.path.relpath(req["dir"], self.get(SESSION_STORE).root),
            "after_object": req["index"] + 1,
            "outcome": outcome,
        }
        if why:
            row["why"] = why
        for k in ("t", "images", "epochs"):
            if k in req:
                row[k if k != "t" else "started_t"] = round(req[k], 3) if k == "t" else req[k]
        row.update(extra or {})
        self.trainings.append(row)
        try:
            atomic_write_json(self.get(SESSION_STORE).path("model", LEARNER_LOG), {"trainings": self.trainings})
        except (StorageError, OSError):
            pass  # the log is also on the blackboard and in the report

    def _failed(self, req: dict, reason: str, message: str):
        self._log(req, "failed", message, {"reason": reason})
        if not self._told_failure:
            self._told_failure = True
            self.backend.teacher.tell(say("learner_failed", why=message), level="warning")

    def _land(self):
        job, cur = self.job, self.current
        self.job = self.current = None
        if isinstance(job.error, Cancelled):
            self._log(cur, "stopped", "a newer request came (learn.coalesce restart)")
            return
        if job.error is not None:
            reason = Reason.LEARNER_DIED if "died" in (job.error_text or "") else Reason.TRAIN_ERROR
            self._failed(cur, reason, str(job.error))
            return
        res = job.result
        self.bb.set(DETECTOR_RESULT, res)
        self.bb.set(DETECTOR_MODEL_PATH, res["model_path"])  # best.pt is complete before result.json
        ap50 = res["val"].get("AP50", float("nan"))
        extra = {
            "landed_t": round(self.now(), 3),
            "val_AP50": ap50,
            "best_epoch": res["best_epoch"],
            "train_wall_s": getattr(job, "wall_s", None),
        }
        self._log(cur, "landed", "", extra)
        names = ", ".join(c["name"] for c in res["categories"])
        self.backend.teacher.tell(say("can_detect", names=names, ap50=ap50))

    def update(self):
        self._take_requests()
        cur = self.current
        if cur is not None and self.pending is not None and self.cfg.learn.coalesce == "restart":
            if not cur.get("stopping"):
                cur["stopping"] = True
                self.job.cancel(wait=None)
        if self.job is not None and self.job.done:
            if cur.get("stopping") or cur["due"] is None or self.now() >= cur["due"]:
                self._land()
        if self.current is None and self.pending is not None:
            req, self.pending = self.pending, None
            self._start(req)
        self._publish()
        return Status.RUNNING

    def _publish(self):
        cur, job = self.current, self.job
        landed = [t for t in self.trainings if t["outcome"] == "landed"]
        state = {
            "busy": cur is not None,
            "pending": self.pending is not None,
            "handled": self.handled,
            "training": os.path.basename(cur["dir"]) if cur else None,
            "status": (job.status or "starting the learner") if job is not None else "idle",
            "progress": job.progress if job is not None else 0.0,
            "last_model": landed[-1]["model_dir"] if landed else None,
            "trainings": self.trainings,
            "pid": self.learner.pid if self.learner is not None else None,
        }
        self.bb.set(LEARNER_STATE, state)
        if job is not None:
            self.bb.set(DETECTOR_PROGRESS, {"status": job.status, "history": getattr(job, "history", [])})
            self.backend.teacher.progress("Train", job.progress)
            if job.done and cur.get("due") is not None and not cur.get("stopping"):
                self.feedback_message = f"{state['training']}: trained, lands at sim {cur['due']:.1f} s"
            else:
                self.feedback_message = f"{state['training']}: {state['status']}"
        else:
            self.feedback_message = f"idle; last model {state['last_model'] or 'none yet'}"

    def on_terminate(self, new_status: Status):
        if self.job is not None and not self.job.done:
            self.job.cancel(wait=None)
        if self.learner is not None:
            self.learner.close()
            self.learner = None
        if self.job is not None:
            self.job.done_event.wait(5.0)
            if self.current is not None:
                self._log(self.current, "stopped", "the session ended while it trained")
        self.job = self.current = None


class AwaitTraining(Leaf):
    """The dialogue is over: wait for the learner to finish what it was given, with a progress
    line; then say which model is the last complete one. SUCCESS.

    Reads: /learner/state, /learner/requests. Writes: /learner/awaited (the wall and simulated
    seconds the person waited here: report.json's timing)."""

    READS = (LEARNER_STATE, LEARNER_REQUESTS)
    WRITES = (LEARNER_AWAITED,)

    def on_initialise(self):
        self._told = False
        self._sim0 = self.now()

    def idle_until(self) -> float | None:
        """For the tick loop's fast-forward: once it has told the person it waits, nothing changes here
        until the learner's state does (inf: the learner's leaves give the time)."""
        return math.inf if self._told else None

    def on_terminate(self, new_status: Status):
        self.bb.set(
            LEARNER_AWAITED,
            {"wall_s": round(time.monotonic() - self._wall0, 3), "sim_s": round(self.now() - self._sim0, 3)},
        )

    def update(self):
        st = self.get(LEARNER_STATE)
        if st is None:  # the learner beside has not ticked yet (a resumed session's first tick): ask again
            self.feedback_message = "waiting for the learner to report"
            return Status.RUNNING
        waiting = st.get("busy") or st.get("pending") or st.get("handled", 0) < len(self.get(LEARNER_REQUESTS) or [])
        if waiting:
            if not self._told:
                self._told = True
                self.backend.teacher.tell(say("finishing_training"))
            self.feedback_message = f"waiting for {st.get('training') or 'the learner'}: {st.get('status', '')}"
            self.backend.teacher.progress("Train", st.get("progress", 0.0))
            return Status.RUNNING
        last = st.get("last_model")
        self.feedback_message = f"last complete model: {last or 'none'}"
        if self._told or last:
            self.backend.teacher.tell(say("training_done", model=last) if last else say("no_training_done"))
        return Status.SUCCESS


def _build_prototypes(job, d: str, dataset: str, out: str, cache: dict):
    from gazeteach.detector import DetectionSet
    from gazeteach.prototypes import ProtoConfig, build_bank, save_bank

    coco = DetectionSet.read_coco(os.path.join(d, "coco.json"))  # the request's snapshot
    cfg = ProtoConfig()
    bank = build_bank(coco, dataset, cfg, job=job, cache=cache)
    save_bank(out, bank, cfg)
    return {"path": out, "objects": bank["objects"], "too_few": bank["too_few"], "crops": len(bank["labels"])}


class LearnPrototypes(Leaf):
    """Beside the dialogue: as soon as an object is handed to the learner, the prototype
    recogniser of every object so far (gazeteach/prototypes.py: ImageNet features of the labelled
    crops), in seconds, on this process; it lands on /detector/prototypes (a complete file) and the
    person is told what it can and cannot recognise yet. Lockstep: it lands at
    ``learn.proto_overhead_s + learn.proto_s_per_crop * new crops`` on the simulated clock.
    RUNNING.

    Reads: /learner/requests. Writes: /detector/prototypes."""

    READS = (LEARNER_REQUESTS,)
    WRITES = (DETECTOR_PROTOTYPES,)

    def __init__(self, name: str):
        super().__init__(name)
        self.job: Job | None = None
        self.current = None
        self.handled = 0
        self.pending = None
        self._cache: dict = {}
        self.built: list[dict] = []

    def preload(self):
        """Build the ImageNet network before the tree's setup (app/session.py), not by the first bank.
        Built on a thread beside the first ticks it crashed a session ("dictionary changed size during
        iteration": timm's model registry and the tick's imports at once); before setup it adds its
        2-5 s to setup_s instead, outside setup's timeout."""
        from gazeteach.prototypes import warm_up

        warm_up()

    def setup(self, **kwargs):
        super().setup(**kwargs)
        self.preload()  # a tree set up by hand (tests): the same network; a no-op once built

    def lockstep_jobs(self, now: float) -> list:
        if self.job is None or self.job.done or self.current is None:
            return []
        due = self.current.get("due")
        return [self.job] if due is not None and now >= due else []

    def live(self):
        pass

    def idle_until(self) -> float | None:
        """As LearnInBackground's: its bank's landing time, inf when idle, None when it acts next tick."""
        if self.pending is not None or self.handled < len(self.get(LEARNER_REQUESTS) or []):
            return None
        if self.current is None:
            return math.inf
        return self.current.get("due")

    def update(self):
        reqs = list(self.get(LEARNER_REQUESTS) or [])
        if len(reqs) > self.handled:
            self.pending, self.handled = reqs[-1], len(reqs)
        store = self.get(SESSION_STORE)
        if self.job is not None and self.job.done:
            due = self.current.get("due")
            if due is None or self.now() >= due:
                job, self.job = self.job, None
                if job.error is not None:
                    self.backend.teacher.tell(say("no_quick_recogniser", why=job.error_text), level="warning")
                    self.built.append({"after_object": self.current["index"] + 1, "error": job.error_text})
                else:
                    r = job.result
                    self.bb.set(DETECTOR_PROTOTYPES, r["path"])
                    self.built.append(
                        {"after_object": self.current["index"] + 1, "landed_t": round(self.now(), 3), **r}
                    )
                    from gazeteach.prototypes import PrototypeError, PrototypeRecogniser

                    try:
                        self.backend.teacher.tell(PrototypeRecogniser(r["path"]).describe())
                    except PrototypeError as e:
                        self.backend.teacher.tell(str(e), level="warning")
                self.current = None
        if self.job is None and self.pending is not None:
            index, self.pending = self.pending, None
            d = model_dir(store, index)
            out = store.path("model", "prototypes", f"after_object_{index + 1:02d}.npz")
            lc = self.cfg.learn
            new = 0
            try:
                coco = read_json(os.path.join(d, "coco.json"))
                new = len(coco["images"]) // 3 - len(self._cache)  # about the crops not pooled yet (stride 3)
            except (OSError, ValueError):
                pass
            due = self.now() + lc.proto_overhead_s + lc.proto_s_per_crop * max(new, 0) if self.lockstep else None
            self.current = {"index": index, "t": self.now(), "due": due}
            self.job = Job("prototypes", _build_prototypes, d, store.dataset, out, self._cache).start()
        last = self.get(DETECTOR_PROTOTYPES)
        self.feedback_message = (
            f"pooling the crops of after_object_{self.current['index'] + 1:02d}"
            if self.current
            else f"ready: {os.path.basename(last)}"
            if last
            else "nothing taught yet"
        )
        return Status.RUNNING

    @property
    def lockstep(self) -> bool:
        return bool(self.cfg.tree.lockstep)

    def on_terminate(self, new_status: Status):
        if self.job is not None and not self.job.done:
            self.job.cancel(wait=None)
            self.job.done_event.wait(10.0)
        self.job = self.current = None
