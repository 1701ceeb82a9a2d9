"""Plan Arc: reachable ring of wrist-camera poses around the box and its trajectories.
Reads /teach/estimate; writes /teach/plan. An unreachable object fails with the reachable share."""
from py_trees.common import Status

from gazeteach.arc import PlanningError, plan_arc

from .common import WorkerLeaf


class PlanArc(WorkerLeaf):
    READS = ("/teach/estimate",)
    WRITES = ("/teach/plan",)

    def on_initialise(self):
        est = self.get("/teach/estimate")
        self.job = None
        if est is None:
            return
        cfg = self.cfg
        arm = self.backend.arm
        self.start_job(lambda job: plan_arc(arm, est, cfg.arc, cfg.trajectory, arm.joint_positions(),
                                            cfg.record.speed_scale, job=job))

    def update(self):
        if self.job is None:
            return self.fail("no_estimate", "there is no segmented object to plan around")
        if not self.job.done:
            self.feedback_message = f"planning {100 * self.job.progress:.0f} %"
            return Status.RUNNING
        job, self.job = self.job, None
        res, idx = self.get("/session/results"), self.get("/session/index")
        if isinstance(job.error, PlanningError):
            if res is not None and idx is not None:
                res[idx]["reachable_fraction"] = job.error.fraction
            return self.fail(job.error.reason, str(job.error))
        if job.error is not None:
            return self.fail("planning_error", f"planning failed: {job.error_text}")
        plan = job.result
        self.bb.set("/teach/plan", plan)
        if res is not None and idx is not None:
            res[idx]["reachable_fraction"] = plan.fraction
        s = plan.summary()
        self.feedback_message = f"{s['kept']}/{s['waypoints']} poses, sweep {s['sweep_s']:.0f} s"
        self.backend.teacher.tell(f"I will record the object from {100 * s['reachable_fraction']:.0f} % of the way around it")
        return Status.SUCCESS
