"""Track Gaze: collect gaze for a window, find fixations, put them on the body camera's scene.
One leaf per segment.method, picked by the tree builder (``BY_METHOD``), each named "Track Gaze":

- ``TrackGaze`` (cloud): the fixations on the body camera's depth, fused over the window;
- ``TrackGazeOnImage`` (proposals): the fixations without depth (the proposals map them through
  the headset's scene camera, whose image it keeps: /teach/headset_view);
- ``ObserveGaze`` (gaze, IROS'23): the observation window (gaze.observation_s) counted down to the
  person, every sample's headset hit point into base_link (/teach/gaze_points); the body camera's
  depth is not used, its image is kept for the dashboard and the report;
- ``ObserveGazeOnDepth`` (auto): the same window, and the fixations on the fused depth too.

Runs under the calibration guard (Calibration Fresh? is ticked before it every tick). Retryable
failure when too few fixations land on the scene.

Reads: /teach/calibration. Writes: /teach/gaze_frame (the body RGB-D frame the fixations are
mapped onto: for segment.method cloud the fusion of up to segment.depth_frames new frames of the
window, one a tick, gazeteach/depth.py; a depth that does not change between two frames stops the
collecting), /teach/fixations, /teach/gaze_points, /teach/calibration, /teach/gaze_live (this
attempt's samples so far, for the dashboard), /teach/headset_view.
"""

import numpy as np
from py_trees.common import Status

from gazeteach.depth import fuse_frames
from gazeteach.failures import Reason
from gazeteach.gaze import DepthMeshScene, fixations_from_gaze, summarise_gaze
from gazeteach.geometry import transform_points
from gazeteach.keys import (
    TEACH_CALIBRATION,
    TEACH_FIXATIONS,
    TEACH_GAZE_FRAME,
    TEACH_GAZE_LIVE,
    TEACH_GAZE_POINTS,
    TEACH_HEADSET_VIEW,
)
from gazeteach.types import GazeBatch

from .common import WorkerLeaf


def _map_fixations(job, batch, T_base_headset, frames, cfg, use_depth=True, min_share=0.25):
    """(fixations, the body frame they were mapped onto: ``frames`` fused, gazeteach/depth.py)."""
    frame = fuse_frames(frames, min_share) if use_depth else frames[0]
    scene = DepthMeshScene(frame) if use_depth else None  # proposals, gaze: no depth
    job.check()
    return fixations_from_gaze(batch, T_base_headset, scene, cfg), frame


def gaze_points(batch: GazeBatch, T_base_headset) -> np.ndarray:
    """The valid samples' headset hit points in base_link (NaN rows where the headset found none)."""
    ok = batch.valid & np.all(np.isfinite(batch.direction), axis=1)
    return transform_points(T_base_headset, batch.hits()[ok])


class TrackGaze(WorkerLeaf):
    """segment.method cloud (module docstring)."""

    READS = (TEACH_CALIBRATION,)
    WRITES = (
        TEACH_GAZE_FRAME,
        TEACH_FIXATIONS,
        TEACH_GAZE_POINTS,
        TEACH_CALIBRATION,
        TEACH_GAZE_LIVE,
        TEACH_HEADSET_VIEW,
    )
    PHASE = "Track Gaze"
    ERROR_REASON = Reason.GAZE_ERROR
    USE_DEPTH = True  # the fixations are put on the body camera's depth, fused over the window

    @property
    def window_s(self) -> float:
        return self.cfg.gaze.window_s

    def headset_view(self):
        """The headset scene camera's image for this attempt (only the proposals need one)."""
        return None

    def start(self):
        self.backend.gaze.read()  # gaze from before this attempt is not about this object
        self.batches = []
        self.bb.set(TEACH_FIXATIONS, [])
        self.bb.set(TEACH_GAZE_POINTS, None)
        self.bb.set(TEACH_HEADSET_VIEW, self.headset_view())
        self.frame = self.backend.body_camera.capture()
        self.frames = [self.frame] if self.frame is not None else []
        self.collecting = True
        self._publish_frame()
        self.next_eval = self.window_s
        return None  # gaze is collected first (before_job), then mapped in a job

    def _publish_frame(self):
        if self.frame is not None:
            cal = self.backend.calibration.headset_to_base()
            self.bb.set(TEACH_GAZE_FRAME, self.frame)
            self.bb.set(
                TEACH_GAZE_LIVE,
                {"batches": self.batches, "T_base_headset": None if cal is None else cal.T_base_headset},
            )

    def before_job(self):
        cfg = self.cfg.gaze
        self.batches.append(self.backend.gaze.read())
        if self.frame is None:
            self.frame = self.backend.body_camera.capture()
            self._publish_frame()
            if self.frame is None:
                if self.elapsed() > cfg.timeout_s:
                    return self.fail(Reason.NO_CAMERA, "the body camera sends no images; check the camera")
                return Status.RUNNING
            self.frames = [self.frame]
        elif self.USE_DEPTH and self.collecting and len(self.frames) < self.cfg.segment.depth_frames:
            fr = self.backend.body_camera.capture()  # one more frame of the window to fuse (a new one only)
            if fr is not None and fr.stamp != self.frames[-1].stamp:
                if np.array_equal(fr.depth, self.frames[-1].depth):
                    self.collecting = False  # a depth with no temporal noise (the sim's exact one): more add nothing
                else:
                    self.frames.append(fr)
        if self.elapsed() < self.next_eval:
            self.gazing()
            return Status.RUNNING
        cal = self.backend.calibration.headset_to_base()
        if cal is None:  # the guard above checks every tick; this is its last word
            return self.fail(Reason.CALIBRATION_LOST, "the headset calibration was lost")
        self.bb.set(TEACH_CALIBRATION, cal)
        self._batch = GazeBatch.concat(self.batches)
        early = self.before_mapping(cal)
        if early is not None:
            return early
        self.start_job(
            _map_fixations,
            self._batch,
            cal.T_base_headset,
            list(self.frames),
            cfg,
            self.USE_DEPTH,
            self.cfg.segment.depth_min_share,
        )
        return Status.RUNNING

    def gazing(self):
        """Each tick of the window: what the dashboard says."""
        self.feedback_message = f"gazing {self.elapsed():.1f}/{self.window_s:.1f} s"

    def before_mapping(self, cal):
        """The window is over and the calibration known: a Status to end with instead of mapping."""
        return None

    def landed(self, fixes) -> list:
        """The fixations that count: those with a point on the body camera's scene."""
        return [f for f in fixes if f.point is not None]

    def running(self, job):
        # the samples are taken every tick while the fixations are mapped too: what the person looks at
        # reaches the leaf the tick it arrives (a console click in at most two; bench dashboard --load),
        # and the next evaluation maps the same samples it would have read then
        self.batches.append(self.backend.gaze.read())
        return Status.RUNNING

    def on_success(self, result):
        fixes, self.frame = result
        cfg = self.cfg.gaze
        hits = self.landed(fixes)
        if len(hits) >= cfg.min_fixations:
            self.bb.set(TEACH_GAZE_FRAME, self.frame)
            self.bb.set(TEACH_FIXATIONS, fixes)
            self.feedback_message = f"{len(hits)} fixations on the scene"
            return Status.SUCCESS
        if self.elapsed() + 1.0 <= cfg.timeout_s:
            self.next_eval = self.elapsed() + 1.0  # keep gazing, look again in a second
            self.feedback_message = f"{len(hits)}/{cfg.min_fixations} fixations so far"
            return Status.RUNNING
        s = summarise_gaze(self._batch)
        if s["samples"] == 0:
            msg = "no gaze samples arrived; is the eye tracker on and connected?"
            reason = Reason.NO_GAZE
        elif s["valid"] == 0:
            msg = f"all {s['samples']} gaze samples were invalid (eyes closed or tracking lost); look at the object"
            reason = Reason.INVALID_GAZE
        else:
            msg = (
                f"only {len(hits)} of {cfg.min_fixations} needed fixations landed on the scene in "
                f"{cfg.timeout_s:.0f} s ({len(fixes)} fixations, {s['valid']}/{s['samples']} valid samples); "
                "look steadily at the object"
            )
            reason = Reason.FEW_FIXATIONS
        return self.fail(reason, msg)


class TrackGazeOnImage(TrackGaze):
    """segment.method proposals: the fixations without depth (module docstring)."""

    USE_DEPTH = False

    def headset_view(self):
        cam = self.backend.capability("headset_camera")
        return cam.capture() if cam is not None else None

    def landed(self, fixes) -> list:
        return list(fixes)  # mapped by the headset camera's image: they need no point on the depth


class ObserveGaze(TrackGaze):
    """segment.method gaze (IROS'23): the observation window and its hit points (module docstring)."""

    USE_DEPTH = False

    @property
    def window_s(self) -> float:
        return self.cfg.gaze.observation_s

    def gazing(self):
        # the observation countdown the person sees (and the headset's progress bar)
        self.feedback_message = f"keep looking all over the object: {self.next_eval - self.elapsed():.0f} s"
        self.backend.teacher.progress("Observe", min(self.elapsed() / self.window_s, 1.0))

    def before_mapping(self, cal):
        if len(self._batch) and self._batch.hit is None:
            return self.fail(
                Reason.NO_GAZE_HITS,
                "segment.method gaze needs the headset's gaze hit points, and the headset sends none "
                "(ROS: the gaze hit-point topic); use segment.method cloud",
            )
        self._points = gaze_points(self._batch, cal.T_base_headset)
        return None

    def on_success(self, result):
        """The window is over; Gaze Box judges its points (too few: look again)."""
        fixes, self.frame = result
        pts = self._points
        s = summarise_gaze(self._batch)
        if s["samples"] == 0:
            return self.fail(Reason.NO_GAZE, "no gaze samples arrived; is the eye tracker on and connected?")
        if s["valid"] == 0:
            return self.fail(
                Reason.INVALID_GAZE,
                f"all {s['samples']} gaze samples were invalid (eyes closed or tracking lost); look at the object",
            )
        self.bb.set(TEACH_GAZE_FRAME, self.frame)
        self.bb.set(TEACH_FIXATIONS, fixes)
        self.bb.set(TEACH_GAZE_POINTS, pts)
        n = int(np.all(np.isfinite(pts), axis=1).sum()) if pts is not None else 0
        self.feedback_message = f"{n} gaze points in {self.window_s:.0f} s"
        return Status.SUCCESS


class ObserveGazeOnDepth(ObserveGaze):
    """segment.method auto: the observation window and its hit points, and the fixations on the body
    camera's fused depth as well (the segmentation's input where that depth returns)."""

    USE_DEPTH = True


#: the leaf of each segment.method (the tree builder picks by it)
BY_METHOD = {"cloud": TrackGaze, "proposals": TrackGazeOnImage, "gaze": ObserveGaze, "auto": ObserveGazeOnDepth}
