"""The teaching tree: the whole dialogue, every branch of it a node the dashboard shows.

    Selector "Teaching Session"
    ├── Session Finished?                           a resumed session with nothing left to teach
    ├── Repeat "For Each Object"                    until the person wants no more
    │   └── Sequence "Object"
    │       ├── Begin Object
    │       ├── Selector "Teach or Give Up"
    │       │   ├── Sequence "Teach Object"
    │       │   │   ├── Timeout "Calibration Timeout" ─ Await Calibration
    │       │   │   ├── Recovery "Until Reachable"
    │       │   │   │   ├── Sequence "Locate"
    │       │   │   │   │   ├── Recovery "Until Confirmed"              a rejected box: look again
    │       │   │   │   │   │   ├── Recovery "Keep Calibrated"          a lost calibration: recalibrate
    │       │   │   │   │   │   │   ├── Sequence "Identify"
    │       │   │   │   │   │   │   │   ├── Sequence "Gaze While Calibrated"   (eternal guard)
    │       │   │   │   │   │   │   │   │   ├── Calibration Fresh?
    │       │   │   │   │   │   │   │   │   └── Sequence "Gaze and Segment" ─ Track Gaze, Segment
    │       │   │   │   │   │   │   │   ├── Selector "Answer or Ask Again"
    │       │   │   │   │   │   │   │   │   ├── Timeout "Confirm Timeout" ─ Await Confirm
    │       │   │   │   │   │   │   │   │   └── Sequence "Ask Again" ─ Show Box Again, Timeout ─ Await Confirm (again)
    │       │   │   │   │   │   │   │   └── Box Confirmed?
    │       │   │   │   │   │   │   └── Sequence "Recalibrate" ─ Calibration Lost?, Ask To Recalibrate,
    │       │   │   │   │   │   │                                Timeout ─ Await Recalibration
    │       │   │   │   │   │   └── Sequence "Look Again" ─ Rejected or Unclear?, Ask To Look Again
    │       │   │   │   │   ├── Selector "Name Object"
    │       │   │   │   │   │   ├── Name Known?                      kept when the object was moved
    │       │   │   │   │   │   └── Recovery "Until Valid Name"
    │       │   │   │   │   │       ├── Sequence "Ask Name" ─ Ask Class Name, Selector "Name or Ask Again"
    │       │   │   │   │   │       │   (Timeout ─ Get Class | Ask Class Name (again), Timeout ─ Get Class (again)),
    │       │   │   │   │   │       │   Validate Name
    │       │   │   │   │   │       └── Sequence "Explain Name" ─ Name Invalid?, Explain The Name
    │       │   │   │   │   └── Plan Arc
    │       │   │   │   └── Sequence "Move It Closer" ─ Unreachable?, Ask To Move Closer, Timeout ─ Await Moved
    │       │   │   ├── Recovery "Until Recorded" ─ Record | Sequence "Resume Sweep" ─ Arm Stopped?, Tell Resuming
    │       │   │   ├── Label
    │       │   │   └── Selector "Train or Defer" ─ Train | Defer Training    (left out with tree.train = false)
    │       │   └── Give Up Object                  tell why, keep the record, go on
    │       ├── Finish Object
    │       └── One More Object?
    └── No More Objects

With learn.mode background (the default) "Train or Defer" is instead Selector "Hand Over or
Defer" ─ Hand To Learner | Defer Training, and the learner runs beside the whole dialogue:

    Parallel "Teach and Learn"                      ends when the dialogue ends
    ├── Sequence "Dialogue" ─ Selector "Teaching Session" (above), Await Training
    ├── Learn In Background                         trains the newest request, lands each model
    └── Learn Prototypes                            the instant recogniser of what was labelled

With tree.dialogue iros23 (IROS'23, segment.method gaze) "Identify" is instead

    Sequence "Observe" ─ Ask To Select, Selector "Select or Ask Again"
    │   (Timeout ─ Await Select | Ask To Select (again), Timeout ─ Await Select (again)),
    └── Sequence "Gaze While Calibrated" ─ Calibration Fresh?, Sequence "Observe and Box" ─
        Track Gaze (the observation countdown), Gaze Box

inside Recovery "Until Boxed" (Keep Calibrated and Look Again as above), and the class prompt
opens as soon as the box is made: there is no Await Confirm. The person aborts an object by
saying nothing when asked for "select" or for the class name (asked twice each), as the seed's
headset sent nothing without a class name.

Recovery (behaviours.idioms) is Nav2's RecoveryNode: run the first child; when it fails, run
the second (a condition on why it failed, then what to do); when that succeeds, run the first
again. Timeout is py_trees' Timeout on the backend clock (ClockTimeout).
"""

from __future__ import annotations

import py_trees
from py_trees.composites import Selector, Sequence

from behaviours import (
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
    FailureIs,
    FinishObject,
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
    TrackGaze,
    Train,
    ValidateName,
)
from gazeteach.config import ConfigError, SessionConfig

RECALIBRATE = "{failure}: please calibrate the headset again (look at the robot's QR markers)"


def answer_or_ask_again(name: str, wait, wait_again, ask_again, timeout_s: float, reason: str, message: str):
    """Wait for an answer; after ``timeout_s`` of silence ask once more and wait again; then fail
    with ``reason`` (the object is given up with ``message``)."""
    return Selector(
        name,
        memory=True,
        children=[
            ClockTimeout(f"{wait.name} Timeout", wait, timeout_s, f"{reason}_once", "no answer within {s:.0f} s"),
            Sequence(
                f"Ask Again ({wait.name})",
                memory=True,
                children=[
                    ask_again,
                    ClockTimeout(f"{wait_again.name} Timeout", wait_again, timeout_s, reason, message),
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
        "calibration_timeout",
        "no fresh headset calibration within {s:.0f} s; run the headset calibration (look at the robot's QR markers)",
    )


def identify(cfg: SessionConfig):
    """Gaze, segment, show the box, get a confirm: retried after a rejection (the box is not shown
    again), with the calibration guarded every tick while gazing and segmenting.

    tree.dialogue iros23 (IROS'23): ask for "select" (asked once more after a silence), then the
    observation window with its countdown (Track Gaze) and the box of the gaze points (Gaze Box);
    no confirm. Too few gaze points on the table, or a box too large to circle, is looked at again."""
    t = cfg.tree
    iros23 = t.dialogue == "iros23"
    if iros23 and cfg.segment.method != "gaze":
        raise ConfigError(
            f"tree.dialogue iros23 boxes the object by the gaze alone, and segment.method is "
            f"{cfg.segment.method!r}; set segment.method gaze (or tree.dialogue hri23)"
        )
    gaze = Sequence(
        "Gaze While Calibrated",
        memory=False,
        children=[  # the eternal guard idiom
            CalibrationFresh("Calibration Fresh?"),
            Sequence(
                "Observe and Box" if iros23 else "Gaze and Segment",
                memory=True,
                children=[TrackGaze("Track Gaze"), Segment("Gaze Box" if iros23 else "Segment")],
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
            "select_timeout",
            'no "select" within {s:.0f} s, asked twice; stopped teaching this object',
        )
        attempt = Sequence("Observe", memory=True, children=[AskToSelect("Ask To Select"), select, gaze])
    else:
        answer = answer_or_ask_again(
            "Answer or Ask Again",
            AwaitConfirm("Await Confirm"),
            AwaitConfirm("Await Confirm (again)"),
            ShowBoxAgain("Show Box Again"),
            t.confirm_timeout_s,
            "confirm_timeout",
            "no confirmation within {s:.0f} s, asked twice; stopped teaching this object",
        )
        attempt = Sequence("Identify", memory=True, children=[gaze, answer, BoxConfirmed("Box Confirmed?")])
    recalibrate = Sequence(
        "Recalibrate",
        memory=True,
        children=[
            FailureIs("Calibration Lost?", reasons={"calibration_lost"}),
            Tell("Ask To Recalibrate", RECALIBRATE),
            ClockTimeout(
                "Recalibration Timeout",
                AwaitCalibration("Await Recalibration"),
                t.recalibration_timeout_s,
                "calibration_timeout",
                "the headset calibration did not come back within {s:.0f} s; calibrate "
                "the headset (look at the robot's QR markers), then teach the object again",
            ),
        ],
    )
    calibrated = Recovery("Keep Calibrated", attempt, recalibrate, retries=t.recalibrations)
    look_again = Sequence(
        "Look Again",
        memory=True,
        children=[
            FailureIs("Rejected or Unclear?", retryable=True, unless={"calibration_lost"}),
            Tell("Ask To Look Again", "{failure}. Please look at the object again"),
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
        "class_name_timeout",
        "no class name within {s:.0f} s, asked twice; stopped teaching this object",
    )
    ask = Sequence(
        "Ask Name", memory=True, children=[AskClassName("Ask Class Name"), answer, ValidateName("Validate Name")]
    )
    explain = Sequence(
        "Explain Name",
        memory=True,
        children=[
            FailureIs("Name Invalid?", reasons={"invalid_class_name"}),
            Tell("Explain The Name", "{failure}; please give another name"),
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
            FailureIs("Unreachable?", reasons={"unreachable"}),
            AskToMoveCloser("Ask To Move Closer"),
            ClockTimeout(
                "Move Timeout",
                AwaitMoved("Await Moved"),
                cfg.tree.move_timeout_s,
                "move_timeout",
                "the object was not moved closer within {s:.0f} s; stopped teaching this object",
            ),
        ],
    )


def record(cfg: SessionConfig):
    resume = Sequence(
        "Resume Sweep",
        memory=True,
        children=[
            FailureIs("Arm Stopped?", reasons={"arm_stop"}),
            Tell("Tell Resuming", "{failure}. I will go on from where the arm stopped"),
        ],
    )
    return Recovery("Until Recorded", Record("Record"), resume, retries=cfg.record.motion_retries)


def create_teach_tree(cfg: SessionConfig) -> py_trees.behaviour.Behaviour:
    locate = Sequence("Locate", memory=True, children=[identify(cfg), name_object(cfg), PlanArc("Plan Arc")])
    steps = [
        await_calibration(cfg),
        Recovery("Until Reachable", locate, move_it_closer(cfg), retries=cfg.tree.move_attempts),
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
