"""py_trees leaves of the teaching dialogue, one module per phase. Thin: read the blackboard,
call gazeteach, write the blackboard. Every leaf takes its ports from the backend object on the
blackboard (``/backend``), so swapping ``/config/backend`` swaps every leaf's world."""

from .calibration import AwaitCalibration
from .track_gaze import TrackGaze
from .segment import Segment
from .confirm import AwaitConfirm
from .get_class import GetClass
from .plan_arc import PlanArc
from .record import Record
from .label import Label
from .train import Train
from .common import Regaze, ForEachObject, PHASES

__all__ = ["AwaitCalibration", "TrackGaze", "Segment", "AwaitConfirm", "GetClass", "PlanArc", "Record",
           "Label", "Train", "Regaze", "ForEachObject", "PHASES"]
