"""The operator console's ports: a person at the dashboard page instead of a headset.

``ConsoleGaze`` (GazeSource): a click on the body-camera image is one fixation, a burst of gaze
samples along the ray through the clicked pixel. ``ConsoleCalibration``: the console's "headset"
is the body camera itself, so its headset -> base transform is the body camera's pose, always
fresh. ``ConsoleTeacher`` (Teacher): the page's confirm / reject buttons and name field.
The tree cannot tell these from a headset: they are the same ports.
All methods are thread-safe (the web server calls them from its own thread).
"""

from __future__ import annotations

import threading

import numpy as np

from gazeteach.types import CalibrationEstimate, GazeBatch


class ConsoleInputError(ValueError):
    """Input from the page that cannot be used; the message says what to send instead."""


class ConsoleCalibration:
    def __init__(self, clock, T_base_body: np.ndarray):
        self.clock, self.T = clock, np.asarray(T_base_body, float)

    def headset_to_base(self):
        return CalibrationEstimate(self.T.copy(), self.clock.now())


class ConsoleGaze:
    DWELL_S = 0.4  # one click = a 0.4 s fixation (fixations last 150-600 ms)
    RATE_HZ = 60.0  # samples per second within it (the simulated eye tracker's rate)
    GAP_S = 0.15  # s between one click's samples and the next's (a saccade, and a clear break)

    def __init__(self, clock, intrinsics):
        self.clock, self.K = clock, intrinsics
        self._buf: list[GazeBatch] = []
        self._lock = threading.Lock()
        self._t_next = 0.0
        self.clicks = 0
        self.stamps: list[float] = []  # each click's first sample time (the page shows how many)

    def click(self, u, v) -> dict:
        """A fixation at body-image pixel (u, v). Raises ConsoleInputError for a pixel that is not
        a finite number inside the image."""
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (u, v)):
            raise ConsoleInputError("a click needs numeric pixel coordinates u, v (JSON numbers)")
        try:
            u, v = float(u), float(v)
        except OverflowError:  # an integer of 400 digits
            raise ConsoleInputError("a click's pixel coordinates are far outside the image") from None
        K = self.K
        if not (np.isfinite(u) and np.isfinite(v) and 0 <= u < K.width and 0 <= v < K.height):
            raise ConsoleInputError(f"pixel ({u}, {v}) is outside the {K.width}x{K.height} body image")
        d = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
        d /= np.linalg.norm(d)
        with self._lock:
            t0 = max(self.clock.now(), self._t_next)  # clicks never overlap in time
            n = int(self.DWELL_S * self.RATE_HZ)
            t = t0 + np.arange(n) / self.RATE_HZ
            # a gap before the next one, clearly longer than the 0.1 s gap that ends a fixation
            # (gaze.detect_fixations' max_gap_s): at exactly 0.1 s, clicks in quick succession met
            # as one fixation by float rounding, and Track Gaze waited for more (a flaky browser test)
            self._t_next = t[-1] + self.GAP_S
            self._buf.append(GazeBatch(t, np.zeros((n, 3)), np.repeat(d[None], n, 0), np.ones(n, bool)))
            self.clicks += 1
            self.stamps.append(float(t0))
        return {"u": u, "v": v, "t": float(t0)}

    def push(self, batch: GazeBatch):
        """The headset's samples (the simulated person's, pushed by the sim backend) are not used:
        the console is the gaze source."""

    def read(self) -> GazeBatch:
        with self._lock:
            out, self._buf = GazeBatch.concat(self._buf), []
        return out


class ConsoleTeacher:
    def __init__(self):
        self._lock = threading.Lock()
        self._answer = None
        self._name = None
        self.waiting_for: str | None = None  # "confirm" | "name" | "moved" | "select" | None
        self.finish = False

    # Teacher port (tree side)
    def begin_object(self, index: int):
        with self._lock:
            self._answer = self._name = None
            self.waiting_for = None

    def more_objects(self) -> bool:
        return not self.finish

    def show_box(self, estimate):
        with self._lock:
            self._answer, self.waiting_for = None, "confirm"

    def confirmation(self):
        with self._lock:
            a, self._answer = self._answer, None
            if a is not None:
                self.waiting_for = None
            return a

    def request_class_name(self, prompt: str):
        with self._lock:
            self._name, self.waiting_for = None, "name"

    def class_name(self):
        with self._lock:
            n, self._name = self._name, None
            if n is not None:
                self.waiting_for = None
            return n

    def request_select(self, prompt: str):
        with self._lock:
            self._answer, self.waiting_for = None, "select"

    def selected(self):
        with self._lock:
            a = self._answer if self.waiting_for == "select" else None
            if a:
                self._answer, self.waiting_for = None, None
                return True
            return None

    def request_move(self, prompt: str):
        with self._lock:
            self._answer, self.waiting_for = None, "moved"

    def moved(self):
        with self._lock:
            a = self._answer if self.waiting_for == "moved" else None
            if a:
                self._answer, self.waiting_for = None, None
                return True
            return None

    def tell(self, message: str, level: str = "info"):
        pass  # the dashboard's teacher tee shows every message

    def progress(self, phase: str, fraction: float):
        pass

    # page side
    def answer(self, ok) -> None:
        if not isinstance(ok, bool):
            raise ConsoleInputError("confirm needs ok: true or false")
        with self._lock:
            if self.waiting_for not in ("confirm", "moved", "select"):
                raise ConsoleInputError(
                    "no box is waiting for a confirmation (nor a moved object for a done, nor a select)"
                )
            self._answer = ok

    def give_name(self, name) -> None:
        if not isinstance(name, str):
            raise ConsoleInputError("the class name must be text")
        if len(name) > 200:
            raise ConsoleInputError("the class name is too long (at most 200 characters)")
        try:
            name.encode("utf-8")
        except UnicodeEncodeError:  # a lone surrogate ("\ud800" in the JSON): no file could hold it
            raise ConsoleInputError("the class name is not valid text (a broken character); type it again") from None
        with self._lock:
            if self.waiting_for != "name":
                raise ConsoleInputError("the robot is not asking for a class name now")
            self._name = name  # validated by Get Class, like a typed or spoken name
