"""The teaching tree: one dialogue per object, nine phases.

    ForEachObject "Teaching Session"
    └── Sequence "Teach Object" (memory)
        ├── Await Calibration
        ├── Regaze "Until Confirmed"            (retries after a rejected box or bad gaze)
        │   └── Sequence "Identify" (memory)
        │       ├── Track Gaze
        │       ├── Segment
        │       └── Await Confirm
        ├── Get Class
        ├── Plan Arc
        ├── Record
        ├── Label
        └── Train                               (left out with tree.train = false)
"""
from __future__ import annotations

import py_trees

from behaviours import (AwaitCalibration, AwaitConfirm, ForEachObject, GetClass, Label, PlanArc, Record, Regaze,
                        Segment, TrackGaze, Train)
from gazeteach.config import SessionConfig


def create_teach_tree(cfg: SessionConfig) -> py_trees.behaviour.Behaviour:
    identify = py_trees.composites.Sequence("Identify", memory=True,
                                            children=[TrackGaze("Track Gaze"), Segment("Segment"),
                                                      AwaitConfirm("Await Confirm")])
    dialogue = py_trees.composites.Sequence("Teach Object", memory=True, children=[
        AwaitCalibration("Await Calibration"),
        Regaze("Until Confirmed", identify, attempts=cfg.tree.gaze_attempts),
        GetClass("Get Class"), PlanArc("Plan Arc"), Record("Record"), Label("Label")]
        + ([Train("Train")] if cfg.tree.train else []))
    return ForEachObject("Teaching Session", dialogue)
