"""py_trees leaves of the teaching dialogue, one module per phase, and the dialogue's small
leaves and two control nodes. Thin: read the blackboard, call gazeteach, write the blackboard.
Every leaf takes its ports from the backend object on the blackboard (``/backend``), so swapping
``/config/backend`` swaps every leaf's world."""

from .calibration import AwaitCalibration, CalibrationFresh
from .common import PHASES
from .confirm import AwaitConfirm, BoxConfirmed, ShowBoxAgain
from .dialogue import BeginObject, FailureIs, FinishObject, GiveUpObject, OneMoreObject, SessionFinished, Tell
from .get_class import AskClassName, GetClass, NameKnown, ValidateName
from .idioms import ClockTimeout, Recovery
from .label import Label
from .learn import AwaitTraining, HandToLearner, LearnInBackground, LearnPrototypes
from .move import AskToMoveCloser, AwaitMoved
from .plan_arc import PlanArc
from .record import Record
from .segment import BY_METHOD as SEGMENT_BY_METHOD
from .segment import DepthReturns, GazeBox, ProposeBox, Segment
from .select import AskToSelect, AwaitSelect
from .track_gaze import BY_METHOD as GAZE_BY_METHOD
from .track_gaze import ObserveGaze, TrackGaze, TrackGazeOnImage
from .train import DeferTraining, Train

__all__ = [
    "AwaitCalibration",
    "CalibrationFresh",
    "TrackGaze",
    "TrackGazeOnImage",
    "ObserveGaze",
    "GAZE_BY_METHOD",
    "Segment",
    "DepthReturns",
    "GazeBox",
    "ProposeBox",
    "SEGMENT_BY_METHOD",
    "AwaitConfirm",
    "AskToSelect",
    "AwaitSelect",
    "BoxConfirmed",
    "ShowBoxAgain",
    "AskClassName",
    "GetClass",
    "NameKnown",
    "ValidateName",
    "PlanArc",
    "AskToMoveCloser",
    "AwaitMoved",
    "Record",
    "Label",
    "Train",
    "DeferTraining",
    "HandToLearner",
    "LearnInBackground",
    "LearnPrototypes",
    "AwaitTraining",
    "BeginObject",
    "FailureIs",
    "FinishObject",
    "GiveUpObject",
    "OneMoreObject",
    "SessionFinished",
    "Tell",
    "ClockTimeout",
    "Recovery",
    "PHASES",
]
