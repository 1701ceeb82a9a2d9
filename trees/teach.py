"""The teaching tree: the whole dialogue, every branch of it a node the dashboard shows.

The tree as built with the defaults (HRI'23's dialogue, learn.mode background: the learner runs
beside the whole dialogue). It is drawn by trees/drawing.py from the tree itself, and a test fails
when this drawing differs from it (``python -m trees.drawing --update`` redraws it):

    [tree: teach]
    Parallel "Teach and Learn"
    ├─ Sequence "Dialogue"
    │  ├─ Selector "Teaching Session"
    │  │  ├─ Session Finished?
    │  │  ├─ Repeat "For Each Object"
    │  │  │  └─ Sequence "Object"
    │  │  │     ├─ Begin Object
    │  │  │     ├─ Selector "Teach or Give Up"
    │  │  │     │  ├─ Sequence "Teach Object"
    │  │  │     │  │  ├─ Timeout "Calibration Timeout" ─ Await Calibration
    │  │  │     │  │  ├─ Recovery "Until Reachable"
    │  │  │     │  │  │  ├─ Sequence "Locate"
    │  │  │     │  │  │  │  ├─ Recovery "Until Confirmed"
    │  │  │     │  │  │  │  │  ├─ Recovery "Keep Calibrated"
    │  │  │     │  │  │  │  │  │  ├─ Sequence "Identify"
    │  │  │     │  │  │  │  │  │  │  ├─ Sequence "Gaze While Calibrated"
    │  │  │     │  │  │  │  │  │  │  │  ├─ Calibration Fresh?
    │  │  │     │  │  │  │  │  │  │  │  └─ Sequence "Gaze and Segment" ─ Track Gaze, Segment
    │  │  │     │  │  │  │  │  │  │  ├─ Selector "Answer or Ask Again"
    │  │  │     │  │  │  │  │  │  │  │  ├─ Timeout "Await Confirm Timeout" ─ Await Confirm
    │  │  │     │  │  │  │  │  │  │  │  └─ Sequence "Ask Again (Await Confirm)"
    │  │  │     │  │  │  │  │  │  │  │     ├─ Show Box Again
    │  │  │     │  │  │  │  │  │  │  │     └─ Timeout "Await Confirm (again) Timeout" ─ Await Confirm (again)
    │  │  │     │  │  │  │  │  │  │  └─ Box Confirmed?
    │  │  │     │  │  │  │  │  │  └─ Sequence "Recalibrate"
    │  │  │     │  │  │  │  │  │     ├─ Calibration Lost?
    │  │  │     │  │  │  │  │  │     ├─ Ask To Recalibrate
    │  │  │     │  │  │  │  │  │     └─ Timeout "Recalibration Timeout" ─ Await Recalibration
    │  │  │     │  │  │  │  │  └─ Sequence "Look Again" ─ Rejected or Unclear?, Ask To Look Again
    │  │  │     │  │  │  │  ├─ Selector "Name Object"
    │  │  │     │  │  │  │  │  ├─ Name Known?
    │  │  │     │  │  │  │  │  └─ Recovery "Until Valid Name"
    │  │  │     │  │  │  │  │     ├─ Sequence "Ask Name"
    │  │  │     │  │  │  │  │     │  ├─ Ask Class Name
    │  │  │     │  │  │  │  │     │  ├─ Selector "Name or Ask Again"
    │  │  │     │  │  │  │  │     │  │  ├─ Timeout "Get Class Timeout" ─ Get Class
    │  │  │     │  │  │  │  │     │  │  └─ Sequence "Ask Again (Get Class)"
    │  │  │     │  │  │  │  │     │  │     ├─ Ask Class Name (again)
    │  │  │     │  │  │  │  │     │  │     └─ Timeout "Get Class (again) Timeout" ─ Get Class (again)
    │  │  │     │  │  │  │  │     │  └─ Validate Name
    │  │  │     │  │  │  │  │     └─ Sequence "Explain Name" ─ Name Invalid?, Explain The Name
    │  │  │     │  │  │  │  └─ Plan Arc
    │  │  │     │  │  │  └─ Sequence "Move It Closer"
    │  │  │     │  │  │     ├─ Unreachable?
    │  │  │     │  │  │     ├─ Ask To Move Closer
    │  │  │     │  │  │     └─ Timeout "Move Timeout" ─ Await Moved
    │  │  │     │  │  ├─ Recovery "Until Recorded"
    │  │  │     │  │  │  ├─ Record
    │  │  │     │  │  │  └─ Sequence "Resume Sweep" ─ Arm Stopped?, Tell Resuming
    │  │  │     │  │  ├─ Label
    │  │  │     │  │  └─ Selector "Hand Over or Defer" ─ Hand To Learner, Defer Training
    │  │  │     │  └─ Give Up Object
    │  │  │     ├─ Finish Object
    │  │  │     └─ One More Object?
    │  │  └─ No More Objects
    │  └─ Await Training
    ├─ Learn In Background
    └─ Learn Prototypes
    [/tree]

Begin Object clears what the last object left; Give Up Object tells the person why (the last
failure) and keeps the record. With learn.mode sequential the root is the Selector "Teaching
Session" and "Hand Over or Defer" is Selector "Train or Defer" ─ Train, Defer Training; with
tree.train false that step is left out.

With tree.dialogue iros23 (IROS'23, segment.method gaze) "Identify" is "Observe": ask for
"select", the observation window with its countdown (Track Gaze) and the box of the gaze points
(Gaze Box); with segment.method auto, the Selector "Segment or Gaze Box" in its place (the
segmentation where the depth returns on the gaze, ``find_object``). The class prompt opens as
soon as the box is made: there is no Await Confirm. The person aborts an object by saying nothing
when asked for "select" or for the class name (asked twice each), as the seed's headset sent
nothing without a class name (ARCHITECTURE.md draws it).

Recovery (behaviours.idioms) is Nav2's RecoveryNode: run the first child; when it fails, run
the second (a condition on why it failed, then what to do); when that succeeds, run the first
again. Timeout is py_trees' Timeout on the backend clock (ClockTimeout).
"""

from __future__ import annotations

import py_trees
from py_trees.composites import Selector, Sequence

from behaviours import (
    GAZE_BY_METHOD,
    SEGMENT_BY_METHOD,
    AskClassName,
    AskToMoveCloser,
    AskToSelect,
    AwaitCalibration,
    AwaitConfirm,
    AwaitMoved,
    AwaitSelect,
    AwaitTraining,
    BeginObject,
    BoxConfirmed,
    CalibrationFresh,
    ClockTimeout,
    DeferTraining,
    DepthReturns,
    FailureIs,
    FinishObject,
    GazeBox,
    GetClass,
    GiveUpObject,
    HandToLearner,
    Label,
    LearnInBackground,
    LearnPrototypes,
    NameKnown,
    OneMoreObject,
    PlanArc,
    Record,
    Recovery,
    Segment,
    SessionFinished,
    ShowBoxAgain,
    Tell,
    Train,
    ValidateName,
)
from behaviours.prompts import prompt
from gazeteach.config import SessionConfig
from gazeteach.failures import Reason


def answer_or_ask_again(
    name: str, wait, wait_again, ask_again, timeout_s: float, reasons: tuple[Reason, Reason], message: str
):
    """Wait for an answer; after ``timeout_s`` of silence (``reasons[0]``) ask once more and wait
    again; then fail with ``reasons[1]`` (the object is given up with ``message``)."""
    return Selector(
        name,
        memory=True,
        children=[
            ClockTimeout(f"{wait.name} Timeout", wait, timeout_s, reasons[0], prompt("no_answer")),
            Sequence(
                f"Ask Again ({wait.name})",
                memory=True,
                children=[
                    ask_again,
                    ClockTimeout(f"{wait_again.name} Timeout", wait_again, timeout_s, reasons[1], message),
                ],
            ),
        ],
    )


def await_calibration(cfg: SessionConfig):
    """Wait for a fresh headset calibration, at most tree.calibration_timeout_s (teach and redetect)."""
    return ClockTimeout(
        "Calibration Timeout",
        AwaitCalibration("Await Calibration"),
        cfg.tree.calibration_timeout_s,
        Reason.CALIBRATION_TIMEOUT,
        prompt("calibration_timeout"),
    )


def track_gaze(cfg: SessionConfig):
    """The leaf that collects the gaze: one per segment.method (behaviours/track_gaze.py)."""
    return GAZE_BY_METHOD[cfg.segment.method]("Track Gaze")


def find_object(cfg: SessionConfig):
    """What finds the object under the gaze: one leaf per segment.method (behaviours/segment.py);
    segment.method auto picks per object, Segment where the body camera's depth returns on the gaze
    hit points (Depth Returns?) and the Gaze Box where it does not or the segmentation finds nothing."""
    m = cfg.segment.method
    if m == "auto":
        cloud = Sequence(
            "Where Depth Returns", memory=True, children=[DepthReturns("Depth Returns?"), Segment("Segment")]
        )
        return Selector("Segment or Gaze Box", memory=True, children=[cloud, GazeBox("Gaze Box")])
    return SEGMENT_BY_METHOD[m]("Gaze Box" if m == "gaze" else "Segment")


def identify(cfg: SessionConfig):
    """Gaze, segment, show the box, get a confirm: retried after a rejection (the box is not shown
    again), with the calibration guarded every tick while gazing and segmenting.

    tree.dialogue iros23 (IROS'23): ask for "select" (asked once more after a silence), then the
    observation window with its countdown (Track Gaze) and the box of the gaze points (Gaze Box);
    no confirm. Too few gaze points on the table, or a box too large to circle, is looked at again."""
    t = cfg.tree
    iros23 = t.dialogue == "iros23"
    cfg.check("the teaching tree")  # the checks across settings are the model's (tree.dialogue iros23 and
    # segment.method gaze among them)
    gaze = Sequence(
        "Gaze While Calibrated",
        memory=False,
        children=[  # the eternal guard idiom
            CalibrationFresh("Calibration Fresh?"),
            Sequence(
                "Observe and Box" if iros23 else "Gaze and Segment",
                memory=True,
                children=[track_gaze(cfg), find_object(cfg)],
            ),
        ],
    )
    if iros23:
        select = answer_or_ask_again(
            "Select or Ask Again",
            AwaitSelect("Await Select"),
            AwaitSelect("Await Select (again)"),
            AskToSelect("Ask To Select (again)"),
            t.select_timeout_s,
            (Reason.SELECT_TIMEOUT_ONCE, Reason.SELECT_TIMEOUT),
            prompt("select_timeout"),
        )
        attempt = Sequence("Observe", memory=True, children=[AskToSelect("Ask To Select"), select, gaze])
    else:
        answer = answer_or_ask_again(
            "Answer or Ask Again",
            AwaitConfirm("Await Confirm"),
            AwaitConfirm("Await Confirm (again)"),
            ShowBoxAgain("Show Box Again"),
            t.confirm_timeout_s,
            (Reason.CONFIRM_TIMEOUT_ONCE, Reason.CONFIRM_TIMEOUT),
            prompt("confirm_timeout"),
        )
        attempt = Sequence("Identify", memory=True, children=[gaze, answer, BoxConfirmed("Box Confirmed?")])
    recalibrate = Sequence(
        "Recalibrate",
        memory=True,
        children=[
            FailureIs("Calibration Lost?", reasons={Reason.CALIBRATION_LOST}),
            Tell("Ask To Recalibrate", "recalibrate"),
            ClockTimeout(
                "Recalibration Timeout",
                AwaitCalibration("Await Recalibration"),
                t.recalibration_timeout_s,
                Reason.CALIBRATION_TIMEOUT,
                prompt("recalibration_timeout"),
            ),
        ],
    )
    calibrated = Recovery("Keep Calibrated", attempt, recalibrate, retries=t.recalibrations)
    look_again = Sequence(
        "Look Again",
        memory=True,
        children=[
            FailureIs("Rejected or Unclear?", retryable=True, unless={Reason.CALIBRATION_LOST}),
            Tell("Ask To Look Again", "look_again"),
        ],
    )
    return Recovery(
        "Until Boxed" if iros23 else "Until Confirmed", calibrated, look_again, retries=max(t.gaze_attempts - 1, 0)
    )


def name_object(cfg: SessionConfig):
    """Ask for the class name until a valid one comes (each invalid one explained); skipped when
    the dialogue already has one."""
    t = cfg.tree
    answer = answer_or_ask_again(
        "Name or Ask Again",
        GetClass("Get Class"),
        GetClass("Get Class (again)"),
        AskClassName("Ask Class Name (again)", again=True),
        t.class_name_timeout_s,
        (Reason.CLASS_NAME_TIMEOUT_ONCE, Reason.CLASS_NAME_TIMEOUT),
        prompt("class_name_timeout"),
    )
    ask = Sequence(
        "Ask Name", memory=True, children=[AskClassName("Ask Class Name"), answer, ValidateName("Validate Name")]
    )
    explain = Sequence(
        "Explain Name",
        memory=True,
        children=[
            FailureIs("Name Invalid?", reasons={Reason.INVALID_CLASS_NAME}),
            Tell("Explain The Name", "explain_name"),
        ],
    )
    return Selector(
        "Name Object",
        memory=True,
        children=[
            NameKnown("Name Known?"),
            Recovery("Until Valid Name", ask, explain, retries=max(t.class_name_attempts - 1, 0)),
        ],
    )


def move_it_closer(cfg: SessionConfig):
    return Sequence(
        "Move It Closer",
        memory=True,
        children=[
            FailureIs("Unreachable?", reasons={Reason.UNREACHABLE}),
            AskToMoveCloser("Ask To Move Closer"),
            ClockTimeout(
                "Move Timeout",
                AwaitMoved("Await Moved"),
                cfg.tree.move_timeout_s,
                Reason.MOVE_TIMEOUT,
                prompt("move_timeout"),
            ),
        ],
    )


def record(cfg: SessionConfig):
    resume = Sequence(
        "Resume Sweep",
        memory=True,
        children=[
            FailureIs("Arm Stopped?", reasons={Reason.ARM_STOP}),
            Tell("Tell Resuming", "resume_sweep"),
        ],
    )
    return Recovery("Until Recorded", Record("Record"), resume, retries=cfg.record.motion_retries)


def create_teach_tree(cfg: SessionConfig) -> py_trees.behaviour.Behaviour:
    locate = Sequence("Locate", memory=True, children=[identify(cfg), name_object(cfg), PlanArc("Plan Arc")])
    steps = [
        await_calibration(cfg),
        Recovery("Until Reachable", locate, move_it_closer(cfg), retries=cfg.tree.move_retries),
        record(cfg),
        Label("Label"),
    ]
    background = cfg.tree.train and cfg.learn.mode == "background"
    if background:
        steps.append(
            Selector(
                "Hand Over or Defer",
                memory=True,
                children=[HandToLearner("Hand To Learner"), DeferTraining("Defer Training")],
            )
        )
    elif cfg.tree.train:
        steps.append(
            Selector("Train or Defer", memory=True, children=[Train("Train"), DeferTraining("Defer Training")])
        )
    teach = Selector(
        "Teach or Give Up",
        memory=True,
        children=[Sequence("Teach Object", memory=True, children=steps), GiveUpObject("Give Up Object")],
    )
    one_object = Sequence(
        "Object",
        memory=True,
        children=[BeginObject("Begin Object"), teach, FinishObject("Finish Object"), OneMoreObject("One More Object?")],
    )
    # memory: Session Finished? asks the person once, at the start; a selector without memory would
    # ask again every tick and end a resumed session as soon as Begin Object told the person which
    # object comes next
    session = Selector(
        "Teaching Session",
        memory=True,
        children=[
            SessionFinished("Session Finished?"),
            py_trees.decorators.Repeat("For Each Object", one_object, num_success=-1),
            py_trees.behaviours.Success("No More Objects"),
        ],
    )
    if not background:
        return session
    # the learner beside the dialogue: a Parallel, so the dashboard shows both branches RUNNING side by side
    # and the one tick loop drives both; it ends when the dialogue ends (SuccessOnSelected), by which time
    # Await Training has waited for the last training (and a resumed session with nothing left to teach
    # still waits for the training its kill cut)
    dialogue = Sequence("Dialogue", memory=True, children=[session, AwaitTraining("Await Training")])
    return py_trees.composites.Parallel(
        "Teach and Learn",
        policy=py_trees.common.ParallelPolicy.SuccessOnSelected(children=[dialogue], synchronise=False),
        children=[dialogue, LearnInBackground("Learn In Background")]
        + ([LearnPrototypes("Learn Prototypes")] if cfg.learn.prototypes else []),
    )
