"""Jerk-limited joint trajectories with ruckig (Community edition).

ruckig's free version cannot take intermediate waypoints offline (it would call a cloud API), so
a path through waypoints is a chain of state-to-state segments with non-zero via velocities; the
exact end state of one segment seeds the next (library-facts §2.3). ruckig 0.19.4 raises on some
displacements that sit exactly on a profile boundary; shrinking jerk by a relative 1e-9 gets past
it (§2.4). ruckig ignores position limits in the Community edition, so they are checked here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import JointLimits


class TrajectoryError(Exception):
    pass


@dataclass
class Limits:
    vmax: np.ndarray
    amax: np.ndarray
    jmax: np.ndarray

    @staticmethod
    def scaled(lim: JointLimits, v: float, a: float, j: float) -> "Limits":
        return Limits(lim.max_velocity * v, lim.max_acceleration * a, lim.max_jerk * j)


def _segment(q0, v0, a0, q1, v1, lim: Limits):
    from ruckig import InputParameter, Result, Ruckig, RuckigError, Trajectory

    dof = len(q0)
    otg, inp = Ruckig(dof), InputParameter(dof)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q0), list(v0), list(a0)
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(q1), list(v1), [0.0] * dof
    inp.max_velocity, inp.max_acceleration = lim.vmax.tolist(), lim.amax.tolist()
    jerk = lim.jmax.astype(float).copy()
    tr = Trajectory(dof)
    for attempt in range(4):
        inp.max_jerk = jerk.tolist()
        try:
            res = otg.calculate(inp, tr)
            if res in (Result.Working, Result.Finished):
                return tr
            raise TrajectoryError(f"ruckig could not plan a segment: {res}")
        except RuckigError as e:
            if attempt == 3:
                raise TrajectoryError(f"ruckig could not plan a segment: {e}") from None
            jerk = jerk * (1 - 1e-9)  # 0.19.4 boundary bug (library-facts §2.4)
    raise TrajectoryError("unreachable")


class JointTrajectory:
    """A chain of ruckig segments; ``sample(t)`` for any t in [0, duration] (clamped outside)."""

    def __init__(self, segments, waypoints):
        self.segments = segments
        self.starts = np.concatenate([[0.0], np.cumsum([s.duration for s in segments])])
        self.duration = float(self.starts[-1])
        self.waypoints = np.asarray(waypoints)

    @property
    def waypoint_times(self) -> np.ndarray:
        return self.starts

    def sample(self, t: float) -> np.ndarray:
        if not self.segments:
            return self.waypoints[0].copy()
        t = min(max(t, 0.0), self.duration)
        k = min(int(np.searchsorted(self.starts, t, side="right")) - 1, len(self.segments) - 1)
        pos, _, _ = self.segments[k].at_time(t - self.starts[k])
        return np.asarray(pos)

    def sample_state(self, t: float):
        t = min(max(t, 0.0), self.duration)
        k = min(int(np.searchsorted(self.starts, t, side="right")) - 1, len(self.segments) - 1)
        return tuple(np.asarray(x) for x in self.segments[k].at_time(t - self.starts[k]))

    def position_bounds(self):
        lo = np.min([[b.min for b in s.position_extrema] for s in self.segments], axis=0)
        hi = np.max([[b.max for b in s.position_extrema] for s in self.segments], axis=0)
        return lo, hi


def via_velocities(wps: np.ndarray, lim: Limits, fraction: float) -> np.ndarray:
    """Heuristic via velocities: the central-difference slope over stop-and-go segment durations,
    zero for a joint that reverses at the waypoint, clipped to ``fraction`` x vmax."""
    n, dof = wps.shape
    V = np.zeros_like(wps)
    if n < 3:
        return V
    T = [
        max(_segment(wps[i], np.zeros(dof), np.zeros(dof), wps[i + 1], np.zeros(dof), lim).duration, 1e-3)
        for i in range(n - 1)
    ]
    for i in range(1, n - 1):
        d0, d1 = wps[i] - wps[i - 1], wps[i + 1] - wps[i]
        slope = (wps[i + 1] - wps[i - 1]) / (T[i - 1] + T[i])
        same = np.sign(d0) * np.sign(d1) > 0
        V[i] = np.where(same, np.clip(slope, -fraction * lim.vmax, fraction * lim.vmax), 0.0)
    return V


def plan_through(
    waypoints, lim: Limits, joint_lower=None, joint_upper=None, via_fraction: float = 0.8, blend: bool = True, stops=()
) -> JointTrajectory:
    """Start and end at rest; pass the inner waypoints with via velocities, stopping at the
    indices in ``stops`` (and at every waypoint when ``blend`` is False)."""
    wps = np.asarray(waypoints, float)
    if wps.ndim != 2 or len(wps) < 1:
        raise TrajectoryError("need at least one waypoint")
    if not np.all(np.isfinite(wps)):
        raise TrajectoryError("waypoints contain NaN or inf")
    # drop consecutive duplicates (a zero-length segment carries no information)
    keep = [0] + [i for i in range(1, len(wps)) if np.max(np.abs(wps[i] - wps[i - 1])) > 1e-6]
    stop_set = set(stops)
    stop_kept = [k for k, i in enumerate(keep) if i in stop_set]
    wps = wps[keep]
    V = via_velocities(wps, lim, via_fraction) if blend else np.zeros_like(wps)
    V[stop_kept] = 0.0
    traj = _chain(wps, V, lim)
    if not traj.segments or joint_lower is None:
        return traj
    lower, upper = np.asarray(joint_lower, float), np.asarray(joint_upper, float)
    while True:
        lo, hi = traj.position_bounds()
        bad = (lo < lower - 1e-6) | (hi > upper + 1e-6)
        if not bad.any():
            return traj
        if not V[:, bad].any():
            break
        # a joint that overshoots a waypoint near its limit passes its waypoints at rest instead: a move from
        # rest to rest stays between its ends, so only waypoints outside the limits can still leave them
        V[:, bad] = 0.0
        traj = _chain(wps, V, lim)
    raise TrajectoryError(f"the trajectory leaves the joint limits of joint(s) {(np.flatnonzero(bad) + 1).tolist()}")


def _chain(wps: np.ndarray, V: np.ndarray, lim: Limits) -> JointTrajectory:
    """Segments from rest through each waypoint at its via velocity, to rest."""
    segs = []
    q, v, a = wps[0], np.zeros(wps.shape[1]), np.zeros(wps.shape[1])
    for i in range(1, len(wps)):
        tr = _segment(q, v, a, wps[i], V[i], lim)
        segs.append(tr)
        q, v, a = (np.asarray(x) for x in tr.at_time(tr.duration))
    return JointTrajectory(segs, wps)


def limit_violations(
    traj: JointTrajectory, lim: Limits, dt: float = 0.001, t_end: float | None = None, rel_tol: float = 1e-6
) -> dict:
    """Samples of ``traj`` (up to ``t_end``) whose finite-difference velocity, acceleration or
    jerk exceeds ``lim``. A k-th divided difference is a weighted mean of the k-th derivative over
    its stencil, so it never exceeds the true maximum: a violation here is a real one (up to float
    rounding, covered by ``rel_tol``)."""
    T = traj.duration if t_end is None else min(traj.duration, t_end)
    n = int(np.floor(T / dt)) + 1
    out = {"samples": n, "velocity": 0, "acceleration": 0, "jerk": 0}
    if n < 4:
        return out
    q = np.array([traj.sample(k * dt) for k in range(n)])
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    for name, x, m in (("velocity", v, lim.vmax), ("acceleration", a, lim.amax), ("jerk", j, lim.jmax)):
        out[name] = int(np.any(np.abs(x) > m * (1 + rel_tol) + 1e-9, axis=1).sum())
    return out
