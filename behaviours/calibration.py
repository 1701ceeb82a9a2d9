"""Calibration: wait until the headset -> base_link transform is known and fresh (Await
Calibration, under a ClockTimeout), and the guard that checks it every tick while the person
gazes (Calibration Fresh?)."""

from py_trees.common import Status

from gazeteach.failures import Reason
from gazeteach.keys import TEACH_CALIBRATION

from .common import Leaf


def _state(leaf):
    """(estimate or None, its age in s or None)."""
    est = leaf.backend.calibration.headset_to_base()
    return est, (None if est is None else leaf.now() - est.stamp)


class AwaitCalibration(Leaf):
    """RUNNING until a calibration no older than tree.calibration_max_age_s is there, then SUCCESS
    (the tree's timeout decides how long to wait).

    Writes: /teach/calibration."""

    WRITES = (TEACH_CALIBRATION,)
    PHASE = "Await Calibration"

    def update(self):
        est, age = _state(self)
        max_age = self.cfg.tree.calibration_max_age_s
        if est is not None and age <= max_age:
            self.bb.set(TEACH_CALIBRATION, est)
            self.feedback_message = f"calibrated (age {age:.2f} s)"
            return Status.SUCCESS
        self.feedback_message = (
            "waiting for the headset calibration"
            if est is None
            else f"calibration is {age:.1f} s old (max {max_age} s)"
        )
        return Status.RUNNING


class CalibrationFresh(Leaf):
    """Condition (the guard over gazing and segmenting): SUCCESS while the calibration is known and
    fresh; FAILURE with reason ``calibration_lost`` when it is gone or stopped updating."""

    def update(self):
        est, age = _state(self)
        max_age = self.cfg.tree.calibration_max_age_s
        if est is not None and age <= max_age:
            self.feedback_message = f"age {age:.2f} s"
            return Status.SUCCESS
        why = (
            "the headset calibration was lost"
            if est is None
            else f"the headset calibration stopped updating ({age:.1f} s old, max {max_age} s)"
        )
        return self.fail(Reason.CALIBRATION_LOST, why)
