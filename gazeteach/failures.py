"""Why a phase failed: one ``Reason`` per cause, and the library's one error base that carries it.

A leaf that fails writes ``/teach/failure`` with a ``Reason``; a recovery branch starts with a
condition (behaviours.FailureIs) that names the reasons it handles, so a misspelt reason is an
``AttributeError`` when the tree is built, not a recovery branch that silently never runs.
``Reason`` is a ``StrEnum``: its members are the strings that the reports, the session's
``status.jsonl`` and the learner's ``error.json`` hold, and they compare equal to those strings.

Each reason is one of three kinds, and tests/test_failures.py checks the three against the built
trees and every place a reason is raised:
- **handled**: a recovery branch's condition names it, or takes it as retryable (``RETRYABLE``:
  the person can put it right by looking again);
- **falls back** (``FALLS_BACK``): the next child of a selector takes over whatever the reason
  (ask once more after the first silence; defer a training that failed; the learner's branch logs
  it and trains again with the next object);
- **ends the object** (``ENDS_OBJECT``): nothing the dialogue can do; Give Up Object tells the
  person why and keeps the record (in the redetect tree: the session ends with the reason).
"""

from __future__ import annotations

from enum import StrEnum


class Reason(StrEnum):
    # the headset calibration (behaviours/calibration.py, the calibration timeouts)
    CALIBRATION_LOST = "calibration_lost"
    CALIBRATION_TIMEOUT = "calibration_timeout"
    # gazing (behaviours/track_gaze.py)
    NO_CAMERA = "no_camera"
    NO_GAZE = "no_gaze"
    INVALID_GAZE = "invalid_gaze"
    FEW_FIXATIONS = "few_fixations"
    NO_GAZE_HITS = "no_gaze_hits"
    GAZE_ERROR = "gaze_error"
    # segmenting and boxing (gazeteach/segmentation.py, gazeteach/localisation/, behaviours/segment.py)
    NO_GAZE_POINTS = "no_gaze_points"
    EMPTY_CLOUD = "empty_cloud"
    GAZE_OFF_TABLE = "gaze_off_table"
    GAZE_ON_TABLE = "gaze_on_table"
    NO_PLANE = "no_plane"
    NO_OBJECTS = "no_objects"
    ALL_REJECTED = "all_rejected"
    FEW_GAZE_POINTS = "few_gaze_points"
    BOX_TOO_LARGE = "box_too_large"
    BAD_IMAGE = "bad_image"
    NO_XIMGPROC = "no_ximgproc"
    NO_PROPOSALS = "no_proposals"
    NO_HEADSET_CAMERA = "no_headset_camera"
    TOO_FEW_MARKERS = "too_few_markers"
    DEGENERATE_MARKERS = "degenerate_markers"
    MARKERS_UNKNOWN = "markers_unknown"
    GAZE_NOT_ON_TABLE = "gaze_not_on_table"
    GAZE_BEHIND_ROBOT_CAMERA = "gaze_behind_robot_camera"
    GAZE_OUTSIDE_IMAGE = "gaze_outside_image"
    GAZE_OUTSIDE_SCENE_CAMERA = "gaze_outside_scene_camera"
    SEGMENTATION_ERROR = "segmentation_error"
    # the person's answers (behaviours/confirm.py, behaviours/get_class.py, the answer timeouts)
    REJECTED = "rejected"
    CONFIRM_TIMEOUT_ONCE = "confirm_timeout_once"
    CONFIRM_TIMEOUT = "confirm_timeout"
    SELECT_TIMEOUT_ONCE = "select_timeout_once"
    SELECT_TIMEOUT = "select_timeout"
    CLASS_NAME_TIMEOUT_ONCE = "class_name_timeout_once"
    CLASS_NAME_TIMEOUT = "class_name_timeout"
    INVALID_CLASS_NAME = "invalid_class_name"
    MOVE_TIMEOUT = "move_timeout"
    # planning the arc (gazeteach/arc.py, behaviours/plan_arc.py)
    NO_ESTIMATE = "no_estimate"
    NO_READY_POSE = "no_ready_pose"
    UNREACHABLE = "unreachable"
    TRAJECTORY = "trajectory"
    COLLISION = "collision"
    PLANNING_ERROR = "planning_error"
    # recording (gazeteach/recording.py, behaviours/record.py)
    NOT_READY = "not_ready"
    ARM_STOP = "arm_stop"
    ARM_CANCELLED = "arm"
    STORAGE = "storage"
    RESUME = "resume"
    NO_FRAMES = "no_frames"
    # labelling (behaviours/label.py)
    NO_LABELS = "no_labels"
    OBJECT_MOVED = "object_moved"
    LABEL_ERROR = "label_error"
    # training, in the dialogue or beside it (gazeteach/detector/, gazeteach/learner.py, behaviours/learn.py)
    TRAIN_ERROR = "train_error"
    TRAIN_OUT_OF_MEMORY = "train_out_of_memory"
    TRAIN_REQUEST = "train_request"
    LEARNER_DIED = "learner_died"
    # finding taught objects again (behaviours/detect.py)
    NO_MODEL = "no_model"
    NO_FRAME = "no_frame"
    NOT_RECOGNISED = "not_recognised"
    DETECTOR_ERROR = "detector_error"
    # the machinery (behaviours/common.py)
    CANCELLED = "cancelled"
    NOT_STARTED = "not_started"
    WORKER_ERROR = "worker_error"
    UNKNOWN = "unknown"

    @property
    def retryable(self) -> bool:
        """Whether looking again can put it right (the "Look Again" and "Unclear?" branches)."""
        return self in RETRYABLE


#: the person can put these right by looking again: gaze that did not land, a box that came out
#: wrong or was rejected, a name to give again, no frame or no detection yet in the redetect view
RETRYABLE = frozenset(
    {
        Reason.NO_GAZE,
        Reason.INVALID_GAZE,
        Reason.FEW_FIXATIONS,
        Reason.GAZE_ERROR,
        Reason.NO_GAZE_POINTS,
        Reason.EMPTY_CLOUD,
        Reason.GAZE_OFF_TABLE,
        Reason.GAZE_ON_TABLE,
        Reason.NO_PLANE,
        Reason.NO_OBJECTS,
        Reason.ALL_REJECTED,
        Reason.FEW_GAZE_POINTS,
        Reason.BOX_TOO_LARGE,
        Reason.BAD_IMAGE,
        Reason.NO_PROPOSALS,
        Reason.TOO_FEW_MARKERS,
        Reason.DEGENERATE_MARKERS,
        Reason.MARKERS_UNKNOWN,
        Reason.GAZE_NOT_ON_TABLE,
        Reason.GAZE_BEHIND_ROBOT_CAMERA,
        Reason.GAZE_OUTSIDE_IMAGE,
        Reason.GAZE_OUTSIDE_SCENE_CAMERA,
        Reason.SEGMENTATION_ERROR,
        Reason.REJECTED,
        Reason.INVALID_CLASS_NAME,
        Reason.ARM_STOP,
        Reason.NO_FRAME,
        Reason.NOT_RECOGNISED,
    }
)

#: a selector's next child takes over, whatever the reason: the first silence is asked again
#: (trees/teach.py answer_or_ask_again), a failed training is deferred (Defer Training), and the
#: learner's branch logs its failures and trains again with the next object
FALLS_BACK = frozenset(
    {
        Reason.CONFIRM_TIMEOUT_ONCE,
        Reason.SELECT_TIMEOUT_ONCE,
        Reason.CLASS_NAME_TIMEOUT_ONCE,
        Reason.TRAIN_ERROR,
        Reason.TRAIN_OUT_OF_MEMORY,
        Reason.TRAIN_REQUEST,
        Reason.LEARNER_DIED,
        Reason.CANCELLED,
    }
)

#: nothing in the dialogue can put these right: the object is given up with the reason (Give Up
#: Object), and the redetect session ends with it
ENDS_OBJECT = frozenset(
    {
        Reason.CALIBRATION_TIMEOUT,
        Reason.NO_CAMERA,
        Reason.NO_GAZE_HITS,
        Reason.NO_XIMGPROC,
        Reason.NO_HEADSET_CAMERA,
        Reason.CONFIRM_TIMEOUT,
        Reason.SELECT_TIMEOUT,
        Reason.CLASS_NAME_TIMEOUT,
        Reason.MOVE_TIMEOUT,
        Reason.NO_ESTIMATE,
        Reason.NO_READY_POSE,
        Reason.TRAJECTORY,
        Reason.COLLISION,
        Reason.PLANNING_ERROR,
        Reason.NOT_READY,
        Reason.ARM_CANCELLED,
        Reason.STORAGE,
        Reason.RESUME,
        Reason.NO_FRAMES,
        Reason.NO_LABELS,
        Reason.OBJECT_MOVED,
        Reason.LABEL_ERROR,
        Reason.NO_MODEL,
        Reason.DETECTOR_ERROR,
        Reason.NOT_STARTED,
        Reason.WORKER_ERROR,
        Reason.UNKNOWN,
    }
)


class TeachingError(Exception):
    """The library's failures that the dialogue acts on: a ``Reason``, a message for the person
    (what happened and what to do), and whether looking again can help (the reason's).
    ``Reason(reason)`` refuses a string that is no reason."""

    def __init__(self, reason: Reason, message: str):
        super().__init__(message)
        self.reason = Reason(reason)
        self.message = message
        self.retryable = self.reason.retryable
