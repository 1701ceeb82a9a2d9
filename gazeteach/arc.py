"""Plan Arc: a circle of wrist-camera poses around the object, the IK-reachable part of it, in
order, and the jerk-limited trajectories to approach, sweep and retreat (HRI'23 "Multiperspective
Recording": calcCircularPath, getReachableWaypoints, calcTrajectory)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ArcConfig, TrajectoryConfig
from .failures import Reason, TeachingError
from .geometry import circle_camera_poses, invert
from .trajectory import JointTrajectory, Limits, TrajectoryError, plan_through
from .types import ObjectEstimate

# A pose with the hand high over the table's near edge: the approach and retreat pass through it
# so the arm never sweeps low across the table between its park pose and the arc (our choice).
# The Panda's; another arm names its own (arm.ready_q) or gets one by IK for the same hand pose.
READY_Q = np.array([0.0, -0.6, 0.0, -2.2, 0.0, 1.7, 0.785])
READY_HAND = np.array([0.385, 0.0, 0.509])  # m in base_link: the Panda's hand at READY_Q (its FK), looking down
READY_IK_SEEDS = 64  # random seeds inside the joint limits for an arm without ready_q (our choice)


def ready_joints(arm) -> np.ndarray:
    """The arm's ready pose: ``arm.ready_q`` when it names one (the simulated Panda: READY_Q), else
    the IK solution (inside the joint limits, clear of the table) that puts the hand at READY_HAND
    looking down, the one nearest the middle of the joint ranges; kept as ``arm.ready_q``."""
    q = getattr(arm, "ready_q", None)
    if q is not None:
        return np.asarray(q, float)
    lower, upper = arm.limits.lower, arm.limits.upper
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # the hand's z (the camera's view) straight down
    T[:3, 3] = READY_HAND
    rng = np.random.default_rng(0)
    mid = (lower + upper) / 2
    best = None
    for seed in [
        np.clip(np.zeros(len(lower)), lower, upper),
        mid,
        *(rng.uniform(lower, upper) for _ in range(READY_IK_SEEDS)),
    ]:
        q = arm.ik(T, seed, restarts=10)
        if q is not None and not arm.in_collision(q, 0.05):
            if best is None or np.sum(((q - mid) / (upper - lower)) ** 2) < np.sum(
                ((best - mid) / (upper - lower)) ** 2
            ):
                best = q
    if best is None:
        raise PlanningError(
            Reason.NO_READY_POSE,
            f"the arm cannot hold its hand at {READY_HAND.tolist()} m looking down (the ready pose the approach and "
            "retreat pass through); give its ready pose (world.ready_q in a scenario)",
        )
    arm.ready_q = best
    return best


class PlanningError(TeachingError):
    """No arc to record along; ``fraction``: the share of the ring's poses that were reachable."""

    def __init__(self, reason: Reason, message: str, fraction: float = 0.0):
        super().__init__(reason, message)
        self.fraction = fraction


@dataclass
class ArcPlan:
    radius: float
    azimuths: np.ndarray  # of the kept waypoints, in execution order (rad)
    camera_poses: list  # T_base_cam per kept waypoint
    joints: np.ndarray  # (K, dof)
    reachable: np.ndarray  # (N,) bool over the full circle
    approach: JointTrajectory
    sweep: JointTrajectory
    retreat: JointTrajectory
    elevations: np.ndarray | None = None  # deg, of the kept waypoints (fallbacks where the ring was out of reach)
    primary_elevation: float = 45.0
    stops: list | None = None  # indices of kept waypoints where the sweep comes to rest

    @property
    def fraction(self) -> float:
        return float(self.reachable.mean())

    def summary(self) -> dict:
        el = self.elevations if self.elevations is not None else np.full(len(self.joints), self.primary_elevation)
        return {
            "radius_m": self.radius,
            "waypoints": int(len(self.reachable)),
            "reachable": int(self.reachable.sum()),
            "reachable_fraction": self.fraction,
            "kept": int(len(self.joints)),
            "reachable_fraction_primary": float(np.sum(el == self.primary_elevation) / len(self.reachable)),
            "elevations_deg": {f"{e:g}": int(np.sum(el == e)) for e in np.unique(el)},
            "sweep_s": self.sweep.duration,
            "approach_s": self.approach.duration,
            "retreat_s": self.retreat.duration,
        }


def arc_radius(extent, cfg: ArcConfig) -> float:
    """Original calc_radius: 2 * max(0.2 m, box diagonal), here ``radius_factor`` x max(``radius_min_term_m``,
    diagonal), no wider than ``radius_max_m``."""
    r = float(cfg.radius_factor * max(cfg.radius_min_term_m, float(np.linalg.norm(extent))))
    return min(r, cfg.radius_max_m) if cfg.radius_max_m > 0 else r


def _roll_z(a: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _order_after_largest_gap(reach: np.ndarray) -> list[int]:
    """Indices of reachable waypoints in circular order, starting just after the longest run of
    unreachable ones (so the sweep never crosses the unreachable part)."""
    n = len(reach)
    if reach.all():
        return list(range(n))
    best_len, best_end, run = -1, 0, 0
    for i in range(2 * n):
        if not reach[i % n]:
            run += 1
            if run > best_len:
                best_len, best_end = run, i % n
        else:
            run = 0
    start = (best_end + 1) % n
    return [(start + k) % n for k in range(n) if reach[(start + k) % n]]


def plan_arc(
    arm,
    est: ObjectEstimate,
    cfg: ArcConfig,
    tcfg: TrajectoryConfig,
    q_start: np.ndarray,
    speed_scale: float = 1.0,
    job=None,
) -> ArcPlan:
    check = job.check if job is not None else (lambda: None)
    center = est.center
    r = arc_radius(est.extent, cfg)
    # start the circle on the robot's side of the object, so a partial arc is centred near it
    start_az = float(np.arctan2(-center[1], -center[0]))
    margin = cfg.collision_margin_m
    arm.clear_obstacles()
    arm.set_obstacle("object", est.aabb_min - margin, est.aabb_max + margin)
    lower, upper = arm.limits.lower, arm.limits.upper
    rings = [
        [float(cfg.elevation_deg), *[float(e) for e in cfg.fallback_elevations_deg]],
        *[[float(e)] for e in cfg.extra_rings_deg],
    ]
    n = cfg.waypoints

    def progress(k):
        """Progress callback for ring k: planning is 70 % of the job, split evenly over the rings."""

        def set_fraction(f):
            if job is not None:
                job.progress = 0.7 * (k + f) / len(rings)

        return set_fraction

    # a gaze box is drawn 1.5x the object (3 x IQR): where its arc is out of reach, the arc tightens to
    # the object's own size (2 x IQR) before the person is asked to move it (our choice)
    radii = [r]
    if est.object_extent is not None:
        r_own = arc_radius(est.object_extent, cfg)
        if r_own < r - 1e-3:
            radii.append(r_own)
    for r in radii:
        az, sols, ee_poses, cam_poses, used_el = _solve_ring(
            arm, center, r, rings[0], n, start_az, cfg, check, progress(0)
        )
        reach = np.array([q is not None for q in sols])
        frac = float(reach.mean())
        if frac >= cfg.min_reachable:
            break
    if frac < cfg.min_reachable:
        raise PlanningError(
            Reason.UNREACHABLE,
            f"the arm can reach only {100 * frac:.0f} % of the circle around the object "
            f"(needs {100 * cfg.min_reachable:.0f} %); move the object closer to the robot",
            frac,
        )
    kept_az, kept_cam, kept_el, qs, stops = [], [], [], [], []
    for k, elevations in enumerate(rings):
        if k > 0:  # an extra ring: solved the same way, recorded after the main one
            az, sols, ee_poses, cam_poses, used_el = _solve_ring(
                arm, center, r, elevations, n, start_az, cfg, check, progress(k)
            )
            if not any(q is not None for q in sols):
                continue
        ring_q, ring_stops, kept = _ring_sequence(arm, sols, ee_poses, cfg, margin, check)
        if qs:
            stops.append(len(qs) - 1)  # come to rest between rings
        stops += [len(qs) + s for s in ring_stops]
        qs += ring_q
        kept_az += [az[i] for i in kept]
        kept_cam += [cam_poses[i] for i in kept]
        kept_el += [used_el[i] for i in kept]
    qs = np.array(qs)
    lim, rec = motion_limits(arm, tcfg, speed_scale)
    ready = ready_joints(arm)
    try:
        approach = plan_through([q_start, ready, qs[0]], lim, lower, upper, tcfg.via_velocity_fraction)
        sweep = plan_through(qs, rec, lower, upper, tcfg.via_velocity_fraction, stops=stops)
        retreat = plan_through([qs[-1], ready, q_start], lim, lower, upper, tcfg.via_velocity_fraction)
    except TrajectoryError as e:
        raise PlanningError(Reason.TRAJECTORY, f"no smooth trajectory along the arc: {e}", frac) from None
    for name, tr in (("approach", approach), ("sweep", sweep), ("retreat", retreat)):
        for t in np.arange(0.0, tr.duration, 0.25):
            check()
            if arm.in_collision(tr.sample(t), 0.0):
                raise PlanningError(
                    Reason.COLLISION,
                    f"the {name} motion would touch the table or the object at "
                    f"t = {t:.1f} s; move the object further from the table edge",
                    frac,
                )
    if job is not None:
        job.progress = 1.0
    return ArcPlan(
        r,
        np.array(kept_az),
        kept_cam,
        qs,
        reach,
        approach,
        sweep,
        retreat,
        elevations=np.array(kept_el),
        primary_elevation=rings[0][0],
        stops=stops,
    )


def _solve_ring(arm, center, r, elevations, n, start_az, cfg: ArcConfig, check, progress):
    """IK for the n waypoints of one ring. The camera may turn about its optical axis: the view
    (and the object in it) stays, only the image rotates, and the arm often reaches a rolled pose
    it cannot reach upright. A waypoint out of reach at the ring's elevation is tried at the
    fallback elevations (steeper views). Cheap tries first (every elevation and roll from the
    ready seed, few IK iterations), then random re-seeds for the upright camera."""
    rings = [circle_camera_poses(center, r, el, n, start_az)[1] for el in elevations]
    az = circle_camera_poses(center, r, elevations[0], n, start_az)[0]
    T_cam_ee = invert(arm.T_ee_camera)
    margin = cfg.collision_margin_m
    sols: list = [None] * n
    ee_poses: list = [None] * n
    cam_poses: list = list(rings[0])
    used_el = np.full(n, np.nan)
    rng = np.random.default_rng(0)
    lower, upper = arm.limits.lower, arm.limits.upper
    ready = ready_joints(arm)
    rolls = sorted({float(x) for x in cfg.roll_candidates_deg}, key=abs)
    prev_roll = 0.0

    def attempt(i, e, ring, roll, seed, restarts):
        T_cam = ring[i] @ _roll_z(np.radians(roll))
        T = T_cam @ T_cam_ee
        q = arm.ik(T, seed, restarts=restarts)
        if q is not None and not arm.in_collision(q, margin):
            sols[i], ee_poses[i], cam_poses[i], used_el[i] = q, T, T_cam, e
            return True
        return False

    for i in range(n):
        check()
        seed = ready.copy()  # turned towards the waypoint about the base joint (an arm's first joint is its base's yaw)
        seed[0] = np.clip(np.arctan2(rings[0][i][1, 3], rings[0][i][0, 3]), lower[0], upper[0])
        done = False
        for e, ring in zip(elevations, rings):
            for roll in sorted(rolls, key=lambda x: abs(_wrap_deg(x - prev_roll))):
                if attempt(i, e, ring, roll, seed, cfg.ik_quick_restarts):
                    prev_roll, done = roll, True
                    break
            if done:
                break
        if not done:
            for sd in [rng.uniform(lower, upper) for _ in range(cfg.ik_restarts)]:
                if attempt(i, elevations[0], rings[0], 0.0, sd, 10):
                    prev_roll = 0.0
                    break
        progress((i + 1) / n)
    return az, sols, ee_poses, cam_poses, used_el


def _ring_sequence(arm, sols, ee_poses, cfg: ArcConfig, margin, check):
    """The reachable waypoints of a ring in execution order (one way round, starting after the
    largest gap), re-solved seeded by the previous one for continuity. Contiguous runs of the
    ring are separate arcs: the arm stops at a run's end and moves on in joint space (frames are
    labelled from the true camera pose anyway). Returns (joints, stop indices, ring indices)."""
    n = len(sols)
    order = _order_after_largest_gap(np.array([q is not None for q in sols]))
    kept, qs, stops = [], [], []
    prev, prev_i = None, None
    for i in order:
        check()
        q = sols[i]
        new_run = prev_i is None or (i - prev_i) % n != 1
        if prev is not None and not new_run:
            q2 = arm.ik(ee_poses[i], prev)
            if (
                q2 is not None
                and not arm.in_collision(q2, margin)
                and np.max(np.abs(q2 - prev)) < np.max(np.abs(q - prev))
            ):
                q = q2
            if np.max(np.abs(q - prev)) > cfg.max_joint_step_rad:
                new_run = True  # a branch flip inside a run: stop there and re-orient
        if new_run and qs:
            stops.append(len(qs) - 1)
        kept.append(i)
        qs.append(q)
        prev, prev_i = q, i
    return qs, stops, kept


def motion_limits(arm, tcfg: TrajectoryConfig, speed_scale: float):
    """(limits for approach and retreat, limits for the recording sweep)."""
    lim = Limits.scaled(arm.limits, tcfg.velocity_scale, tcfg.acceleration_scale, tcfg.jerk_scale)
    return lim, Limits(lim.vmax * speed_scale, lim.amax * speed_scale, lim.jmax * speed_scale)


def remaining_sweep(plan: ArcPlan, t_done: float, q_now: np.ndarray, arm, tcfg: TrajectoryConfig, speed_scale: float):
    """After a sweep stopped at ``t_done`` (the arm now at ``q_now``): (a short move back onto the
    sweep, the rest of the sweep from there). Both start and end at rest."""
    lim, rec = motion_limits(arm, tcfg, speed_scale)
    lower, upper = arm.limits.lower, arm.limits.upper
    q_resume = plan.sweep.sample(t_done)
    wps, times = plan.sweep.waypoints, plan.sweep.waypoint_times
    k = int(np.searchsorted(times, t_done, side="right"))  # first waypoint still ahead
    rest = [q_resume, *wps[k:]] if k < len(wps) else [q_resume, wps[-1]]
    same = len(wps) == len(plan.joints)  # stops index plan.joints
    stops = [s - k + 1 for s in (plan.stops or []) if s >= k] if same else []
    back = plan_through([q_now, q_resume], rec, lower, upper, tcfg.via_velocity_fraction)
    return back, plan_through(rest, rec, lower, upper, tcfg.via_velocity_fraction, stops=stops)
