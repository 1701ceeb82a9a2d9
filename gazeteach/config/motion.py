"""The arm's settings: the arc of wrist views, its trajectories, and the recording along it."""

from __future__ import annotations

from .base import section, setting


@section
class ArcConfig:
    radius_factor: float = setting(
        1.5,
        gt=0,
        doc=(
            "r = factor * max(min_term, box diagonal). Seed and original: 2.0; a Panda beside the table then "
            "reaches only 50-56 % of the ring for 18-25 cm tall objects, 61-81 % with 1.5 (measured); the "
            "object still fits the wrist FOV"
        ),
    )
    radius_min_term_m: float = setting(
        0.125,
        gt=0,
        doc=(
            "m; seed: r = max(2 diag, 2 d_cam_EE) [seed L3248]. The original's 0.2 m was the Jaco's "
            "camera-to-EE distance; our camera sits at the Panda's grasp target, and at 0.2 m a Panda reaches "
            "< 55 % of the ring (measured)"
        ),
    )
    radius_max_m: float = setting(
        0.65,
        ge=0,
        doc=(
            "m, 0 = none; the widest arc (our choice). A 27 cm frisbee's 3 x IQR gaze box (1.5x the object) "
            "asks 0.85 m, which the Panda cannot circle; segmented boxes stay under it (HRI'23's frisbee: "
            "0.57 m). A gaze box whose arc is out of reach gets a second plan at its object's own size (2 x "
            "IQR) before Move It Closer"
        ),
    )
    elevation_deg: float = setting(
        45.0,
        gt=0,
        le=90,
        doc=("deg camera elevation above the box centre (HRI'23 [seed L3247])"),
    )
    fallback_elevations_deg: tuple[float, ...] = setting(
        (60.0, 70.0),
        doc=(
            "deg, tried in turn for a waypoint the arm cannot reach at elevation_deg; () for the original's "
            "single ring. A Panda beside the table reaches 56-58 % of the 45 deg ring for objects past 0.5 m, "
            "69-100 % with these (measured)"
        ),
    )
    waypoints: int = setting(36, ge=2, doc="original: 36 x 10 deg")
    extra_rings_deg: tuple[float, ...] = setting(
        (),
        doc=(
            "deg; more full rings at these elevations, recorded after the main one (e.g. [20, 65] for views "
            "from low and from above; off like the original)"
        ),
    )
    roll_candidates_deg: tuple[float, ...] = setting(
        (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0),
        doc=("deg about the optical axis tried per waypoint (the view is the same; our choice)"),
    )
    min_reachable: float = setting(0.6, gt=0, le=1, doc="fraction; original succeeded when > 60 % reachable")
    ik_position_tol_m: float = setting(0.005, gt=0, doc="m; FK check of every IK solution (library-facts §3.4)")
    ik_orientation_tol_deg: float = setting(3.0, gt=0, le=180, doc="deg")
    ik_restarts: int = setting(4, ge=0, doc="random re-seeds per waypoint after the neighbour seed fails")
    ik_quick_restarts: int = setting(3, ge=0, doc="IK continuation steps for the cheap tries (each roll and elevation)")
    collision_margin_m: float = setting(0.015, ge=0, doc="m clearance to table and obstacles")
    max_joint_step_rad: float = setting(1.2, gt=0, doc="rad; larger jumps between neighbour waypoints are re-solved")


@section
class TrajectoryConfig:
    velocity_scale: float = setting(
        0.5,
        gt=0,
        le=1,
        doc=("of the datasheet limits; original recorded at velocity scaling 0.5"),
    )
    acceleration_scale: float = setting(
        0.1,
        gt=0,
        le=1,
        doc=("of the datasheet limits (our choice: smooth camera motion)"),
    )
    jerk_scale: float = setting(0.01, gt=0, le=1, doc="of the datasheet limits (our choice)")
    via_velocity_fraction: float = setting(
        0.8,
        ge=0,
        le=1,
        doc=("via velocities clipped to this fraction of vmax (library-facts §2.3)"),
    )


@section
class RecordConfig:
    rate_hz: float = setting(5.0, gt=0, doc="Hz; HRI'23: ~300 images in ~1 min [seed L3267]")
    views: int = setting(
        0,
        ge=0,
        doc=(
            "> 0: exactly this many frames, evenly spaced over the sweep, instead of rate_hz (the original "
            "stopped at 36 waypoints, one image each)"
        ),
    )
    speed_scale: float = setting(
        0.4,
        gt=0,
        le=1,
        doc=("extra scale on the trajectory limits while recording (original 0.5)"),
    )
    settle_s: float = setting(0.3, ge=0, doc="s the arm rests at the arc start before frames are taken")
    motion_retries: int = setting(
        1,
        ge=0,
        doc=(
            "a sweep the arm stops part way (protective stop, controller abort) is resumed from where it "
            "stopped this many times (our choice; Nav2 retries a failed action a bounded number of times "
            "before giving up)"
        ),
    )
