"""Segment: the body camera's cloud -> the object the fixations vote for -> 3D box; the box is
shown to the person (Teacher.show_box). Reads /teach/gaze_frame, /teach/fixations; writes
/teach/estimate. Segmentation failures are retryable (the tree re-gazes)."""
from py_trees.common import Status

from gazeteach.segmentation import SegmentationError, segment_object

from .common import WorkerLeaf


def _segment(job, frame, fixations, cfg):
    pts, rgb = frame.colored_cloud(stride=cfg.cloud_stride)
    return segment_object(pts, fixations, cfg, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics, colors=rgb)


class Segment(WorkerLeaf):
    READS = ("/teach/gaze_frame", "/teach/fixations")
    WRITES = ("/teach/estimate",)

    def on_initialise(self):
        frame, fixes = self.get("/teach/gaze_frame"), self.get("/teach/fixations")
        self.job = None
        if frame is None or not fixes:
            return
        self.start_job(_segment, frame, fixes, self.cfg.segment)

    def update(self):
        if self.job is None:
            return self.fail("no_gaze_points", "there are no fixations to segment; look at the object", retryable=True)
        if not self.job.done:
            return Status.RUNNING
        job, self.job = self.job, None
        if isinstance(job.error, SegmentationError):
            return self.fail(job.error.reason, str(job.error), retryable=True)
        if job.error is not None:
            return self.fail("segmentation_error", f"segmentation failed: {job.error_text}", retryable=True)
        est = job.result
        self.bb.set("/teach/estimate", est)
        self.backend.teacher.show_box(est)
        e = est.extent
        self.feedback_message = f"box {e[0]*100:.0f}x{e[1]*100:.0f}x{e[2]*100:.0f} cm, {len(est.points)} points"
        return Status.SUCCESS
