"""The dialogue's settings: the tree's timeouts and attempts, and the gaze (Track Gaze)."""

from __future__ import annotations

from typing import Literal

from .base import section, setting


@section
class TreeConfig:
    tick_hz: float = setting(
        10.0,
        gt=0,
        doc=("Hz, tree tick on the backend clock (our choice; Nav2 ticks at 100 Hz, HRI'22 boxes at 2 Hz)"),
    )
    calibration_timeout_s: float = setting(60.0, gt=0, doc="s; HRI'22 calibration takes 15-40 s by hand [seed L2850]")
    calibration_max_age_s: float = setting(
        1.0,
        gt=0,
        doc=("s; the transform must be this fresh (TF republished at 10 Hz in the original)"),
    )
    confirm_timeout_s: float = setting(30.0, gt=0, doc="s to confirm or reject a shown box (our choice)")
    dialogue: Literal["hri23", "iros23"] = setting(
        "hri23",
        doc=(
            'hri23: gaze, segment, the box shown and confirmed (HRI\'23); iros23: "select", the observation '
            "window with its countdown, the box of the gaze points, the class prompt opening by itself, no "
            "confirm (IROS'23 [seed L3620-3660]; needs `segment.method gaze`; trees/teach.py)."
        ),
    )
    select_timeout_s: float = setting(
        30.0,
        gt=0,
        doc=(
            's; iros23: to say "select" when asked, asked twice before the object is given up (our choice, = '
            "confirm_timeout_s)"
        ),
    )
    class_name_timeout_s: float = setting(60.0, gt=0, doc="s to type or say a name (our choice)")
    class_name_attempts: int = setting(
        3,
        ge=1,
        doc=("names asked for at most (tries), each invalid one explained, before the object is given up"),
    )
    train: bool = setting(True, doc="False: record and label only (train later, e.g. on a GPU machine)")
    gaze_attempts: int = setting(5, ge=1, doc="tries at the box (rejected boxes, failed segmentations) per object")
    recalibrations: int = setting(
        3,
        ge=0,
        doc=("calibrations lost while gazing that are waited out, per try (our choice)"),
    )
    recalibration_timeout_s: float = setting(
        30.0,
        gt=0,
        doc=(
            "s to wait for a lost calibration to come back (our choice: half of calibration_timeout_s; the "
            "person redoes a QR look, not the whole setup)"
        ),
    )
    move_retries: int = setting(
        2,
        ge=0,
        doc=(
            "times the person is asked to move an unreachable object closer (retries of Locate, as "
            "record.motion_retries; called move_attempts before)"
        ),
    )
    move_timeout_s: float = setting(60.0, gt=0, doc="s for the person to move it and say done (our choice)")
    lockstep: bool = setting(
        True,
        doc=(
            "simulation only, the pace: after each tick the world waits until the robot's workers "
            "(segmentation, planning, labelling, training) are done, so a run depends only on its seeds and "
            "settings, not on the machine's speed or load (two runs, in any clone, give the same report). "
            "`false` is the **free-running** pace, for timing figures only: the world goes on while they "
            "work, at most one tick period of wall time per tick, so how many ticks a worker spans depends on "
            "the machine (the quick scenario's mAP50 spread 0.18-0.55, measured). The progress line and the "
            "dashboard stay live while the world waits. Our choice."
        ),
    )


@section
class GazeConfig:
    window_s: float = setting(
        3.0,
        gt=0,
        doc=("s of gaze per attempt (IROS'23 used 10 s; 3 s holds >= 5 fixations of 150-600 ms)"),
    )
    observation_s: float = setting(
        10.0,
        gt=0,
        doc=(
            "s; `segment.method gaze`: the observation window whose gaze hit points make the box, counted "
            "down to the person (IROS'23 [seed L3630])"
        ),
    )
    min_fixations: int = setting(3, ge=1, doc="fixations with a 3D point needed to vote (our choice)")
    timeout_s: float = setting(20.0, gt=0, doc="s to collect them before Track Gaze fails")
    idt_dispersion_deg: float = setting(
        2.5,
        gt=0,
        le=90,
        doc=(
            "deg; I-DT threshold. Salvucci & Goldberg use ~1 deg, but 0.3 deg jitter alone spans ~2.3 deg "
            "(yaw+pitch range) in a 0.5 s window (measured)"
        ),
    )
    idt_min_duration_s: float = setting(
        0.1,
        gt=0,
        doc=("s; shortest fixation (fixations last >= 150 ms; ~100 ms minimum is standard)"),
    )
    merge_gap_s: float = setting(
        0.075,
        ge=0,
        doc=("s; consecutive fixations closer than this in time ... (Tobii I-VT default)"),
    )
    merge_deg: float = setting(
        1.0,
        ge=0,
        le=90,
        doc=(
            "deg; ... and in direction are one fixation (Tobii: 0.5 deg; our jitter of 0.3 deg per axis cuts "
            "fixations apart at 0.5-1 deg, measured)"
        ),
    )
    ray_tolerance_m: float = setting(
        0.008,
        gt=0,
        doc=("m; a cloud point this close to the ray is a hit (~4 body-camera pixels at 1 m)"),
    )
