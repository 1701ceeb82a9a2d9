"""Await Calibration: wait until the headset -> base_link transform is known and fresh.

Writes /teach/calibration. Fails after tree.calibration_timeout_s with a message the person sees.
"""
from py_trees.common import Status

from .common import Leaf


class AwaitCalibration(Leaf):
    WRITES = ("/teach/calibration",)

    def update(self):
        cfg = self.cfg.tree
        est = self.backend.calibration.headset_to_base()
        if est is not None:
            age = self.now() - est.stamp
            if age <= cfg.calibration_max_age_s:
                self.bb.set("/teach/calibration", est)
                self.feedback_message = f"calibrated (age {age:.2f} s)"
                return Status.SUCCESS
            self.feedback_message = f"calibration is {age:.1f} s old (max {cfg.calibration_max_age_s} s)"
        else:
            self.feedback_message = "waiting for the headset calibration"
        if self.elapsed() > cfg.calibration_timeout_s:
            why = "no headset calibration arrived" if est is None else \
                f"the headset calibration is stale ({self.now() - est.stamp:.1f} s old)"
            return self.fail("calibration_timeout", f"{why} within {cfg.calibration_timeout_s:.0f} s; "
                             "run the headset calibration (look at the robot's QR markers)")
        return Status.RUNNING
