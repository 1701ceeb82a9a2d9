"""Record: approach the arc, sweep it while capturing wrist RGB-D frames, retreat.

Every frame's pose is the camera pose at the frame's own stamp. Frames are written by a
background writer, each file atomically, the pose file last (so a frame is complete or absent).
Halting the leaf stops the arm, writes what was captured and marks the object "halted". If
the leaf runs again with the same plan (its parent re-ticks it after a pause), the recording
resumes: the arm moves back onto the sweep where it stopped and records the rest into the
same object directory, numbering on from the last complete frame. Otherwise the halted
directory stays marked "halted" (left out of the dataset) and a new one is started.
Reads /teach/plan, /teach/estimate, /teach/class_name, /teach/fixations, /session/store;
writes /teach/object_dir, /teach/frames, /teach/last_view (the newest frame, for the dashboard).
"""
import os

import numpy as np
from py_trees.common import Status

from gazeteach.dataset import save_cloud
from gazeteach.storage import FrameWriter, StorageError, atomic_write_json, complete_frames

from .common import Leaf


class Record(Leaf):
    READS = ("/teach/plan", "/teach/estimate", "/teach/class_name", "/teach/fixations", "/session/store")
    WRITES = ("/teach/object_dir", "/teach/frames", "/teach/last_view")

    def __init__(self, name: str):
        super().__init__(name)
        self._paused = None          # state of a recording halted during its sweep

    def on_initialise(self):
        self.writer = None
        self.labeller = None
        self.stage = "none"
        self.index = 0
        plan, est, cls = self.get("/teach/plan"), self.get("/teach/estimate"), self.get("/teach/class_name")
        if plan is None or est is None or not cls:
            return
        paused, self._paused = self._paused, None
        if paused is not None and paused["plan"] is plan and paused["class"] == cls and os.path.isdir(paused["dir"]):
            self._resume(paused)
            return
        store = self.get("/session/store")
        try:
            self.dir = store.new_object_dir(cls)
            fixes = self.get("/teach/fixations") or []
            self.meta = {"class": cls, "order": self.get("/session/index", 0), "status": "recording",
                         **est.to_dict(), "plan": plan.summary(),
                         "gaze_points": [f.point.tolist() for f in fixes if f.point is not None],
                         "gaze_rays": [{"origin": f.origin.tolist(), "direction": f.direction.tolist(),
                                        "t": [f.t_start, f.t_end]} for f in fixes]}
            save_cloud(os.path.join(self.dir, "cloud.npy"), est.points)
            atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
            self.writer = FrameWriter(self.dir)
            self._start_labeller()
        except (StorageError, OSError) as e:
            self._init_error = str(e)
            return
        self.bb.set("/teach/object_dir", self.dir)
        res = self.get("/session/results")
        res[self.get("/session/index")]["object_dir"] = self.dir
        self.plan = plan
        self.sweep, self.t_offset = plan.sweep, 0.0
        self.views_left = self.cfg.record.views
        self.camera_info_written = False
        self.retries_left = self.cfg.record.motion_retries
        self.stage = "approach"
        self.backend.arm.execute(plan.approach)

    def _resume(self, p):
        from gazeteach.arc import remaining_sweep
        from gazeteach.trajectory import TrajectoryError
        self.dir, self.meta, self.plan = p["dir"], p["meta"], p["plan"]
        done = complete_frames(self.dir)
        self.index = (max(done) + 1) if done else 0
        self.writer = FrameWriter(self.dir, written=len(done))
        self._start_labeller()
        self.camera_info_written = os.path.exists(os.path.join(self.dir, "camera_info.json"))
        self.meta.update(status="recording", resumed=self.meta.get("resumed", 0) + 1)
        atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
        self.bb.set("/teach/object_dir", self.dir)
        try:
            back, rest = remaining_sweep(self.plan, p["t_done"], self.backend.arm.joint_positions(), self.backend.arm,
                                         self.cfg.trajectory, self.cfg.record.speed_scale)
        except TrajectoryError as e:    # no smooth way back onto the sweep
            self.writer.close()
            self.writer, self._init_error = None, f"cannot resume the recording: {e}"
            return
        self.sweep, self.t_offset = rest, p["t_done"]
        self.views_left = p["views_left"]
        self.retries_left = self.cfg.record.motion_retries
        self.stage = "approach"
        self.backend.arm.execute(back)
        self.backend.teacher.tell(f"resuming the recording from frame {self.index}")

    def _capture(self):
        frame = self.backend.wrist_camera.capture()
        if frame is None:
            return
        if not self.camera_info_written:
            atomic_write_json(os.path.join(self.dir, "camera_info.json"), frame.intrinsics.to_dict() | {"frame_id": frame.frame_id})
            self.camera_info_written = True
        self.writer.put(self.index, frame, {"index": self.index, "gaze_px": self._gaze_in(frame)})
        if self.labeller is not None:
            self.labeller.submit(self.index, frame)
        self.bb.set("/teach/last_view", frame)
        self.index += 1

    def _start_labeller(self):
        """Saliency labels made during the sweep (label.online), for this object's frames."""
        self.labeller = None
        lc = self.cfg.label
        if lc.method != "projection" and lc.online:
            from gazeteach.dataset import OnlineLabeller
            cloud = np.load(os.path.join(self.dir, "cloud.npy")).astype(float)
            self.labeller = OnlineLabeller({**self.meta, "cloud": cloud, "dir": self.dir}, lc)

    def _stop_labeller(self):
        lab, self.labeller = getattr(self, "labeller", None), None
        if lab is not None:
            stats = lab.close()
            before = self.meta.get("online_labels", {})      # a resumed recording adds to its counts
            for k in ("online", "skipped"):
                stats[k] += before.get(k, 0)
            self.meta["online_labels"] = stats

    def _gaze_in(self, frame):
        """The teaching's 3D gaze points seen from this frame: pixel (u, v) and depth, only those in
        front of the camera and inside the image (saliency labels start from them)."""
        from gazeteach.labels import gaze_in_view
        g = gaze_in_view(self.meta.get("gaze_points") or [], frame.T_base_cam, frame.intrinsics)
        return [[round(float(u), 2), round(float(v), 2), round(float(d), 4)] for u, v, d in g]

    def update(self):
        if self.writer is None:
            if getattr(self, "_init_error", None):
                return self.fail("storage", f"cannot store the recording: {self._init_error}")
            return self.fail("not_ready", "nothing to record: no plan, box or class name")
        arm = self.backend.arm
        m = arm.motion()
        try:
            self.writer.check()
        except Exception as e:
            return self._storage_failed(e)
        if m.error and self.stage == "sweep" and self.retries_left > 0:
            return self._retry_sweep(m.error)
        if m.error and self.stage == "retreat":           # every frame is taken: keep the recording
            self.backend.teacher.tell(f"the arm stopped on its way back ({m.error}); the recording is complete, "
                                      "but check the arm", level="warning")
            return self._finish("complete")
        if m.error:
            kept = self._stop_recording(f"the arm stopped: {m.error}")
            return self.fail("arm", f"the arm stopped: {m.error}. Recording stopped; the {kept} complete frames are "
                             f"kept in {self.dir}")
        now = self.now()
        if self.stage == "approach" and not m.running:
            self.stage, self.t_stage = "settle", now
        if self.stage == "settle" and now - self.t_stage >= self.cfg.record.settle_s:
            arm.execute(self.sweep)
            self.stage, self.t_sweep0 = "sweep", now
            views, dur = self.views_left, self.sweep.duration
            if views > 0:      # evenly spaced views over the sweep
                self.capture_times = [now + (k + 0.5) * dur / views for k in range(views)]
            else:
                self.capture_times = None
                self.next_capture = now
            m = arm.motion()
        if self.stage == "sweep":
            if self.capture_times is not None:        # views mode: the next planned view, if any is left
                due = self.capture_times[0] if self.capture_times else np.inf
            else:
                due = self.next_capture
            if now >= due - 1e-9:
                try:
                    self._capture()
                except Exception as e:
                    return self._storage_failed(e)
                if self.capture_times is not None:
                    while self.capture_times and self.capture_times[0] <= now + 1e-9:
                        self.capture_times.pop(0)
                        self.views_left -= 1
                else:
                    self.next_capture += 1.0 / self.cfg.record.rate_hz
            self.backend.teacher.progress("Record", m.progress)
            self.feedback_message = f"sweep {100 * m.progress:.0f} %, {self.index} frames"
            if not m.running:
                if m.cancelled:
                    kept = self._stop_recording("the arm motion was cancelled")
                    return self.fail("arm", f"the arm motion was cancelled; the {kept} complete frames are kept")
                self.stage = "retreat"
                arm.execute(self.plan.retreat)
                return Status.RUNNING
        if self.stage == "retreat":
            self.feedback_message = f"retreating, {self.index} frames"
            if not arm.motion().running:
                return self._finish("complete")
        return Status.RUNNING

    def _sweep_time_done(self) -> float:
        """Where along the planned sweep the arm is now (also right for an already resumed sweep)."""
        q = self.backend.arm.joint_positions()
        ts = np.arange(self.t_offset, self.plan.sweep.duration + 1e-9, 0.02)
        return float(ts[np.argmin([np.abs(self.plan.sweep.sample(t) - q).max() for t in ts])]) \
            if len(ts) else self.plan.sweep.duration

    def _retry_sweep(self, error: str):
        """The arm stopped part way through the sweep: back onto it from where it stopped, then on."""
        from gazeteach.arc import remaining_sweep
        from gazeteach.trajectory import TrajectoryError
        self.retries_left -= 1
        t_done = self._sweep_time_done()
        self.backend.arm.cancel()
        try:
            back, rest = remaining_sweep(self.plan, t_done, self.backend.arm.joint_positions(), self.backend.arm,
                                         self.cfg.trajectory, self.cfg.record.speed_scale)
        except TrajectoryError as e:
            kept = self._stop_recording(f"the arm stopped: {error}; no way back onto the sweep: {e}")
            return self.fail("arm", f"the arm stopped: {error}, and cannot get back onto the sweep ({e}). Recording "
                             f"stopped; the {kept} complete frames are kept in {self.dir}")
        self.sweep, self.t_offset = rest, t_done
        self.stage = "approach"
        self.backend.arm.execute(back)
        self.backend.teacher.tell(f"the arm stopped ({error}); continuing the recording from frame {self.index}",
                                  level="warning")
        return Status.RUNNING

    def _storage_failed(self, e):
        kept = self._stop_recording(e)
        return self.fail("storage", f"writing frames failed: {e}. Recording stopped; the {kept} complete "
                         f"frames are kept in {self.dir}")

    def _stop_recording(self, e) -> int:
        """Stop the arm, close the writer, keep every complete frame; returns how many."""
        self.backend.arm.cancel()
        self._stop_labeller()
        writer, self.writer = self.writer, None
        try:
            writer.close()
        except Exception:
            pass
        kept = len(complete_frames(self.dir))
        try:
            self.meta.update(status="stopped", frames=kept, error=str(e))
            atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
        except Exception:
            pass          # the disk is full: object.json still says "recording"; the frames are complete
        self.stage = "none"
        return kept

    def _finish(self, status: str):
        try:
            self.writer.close()
        except Exception as e:
            self._stop_labeller()
            return self.fail("storage", f"writing frames failed: {e}")
        self._stop_labeller()
        if self.writer.written == 0:
            why = getattr(self.backend.wrist_camera, "last_problem", None)
            self.meta.update(status="stopped", frames=0, error="no frames")
            atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
            self.writer = None
            return self.fail("no_frames", "the wrist camera gave no usable frame during the sweep"
                             + (f": {why}" if why else "; check that it is publishing"))
        self.meta.update(status=status, frames=self.writer.written)
        atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
        self.bb.set("/teach/frames", self.writer.written)
        res = self.get("/session/results")
        res[self.get("/session/index")]["frames"] = self.writer.written
        self.backend.teacher.progress("Record", 1.0)
        self.writer = None
        return Status.SUCCESS

    def on_terminate(self, new_status):
        if new_status == Status.INVALID and self.stage != "none":
            if self.stage == "sweep" and self.writer is not None:
                t_done = self._sweep_time_done()
                self._paused = {"plan": self.plan, "class": self.meta["class"], "dir": self.dir, "meta": self.meta,
                                "t_done": t_done, "views_left": self.views_left}
            self.backend.arm.cancel()
            self._stop_labeller()
            if self.writer is not None:
                try:
                    self.writer.close()
                    self.meta.update(status="halted", frames=self.writer.written)
                    atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
                except Exception:
                    pass
                self.writer = None
            self.feedback_message = "halted: arm stopped"
