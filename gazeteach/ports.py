"""The ports the behaviour tree's leaves use to reach the world (DESIGN.md, "Ports").

Two implementations: the PyBullet simulation (``sim/backend.py``) and ROS 2 (``gazeteach/ros``,
issue 8). Leaves never see anything but these protocols.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .types import CalibrationEstimate, GazeBatch, JointLimits, MotionState, ObjectEstimate, RGBDFrame


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Seconds. The simulation's clock advances only with the tree's ticks."""


@runtime_checkable
class Calibration(Protocol):
    def headset_to_base(self) -> CalibrationEstimate | None:
        """The latest headset -> base_link transform, or None while none is known."""


@runtime_checkable
class GazeSource(Protocol):
    def read(self) -> GazeBatch:
        """Every gaze sample that arrived since the previous call (headset frame)."""


@runtime_checkable
class Camera(Protocol):
    frame_id: str

    def capture(self) -> RGBDFrame | None:
        """The newest RGB-D frame, its pose at its own stamp; None when no frame is available (a
        camera may say why in an optional ``last_problem`` string, which leaves pass on)."""


@runtime_checkable
class Arm(Protocol):
    joint_names: list[str]
    limits: JointLimits
    T_ee_camera: np.ndarray      # wrist camera optical frame in the end-effector frame

    def joint_positions(self) -> np.ndarray: ...

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector pose in base_link."""

    def ik(self, T_base_ee: np.ndarray, seed: np.ndarray, restarts: int = 10) -> np.ndarray | None:
        """Joint positions reaching the pose (verified), or None; ``restarts`` bounds the solver's
        effort (continuation attempts from the seed)."""

    def in_collision(self, q: np.ndarray) -> bool:
        """True when the arm at q touches the table or a registered obstacle."""

    def set_obstacle(self, name: str, lo: np.ndarray, hi: np.ndarray) -> None: ...

    def clear_obstacles(self) -> None: ...

    def execute(self, trajectory) -> None:
        """Start following a joint trajectory (has .duration and .sample(t) -> q)."""

    def motion(self) -> MotionState: ...

    def cancel(self) -> None:
        """Stop the arm where it is."""


@runtime_checkable
class Teacher(Protocol):
    """The person's AR interface: boxes and messages out; confirmations and names in."""

    def begin_object(self, index: int) -> None: ...

    def more_objects(self) -> bool:
        """Does the person want to teach another object?"""

    def show_box(self, estimate: ObjectEstimate) -> None: ...

    def confirmation(self) -> bool | None:
        """True = confirmed, False = rejected, None = no answer yet (since the last show_box)."""

    def request_class_name(self, prompt: str) -> None: ...

    def class_name(self) -> str | None:
        """The name typed or said since the last request, or None while waiting."""

    def request_move(self, prompt: str) -> None:
        """Ask the person to move the object (closer to the robot) and say when it is done."""

    def moved(self) -> bool | None:
        """True once the person says the object is moved (since the last request_move), else None."""

    def tell(self, message: str, level: str = "info") -> None: ...

    def progress(self, phase: str, fraction: float) -> None: ...
