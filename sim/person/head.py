"""The person's head: where it stands, how it sways and turns toward the object it is shown.

Its rest pose is the headset's world frame (``T_base_headset``, facing the robot): a HoloLens
reports everything in the frame fixed where the head stood at the start [seed L2775].
"""

from __future__ import annotations

import numpy as np

from gazeteach.geometry import axis_angle, make_pose, transform_points

from .config import PersonConfig


class Head:
    def __init__(self, cfg: PersonConfig, rng: np.random.Generator):
        """``rng``: the imperfect person's own stream (after their per-person draws): the sway's
        periods and phases."""
        self.cfg = cfg
        R = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])  # facing the robot (-x)
        self.T_base_headset = make_pose(R, np.asarray(cfg.head_position, float))
        # sway: per axis (x, y, z, yaw, pitch) a sinusoid of a drawn period and phase, amplitude sqrt(2) std
        self._sway_w = 2 * np.pi / rng.uniform(*cfg.head_sway_period_s, size=5)
        self._sway_phase = rng.uniform(0, 2 * np.pi, size=5)
        self._sway_amp = np.sqrt(2) * np.array([cfg.head_sway_m] * 3 + [np.radians(cfg.head_sway_deg)] * 2)
        self._turn = (0.0, np.zeros(2), np.zeros(2))  # (start time, from, to) yaw / pitch of the head's turn

    @property
    def moving(self) -> bool:
        """Whether the head ever leaves its rest pose (the ideal person's never does)."""
        return bool(self._sway_amp.any() or self.cfg.head_turn_fraction)

    def _sway_angles(self, t: float) -> np.ndarray:
        return self._sway_amp[3:] * np.sin(self._sway_w[3:] * t + self._sway_phase[3:])

    def _angles(self, t: float) -> np.ndarray:
        """The head's (yaw, pitch) about its rest, rad: sway plus the lagged turn toward the object."""
        t0, a_from, a_to = self._turn
        k = 1.0 - np.exp(-max(t - t0, 0.0) / max(self.cfg.head_turn_tau_s, 1e-6))
        return a_from + k * (a_to - a_from) + self._sway_angles(t)

    def pose(self, t: float) -> np.ndarray:
        """T_headset_head at time ``t``: identity for the ideal person."""
        if not self.moving:
            return np.eye(4)
        yaw, pitch = self._angles(t)
        R = axis_angle([0.0, 0.0, 1.0], yaw) @ axis_angle([0.0, -1.0, 0.0], pitch)  # pitch > 0 looks up
        p = self._sway_amp[:3] * np.sin(self._sway_w[:3] * t + self._sway_phase[:3])
        return make_pose(R, p)

    def eye(self, t: float) -> np.ndarray:
        """The eye's position in base_link at time ``t``."""
        return transform_points(self.T_base_headset, self.pose(t)[:3, 3][None])[0]

    def turn_toward(self, point, t: float):
        """Start turning the head to ``head_turn_fraction`` of the direction to ``point`` (base_link)."""
        f = self.cfg.head_turn_fraction
        if not f:
            return
        d = self.T_base_headset[:3, :3].T @ (np.asarray(point, float) - self.T_base_headset[:3, 3])
        aim = np.array([np.arctan2(d[1], d[0]), np.arctan2(d[2], np.hypot(d[0], d[1]))])
        self._turn = (t, self._angles(t) - self._sway_angles(t), f * aim)
