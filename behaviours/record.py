"""Record: step the recording (gazeteach.recording.SweepRecorder: approach, settle, sweep with
captures, retreat) once per tick.

An arm that stops part way (a protective stop) fails with ``Reason.ARM_STOP`` and
keeps where it stopped: when the tree runs Record again with the same plan (its recovery branch
"Resume Sweep"), the recording resumes into the same object directory. Halting the leaf stops
the arm, writes what was captured and marks the object "halted" (resumable the same way).
Otherwise a halted or stopped directory stays out of the dataset and a new one is started.

Reads: /teach/plan, /teach/estimate, /teach/class_name, /teach/fixations, /teach/gaze_points,
/teach/gaze_frame (its image is kept as body.png, the picture the person's box was drawn on).
Writes: /teach/object_dir, /teach/frames, /teach/last_view (the newest frame, for the dashboard).
"""

import os

import numpy as np
from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import (
    SESSION_STORE,
    TEACH_CLASS_NAME,
    TEACH_ESTIMATE,
    TEACH_FIXATIONS,
    TEACH_FRAMES,
    TEACH_GAZE_FRAME,
    TEACH_GAZE_POINTS,
    TEACH_LAST_VIEW,
    TEACH_OBJECT_DIR,
    TEACH_PLAN,
)
from gazeteach.recording import RecordingError, SweepRecorder, new_object_dir, object_meta

from .common import Leaf
from .prompts import say


class Record(Leaf):
    READS = (
        TEACH_PLAN,
        TEACH_ESTIMATE,
        TEACH_CLASS_NAME,
        TEACH_FIXATIONS,
        TEACH_GAZE_POINTS,
        TEACH_GAZE_FRAME,
    )
    WRITES = (TEACH_OBJECT_DIR, TEACH_FRAMES, TEACH_LAST_VIEW)
    PHASE = "Record"

    def __init__(self, name: str):
        super().__init__(name)
        self._paused = None  # where a stopped or halted recording can go on
        self.rec = None

    def on_initialise(self):
        self.rec, self._error = None, None
        plan, est, cls = self.get(TEACH_PLAN), self.get(TEACH_ESTIMATE), self.get(TEACH_CLASS_NAME)
        if plan is None or est is None or not cls:
            self._error = RecordingError(Reason.NOT_READY, "nothing to record: no plan, box or class name")
            return
        paused, self._paused = self._paused, None
        resume = (
            paused is not None and paused["plan"] is plan and paused["class"] == cls and os.path.isdir(paused["dir"])
        )
        c, b = self.cfg, self.backend
        try:
            if resume:
                obj_dir, meta = paused["dir"], paused["meta"]
            else:
                hits = None  # segment.method gaze, auto: the labels' gaze is every hit point of the window
                if self.cfg.segment.method in ("gaze", "auto"):
                    hits = self.get(TEACH_GAZE_POINTS)
                    hits = np.zeros((0, 3)) if hits is None else hits
                fixes = self.get(TEACH_FIXATIONS) or []
                meta = object_meta(cls, self.record()["index"], est, plan, fixes, hits)
                frame = self.get(TEACH_GAZE_FRAME)
                obj_dir = new_object_dir(
                    self.get(SESSION_STORE), cls, meta, est.points, None if frame is None else frame.rgb
                )
            self.rec = SweepRecorder(
                b.arm,
                b.wrist_camera,
                plan,
                c.record,
                c.trajectory,
                c.label,
                obj_dir,
                meta,
                resume=paused if resume else None,
            )
        except RecordingError as e:
            self._error = e
            return
        except OSError as e:
            self._error = RecordingError(Reason.STORAGE, str(e))
            return
        self.bb.set(TEACH_OBJECT_DIR, obj_dir)
        self.update_record(object_dir=obj_dir)
        if resume:
            b.teacher.tell(say("resuming_recording", frame=self.rec.index))

    def update(self):
        if self.rec is None:
            return self.fail(self._error.reason, str(self._error))
        step = self.rec.step(self.now())
        if self.rec.last_frame is not None:
            self.bb.set(TEACH_LAST_VIEW, self.rec.last_frame)
        self.backend.teacher.progress("Record", self.rec.progress if step.state == "running" else 1.0)
        if step.state == "running":
            self.feedback_message = f"{self.rec.stage} {100 * self.rec.progress:.0f} %, {self.rec.index} frames"
            return Status.RUNNING
        rec, self.rec = self.rec, None
        if step.state == "complete":
            if step.message:
                self.backend.teacher.tell(step.message, level="warning")
            self.bb.set(TEACH_FRAMES, rec.frames)
            self.update_record(frames=rec.frames)
            return Status.SUCCESS
        if step.reason == Reason.ARM_STOP:
            self._paused = rec._pause
        return self.fail(step.reason, step.message)

    def on_terminate(self, new_status):
        rec, self.rec = self.rec, None
        if new_status == Status.INVALID and rec is not None and rec.stage != "none":
            self._paused = rec.pause_state()
            rec.stop("halted", status="halted")
            self.feedback_message = "halted: arm stopped"
