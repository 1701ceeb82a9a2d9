"""What the robot says to the person: every prompt of the dialogue in one table, ready for
another language. A leaf says one with ``say(key, **fields)``; the tree builder gives Tell and the
timeouts a key. tests/test_prompts.py checks that every key is used and that no leaf speaks
around the table.

``{failure}`` is the last failure's message (Tell); ``{s}`` a timeout's duration (ClockTimeout).
"""

from __future__ import annotations

PROMPTS = {
    # the calibration
    "calibration_timeout": (
        "no fresh headset calibration within {s:.0f} s; run the headset calibration (look at the robot's QR markers)"
    ),
    "recalibrate": "{failure}: please calibrate the headset again (look at the robot's QR markers)",
    "recalibration_timeout": (
        "the headset calibration did not come back within {s:.0f} s; calibrate the headset (look at the robot's "
        "QR markers), then teach the object again"
    ),
    # looking, the box, the name
    "select": 'look at the object you want to teach me and say "select"; then keep looking all over it for {s:.0f} s',
    "select_timeout": 'no "select" within {s:.0f} s, asked twice; stopped teaching this object',
    "look_again": "{failure}. Please look at the object again",
    "confirm_again": "I did not get an answer: is this the object? Confirm or reject the box",
    "confirm_timeout": "no confirmation within {s:.0f} s, asked twice; stopped teaching this object",
    "no_answer": "no answer within {s:.0f} s",
    "class_name": "What is this object called?",
    "class_name_again": "I did not hear a name. What is this object called?",
    "class_name_timeout": "no class name within {s:.0f} s, asked twice; stopped teaching this object",
    "explain_name": "{failure}; please give another name",
    # reaching and recording
    "move_closer": "I cannot reach around the {name} ({why}). Please move it closer to me, then say done",
    "move_timeout": "the object was not moved closer within {s:.0f} s; stopped teaching this object",
    "arc_coverage": "I will record the object from {percent:.0f} % of the way around it",
    "resume_sweep": "{failure}. I will go on from where the arm stopped",
    "resuming_recording": "resuming the recording from frame {frame}",
    "give_up": "{phase}: {message}. I stop teaching this object.",
    # learning
    "can_detect": "I can now detect: {names} (validation AP50 {ap50:.2f})",
    "train_deferred": "{why}. The object is recorded and labelled; I will train again after the next object",
    "learner_failed": (
        "training failed ({why}). Everything you showed me is recorded and labelled; "
        "I will train again after the next object"
    ),
    "finishing_training": "I am finishing the training on everything you showed me",
    "training_done": "training done; the last complete model is {model}",
    "no_training_done": "no training has finished",
    "no_quick_recogniser": "I could not build the quick recogniser: {why}",
    # finding a taught object again
    "that_is": "that is a {name} ({score:.2f})",
}


def say(key: str, **fields) -> str:
    """The prompt ``key`` with its ``fields`` filled in; an unknown key is a KeyError that names it."""
    try:
        text = PROMPTS[key]
    except KeyError:
        raise KeyError(f"no prompt {key!r} in behaviours/prompts.py; add it to PROMPTS") from None
    return text.format(**fields) if fields else text


def prompt(key: str) -> str:
    """The prompt ``key`` unfilled (for a node that fills it in later: Tell, ClockTimeout)."""
    return say(key)
