"""Plan Arc: reachable ring of wrist-camera poses around the box and its trajectories. An
unreachable object fails with the reachable share (reason ``unreachable``: the tree asks the
person to move it closer).

Reads: /teach/estimate. Writes: /teach/plan, /teach/record (reachable_fraction)."""

from py_trees.common import Status

from gazeteach.arc import PlanningError, plan_arc
from gazeteach.failures import Reason
from gazeteach.keys import TEACH_ESTIMATE, TEACH_PLAN

from .common import WorkerLeaf
from .prompts import say


class PlanArc(WorkerLeaf):
    READS = (TEACH_ESTIMATE,)
    WRITES = (TEACH_PLAN,)
    PHASE = "Plan Arc"
    ERROR_REASON = Reason.PLANNING_ERROR

    def start(self):
        est = self.get(TEACH_ESTIMATE)
        if est is None:
            return self.fail(Reason.NO_ESTIMATE, "there is no segmented object to plan around")
        cfg, arm = self.cfg, self.backend.arm
        self.start_job(
            lambda job: plan_arc(
                arm, est, cfg.arc, cfg.trajectory, arm.joint_positions(), cfg.record.speed_scale, job=job
            )
        )
        return None

    def running(self, job):
        self.feedback_message = f"planning {100 * job.progress:.0f} %"
        return Status.RUNNING

    def on_error(self, job):
        if isinstance(job.error, PlanningError):
            self.update_record(reachable_fraction=job.error.fraction)
            return self.fail(job.error.reason, str(job.error))
        return super().on_error(job)

    def on_success(self, plan):
        self.bb.set(TEACH_PLAN, plan)
        self.update_record(reachable_fraction=plan.fraction)
        s = plan.summary()
        self.feedback_message = f"{s['kept']}/{s['waypoints']} poses, sweep {s['sweep_s']:.0f} s"
        self.backend.teacher.tell(say("arc_coverage", percent=100 * s["reachable_fraction"]))
        return Status.SUCCESS
