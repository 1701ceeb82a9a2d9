"""The multiperspective recording's stage machine (HRI'23 Alg. "Multiperspective Recording"):
approach the arc, settle, sweep it while capturing wrist RGB-D frames on a schedule, retreat.

A plain class on the ports (an Arm, a Camera) and storage; the Record leaf steps it once per
tick. Every frame's pose is the camera pose at the frame's own stamp. Frames go through a
background FrameWriter, each file atomically, the pose file last (a frame is complete or absent).

An arm that stops before the retreat (a protective stop) ends the step with ``arm_stop`` and a
``pause_state()``: a new SweepRecorder made with ``resume`` from it moves back onto the sweep
where it stopped and records the rest into the same object directory, numbering on from the last
complete frame. The tree decides whether to resume (Record's recovery branch)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .failures import Reason, TeachingError
from .storage import FrameWriter, StorageError, atomic_write_json, complete_frames


class RecordingError(TeachingError):
    """The recording cannot start or go on; ``reason`` names why (``Reason.STORAGE``, ``Reason.RESUME``)."""


@dataclass
class Step:
    """What one step of the recording came to. ``state``: running | complete | failed (why:
    ``reason``, ``Reason.ARM_STOP`` when the arm stopped and the sweep can be resumed);
    ``message`` for the person where it is not running."""

    state: str
    message: str = ""
    reason: Reason | None = None


def object_meta(cls: str, order: int, estimate, plan, fixations, gaze_points=None) -> dict:
    """What object.json starts as: the class, the dialogue's order, the box, the plan's summary and
    the labels' gaze: the fixations' points, or (``gaze_points``: segment.method gaze) every finite
    hit point of the observation window, as IROS'23 labels by all of them."""
    if gaze_points is not None:
        pts = np.asarray(gaze_points, float).reshape(-1, 3)
        points = pts[np.all(np.isfinite(pts), axis=1)].round(5).tolist()
    else:
        points = [f.point.tolist() for f in fixations if f.point is not None]
    return {
        "class": cls,
        "order": order,
        "status": "recording",
        **estimate.to_dict(),
        "plan": plan.summary(),
        "gaze_points": points,
        "gaze_rays": [
            {"origin": f.origin.tolist(), "direction": f.direction.tolist(), "t": [f.t_start, f.t_end]}
            for f in fixations
        ],
    }


def new_object_dir(store, cls: str, meta: dict, cloud, body_rgb=None) -> str:
    """The object's directory with its object.json (status ``recording``), segmented cloud and
    (``body_rgb``) the body camera's image the person's box was drawn on (body.png)."""
    from .dataset import save_cloud
    from .storage import atomic_write_bytes, encode_png

    try:
        d = store.new_object_dir(cls)
        save_cloud(os.path.join(d, "cloud.npy"), cloud)
        if body_rgb is not None:
            atomic_write_bytes(os.path.join(d, "body.png"), encode_png(body_rgb))
        atomic_write_json(os.path.join(d, "object.json"), meta)
    except (StorageError, OSError) as e:
        raise RecordingError(Reason.STORAGE, f"cannot store the recording: {e}") from None
    return d


class SweepRecorder:
    """One recording along ``plan`` into ``obj_dir`` (its object.json is ``meta``). ``resume``: a
    ``pause_state()`` of an earlier recorder of the same plan and directory."""

    def __init__(
        self, arm, camera, plan, rec_cfg, traj_cfg, label_cfg, obj_dir: str, meta: dict, resume: dict | None = None
    ):
        self.arm, self.camera, self.plan, self.cfg, self.traj_cfg = arm, camera, plan, rec_cfg, traj_cfg
        self.label_cfg = label_cfg
        self.dir, self.meta = obj_dir, meta
        self.last_frame = None
        self.repeated = 0  # captures that repeated the previous frame (same stamp), not stored
        self.progress = 0.0
        self.stage = "none"
        self.labeller = None
        done = complete_frames(obj_dir)
        self.index = (max(done) + 1) if done else 0
        self.writer = FrameWriter(obj_dir, written=len(done))
        self.camera_info_written = os.path.exists(os.path.join(obj_dir, "camera_info.json"))
        self.sweep, self.t_offset = plan.sweep, 0.0
        self.views_left = rec_cfg.views
        first = plan.approach
        if resume is not None:
            from .arc import remaining_sweep
            from .trajectory import TrajectoryError

            try:
                first, self.sweep = remaining_sweep(
                    plan, resume["t_done"], arm.joint_positions(), arm, traj_cfg, rec_cfg.speed_scale
                )
            except TrajectoryError as e:  # no smooth way back onto the sweep
                self.writer.close()
                raise RecordingError(Reason.RESUME, f"cannot get back onto the sweep: {e}") from None
            self.t_offset, self.views_left = resume["t_done"], resume["views_left"]
            self.meta.update(resumed=self.meta.get("resumed", 0) + 1)
        self.meta["status"] = "recording"
        atomic_write_json(os.path.join(obj_dir, "object.json"), self.meta)
        self._start_labeller()
        self.stage = "approach"
        self.arm.execute(first)

    # ---------------------------------------------------------------- online labels
    def _start_labeller(self):
        """Saliency labels made during the sweep (label.online), for this object's frames."""
        lc = self.label_cfg
        self.labeller = None
        if lc.method != "projection" and lc.online:
            from .dataset import OnlineLabeller

            cloud = np.load(os.path.join(self.dir, "cloud.npy")).astype(float)
            self.labeller = OnlineLabeller({**self.meta, "cloud": cloud, "dir": self.dir}, lc)

    def _stop_labeller(self):
        lab, self.labeller = self.labeller, None
        if lab is not None:
            stats = lab.close()
            before = self.meta.get("online_labels", {})  # a resumed recording adds to its counts
            for k in ("online", "skipped"):
                stats[k] += before.get(k, 0)
            self.meta["online_labels"] = stats

    # ---------------------------------------------------------------- capture
    def _gaze_in(self, frame):
        """The teaching's 3D gaze points seen from this frame: pixel (u, v) and depth, only those in
        front of the camera and inside the image (saliency labels start from them)."""
        from .labels import gaze_in_view

        g = gaze_in_view(self.meta.get("gaze_points") or [], frame.T_base_cam, frame.intrinsics)
        return [[round(float(u), 2), round(float(v), 2), round(float(d), 4)] for u, v, d in g]

    def _capture(self):
        frame = self.camera.capture()
        if frame is None:
            return
        if self.last_frame is not None and frame.stamp <= self.last_frame.stamp:
            # the camera gave its previous frame again (a stalled driver): one view is stored once
            self.repeated += 1
            return
        if not self.camera_info_written:
            atomic_write_json(
                os.path.join(self.dir, "camera_info.json"), frame.intrinsics.to_dict() | {"frame_id": frame.frame_id}
            )
            self.camera_info_written = True
        self.writer.put(self.index, frame, {"index": self.index, "gaze_px": self._gaze_in(frame)})
        if self.labeller is not None:
            self.labeller.submit(self.index, frame)
        self.last_frame = frame
        self.index += 1

    def _schedule(self, now):
        """Capture times over the sweep: ``views`` evenly spaced, or every 1/rate_hz."""
        views, dur = self.views_left, self.sweep.duration
        if views > 0:
            self.capture_times, self.next_capture = [now + (k + 0.5) * dur / views for k in range(views)], None
        else:
            self.capture_times, self.next_capture = None, now

    def _capture_due(self, now):
        due = (
            (self.capture_times[0] if self.capture_times else np.inf)
            if self.capture_times is not None
            else self.next_capture
        )
        if now < due - 1e-9:
            return
        self._capture()
        if self.capture_times is not None:
            while self.capture_times and self.capture_times[0] <= now + 1e-9:
                self.capture_times.pop(0)
                self.views_left -= 1
        else:
            self.next_capture += 1.0 / self.cfg.rate_hz

    # ---------------------------------------------------------------- the stage machine
    def step(self, now: float) -> Step:
        m = self.arm.motion()
        try:
            self.writer.check()
        except Exception as e:
            return self._storage_failed(e)
        if m.error and self.stage == "retreat":  # every frame is taken: keep the recording
            self.finish_note = (
                f"the arm stopped on its way back ({m.error}); the recording is complete, but check the arm"
            )
            return self.finish()
        if m.error:
            self._pause = self.pause_state()
            kept = self.stop(f"the arm stopped: {m.error}", status="paused")
            return Step(
                "failed", f"the arm stopped: {m.error}; {kept} complete frames are kept in {self.dir}", Reason.ARM_STOP
            )
        if self.stage == "approach" and not m.running:
            self.stage, self.t_stage = "settle", now
        if self.stage == "settle" and now - self.t_stage >= self.cfg.settle_s:
            self.arm.execute(self.sweep)
            self.stage = "sweep"
            self._schedule(now)
            m = self.arm.motion()
        if self.stage == "sweep":
            try:
                self._capture_due(now)
            except Exception as e:
                return self._storage_failed(e)
            self.progress = m.progress
            if not m.running:
                if m.cancelled:
                    kept = self.stop("the arm motion was cancelled")
                    return Step(
                        "failed",
                        f"the arm motion was cancelled; the {kept} complete frames are kept",
                        Reason.ARM_CANCELLED,
                    )
                self.stage = "retreat"
                self.arm.execute(self.plan.retreat)
                return Step("running")
        if self.stage == "retreat" and not self.arm.motion().running:
            return self.finish()
        return Step("running")

    def sweep_time_done(self) -> float:
        """Where along the planned sweep the arm is now (also right for an already resumed sweep);
        before the sweep, where this recorder was to start it."""
        if self.stage in ("approach", "settle"):
            return self.t_offset
        q = self.arm.joint_positions()
        ts = np.arange(self.t_offset, self.plan.sweep.duration + 1e-9, 0.02)
        return (
            float(ts[np.argmin([np.abs(self.plan.sweep.sample(t) - q).max() for t in ts])])
            if len(ts)
            else self.plan.sweep.duration
        )

    def pause_state(self) -> dict | None:
        """What a resumed recorder needs; None once the sweep is over (retreat) or stopped."""
        if self.stage not in ("approach", "settle", "sweep") or self.writer is None:
            return None
        return {
            "plan": self.plan,
            "class": self.meta["class"],
            "dir": self.dir,
            "meta": self.meta,
            "t_done": self.sweep_time_done(),
            "views_left": self.views_left,
        }

    def _storage_failed(self, e) -> Step:
        kept = self.stop(e)
        return Step(
            "failed",
            f"writing frames failed: {e}. Recording stopped; the {kept} complete frames are kept in {self.dir}",
            Reason.STORAGE,
        )

    def stop(self, why, status: str = "stopped") -> int:
        """Stop the arm, close the writer, keep every complete frame; returns how many."""
        self.arm.cancel()
        self._stop_labeller()
        writer, self.writer = self.writer, None
        if writer is not None:
            try:
                writer.close()
            except Exception:
                pass
        kept = len(complete_frames(self.dir))
        try:
            self.meta.update(status=status, frames=kept, error=str(why))
            atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
        except Exception:
            pass  # the disk is full: object.json still says "recording"; the frames are complete
        self.stage = "none"
        return kept

    def finish(self) -> Step:
        try:
            self.writer.close()
        except Exception as e:
            self._stop_labeller()
            self.writer = None
            return Step("failed", f"writing frames failed: {e}", Reason.STORAGE)
        self._stop_labeller()
        written, self.writer = self.writer.written, None
        self.stage = "none"
        if written == 0:
            why = getattr(self.camera, "last_problem", None)
            self.meta.update(status="stopped", frames=0, error="no frames")
            atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
            return Step(
                "failed",
                "the wrist camera gave no usable frame during the sweep"
                + (f": {why}" if why else "; check that it is publishing"),
                Reason.NO_FRAMES,
            )
        self.meta.update(status="complete", frames=written)
        self.meta.pop("error", None)
        atomic_write_json(os.path.join(self.dir, "object.json"), self.meta)
        self.frames = written
        return Step("complete", getattr(self, "finish_note", ""))
