"""The ports the behaviour tree's leaves use to reach the world, and the ``Backend`` that holds them.

A backend has the seven required ports of ``REQUIRED_PORTS`` and offers optional capabilities by
name (``CAPABILITIES``); a leaf asks ``backend.capability(name)`` instead of probing attributes.
Implementations: the simulation (``sim/backend.py``), the ROS 2 node (``gazeteach/ros/node.py``)
and the ROS ports over the simulation (``sim/ros_bridge/``). Wrappers (the session bag, the
dashboard's console, fault injection) never change a backend: they make a ``BackendView`` with
some ports replaced, which is the one way to wrap one.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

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
    T_ee_camera: np.ndarray  # wrist camera optical frame in the end-effector frame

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

    def request_select(self, prompt: str) -> None:
        """Ask the person to say "select" (or pinch) when they look at the object (tree.dialogue iros23)."""

    def selected(self) -> bool | None:
        """True once the person says "select" (since the last request_select), else None."""

    def request_move(self, prompt: str) -> None:
        """Ask the person to move the object (closer to the robot) and say when it is done."""

    def moved(self) -> bool | None:
        """True once the person says the object is moved (since the last request_move), else None."""

    def tell(self, message: str, level: str = "info") -> None: ...

    def progress(self, phase: str, fraction: float) -> None: ...


REQUIRED_PORTS = {
    "clock": Clock,
    "calibration": Calibration,
    "gaze": GazeSource,
    "body_camera": Camera,
    "wrist_camera": Camera,
    "arm": Arm,
    "teacher": Teacher,
}

CAPABILITIES = {
    "headset_camera": "the headset's scene camera, a Camera of HeadsetView frames (segment.method proposals)",
    "markers": "the table markers' corners in base_link, {id: 4x3 array} (segment.method proposals)",
    "ground_truth": "the simulated world behind the ports: scenario, world, person (reports, benchmarks; never a leaf)",
    "input_problems": "counts of dropped inputs by reason (ROS), for the report",
    "frames": "the robot's frame names, {'base': ..., 'headset': ...}, for the session bag",
    "tick_hook": "a callable(loop) run after every tick (ROS: publishes the tree's status)",
}


class BackendError(RuntimeError):
    """A backend that lacks a port or a capability the tree needs."""


@runtime_checkable
class Backend(Protocol):
    name: str  # the /config/backend flag it answers to: "sim", "ros", "loopback"
    realtime: bool  # True: the world does not wait for the tree (tick at wall-clock rate)
    clock: Clock
    calibration: Calibration
    gaze: GazeSource
    body_camera: Camera
    wrist_camera: Camera
    arm: Arm
    teacher: Teacher

    def capability(self, name: str) -> Any | None:
        """The capability ``name`` (a key of CAPABILITIES), or None when this backend lacks it."""

    def step(self, dt: float) -> None:
        """Advance the world by one tick (simulation); nothing where the world runs on its own."""

    def close(self) -> None: ...


class BackendBase:
    """What every backend shares: the capability table, set by the subclass in ``capabilities``."""

    name = "?"
    realtime = False
    capabilities: dict[str, Any] = {}

    def capability(self, name: str) -> Any | None:
        if name not in CAPABILITIES:
            raise KeyError(f"unknown capability {name!r}; known: {', '.join(CAPABILITIES)}")
        return self.capabilities.get(name)

    def step(self, dt: float) -> None:
        pass

    def close(self) -> None:
        pass


class BackendView(BackendBase):
    """``inner`` with some ports (and capabilities) replaced: how the bag, the console and the
    faults wrap a backend. Every other port, capability, ``step`` and ``close`` is the inner one's;
    ``on_close`` runs first when the view is closed. Views stack: the outermost is the session's."""

    def __init__(self, inner, *, capabilities: dict | None = None, on_close: Callable[[], None] | None = None, **ports):
        unknown = set(ports) - set(REQUIRED_PORTS)
        if unknown:
            raise TypeError(
                f"BackendView replaces ports ({', '.join(REQUIRED_PORTS)}), not {', '.join(sorted(unknown))}"
            )
        self.inner, self.name, self.realtime = inner, inner.name, inner.realtime
        for k in REQUIRED_PORTS:
            setattr(self, k, ports.get(k, getattr(inner, k)))
        self._caps, self._on_close = dict(capabilities or {}), on_close

    def capability(self, name: str) -> Any | None:
        if name in self._caps:
            return self._caps[name]
        return self.inner.capability(name)

    def step(self, dt: float) -> None:
        self.inner.step(dt)

    def close(self) -> None:
        try:
            if self._on_close is not None:
                self._on_close()
        finally:
            self.inner.close()


def check_backend(backend) -> None:
    """Raise BackendError naming every required port the backend lacks (or offers in a wrong shape)."""
    missing = [
        k
        for k, proto in REQUIRED_PORTS.items()
        if getattr(backend, k, None) is None or not isinstance(getattr(backend, k), proto)
    ]
    if missing or not callable(getattr(backend, "capability", None)):
        what = ", ".join(missing) if missing else "capability()"
        raise BackendError(
            f"the {getattr(backend, 'name', type(backend).__name__)} backend lacks the required "
            f"port(s) {what} (gazeteach.ports.REQUIRED_PORTS); a backend offers all seven"
        )


def require(backend, name: str, needed_for: str, setting: str):
    """The capability ``name``, or a BackendError that says what needs it and which setting to change."""
    cap = backend.capability(name)
    if cap is None:
        raise BackendError(
            f"{needed_for} needs the backend's {name!r} capability ({CAPABILITIES[name]}), which the "
            f"{backend.name} backend lacks; {setting}"
        )
    return cap
