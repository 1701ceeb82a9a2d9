"""The leaves that find the object under the gaze and show its box to the person
(Teacher.show_box), one per method; the tree builder picks the one that ``segment.method`` names.
Boxes the person rejected in this dialogue (/teach/rejected) are excluded, so the same box is
never shown twice. Their failures are retryable (the tree re-gazes).

- Segment (``cloud``, HRI'22): the body camera's cloud -> the object the fixations point at -> 3D box.
- Propose Box (``proposals``, IROS'20, an RGB camera only): the gaze is mapped into the body image
  through the table markers seen by the headset's scene camera (/teach/headset_view), selective
  search is distilled by it, and the best box not rejected yet is shown.
- Gaze Box (``gaze``, IROS'23, no depth): the box of the observation window's gaze hit points,
  median and 3 x IQR (gazeteach/localisation/gazebox.py).
- Depth Returns? (``auto``): the condition that picks Segment over Gaze Box, per object
  (trees/teach.py ``find_object``).
"""

from py_trees.common import Status

from gazeteach.depth import depth_returns
from gazeteach.failures import Reason
from gazeteach.keys import (
    TEACH_CALIBRATION,
    TEACH_ESTIMATE,
    TEACH_FIXATIONS,
    TEACH_GAZE_FRAME,
    TEACH_GAZE_POINTS,
    TEACH_HEADSET_VIEW,
    TEACH_RECORD,
    TEACH_REJECTED,
)
from gazeteach.localisation.gazebox import gaze_box
from gazeteach.localisation.proposals import gaze_proposals
from gazeteach.ports import require
from gazeteach.segmentation import segment_object

from .common import Leaf, WorkerLeaf


def _segment(job, frame, fixations, cfg, exclude):
    pts, rgb = frame.colored_cloud(stride=cfg.cloud_stride)
    job.check()
    return segment_object(
        pts,
        fixations,
        cfg,
        T_base_cam=frame.T_base_cam,
        intrinsics=frame.intrinsics,
        colors=rgb,
        exclude=exclude,
        check=job.check,
    )


def _gaze_box(job, frame, points, cfg):
    return gaze_box(points, cfg, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics)


def _propose(job, frame, view, fixations, T_base_headset, cfg, board, exclude):
    return gaze_proposals(frame, view, fixations, T_base_headset, cfg, board, exclude=exclude, check=job.check)


class _ShowsBox(WorkerLeaf):
    """What the three have in common: the box found is the estimate, and the person sees it."""

    WRITES = (TEACH_ESTIMATE,)
    PHASE = "Segment"
    ERROR_REASON = Reason.SEGMENTATION_ERROR

    def running(self, job):
        self.feedback_message = "segmenting"
        return Status.RUNNING

    def describe(self, est, n_rejected: int) -> str:
        e = est.extent
        what = f"{est.votes} gaze points" if est.source == "gaze" else f"{len(est.points)} points"
        return f"box {e[0] * 100:.0f}x{e[1] * 100:.0f}x{e[2] * 100:.0f} cm, {what}" + (
            f", {n_rejected} rejected box(es) excluded" if n_rejected else ""
        )

    def on_success(self, est):
        self.feedback_message = self.describe(est, len(self.get(TEACH_REJECTED) or []))
        if isinstance(est, dict):  # proposals: the best box not rejected yet
            est = est["candidates"][0]
        self.bb.set(TEACH_ESTIMATE, est)
        self.backend.teacher.show_box(est)
        return Status.SUCCESS


class Segment(_ShowsBox):
    """segment.method cloud: the object the fixations point at in the body camera's cloud.

    Reads: /teach/gaze_frame, /teach/fixations, /teach/rejected. Writes: /teach/estimate."""

    READS = (TEACH_GAZE_FRAME, TEACH_FIXATIONS, TEACH_REJECTED)

    def start(self):
        frame, fixes = self.get(TEACH_GAZE_FRAME), self.get(TEACH_FIXATIONS)
        if frame is None or not fixes:
            return self.fail(Reason.NO_GAZE_POINTS, "there are no fixations to segment; look at the object")
        rejected = self.get(TEACH_REJECTED) or []
        self.start_job(_segment, frame, fixes, self.cfg.segment, [(r.aabb_min, r.aabb_max) for r in rejected])
        return None


class ProposeBox(_ShowsBox):
    """segment.method proposals: the best selective-search box holding the gaze, mapped through
    the table markers the headset's scene camera sees.

    Reads: /teach/gaze_frame, /teach/fixations, /teach/headset_view, /teach/calibration,
    /teach/rejected. Writes: /teach/estimate."""

    READS = (TEACH_GAZE_FRAME, TEACH_FIXATIONS, TEACH_HEADSET_VIEW, TEACH_CALIBRATION, TEACH_REJECTED)

    def needs(self, backend):
        require(
            backend,
            "headset_camera",
            f"{self.name} with segment.method proposals",
            "set segment.method: cloud (--segment-method cloud), or give the backend a headset camera",
        )

    def start(self):
        frame, fixes = self.get(TEACH_GAZE_FRAME), self.get(TEACH_FIXATIONS)
        if frame is None or not fixes:
            return self.fail(Reason.NO_GAZE_POINTS, "there are no fixations to segment; look at the object")
        view, cal = self.get(TEACH_HEADSET_VIEW), self.get(TEACH_CALIBRATION)
        if view is None or cal is None:
            return self.fail(
                Reason.NO_HEADSET_CAMERA,
                "segment.method proposals maps gaze through the headset's "
                "scene camera, and this backend sends no headset images; use segment.method cloud",
            )
        rejected = self.get(TEACH_REJECTED) or []
        self.start_job(
            _propose,
            frame,
            view,
            fixes,
            cal.T_base_headset,
            self.cfg.segment,
            self.backend.capability("markers"),
            [r.box2d for r in rejected],
        )
        return None

    def describe(self, res, n_rejected: int) -> str:
        return (
            f"proposal {res['indices'][0]} of {res['distilled']} holding the gaze "
            f"({res['proposals']} in all, {n_rejected} rejected)"
        )


class GazeBox(_ShowsBox):
    """segment.method gaze: the box of the observation window's gaze hit points.

    Reads: /teach/gaze_frame, /teach/gaze_points, /teach/rejected. Writes: /teach/estimate."""

    READS = (TEACH_GAZE_FRAME, TEACH_GAZE_POINTS, TEACH_REJECTED)

    def start(self):
        frame, points = self.get(TEACH_GAZE_FRAME), self.get(TEACH_GAZE_POINTS)
        if frame is None or points is None:
            return self.fail(Reason.NO_GAZE_POINTS, "there are no gaze points to box; look at the object")
        self.start_job(_gaze_box, frame, points, self.cfg.segment)
        return None


class DepthReturns(Leaf):
    """Condition (segment.method auto): SUCCESS when the body camera's depth returns on at least
    segment.auto_depth_share of the gaze hit points it sees (the cloud has the object: Segment),
    FAILURE otherwise (a black, chrome or flat thing: the Gaze Box). Not a failure of the dialogue:
    it records no reason. The share goes into the dialogue's record (``depth_returns``).

    Reads: /teach/gaze_frame, /teach/gaze_points. Writes: /teach/record."""

    READS = (TEACH_GAZE_FRAME, TEACH_GAZE_POINTS)
    WRITES = (TEACH_RECORD,)

    def update(self):
        frame, points = self.get(TEACH_GAZE_FRAME), self.get(TEACH_GAZE_POINTS)
        c = self.cfg.segment
        r = depth_returns(points, frame, c.auto_depth_tol_m) if frame is not None else {"share": None, "in_view": 0}
        self.update_record(depth_returns=None if r["share"] is None else round(r["share"], 3))
        if r["share"] is not None and r["share"] >= c.auto_depth_share:
            self.feedback_message = f"depth on {100 * r['share']:.0f} % of {r['in_view']} gaze points: segment"
            return Status.SUCCESS
        seen = "no gaze point in view" if r["share"] is None else f"depth on {100 * r['share']:.0f} %"
        self.feedback_message = f"{seen} (< {100 * c.auto_depth_share:.0f} %): the gaze box"
        return Status.FAILURE


#: the leaf of each segment.method (the tree builder picks by it)
BY_METHOD = {"cloud": Segment, "proposals": ProposeBox, "gaze": GazeBox}
