"""Segment: the body camera's cloud -> the object the fixations vote for -> 3D box; the box is
shown to the person (Teacher.show_box). Reads /teach/gaze_frame, /teach/fixations; writes
/teach/estimate. Segmentation failures are retryable (the tree re-gazes).

With segment.method = proposals (IROS'20, an RGB camera only): the gaze is mapped into the body
image through the table markers seen by the headset's scene camera (/teach/headset_view),
selective search is distilled by it, and the first few boxes become /teach/estimate (the first,
shown) and /teach/candidates (the rest, which Await Confirm shows in turn when one is rejected)."""
from py_trees.common import Status

from gazeteach.localisation.markers import MappingError
from gazeteach.localisation.proposals import ProposalError, gaze_proposals
from gazeteach.segmentation import SegmentationError, segment_object

from .common import WorkerLeaf


def _segment(job, frame, fixations, cfg):
    pts, rgb = frame.colored_cloud(stride=cfg.cloud_stride)
    return segment_object(pts, fixations, cfg, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics, colors=rgb)


def _propose(job, frame, view, fixations, T_base_headset, cfg, board):
    return gaze_proposals(frame, view, fixations, T_base_headset, cfg, board)


class Segment(WorkerLeaf):
    READS = ("/teach/gaze_frame", "/teach/fixations", "/teach/headset_view", "/teach/calibration")
    WRITES = ("/teach/estimate", "/teach/candidates")

    def on_initialise(self):
        frame, fixes = self.get("/teach/gaze_frame"), self.get("/teach/fixations")
        self.job = None
        self._no_view = False
        self.bb.set("/teach/candidates", [])
        if frame is None or not fixes:
            return
        if self.cfg.segment.method == "proposals":
            view, cal = self.get("/teach/headset_view"), self.get("/teach/calibration")
            if view is None or cal is None:
                self._no_view = True
                return
            self.start_job(_propose, frame, view, fixes, cal.T_base_headset, self.cfg.segment,
                           getattr(self.backend, "marker_board", None))
            return
        self.start_job(_segment, frame, fixes, self.cfg.segment)

    def update(self):
        if self._no_view:
            return self.fail("no_headset_camera", "segment.method proposals maps gaze through the headset's scene "
                             "camera, and this backend sends no headset images; use segment.method cloud")
        if self.job is None:
            return self.fail("no_gaze_points", "there are no fixations to segment; look at the object", retryable=True)
        if not self.job.done:
            return Status.RUNNING
        job, self.job = self.job, None
        if isinstance(job.error, (SegmentationError, MappingError, ProposalError)):
            return self.fail(job.error.reason, str(job.error), retryable=True)
        if job.error is not None:
            return self.fail("segmentation_error", f"segmentation failed: {job.error_text}", retryable=True)
        est = job.result
        if isinstance(est, dict):            # proposals: the first box is shown, the rest wait their turn
            res, est = est, est["candidates"][0]
            self.bb.set("/teach/candidates", list(res["candidates"][1:]))
            self.bb.set("/teach/estimate", est)
            self.backend.teacher.show_box(est)
            self.feedback_message = (f"box 1 of {len(res['candidates'])}: proposal {res['indices'][0]} of "
                                     f"{res['distilled']} holding the gaze ({res['proposals']} in all)")
            return Status.SUCCESS
        self.bb.set("/teach/estimate", est)
        self.backend.teacher.show_box(est)
        e = est.extent
        self.feedback_message = f"box {e[0]*100:.0f}x{e[1]*100:.0f}x{e[2]*100:.0f} cm, {len(est.points)} points"
        return Status.SUCCESS
