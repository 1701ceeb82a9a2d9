"""The dashboard's web server: starlette + uvicorn on a thread of their own, updates pushed with
server-sent events.

The tick loop's only cost is the hook ``Dashboard.on_tick``: it keeps a reference to the
tick's snapshot (already made for status.jsonl) and bumps a counter. Everything else
(serialising, JPEG, projections, the blackboard listing) runs on the server's thread when a
browser asks, from references the leaves published on the blackboard. A slow browser gets
fewer events (each event is the newest state), never a slower tick.
"""

from __future__ import annotations

import asyncio
import collections
import json
import os
import secrets
import threading
import time

import numpy as np

from gazeteach.keys import (
    DETECTOR_PROGRESS,
    TEACH_ESTIMATE,
    TEACH_FIXATIONS,
    TEACH_GAZE_FRAME,
    TEACH_GAZE_LIVE,
    TEACH_LAST_VIEW,
)

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def allowed_hosts(host: str) -> list[str]:
    """The Host names a request may carry: the loopback's for a loopback bind, else the bound
    address, this machine's names, and (for a wildcard bind) its addresses."""
    import socket

    loop = ["127.0.0.1", "[::1]", "localhost"]
    if host in LOOPBACK:
        return loop
    names = {host if ":" not in host else f"[{host}]"} - {"0.0.0.0", "[::]"}
    if host in ("0.0.0.0", "::", ""):
        names |= {socket.gethostname(), socket.getfqdn()}
        try:
            for *_, addr in socket.getaddrinfo(socket.gethostname(), None):
                a = addr[0]
                names.add(f"[{a}]" if ":" in a else a)
        except OSError:
            pass
        names |= set(loop)  # a wildcard bind serves the loopback too
    return sorted(n.lower() for n in names if n)


class TeacherTee:
    """The Teacher port, forwarded to the real one (simulated person, console or headset), with
    every message, progress report and shown box kept for the page."""

    def __init__(self, inner):
        self.inner = inner
        self.messages = collections.deque(maxlen=200)
        self.progress_by_phase: dict[str, float] = {}
        self.shown = None
        self.prompt = None
        self._n = 0
        self._lock = threading.Lock()

    def __getattr__(self, name):
        """Anything else of the port (a ROS teacher's callbacks, say) is the real one's."""
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def _log(self, level, text):
        with self._lock:
            self._n += 1
            self.messages.append({"n": self._n, "level": level, "text": text})

    def begin_object(self, index):
        self.shown, self.prompt = None, None
        self.progress_by_phase = {}
        self._log("info", f"object {index + 1}: look at the object you want to teach")
        return self.inner.begin_object(index)

    def more_objects(self):
        return self.inner.more_objects()

    def show_box(self, estimate):
        self.shown = estimate
        self._log("info", "is this the object? confirm or reject the box")
        return self.inner.show_box(estimate)

    def confirmation(self):
        return self.inner.confirmation()

    def request_class_name(self, prompt):
        self.prompt = prompt
        self._log("prompt", prompt)
        return self.inner.request_class_name(prompt)

    def class_name(self):
        return self.inner.class_name()

    def request_select(self, prompt):
        self.prompt = prompt
        self._log("prompt", prompt)
        return self.inner.request_select(prompt)

    def selected(self):
        return self.inner.selected()

    def request_move(self, prompt):
        self.prompt = prompt
        self._log("prompt", prompt)
        return self.inner.request_move(prompt)

    def moved(self):
        return self.inner.moved()

    def tell(self, message, level="info"):
        self._log(level, message)
        return self.inner.tell(message, level)

    def progress(self, phase, fraction):
        self.progress_by_phase[phase] = float(fraction)
        return self.inner.progress(phase, fraction)


def console_ports(backend) -> dict:
    """The ports that make the page the person: its clicks the gaze, its buttons the answers, the
    body camera the 'headset' (for a ``BackendView``: ``gaze``, ``calibration``, ``teacher``)."""
    from .console import ConsoleCalibration, ConsoleGaze, ConsoleTeacher

    frame = backend.body_camera.capture()
    if frame is None:
        raise RuntimeError("the body camera sends no image; the console needs one to click on")
    return {
        "gaze": ConsoleGaze(backend.clock, frame.intrinsics),
        "calibration": ConsoleCalibration(backend.clock, frame.T_base_cam),
        "teacher": TeacherTee(ConsoleTeacher()),
    }


def load_history(session_dir: str) -> dict:
    """The per-tick status log of a session: its layout and every tick's snapshot."""
    path = os.path.join(session_dir, "status.jsonl")
    if not os.path.exists(path):
        raise FileNotFoundError(
            f"{session_dir} has no status.jsonl; give a session directory written by 'gazeteach teach'"
        )
    layout, ticks, tick_hz = None, [], None
    with open(path) as fh:
        for _n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by a crash: the rest still replays
            if "layout" in rec:
                layout, tick_hz = rec["layout"], rec.get("tick_hz")
            else:
                ticks.append(rec)
    if layout is None:
        raise ValueError(f"{path} has no tree layout line; it was not written by a gazeteach session")
    return {"layout": layout, "tick_hz": tick_hz, "ticks": ticks, "dir": os.path.abspath(session_dir)}


# ------------------------------------------------------------------ what the page is shown
def _bb(key, default=None):
    from py_trees.blackboard import Blackboard

    return Blackboard.storage.get(key, default)


def _project(points_base, T_base_cam, K):
    from gazeteach.geometry import invert, project, transform_points

    p = np.asarray(points_base, float).reshape(-1, 3)
    if not len(p):
        return np.zeros((0, 2)), np.zeros(0)
    return project(transform_points(invert(np.asarray(T_base_cam)), p), K)


def _samples_on_scene(live, frame, max_samples=240):
    """Where the attempt's raw gaze rays meet the body camera's depth (a march along each ray)."""
    if not live or live.get("T_base_headset") is None:
        return []
    batches = list(live["batches"])
    if not batches:
        return []
    from gazeteach.types import GazeBatch

    b = GazeBatch.concat(batches)
    ok = b.valid & np.all(np.isfinite(b.direction), 1) & np.all(np.isfinite(b.origin), 1)
    o, d = b.origin[ok][-max_samples:], b.direction[ok][-max_samples:]
    if not len(o):
        return []
    T = np.asarray(live["T_base_headset"])
    o = o @ T[:3, :3].T + T[:3, 3]
    d = d @ T[:3, :3].T
    K, depth = frame.intrinsics, frame.depth
    s = np.linspace(0.2, 3.0, 57)
    pts = o[:, None, :] + d[:, None, :] * s[None, :, None]
    uv, z = _project(pts.reshape(-1, 3), frame.T_base_cam, K)
    uv, z = uv.reshape(len(o), len(s), 2), z.reshape(len(o), len(s))
    col, row = np.floor(uv[..., 0]).astype(int), np.floor(uv[..., 1]).astype(int)
    inside = (z > 0) & (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
    dd = np.where(inside, depth[np.clip(row, 0, K.height - 1), np.clip(col, 0, K.width - 1)], 0)
    hit = inside & (dd > 0) & (z >= dd)
    out = []
    for i in range(len(o)):
        j = np.flatnonzero(hit[i])
        if len(j):
            out.append([round(float(uv[i, j[0], 0]), 1), round(float(uv[i, j[0], 1]), 1)])
    return out


class Dashboard:
    """Serves the page for one running session (``loop``, ``backend``) or a finished one
    (``history``)."""

    def __init__(
        self,
        loop=None,
        backend=None,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        console=None,
        history: dict | None = None,
    ):
        self.loop, self.backend, self.host, self.port = loop, backend, host, port
        self.console = console  # (ConsoleTeacher, ConsoleGaze) or None
        self.history = history
        if token is None and host not in LOOPBACK:
            token = secrets.token_urlsafe(16)  # off the loopback every request must carry it
        self.token = token
        self.csrf = secrets.token_urlsafe(32)  # the page's secret: every action carries it (routes.Guard)
        self.allowed_hosts = allowed_hosts(host)  # the Host names a request may carry (routes.py)
        self.streams = 0  # event-stream clients now
        self._state_json: tuple = (None, None)  # (seq, JSON): one serialisation per tick for every client
        self._state_lock = threading.Lock()
        self.seq = 0
        self.snap = None
        self.events_sent = 0
        self.serialise_s: collections.deque = collections.deque(maxlen=2000)
        self._rate = collections.deque(maxlen=50)
        self._jpeg_cache: dict[str, tuple] = {}
        self._server = None
        self._thread = None
        self.final = None
        self.view3d = None  # the 3D view's address (app/scene3d.py), linked from the page

    # ---------------------------------------------------------------- tick side
    def on_tick(self, loop):
        """The tick loop's hook: a reference and a counter, nothing more."""
        self.snap = loop.last_snapshot
        self.seq += 1
        self._rate.append((time.monotonic(), loop.ticks))

    # ---------------------------------------------------------------- state for the page
    def layout(self) -> dict:
        from trees.runner import tree_layout

        if self.history is not None:
            return {"layout": self.history["layout"], "replay": True, "view3d": self.view3d}
        return {
            "view3d": self.view3d,
            "layout": tree_layout(self.loop.tree.root),
            "replay": False,
            "console": self.console is not None,
            "tick_hz": 1.0 / self.loop.dt,
        }

    def state(self) -> dict:
        snap = dict(self.snap or {})
        r = list(self._rate)
        rate = (r[-1][1] - r[0][1]) / (r[-1][0] - r[0][0]) if len(r) > 1 and r[-1][0] > r[0][0] else 0.0
        tee = self.backend.teacher if isinstance(self.backend.teacher, TeacherTee) else None
        gf, lv = _bb(TEACH_GAZE_FRAME), _bb(TEACH_LAST_VIEW)
        snap.update(
            rate=round(rate, 1),
            seq=self.seq,
            final=self.final,
            body_v=id(gf) if gf is not None else None,
            wrist_v=id(lv) if lv is not None else None,
            progress=dict(tee.progress_by_phase) if tee else {},
            messages=list(tee.messages)[-30:] if tee else [],
            prompt=tee.prompt if tee else None,
            waiting=self.console[0].waiting_for if self.console else None,
            clicks=self.console[1].clicks if self.console else None,
        )
        tp = _bb(DETECTOR_PROGRESS)
        if tp:
            snap["train"] = {
                "status": tp.get("status"),
                "history": [
                    {"epoch": h["epoch"], "loss": round(h["loss"], 4), "val_AP50": h.get("val_AP50")}
                    for h in list(tp.get("history") or [])
                ],
            }
        return snap

    def body(self) -> dict:
        from gazeteach.geometry import box_corners

        f = _bb(TEACH_GAZE_FRAME)
        if f is None:
            return {"v": None}
        K = f.intrinsics
        out = {"v": id(f), "w": K.width, "h": K.height, "fixations": [], "samples": [], "box": None}
        fixes = _bb(TEACH_FIXATIONS) or []
        pts = [x.point for x in fixes if getattr(x, "point", None) is not None]
        if pts:
            uv, z = _project(np.array(pts), f.T_base_cam, K)
            out["fixations"] = [[round(float(u), 1), round(float(v), 1)] for (u, v), zz in zip(uv, z) if zz > 0]
        out["samples"] = _samples_on_scene(_bb(TEACH_GAZE_LIVE), f)
        est = _bb(TEACH_ESTIMATE)
        if est is not None:
            uv, z = _project(box_corners(est.aabb_min, est.aabb_max), f.T_base_cam, K)
            if np.all(z > 0):
                out["box"] = [[round(float(u), 1), round(float(v), 1)] for u, v in uv]
        return out

    def wrist(self) -> dict:
        f = _bb(TEACH_LAST_VIEW)
        if f is None:
            return {"v": None}
        from gazeteach.labels import projection_roi

        K = f.intrinsics
        out = {"v": id(f), "w": K.width, "h": K.height, "roi": None}
        est = _bb(TEACH_ESTIMATE)
        if est is not None and len(est.points):
            box, _ = projection_roi(est.points, f.T_base_cam, K, None, 20)
            out["roi"] = None if box is None else [round(float(x), 1) for x in box]
        return out

    def jpeg(self, which: str) -> bytes | None:
        import cv2

        f = _bb(TEACH_GAZE_FRAME if which == "body" else TEACH_LAST_VIEW)
        if f is None:
            return None
        cached = self._jpeg_cache.get(which)
        if cached and cached[0] == id(f):
            return cached[1]
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(f.rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
        data = buf.tobytes() if ok else None
        self._jpeg_cache[which] = (id(f), data)
        return data

    # ---------------------------------------------------------------- server
    def url(self) -> str:
        host = self.host if ":" not in self.host else f"[{self.host}]"
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def start(self, timeout: float = 10.0, any_port_if_taken: bool = False) -> "Dashboard":
        """Serve on a thread. ``any_port_if_taken``: when the port is in use, take a free one
        (``taken_port`` says which was asked for) instead of failing."""
        import socket

        import uvicorn

        from .routes import make_app

        self.taken_port = None
        # the socket bound here and handed to uvicorn: a port taken is said at once, without
        # uvicorn's thread dying with a traceback, and a free one replacing it is ours as it is checked
        sock = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn's own: a port in TIME_WAIT is free
        try:
            try:
                sock.bind((self.host, self.port))
            except OSError as e:
                if not (any_port_if_taken and self.port):
                    raise RuntimeError(
                        f"the dashboard could not listen on {self.host}:{self.port} ({e.strerror}: is the port in "
                        "use? choose another with --port)"
                    ) from None
                self.taken_port = self.port
                sock.bind((self.host, 0))
        except BaseException:
            sock.close()
            raise
        self.port = sock.getsockname()[1]
        config = uvicorn.Config(
            make_app(self), host=self.host, port=self.port, log_level="warning", lifespan="off", access_log=False
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [sock]}, name="dashboard", daemon=True
        )
        self._thread.start()
        t_end = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive():
                raise RuntimeError(
                    f"the dashboard server on {self.host}:{self.port} stopped as it started (why: above)"
                )
            if time.monotonic() > t_end:
                raise RuntimeError("the dashboard server did not start")
            time.sleep(0.02)
        return self

    def stop(self):
        if self._server is not None:
            self._server.should_exit = True
            self._thread.join(5)
            self._server = None

    def state_json(self) -> str:
        """The newest state as JSON, made once per tick however many pages watch."""
        with self._state_lock:
            seq = self.seq if self.history is None else -1
            if self._state_json[0] != seq or self._state_json[1] is None:
                t0 = time.perf_counter()
                data = json.dumps(self.state() if self.history is None else {"replay": True}, default=str)
                self.serialise_s.append(time.perf_counter() - t0)
                self._state_json = (seq, data)
            return self._state_json[1]

    async def events(self, request, max_hz: float = 10.0):
        """The newest state whenever it changed, at most ``max_hz`` a second per browser. Nothing is
        queued: a page that reads slowly gets the state of the moment it can take one (it skips
        ahead), and one that takes nothing for routes.SEND_TIMEOUT_S is dropped."""
        last = None
        self.streams += 1  # the server's one event loop: no lock needed
        try:
            while True:
                if await request.is_disconnected():
                    return
                seq = self.seq if self.history is None else -1
                if seq != last:
                    last = seq
                    data = self.state_json()
                    self.events_sent += 1
                    yield {"event": "state", "data": data}
                await asyncio.sleep(1.0 / max_hz)
        finally:
            self.streams -= 1
