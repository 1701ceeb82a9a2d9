"""The teaching in 3D, live and afterwards: a Rerun recording of every session (``scene.rrd`` next
to report.json) and, beside the dashboard, Rerun's web viewer on it while the session runs.

Why Rerun (measured here, 2026-12-22; see bench/README "the teaching in 3D"): its recordings keep a
timeline that a person scrubs, a test reads them back (``rerun.chunk.RrdReader``), a killed
session's file opens up to its last chunk, its web viewer renders in headless Chromium with the
software rasteriser, and it loads the robot's URDF itself (``rerun.urdf.UrdfTree``). viser
(three.js, 9 MB) has no readable recording format; Foxglove already opens the session's MCAP bag.
Its cost: rerun-sdk and pyarrow take 660 MB of the venv.

The tick loop's only cost is ``Scene3D.on_tick``: the simulated time, the arm's joints and a
reference to each watched blackboard value go on a queue. A thread of the session's (the feeder)
keeps what changed and appends it, pickled, to a spool file beside the recording
(``scene.rrd.spool``), which a recorder process of its own reads as it grows and turns into
Rerun entities, logged at the simulated time (timeline ``sim``) and tick (``tick``) they were seen
at; a wrist frame at its own stamp, so each label lands on the frame it labels. In a thread of the
session's interpreter, Rerun's Python side (about 0.17 s of a one-object session, spread over its
archetypes' arrow conversions) held the interpreter the tick loop runs in: the session took 3-4 %
longer on two cores (measured, bench/README); at the session's priority the recorder's own CPU slowed
it as much, so it runs at nice 19 (RECORDER_NICE). The recorder owns the file and the live server.
Why a spool and not the pipe: at nice 19 on two busy cores the recorder had not read what it was
sent when the session was killed seconds later (CI; and here, with two busy loops beside the test:
the first session's file was not even there yet), a pipe holds about 200 kB (a body frame's depth
alone is 615 kB), and what waited in the session's memory died with it. Written,
it outlives the session: killed outright, the session leaves the pipe's end, on which the recorder
reads the spool to its end and closes the file; killed with it, or stopped before it was done, the
spool stays (the recorder removes it last) and the next Scene3D in that directory (a --resume) or
``gazeteach replay`` turns it into the recording again (finish_orphans); a directory may come from
anyone, so the spool's pickles are read by _SpoolUnpickler, which takes data only. The recorder reads it
SPOOL_READ_BYTES at a look, however far behind it is. Its size: what the session
hands over, about 0.25 MB a wrist frame (most of it their images, uncompressed): 17 MB for the mug
of `bench dashboard --3d`, 148 MB for `make demo`'s four objects; gone once the file is closed
(measured 2026-12-25).

    /panda/...                     the URDF (static) and its joints' transforms (/tf)
    /world/table                   the table top (sim)
    /world/body_camera             pose, pinhole, rgb, depth of the frame the gaze was mapped onto
    /world/wrist_camera            pose, pinhole, rgb of each wrist frame; roi (the box projected
                                   as Record saw it), label (Label's box, logged when it is made)
                                   and saliency (the map a saliency label was made from)
    /world/gaze/rays, /hits, /fixations
    /world/headset/calibrated, /world/headset/true   the headset as the robot has it and as it is
    /world/object/cloud, /box, /rejected             the estimate shown, the boxes turned down
    /world/arc/kept, /unreachable, /wrist_path       Plan Arc's ring, the wrist camera's path
    /training/loss, /training/val_AP50               the running training's curves
    /calibration/error_mm                            the calibration's position error (sim)
"""

from __future__ import annotations

import collections
import glob
import io
import json
import operator
import os
import pickle
import socket
import struct
import sys
import threading
import time
import types

import numpy as np

# what the recorder process imports is its own start-up CPU: py_trees and gazeteach.config (pydantic,
# 0.2 s) are the session side's, imported where it starts (Scene3D.start)
from gazeteach.keys import (
    DETECT_DETECTIONS,
    DETECTOR_PROGRESS,
    TEACH_CALIBRATION,
    TEACH_CLASS_NAME,
    TEACH_ESTIMATE,
    TEACH_FIXATIONS,
    TEACH_GAZE_FRAME,
    TEACH_GAZE_LIVE,
    TEACH_GAZE_POINTS,
    TEACH_LABELS,
    TEACH_LAST_VIEW,
    TEACH_OBJECT_DIR,
    TEACH_PLAN,
    TEACH_REJECTED,
)
from gazeteach.memory import peak_rss_mb

RECORDING = "scene.rrd"  # in the session directory, next to report.json
SPOOL = ".spool"  # the recording's path + this: what the session handed over, until the file is closed
_FRAME = struct.Struct("<Q")  # a spool record: its length, then a pickle (the first: the recorder's spec)
WRIST = "/world/wrist_camera"
WATCHED = (
    TEACH_GAZE_FRAME,
    TEACH_GAZE_LIVE,
    TEACH_GAZE_POINTS,
    TEACH_FIXATIONS,
    TEACH_CALIBRATION,
    TEACH_ESTIMATE,
    TEACH_REJECTED,
    TEACH_CLASS_NAME,
    TEACH_PLAN,
    TEACH_LAST_VIEW,
    TEACH_LABELS,
    DETECTOR_PROGRESS,
    DETECT_DETECTIONS,
    TEACH_OBJECT_DIR,  # read by the labels' handler
)
_LIVE, _PROGRESS = WATCHED.index(TEACH_GAZE_LIVE), WATCHED.index(DETECTOR_PROGRESS)  # the values that grow in place
RAYS_SHOWN = 30  # the newest gaze rays drawn (a ray every 1/60 s: half a second of gaze)
RAY_M = 1.5  # m, how far a gaze ray is drawn from the headset
JPEG_QUALITY = 75  # the cameras' images (measured: a 320 x 240 wrist frame 3.4 kB; the body depth, raw 16-bit, 615 kB)
IMAGE_PLANE_M = 0.08  # m, the drawn frustum's depth
SALIENCY_OPACITY = 0.45  # the map over the wrist frame (drawn above the image, under the boxes): both seen
# s of wall time between two sends of the columns (the joints, the wrist frames), by the recorder:
# the live arm and wrist camera lag by at most this. Sent every tick, 14 calls into Rerun a tick
# cost the session ~1 ms of wall a tick on 2 cores when the logging ran in the session's
# interpreter (measured); every 1 s instead of 0.5 s saved about 0.015 s of its 0.2 s (bench/README)
COLUMNS_EVERY_S = 0.5
# the recorder process's niceness: its 1.4-1.7 s of CPU a one-object session takes what the session
# leaves (measured, two cores: at 0 the session took 3.5-4 % longer, at 19 1.00-1.01 of off; bench/README)
RECORDER_NICE = 19
# bytes of the spool the recorder reads at a look (a longer record is read whole): behind the session by
# a whole object's frames (18 MB, 0.25 MB a wrist frame), it held them all at once, raw and unpickled
# (measured: a whole quick session's 37 MB spool made afterwards, the recorder's peak 195 -> 190 MB;
# most of its peak is its interpreter with Rerun, about 150 MB before the first entity)
SPOOL_READ_BYTES = 4 << 20
SPOOL_RECORD_MAX = 1 << 30  # bytes: a session hands over a look's changes at a time (a body frame 1.5 MB)
# s of wall time between two looks at the queue: woken every tick, the thread took the interpreter
# from the tick loop ~10 times a second more than it needs to (the live view lags by at most this)
DRAIN_S = 0.1


class Scene3DUnavailable(RuntimeError):
    """The viewer cannot run (its package missing): the session goes on without it."""


def _rerun():
    try:
        import rerun as rr
    except ImportError as e:
        raise Scene3DUnavailable(
            f"rerun-sdk is not installed ({e}); the session goes on without its 3D recording: "
            "run 'make setup' (pip install rerun-sdk) to have one"
        ) from None
    return rr


def free_port(host: str, port: int) -> tuple[int, int | None]:
    """``port`` when it is free on ``host``, else (or for 0) a free one; and the taken one (or None)."""
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    if port:
        with socket.socket(fam) as probe:
            try:
                probe.bind((host, port))
                return port, None
            except OSError:
                pass
    with socket.socket(fam) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1], (port or None)


def _check_rerun():
    """Scene3DUnavailable unless rerun-sdk can be found: looked for, not imported (the recorder
    process imports it; this interpreter does not pay its 0.7 s, measured, for a session)."""
    import importlib.util

    try:
        found = importlib.util.find_spec("rerun") is not None
    except (ImportError, ValueError) as e:
        found, why = False, str(e)
    else:
        why = "no module named 'rerun'"
    if not found:
        raise Scene3DUnavailable(
            f"rerun-sdk is not installed ({why}); the session goes on without its 3D recording: "
            "run 'make setup' (pip install rerun-sdk) to have one"
        )


def _ports(host: str, grpc_port: int, web_port: int) -> tuple[int, int, list[int]]:
    """The gRPC sink's port on ``host`` (the data; loopback by default) and the web viewer's (its
    page's assets only: it binds every address, and holds no data); and the ports asked for that
    were taken."""
    gport, gtaken = free_port(host, grpc_port)
    wport, wtaken = free_port("0.0.0.0", web_port)
    return gport, wport, [p for p in (gtaken, wtaken) if p is not None]


def _sink_uri(host: str, port: int) -> str:
    """The address Rerun's gRPC server sink gives itself (GrpcServerSink.uri; the recorder checks
    that the two agree, and says so in the report if they do not)."""
    h = host if ":" not in host else f"[{host}]"
    return f"rerun+http://{h}:{port}/proxy"


def _view_url(host: str, gport: int, wport: int) -> str:
    """The web viewer's page, pointed at the gRPC sink."""
    from urllib.parse import quote

    h = host if ":" not in host else f"[{host}]"
    return f"http://{h}:{wport}/?url={quote(_sink_uri(host, gport), safe='')}"


def _blueprint(rr):
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="/",
                name="scene",
                eye_controls=rrb.EyeControls3D(position=[1.9, -1.3, 1.2], look_target=[0.5, 0.0, 0.1]),
                spatial_information=rrb.SpatialInformation(target_frame="tf#/world"),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/world/body_camera", name="body camera"),
                rrb.Spatial2DView(origin="/world/wrist_camera", name="wrist camera"),
                rrb.TimeSeriesView(origin="/training", name="training"),
            ),
            column_shares=[3, 1],
        ),
        # the simulated clock, at its newest: a live view follows the session, a replay opens at its end
        rrb.TimePanel(timeline="sim", play_state="following"),
        collapse_panels=True,
    )


def _urdf_of(backend) -> str | None:
    truth = backend.capability("ground_truth")
    if truth is None:
        return None
    path = truth.world.cfg.robot_urdf
    if not os.path.isabs(path):
        import pybullet_data

        path = os.path.join(pybullet_data.getDataPath(), path)
    return path if os.path.exists(path) else None


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions (x, y, z, w), row by row."""
    av, aw, bv, bw = a[:, :3], a[:, 3:], b[:, :3], b[:, 3:]
    return np.hstack([aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, 1, keepdims=True)])


def _qaxis(axis: int, angle: np.ndarray) -> np.ndarray:
    """Quaternions of turns by ``angle`` about the coordinate axis ``axis`` (0, 1, 2)."""
    out = np.zeros((len(angle), 4))
    out[:, axis], out[:, 3] = np.sin(angle / 2), np.cos(angle / 2)
    return out


def _qrotvec(r: np.ndarray) -> np.ndarray:
    """Quaternions of rotation vectors (axis times angle, rad); no turn for a zero vector."""
    angle = np.linalg.norm(r, axis=1, keepdims=True)
    half = np.sinc(angle / (2 * np.pi)) / 2  # sin(angle/2)/angle, 1/2 at angle 0 (np.sinc(x) = sin(pi x)/(pi x))
    return np.hstack([r * half, np.cos(angle / 2)])


def _qapply(qs: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` turned by the unit quaternions ``qs``, row by row."""
    u, w = qs[:, :3], qs[:, 3:]
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def joint_transforms(joints, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each URDF joint's transform, parent link to child link, at each row of ``q`` (ticks x
    joints): translations (joints x ticks x 3) and quaternions (x, y, z, w). The URDF's rule
    (origin xyz and fixed-axis rpy, then the motion along or about the joint's axis) vectorised
    over all joints and rows at once, as Rerun's UrdfJoint.compute_transform does it one value at
    a time in Rust but behind a Python conversion of 0.05 ms a row (measured; the two agree,
    tests/test_scene3d.py). Values outside a joint's limits are clamped to them, as there. The
    quaternions by hand in numpy, not scipy's Rotation: importing scipy.spatial took the recorder
    0.34 s of CPU a session, a sixth of all it spends (measured 2026-12-25)."""
    nj = len(joints)
    q = np.asarray(q, float).reshape(len(q), -1)[:, :nj]
    n = len(q)
    limited = [j.joint_type in ("revolute", "prismatic") and j.limit_lower < j.limit_upper for j in joints]
    lo = np.array([j.limit_lower if ok else -np.inf for j, ok in zip(joints, limited)])
    hi = np.array([j.limit_upper if ok else np.inf for j, ok in zip(joints, limited)])
    v = np.clip(q, lo, hi).T.reshape(-1, 1)  # joint-major: joint 0's rows, then joint 1's
    prismatic = np.repeat([j.joint_type == "prismatic" for j in joints], n)[:, None]
    motion = np.repeat(np.array([j.axis for j in joints], float).reshape(nj, 3), n, axis=0) * v
    # fixed axes, as URDF's rpy: about x by roll, then about the fixed y by pitch, then the fixed z by yaw
    rpy = np.array([j.origin_rpy for j in joints], float).reshape(nj, 3)
    origin = _qmul(_qaxis(2, rpy[:, 2]), _qmul(_qaxis(1, rpy[:, 1]), _qaxis(0, rpy[:, 0])))
    origin = np.repeat(origin, n, axis=0)
    xyz = np.repeat(np.array([j.origin_xyz for j in joints], float).reshape(nj, 3), n, axis=0)
    tr = xyz + np.where(prismatic, _qapply(origin, motion), 0.0)
    quat = _qmul(origin, _qrotvec(np.where(prismatic, 0.0, motion)))
    return tr.reshape(nj, n, 3), quat.reshape(nj, n, 4)


def _durations(seconds) -> np.ndarray:
    """Simulated seconds as the nanoseconds of Rerun's duration timeline, rounded (a numpy float
    column is truncated there: 0.1 s -> 99 999 999 ns) and as one array: a list is turned one value
    at a time in Python, 0.017 ms a value (measured)."""
    return np.round(np.asarray(seconds, float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _jpeg(rgb) -> bytes | None:
    """An RGB image as JPEG bytes. OpenCV's encoder lets go of the interpreter (Rerun's compress()
    goes through PIL); cvtColor turns the channels in 0.01 ms where numpy's reversed copy took 0.4 ms
    holding it (a 320 x 240 frame, measured)."""
    import cv2

    ok, jpg = cv2.imencode(
        ".jpg", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    )
    return jpg.tobytes() if ok else None


class Scene3D:
    """The 3D recording of one session, the session's side (module docstring). ``start`` opens it
    (the recorder process, the live view's ports), ``on_tick`` is the loop's hook, ``close`` hands
    the rest over, waits for the recorder to close the file and says what it holds."""

    def __init__(self, loop, backend, path: str, live: bool = False, host="127.0.0.1", grpc_port=9876, web_port=9090):
        self.loop, self.backend, self.path = loop, backend, path
        self.live, self.host, self.grpc_port, self.web_port = live, host, grpc_port, web_port
        self.url = None  # the live view's address
        self.taken: list[int] = []  # ports asked for that were in use
        self.logged = 0  # queue items looked at and, where something changed, in the recorder's pipe
        self.errors: list[str] = []  # the first values that could not be logged (the session went on)
        self.thread_cpu_s = None  # the feeding thread's CPU seconds (in this interpreter), when it has ended
        self.recorder_cpu_s = None  # the recorder process's CPU seconds (all its threads), when it has closed
        self._q: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._stop = False
        self._thread = None
        self._proc = self._conn = None
        self.spool = path + SPOOL
        self._spool = None  # the spool, open for appending
        self.finishing: list = []  # (process, spool) turning a killed session's spool into its recording
        self._closed = None  # the recorder's last word: its counts, or None while it runs
        self._failed = None  # why the recording stopped before the session did (said once), or None
        self._gone = None  # why the recorder is gone mid-session (said once), or None
        self.ready = threading.Event()  # set when the recorder has the file open and the live view served
        self._vals = (None,) * len(WATCHED)  # the references last handed over, in WATCHED's order
        self._versions = (0, 0)  # the gaze batches' and the epochs' counts last handed over
        self._last_q = None
        self._true_headset = None
        self.truth = backend.capability("ground_truth")

    # ---------------------------------------------------------------- opening
    def start(self) -> Scene3D:
        from py_trees.blackboard import Blackboard

        from gazeteach.config import SALIENCY_METHODS  # the labels made from a saliency map

        _check_rerun()
        self._bb = Blackboard
        spec = {"recording_id": os.path.basename(os.path.dirname(self.path)) or None}  # the file: beside the spool
        spec["saliency_methods"] = sorted(SALIENCY_METHODS)
        spec["urdf"] = _urdf_of(self.backend)
        if self.truth is not None:
            wc = self.truth.world.cfg
            spec["table"] = (*wc.table_x, *wc.table_y, float(self.truth.world.table_top_z))
        if self.live:
            gport, wport, self.taken = _ports(self.host, self.grpc_port, self.web_port)
            spec["serve"] = (self.host, gport, wport)
            self.url = _view_url(self.host, gport, wport)
        here = os.path.dirname(os.path.abspath(self.path))
        self.finishing = [(_spawn_recorder(None, o), o) for o in orphans(here) if o != os.path.abspath(self.spool)]
        self._spool = open(self.spool, "wb")  # an OSError (a full disk, no such directory) is the caller's
        _share_lock(self._spool)  # held while the session writes: the spool is not an orphan
        self._spool_write(spec)
        self._conn, theirs = _pipe()
        self._proc = _spawn_recorder(theirs, self.spool)
        theirs.close()
        self._thread = threading.Thread(target=self._run, name="scene3d", daemon=True)
        self._thread.start()
        return self

    # ---------------------------------------------------------------- tick side
    def on_tick(self, loop):
        """The loop's hook: the time, the joints and references, queued (module docstring)."""
        st = self._bb.storage
        vals = tuple(map(st.get, WATCHED))  # references, in WATCHED's order
        live = vals[_LIVE]
        gaze_n = len(live["batches"]) if live else 0
        prog = vals[_PROGRESS]
        epochs = len(prog.get("history") or []) if prog else 0
        head = None
        if self.truth is not None:
            head = np.array(self.truth.person.T_base_headset, float)
        # deque.append is atomic: no lock, and no wake-up per tick (the thread looks every DRAIN_S)
        self._q.append(
            (loop.ticks, self.backend.clock.now(), self.backend.arm.joint_positions(), vals, gaze_n, epochs, head)
        )

    # ---------------------------------------------------------------- the feeding thread
    def _run(self):
        while True:
            with self._cv:
                if not self._stop:
                    self._cv.wait(DRAIN_S)
                stop = self._stop and not self._q
            items = [self._q.popleft() for _ in range(len(self._q))]
            msgs = []
            for it in items:
                try:
                    msg = self._changes(*it)
                    if msg is not None:
                        msgs.append(msg)
                except Exception as e:  # a bad value costs its entity, never the session
                    self._error(f"tick {it[0]}: {type(e).__name__}: {e}")
            if msgs and not self._hand(("items", msgs)):  # pickled at once: one per tick took 2 x the time (measured)
                for msg in msgs:  # a value that would not pickle: it is not drawn, the rest still goes
                    if self._hand(("items", [msg])):
                        continue
                    bad = [k for k, v in msg[4].items() if not _pickles(v)]
                    for k in bad:
                        self._error(f"tick {msg[0]}: {k} ({type(msg[4][k]).__name__}) does not pickle: not drawn")
                    self._hand(("items", [(*msg[:4], {k: v for k, v in msg[4].items() if k not in bad})]))
            self.logged += len(items)  # in the spool: the recorder writes it even if the session is killed now
            self._hand(None)  # what the recorder said
            if stop:
                self._spool.close()  # all of it written: the recorder reads to its end when told to close
                self._hand(("close",))
                self.thread_cpu_s = time.thread_time()
                return

    def _spool_write(self, msg):
        """One record on the spool: its length, its pickle, on disk (in the page cache) once this returns."""
        body = pickle.dumps(msg, pickle.HIGHEST_PROTOCOL)  # whole before a byte is written
        self._spool.write(_FRAME.pack(len(body)))
        self._spool.write(body)
        self._spool.flush()

    def _hand(self, msg) -> bool:
        """Items to the spool, ``("close",)`` down the pipe, None only to hear what the recorder said.
        A recorder gone does not stop the spool (the file is made from it at close); a spool that
        cannot be written does (what follows is dropped; each said once). False where ``msg``
        would not pickle (nothing of it was written)."""
        if self._gone is None:
            conn = self._conn
            try:
                while conn.poll():  # what the recorder said meanwhile (it failed, it closed)
                    self._heard(conn.recv())
                if msg is not None and msg[0] == "close":
                    conn.send(msg)
            except (OSError, EOFError) as e:
                self._gone = f"the recorder process is gone ({type(e).__name__}: {e})"
                self._say(f"live view stopped ({self._gone}); the file is made from the spool at the session's end")
        if msg is None or msg[0] == "close" or self._failed is not None:
            return True
        try:
            self._spool_write(msg)
        except (pickle.PicklingError, TypeError, AttributeError):
            return False
        except OSError as e:
            self._failed = f"the spool {self.spool} could not be written ({type(e).__name__}: {e})"
            self._say(f"stopped ({self._failed})")
        return True

    def _say(self, why: str):
        print(f"3D view: {why}", file=sys.stderr, flush=True)

    def wait_ready(self, timeout: float) -> bool:
        """Whether the recorder is up (the file open, the live view's page answering) within
        ``timeout`` s: it starts beside the session (about 0.8 s of CPU, measured), which never waits
        for it; a page opened before then is refused."""
        t_end = time.monotonic() + timeout
        while not self.ready.wait(0.05):
            if self._failed is not None or time.monotonic() > t_end:
                return False
        return True

    def _heard(self, msg):
        kind, body = msg
        if kind == "ready":
            self.ready.set()
        elif kind == "failed":  # it could not open the file or serve the view: nothing is made
            self._failed = body
            self._say(f"stopped ({body})")
        elif kind == "closed":
            self._closed = body

    def _changes(self, tick, t, q, vals, gaze_n, epochs, head):
        """What changed at this tick, for the recorder: (tick, sim s, the joints or None, the true
        headset or None, {watched key: its value as the recorder takes it}); None if nothing did."""
        if q is not None:
            qa = np.asarray(q, float)
            if self._last_q is not None and qa.tobytes() == self._last_q.tobytes():
                q = None
            else:
                q = self._last_q = qa.copy()
        # a value's version: the list lengths the tick saw (the gaze batches and the epochs grow in place)
        ver = (gaze_n, epochs)
        new_head = head is not None and (self._true_headset is None or head.tobytes() != self._true_headset.tobytes())
        if ver == self._versions and all(map(operator.is_, vals, self._vals)) and not new_head:
            return None if q is None else (tick, t, q, None, {})  # most ticks: only the joints moved
        changed = [i for i, (a, b) in enumerate(zip(vals, self._vals)) if a is not b]
        changed += [
            i for i, a, b in ((_LIVE, gaze_n, self._versions[0]), (_PROGRESS, epochs, self._versions[1])) if a != b
        ]
        # the tuple held keeps each object alive, so an id is never reused; a key still unset logs nothing
        self._vals, self._versions = vals, ver
        if new_head:
            self._true_headset = head
        out = {}
        for i in sorted(set(changed)):  # in WATCHED's order
            slim = _SLIM.get(WATCHED[i])
            out[WATCHED[i]] = vals[i] if slim is None else slim(vals[i], ver[0] if i == _LIVE else ver[1])
        return (tick, t, q, head if new_head else None, out)

    def _error(self, text):
        if len(self.errors) < 20:
            self.errors.append(text)

    def close(self, timeout: float = 60.0) -> dict:
        """Hand over what is queued, then wait for the recorder to log it and close the file (its
        footer) and the live server, and for a killed session's spool being finished; what the
        report says of the recording. A recorder not done within ``timeout`` s is stopped: its
        spool stays, finished by the next Scene3D here (a --resume) or ``gazeteach replay``."""
        errors = []
        if self._thread is not None:
            with self._cv:
                self._stop = True
                self._cv.notify()
            self._thread.join(timeout)
            self._thread = None
            t_end = time.monotonic() + timeout
            conn = self._conn
            try:
                while self._closed is None and time.monotonic() < t_end:
                    if conn.poll(0.1):
                        self._heard(conn.recv())
                    elif not self._proc.is_alive():
                        break
            except (OSError, EOFError):
                pass
            conn.close()
            if not self._spool.closed:  # the feeding thread did not get to it
                self._spool.close()
            if self._closed is None and self._proc.is_alive():  # not done within the timeout
                self._proc.join(5.0)
                if self._proc.is_alive():
                    self._proc.terminate()
                errors.append(
                    f"the recorder did not close the file within {timeout:.0f} s: {self.spool} stays, made into "
                    "the recording by the next start here or `gazeteach replay`"
                )
            elif self._closed is None and self._gone is not None:
                # gone mid-session: the file is made from the spool (everything the session handed over)
                self.finishing.append((_spawn_recorder(None, self.spool), self.spool))
            elif self._closed is None and os.path.exists(self.spool):  # it could not open the file: nothing to make
                os.unlink(self.spool)
            # else the file is closed, and the process ends by itself: its interpreter's exit took
            # 0.2 s (measured), not waited for (multiprocessing reaps it at the next start or at exit)
            t_end = time.monotonic() + timeout
            for proc, spool in self.finishing:
                proc.join(max(0.0, t_end - time.monotonic()))
                if os.path.exists(spool):
                    errors.append(f"{spool} is not made into its recording yet: the next start here does")
        said = self._closed or {}
        self.recorder_cpu_s = said.get("cpu_s")
        size = os.path.getsize(self.path) if os.path.exists(self.path) else 0
        cpu = None if self.thread_cpu_s is None else round(self.thread_cpu_s, 4)
        failed = [w for w in (self._gone, self._failed) if w is not None]
        return {
            "path": self.path,
            "bytes": size,
            "ticks_logged": self.logged,
            "thread_cpu_s": cpu,
            "recorder_cpu_s": None if self.recorder_cpu_s is None else round(self.recorder_cpu_s, 4),
            "recorder_peak_rss_mb": None if said.get("peak_rss_mb") is None else round(said["peak_rss_mb"], 1),
            "spool_bytes": said.get("spool_bytes"),  # on disk until the file was closed
            # recordings made from a spool: a killed session's found here, or this one's (its recorder gone)
            "finished": [os.path.basename(sp)[: -len(SPOOL)] for _, sp in self.finishing],
            "errors": (list(self.errors) + failed + errors + list(said.get("errors") or []))[:20],
        }


def _pickles(value) -> bool:
    try:
        pickle.dumps(value, pickle.HIGHEST_PROTOCOL)
        return True
    except Exception:
        return False


def _live_slim(live, n):
    """The gaze the recorder draws: the headset's pose and the tick's newest batches (not the whole list)."""
    if not live or live.get("T_base_headset") is None or not n:
        return None
    return {"T_base_headset": live["T_base_headset"], "batches": list(live["batches"])[max(0, n - 4) : n]}


# a watched value as the recorder takes it, where that is less than the whole: the gaze's newest
# batches, a wrist frame's image and pose (its depth is not drawn), Plan Arc's ring, the epochs the tick saw (the
# learner appends to the same list), whether labels are made (the recorder reads them from the
# object's directory)
_SLIM = {
    TEACH_GAZE_LIVE: _live_slim,
    TEACH_LAST_VIEW: lambda f, n: (
        None
        if f is None
        else types.SimpleNamespace(rgb=f.rgb, T_base_cam=f.T_base_cam, intrinsics=f.intrinsics, stamp=f.stamp)
    ),
    # the ring as drawn (the plan's trajectories hold ruckig's, which do not pickle)
    TEACH_PLAN: lambda p, n: (
        None
        if p is None
        else types.SimpleNamespace(
            camera_poses=p.camera_poses, radius=p.radius, primary_elevation=p.primary_elevation, reachable=p.reachable
        )
    ),
    DETECTOR_PROGRESS: lambda prog, n: {"history": list((prog or {}).get("history") or [])[:n]},
    TEACH_LABELS: lambda labels, n: None if labels is None else True,
}


def _pipe():
    import multiprocessing

    return multiprocessing.get_context("spawn").Pipe()


def _spawn_recorder(conn, spool: str):
    """A recorder process (a fresh interpreter: no locks or threads inherited) on ``spool``, at
    RECORDER_NICE; ``conn`` None: a spool nobody writes to any more, made into its recording."""
    import multiprocessing

    proc = multiprocessing.get_context("spawn").Process(
        target=_recorder_main, args=(conn, spool), name="scene3d", daemon=True
    )
    proc.start()
    try:  # the recorder yields its core to the session (threads it starts inherit this)
        os.setpriority(os.PRIO_PROCESS, proc.pid, RECORDER_NICE)
    except (AttributeError, OSError):  # no such call here, or not allowed: it runs at the session's
        pass
    return proc


def _share_lock(fh) -> bool:
    """A shared lock on an open spool, held by its writer and its recorder while they run (a spool
    nobody holds is an orphan); False where locks are not had (not Linux/macOS)."""
    try:
        import fcntl

        fcntl.flock(fh, fcntl.LOCK_SH)
        return True
    except (ImportError, OSError):
        return False


def _sole_lock(fh) -> bool:
    """An exclusive lock on an open spool, if nobody else holds one (True where locks are not had)."""
    try:
        import fcntl
    except ImportError:
        return True
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:
        return False


def orphans(directory: str) -> list[str]:
    """The spools in ``directory`` that neither a session nor a recorder holds: those of a session
    killed with its recorder, or of a recorder stopped before it was done."""
    out = []
    for spool in sorted(glob.glob(os.path.join(glob.escape(directory), "*" + SPOOL))):
        try:
            with open(spool, "rb") as fh:  # the lock goes as it closes
                if _sole_lock(fh):
                    out.append(os.path.abspath(spool))
        except OSError:  # gone meanwhile
            continue
    return out


def finish_orphans(directory: str, timeout: float = 120.0) -> list[str]:
    """Make ``directory``'s orphaned spools into their recordings, waiting up to ``timeout`` s;
    the recordings made."""
    procs = [(_spawn_recorder(None, sp), sp) for sp in orphans(directory)]
    t_end = time.monotonic() + timeout
    for proc, _ in procs:
        proc.join(max(0.0, t_end - time.monotonic()))
    return [sp[: -len(SPOOL)] for _, sp in procs if not os.path.exists(sp)]


# what a spool's pickles may name: a spool is a file in a session directory, which may have come
# from elsewhere (`gazeteach replay DIR` makes a left one into its recording), and a pickle that
# names a callable runs it (or a module, imports it). So: numpy's arrays, plain values, gazeteach's
# data classes (dataclasses, named tuples, enums: their constructors only set fields and check
# them), and enums of modules already imported (py_trees' Status)
_SPOOL_NAMES = {
    ("numpy", "dtype"),
    ("numpy", "ndarray"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy._core.numeric", "_frombuffer"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "complex"),
    ("builtins", "slice"),
    ("builtins", "bytearray"),
    ("types", "SimpleNamespace"),
    ("collections", "OrderedDict"),
    ("collections", "deque"),
    ("pathlib", "PosixPath"),
    ("pathlib", "PurePosixPath"),
    ("pathlib", "WindowsPath"),
    ("pathlib", "PureWindowsPath"),
    ("datetime", "datetime"),
    ("datetime", "date"),
    ("datetime", "time"),
    ("datetime", "timedelta"),
    ("datetime", "timezone"),
}


class _SpoolUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        import dataclasses
        import enum

        if (module, name) in _SPOOL_NAMES:
            return super().find_class(module, name)
        ours = module == "gazeteach" or module.startswith("gazeteach.")
        if ours or module in sys.modules:
            obj = super().find_class(module, name)
            if isinstance(obj, type) and (
                issubclass(obj, enum.Enum)
                or (ours and (dataclasses.is_dataclass(obj) or (issubclass(obj, tuple) and hasattr(obj, "_fields"))))
            ):
                return obj
        raise pickle.UnpicklingError(
            f"the spool names {module}.{name}, which a session's spool never holds: not a gazeteach spool"
        )


class _SpoolReader:
    """The records of a spool as it grows: each whole one once, at most SPOOL_READ_BYTES read at a
    look (``more``: there may be more to read now); a record cut short (its writer killed as it
    wrote) is left, and said, at the end; one that does not unpickle, or names what a gazeteach
    spool never holds, is skipped (``skipped`` says why); a length no record has ends the reading
    (``error`` says why; the records before it are still had)."""

    def __init__(self, fh):
        self.fh, self.buf, self.more, self.error, self.skipped = fh, bytearray(), False, None, []

    def records(self) -> list:
        if self.error is not None:
            return []
        out, at = [], 0
        try:
            want = SPOOL_READ_BYTES
            if len(self.buf) >= _FRAME.size:  # a record begun: read it whole, however long
                (n,) = _FRAME.unpack_from(self.buf, 0)
                if n > SPOOL_RECORD_MAX:
                    raise ValueError(f"a record of {n} bytes (at most {SPOOL_RECORD_MAX}): not a gazeteach spool")
                want = max(want, _FRAME.size + n - len(self.buf))
            chunk = self.fh.read(want)  # a file read past its end reads what has been added since
            self.more = len(chunk) == want
            if chunk:
                self.buf += chunk
            while len(self.buf) - at >= _FRAME.size:
                (n,) = _FRAME.unpack_from(self.buf, at)
                if len(self.buf) - at - _FRAME.size < n:
                    break
                body = bytes(self.buf[at + _FRAME.size : at + _FRAME.size + n])  # no view kept on buf
                at += _FRAME.size + n
                try:
                    out.append(_SpoolUnpickler(io.BytesIO(body)).load())
                except Exception as e:  # that record alone is lost (its length is known): the rest still read
                    self.skipped.append(f"{type(e).__name__}: {e}")
        except Exception as e:
            self.error, self.more = f"{type(e).__name__}: {e}", False
        del self.buf[:at]
        return out


def _recorder_main(conn, spool: str):
    """The recorder process: it opens the file (and the live server) as the spool's first record
    says, then logs the spool's records as they come until the session says close, or is gone
    (killed: what it wrote is still logged), or, ``conn`` None, to the spool's end; then it closes
    the file and removes the spool. Ctrl-C in a terminal goes to the whole process group: the
    session handles it and closes the recorder, which ignores it so as not to die with the file
    half written."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        fh = open(spool, "rb")
        if conn is None and not _sole_lock(fh):  # another process is making it already
            return
        if conn is not None:
            _share_lock(fh)  # until the process ends
        reader = _SpoolReader(fh)
        first = reader.records()
        if not first and (reader.error is not None or reader.skipped):  # not ours: left as it is, said
            raise RuntimeError(f"{spool}: {reader.error or reader.skipped[0]}")
        if not first:  # the writer was killed before its first record was whole: nothing to make
            fh.close()
            os.unlink(spool)
            raise RuntimeError(f"{spool} holds no recording's start (its session was killed as it began): removed")
        spec = dict(first[0], path=spool[: -len(SPOOL)])  # beside the spool (its directory may have been moved)
        if conn is None:  # made afterwards: no live view
            spec.pop("serve", None)
        rec = _Recorder(spec)
    except Exception as e:
        _tell(conn, ("failed", f"{type(e).__name__}: {e}"))
        if conn is None:  # made afterwards: nobody to report to but the terminal
            print(f"3D view: {spool} not made into its recording: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        return
    _tell(conn, ("ready", None))
    pending = first[1:]
    closing = conn is None  # made afterwards: everything is on disk already
    refused = False  # a length no record has: the rest not read, said
    while True:
        if not closing:
            try:
                # behind: the next look at once; else the session's word, or the columns' next send
                wait = (
                    0.0
                    if reader.more
                    else min(DRAIN_S, max(0.0, COLUMNS_EVERY_S - (time.monotonic() - rec.columns_sent)))
                )
                msg = conn.recv() if conn.poll(wait) else None
                closing = msg is not None and msg[0] == "close"
            except (EOFError, OSError):
                closing = True  # the session is gone: close the file with what it wrote
        pending += reader.records()  # after the close: the session wrote all of it before saying so
        for why in reader.skipped:
            rec.error(f"{spool}: a record skipped ({why})")
        reader.skipped.clear()
        if reader.error is not None and not refused:
            rec.error(f"{spool}: {reader.error}: the rest of it is not read")
            refused = closing = True
        for _, items in pending:
            for item in items:
                try:
                    rec.log(*item)
                except Exception as e:  # a bad value costs its entity, never the session
                    rec.error(f"{type(e).__name__}: {e}")
        pending = []
        if closing and not reader.more:  # the spool read to its end
            if reader.buf and reader.error is None:
                rec.error(f"{spool} ends in a record cut short ({len(reader.buf)} bytes, its writer killed): not drawn")
            rec.send_columns()
            rec.rec.flush()
            rec.rec.disconnect()
            spooled = os.path.getsize(spool)
            os.unlink(spool)  # last: until the file is closed, the spool can make it again
            said = {
                "spool_bytes": spooled,
                "cpu_s": time.process_time(),
                "peak_rss_mb": peak_rss_mb(),  # its own (gazeteach.memory)
                "logged": rec.logged,
                "errors": rec.errors,
            }
            _tell(conn, ("closed", said))
            if conn is None and rec.errors:  # made afterwards: nobody to report to but the terminal
                print(
                    f"3D view: {spec['path']} made from its spool: {'; '.join(rec.errors)}", file=sys.stderr, flush=True
                )
            return
        if time.monotonic() - rec.columns_sent >= COLUMNS_EVERY_S:
            rec.send_columns()


def _tell(conn, msg):
    """To the session, if it is still there (killed, it reads nothing: the recorder goes on)."""
    if conn is None:
        return
    try:
        conn.send(msg)
    except OSError:
        pass


class _Recorder:
    """The recorder process's side: Rerun's stream, and what changed turned into entities."""

    def __init__(self, spec: dict):
        rr = _rerun()
        self.rr, self.spec = rr, spec
        self.saliency_methods = frozenset(spec.get("saliency_methods") or ())
        self.logged = 0
        self.errors: list[str] = []
        self.rec = rr.RecordingStream("gazeteach", recording_id=spec["recording_id"])
        sinks = [rr.FileSink(spec["path"])]
        if spec.get("serve"):
            host, gport, wport = spec["serve"]
            sink = rr.GrpcServerSink(bind_ip=host, port=gport)
            if sink.uri != _sink_uri(host, gport):
                self.error(f"Rerun's gRPC address {sink.uri} is not the one linked ({_sink_uri(host, gport)})")
            rr.serve_web_viewer(web_port=wport, open_browser=False, connect_to=sink.uri)
            sinks.append(sink)
        self.rec.set_sinks(*sinks, default_blueprint=_blueprint(rr))
        self.vals: dict = {}  # each watched key's latest value, as the session sent it
        self.columns_sent = time.monotonic()  # of the last send of the columns
        self._joint_rows: list = []  # (tick, sim s, q) not yet sent
        self._joint_sent: dict = {}  # joint name -> the value last sent
        self._true_headset = None
        self._path_pts: list = []
        self._wrist_rows: list = []  # (tick, stamp, T_base_cam, jpeg, projected box) not yet sent
        self._tick = 0  # the tick being logged
        self._epochs = 0
        self._saliency_shown = False  # a saliency map is up on the wrist view
        self._wrist_size = None  # (w, h) of the wrist camera, read with the first saliency map
        self.joints: list = []  # the URDF's moving joints
        self._pinholes: dict = {}  # camera entity -> the intrinsics last logged
        try:
            self._static()
        except Exception as e:  # no robot in the view; the rest is still logged
            self.error(f"static: {type(e).__name__}: {e}")

    def error(self, text):
        if len(self.errors) < 20:
            self.errors.append(text)

    def _static(self):
        rr, rec = self.rr, self.rec
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        urdf = self.spec.get("urdf")
        if urdf is not None:
            from rerun.urdf import UrdfTree

            old = os.environ.get("ROS_PACKAGE_PATH")
            os.environ["ROS_PACKAGE_PATH"] = os.path.dirname(urdf) + (os.pathsep + old if old else "")
            try:  # pybullet_data's URDFs name their meshes package://meshes/...
                tree = UrdfTree.from_file_path(urdf)
                # the collision meshes (the shapes Plan Arc checks) and the fixed joints: the Panda's
                # visual meshes would be 6.5 of a quick session's 7.2 MB (measured)
                rr.send_chunks(tree.stream().drop(content=f"+ /{tree.name}/visual_geometries/**"), recording=rec)
            finally:
                if old is None:
                    os.environ.pop("ROS_PACKAGE_PATH", None)
                else:
                    os.environ["ROS_PACKAGE_PATH"] = old
            self.joints = [j for j in tree.joints() if j.joint_type in ("revolute", "continuous", "prismatic")]
            # the URDF's links are named frames; its root is base_link, which /world is
            rec.log(
                "/world/robot_base",
                rr.Transform3D(parent_frame="tf#/world", child_frame=tree.root_link().name),
                static=True,
            )
        if self.spec.get("table") is not None:
            x0, x1, y0, y1, z = self.spec["table"]
            rec.log(
                "/world/table",
                rr.Boxes3D(
                    centers=[[(x0 + x1) / 2, (y0 + y1) / 2, z - 0.01]],
                    half_sizes=[[(x1 - x0) / 2, (y1 - y0) / 2, 0.01]],
                    colors=[[184, 153, 115, 90]],
                    fill_mode="solid",
                ),
                static=True,
            )

    def log(self, tick, t, q, head, changed):
        """One tick's changes (Scene3D._changes) as entities, at the tick's simulated time."""
        self.logged += 1
        if q is not None and self.joints:
            self._joint_rows.append((tick, t, q))  # sent in columns (_send_joints)
        if head is None and not changed:
            return
        self.vals.update(changed)
        self._tick = tick
        if head is not None or list(changed) != [TEACH_LAST_VIEW]:  # a wrist frame alone goes to the columns
            self.rec.set_time("tick", sequence=tick)
            self.rec.set_time("sim", duration=t)
        if head is not None:
            self._pose("/world/headset/true", head, axes=0.12)
            self._true_headset = head
            self._calibration_error(self.vals.get(TEACH_CALIBRATION))
        for key, value in changed.items():
            handler = _HANDLERS.get(key)
            if handler is not None:
                try:
                    handler(self, value, self.vals, t)
                except Exception as e:  # a bad value costs its entity, never the others
                    self.error(f"tick {tick}, {key}: {type(e).__name__}: {e}")

    def send_columns(self):
        """What is sent in columns (the joints, the wrist frames), every COLUMNS_EVERY_S and at the end."""
        self.columns_sent = time.monotonic()
        for what, send in (
            ("joints", self._send_joints),
            ("wrist frames", self._send_wrist),
        ):
            try:
                send()
            except Exception as e:
                self.error(f"{what}: {type(e).__name__}: {e}")

    def _send_joints(self):
        """The joints of every tick the arm moved since the last call, in one send to ``/tf`` (a
        row per joint and tick, named by its parent and child frames as ROS's /tf is). A Transform3D
        logged per joint per tick cost 16 ms of this thread's time a tick; a send per joint through
        Rerun's compute_transform_columns 7.7 ms a send (measured, bench/README)."""
        rows, self._joint_rows = self._joint_rows, []
        if not rows:
            return
        q = np.array([r[2] for r in rows])
        moved = [
            k for k, j in enumerate(self.joints[: q.shape[1]]) if not np.all(q[:, k] == self._joint_sent.get(j.name))
        ]
        if not moved:
            return  # only joints that held still (the fingers, mostly): their last transforms hold
        js = [self.joints[k] for k in moved]
        tr, quat = joint_transforms(js, q[:, moved])
        for k, j in zip(moved, js):
            self._joint_sent[j.name] = q[-1, k]
        rr, n = self.rr, len(rows)
        idx = [
            rr.TimeColumn("tick", sequence=np.tile([r[0] for r in rows], len(js))),
            rr.TimeColumn("sim", duration=_durations(np.tile([r[1] for r in rows], len(js)))),
        ]
        self.rec.send_columns(
            "/tf",
            indexes=idx,
            columns=rr.Transform3D.columns(
                translation=tr.reshape(-1, 3),
                quaternion=quat.reshape(-1, 4),
                parent_frame=np.repeat([j.parent_link for j in js], n),
                child_frame=np.repeat([j.child_link for j in js], n),
            ),
        )

    def _pose(self, path, T, axes=None):
        rr = self.rr
        T = np.asarray(T, float)
        self.rec.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if axes:
            self.rec.log(path, rr.TransformAxes3D(axis_length=axes))

    def _pinhole(self, path, K):
        """The camera's intrinsics, logged when they change (they hold by Rerun's latest-at)."""
        if self._pinholes.get(path) == K:
            return
        self._pinholes[path] = K
        self.rec.log(
            path,
            self.rr.Pinhole(
                focal_length=[K.fx, K.fy],
                principal_point=[K.cx, K.cy],
                resolution=[K.width, K.height],
                camera_xyz=self.rr.ViewCoordinates.RDF,
                image_plane_distance=IMAGE_PLANE_M,
            ),
        )

    def _camera(self, path, frame, depth=False):
        rr, rec = self.rr, self.rec
        self._pose(path, frame.T_base_cam)
        self._pinhole(path, frame.intrinsics)
        jpg = _jpeg(frame.rgb)
        if jpg is not None:
            rec.log(f"{path}/rgb", rr.EncodedImage(contents=jpg, media_type="image/jpeg"))
        if depth:
            mm = np.round(np.nan_to_num(frame.depth, nan=0.0, posinf=0.0) * 1000.0).clip(0, 65535).astype(np.uint16)
            rec.log(f"{path}/depth", rr.DepthImage(mm, meter=1000.0))  # 16-bit mm, as the session stores it

    def _send_wrist(self):
        """The wrist frames seen since the last call, in columns: their poses, images and projected
        boxes, each row at its frame's stamp and the tick it was seen at. Logged frame by frame, a
        frame's three ``log`` calls held the interpreter about 1 ms (measured, bench/README)."""
        rows, self._wrist_rows = self._wrist_rows, []
        if not rows:
            return
        rr, rec = self.rr, self.rec

        def index(sel):
            return [
                rr.TimeColumn("tick", sequence=[r[0] for r in sel]),
                rr.TimeColumn("sim", duration=_durations([r[1] for r in sel])),
            ]

        T = np.stack([r[2] for r in rows])
        rec.send_columns(
            WRIST, indexes=index(rows), columns=rr.Transform3D.columns(translation=T[:, :3, 3], mat3x3=T[:, :3, :3])
        )
        img = [r for r in rows if r[3] is not None]
        if img:
            rec.send_columns(
                f"{WRIST}/rgb",
                indexes=index(img),
                columns=rr.EncodedImage.columns(blob=[r[3] for r in img], media_type=["image/jpeg"] * len(img)),
            )
        boxed = [np.asarray(r[4], float) for r in rows if r[4] is not None]  # a frame without one: no box shown
        b = np.array(boxed).reshape(-1, 4)
        rec.send_columns(
            f"{WRIST}/roi",
            indexes=index(rows),
            columns=rr.Boxes2D.columns(
                centers=(b[:, :2] + b[:, 2:]) / 2,
                half_sizes=(b[:, 2:] - b[:, :2]) / 2,
                colors=[[0, 200, 255]] * len(b),
                labels=["projected"] * len(b),
            ).partition([int(r[4] is not None) for r in rows]),
        )

    def _calibration_error(self, cal):
        if cal is None or self._true_headset is None:
            return
        err = float(np.linalg.norm(np.asarray(cal.T_base_headset)[:3, 3] - self._true_headset[:3, 3]))
        self.rec.log("/calibration/error_mm", self.rr.Scalars(1000.0 * err))

    def _box(self, est, color, label):
        rr = self.rr
        return rr.Boxes3D(
            centers=[est.obb_center],
            half_sizes=[np.asarray(est.obb_extent) / 2],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=float(est.obb_yaw))],
            colors=[color],
            labels=[label],
        )


# ------------------------------------------------------------------ one handler per watched key
def _on_gaze_frame(s: _Recorder, f, vals, t):
    if f is not None:
        s._camera("/world/body_camera", f, depth=True)


def _on_gaze_live(s: _Recorder, live, vals, t):
    """``live``: the headset's pose and the tick's newest batches (_live_slim), or None."""
    rr = s.rr
    if not live:
        s.rec.log("/world/gaze/rays", rr.Clear(recursive=False))
        return
    from gazeteach.types import GazeBatch

    b = GazeBatch.concat(live["batches"])
    ok = b.valid & np.all(np.isfinite(b.direction), 1) & np.all(np.isfinite(b.origin), 1)
    o, d = b.origin[ok][-RAYS_SHOWN:], b.direction[ok][-RAYS_SHOWN:]
    T = np.asarray(live["T_base_headset"], float)
    o, d = o @ T[:3, :3].T + T[:3, 3], d @ T[:3, :3].T
    s.rec.log("/world/gaze/rays", rr.Arrows3D(origins=o, vectors=RAY_M * d, colors=[[255, 200, 0, 120]], radii=0.002))


def _on_gaze_points(s: _Recorder, pts, vals, t):
    rr = s.rr
    p = np.asarray(pts if pts is not None else np.zeros((0, 3)), float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), 1)]
    s.rec.log("/world/gaze/hits", rr.Points3D(p, colors=[[255, 140, 0]], radii=0.003))


def _on_fixations(s: _Recorder, fixes, vals, t):
    rr = s.rr
    p = [x.point for x in (fixes or ()) if getattr(x, "point", None) is not None]
    s.rec.log(
        "/world/gaze/fixations",
        rr.Points3D(np.asarray(p, float).reshape(-1, 3), colors=[[255, 0, 200]], radii=0.008),
    )


def _on_calibration(s: _Recorder, cal, vals, t):
    if cal is None:
        s.rec.log("/world/headset/calibrated", s.rr.Clear(recursive=True))
        return
    s._pose("/world/headset/calibrated", cal.T_base_headset, axes=0.08)
    s._calibration_error(cal)


def _on_estimate(s: _Recorder, est, vals, t):
    rr = s.rr
    if est is None:
        for p in ("/world/object/cloud", "/world/object/box"):
            s.rec.log(p, rr.Clear(recursive=False))
        return
    pts = np.asarray(est.points, float).reshape(-1, 3)
    s.rec.log("/world/object/cloud", rr.Points3D(pts, colors=[[30, 144, 255]], radii=0.002))
    s.rec.log("/world/object/box", s._box(est, [0, 200, 255], f"estimate ({est.source})"))


def _on_class_name(s: _Recorder, name, vals, t):
    est = vals.get(TEACH_ESTIMATE)
    if name and est is not None:
        s.rec.log("/world/object/box", s._box(est, [0, 220, 0], f"confirmed: {name}"))


def _on_rejected(s: _Recorder, rejected, vals, t):
    rr = s.rr
    rej = list(rejected or ())
    if not rej:
        s.rec.log("/world/object/rejected", rr.Clear(recursive=False))
        return
    s.rec.log(
        "/world/object/rejected",
        rr.Boxes3D(
            centers=[e.obb_center for e in rej],
            half_sizes=[np.asarray(e.obb_extent) / 2 for e in rej],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=float(e.obb_yaw)) for e in rej],
            colors=[[230, 40, 40]] * len(rej),
            labels=[f"rejected {k + 1}" for k in range(len(rej))],
        ),
    )


def _on_plan(s: _Recorder, plan, vals, t):
    rr = s.rr
    s._path_pts = []
    if plan is None:
        for p in ("/world/arc/kept", "/world/arc/unreachable", "/world/arc/wrist_path"):
            s.rec.log(p, rr.Clear(recursive=False))
        return
    from gazeteach.geometry import circle_camera_poses  # (gazeteach.arc's imports cost the recorder 0.2 s)

    kept = np.array([np.asarray(T)[:3, 3] for T in plan.camera_poses]).reshape(-1, 3)
    s.rec.log("/world/arc/kept", rr.Points3D(kept, colors=[[0, 200, 0]], radii=0.008))
    est = vals.get(TEACH_ESTIMATE)
    if est is not None:
        c = est.center
        _, ring = circle_camera_poses(
            c, plan.radius, plan.primary_elevation, len(plan.reachable), float(np.arctan2(-c[1], -c[0]))
        )
        out = np.array([T[:3, 3] for T, ok in zip(ring, plan.reachable) if not ok]).reshape(-1, 3)
        s.rec.log("/world/arc/unreachable", rr.Points3D(out, colors=[[230, 40, 40]], radii=0.008))


def _on_last_view(s: _Recorder, f, vals, t):
    """A wrist frame: its pinhole now (when it changes), its pose, image and projected box queued
    for the next columns (_Recorder._send_wrist), every COLUMNS_EVERY_S like the joints'."""
    if f is None:
        return
    if s._pinholes.get(WRIST) != f.intrinsics:  # _Recorder.log sets no time for a frame alone
        s.rec.set_time("tick", sequence=s._tick)
        s.rec.set_time("sim", duration=f.stamp)  # the frame at its own stamp: its label lands on it
        s._pinhole(WRIST, f.intrinsics)
        s.rec.set_time("sim", duration=t)  # the tick's time again, for the handlers after this one
    box = None
    est = vals.get(TEACH_ESTIMATE)
    if est is not None and len(est.points):
        from gazeteach.labels import projection_roi

        box, _ = projection_roi(est.points, f.T_base_cam, f.intrinsics, None, 20)
    T = np.asarray(f.T_base_cam, float)
    s._wrist_rows.append((s._tick, float(f.stamp), T, _jpeg(f.rgb), box))
    s._path_pts.append(T[:3, 3])
    # the wrist's path so far, at the frame's tick: the whole strip again each frame (here, in the
    # recorder, its cost is off the session's interpreter; sent with the wall-paced columns, the
    # ticks it was drawn at moved between two runs of one session)
    s.rec.set_time("tick", sequence=s._tick)
    s.rec.set_time("sim", duration=t)
    s.rec.log(
        "/world/arc/wrist_path", s.rr.LineStrips3D([np.array(s._path_pts)], colors=[[255, 255, 255]], radii=0.002)
    )


def _on_labels(s: _Recorder, labels, vals, t):
    """Label's boxes, each on the wrist frame it labels (at that frame's stamp, the tick Label made
    them), and the saliency map a frame's label was made from, in columns: one ``log`` per frame
    held the interpreter 0.45 ms a frame (measured)."""
    d = vals.get(TEACH_OBJECT_DIR)
    if labels is None or not d or not os.path.isdir(os.path.join(d, "roi")):
        return
    rr, rec = s.rr, s.rec
    rows = []  # (stamp, boxes, names, the saliency map's JPEG or None)
    for roi_path in sorted(glob.glob(os.path.join(d, "roi", "*.json"))):
        name = os.path.basename(roi_path)
        try:
            with open(roi_path) as fh:
                roi = json.load(fh)
            with open(os.path.join(d, "pose", name)) as fh:
                stamp = float(json.load(fh)["stamp"])
        except (OSError, ValueError, KeyError):
            continue  # a frame cut short: its label is not shown
        labs = [lab for lab in roi.get("labels", []) if lab.get("box") is not None]
        names = [f"{lab.get('class', '')} {lab.get('method', roi.get('method', ''))}".strip() for lab in labs]
        rows.append((stamp, [lab["box"] for lab in labs], names, _saliency(s, d, name, roi)))
    if not rows:
        return
    idx = [
        rr.TimeColumn("tick", sequence=[s._tick] * len(rows)),
        rr.TimeColumn("sim", duration=_durations([r[0] for r in rows])),
    ]
    b = np.array([box for r in rows for box in r[1]], float).reshape(-1, 4)
    rec.send_columns(
        f"{WRIST}/label",
        indexes=idx,
        columns=rr.Boxes2D.columns(
            centers=(b[:, :2] + b[:, 2:]) / 2,
            half_sizes=(b[:, 2:] - b[:, :2]) / 2,
            colors=[[0, 230, 0]] * len(b),
            labels=[nm for r in rows for nm in r[2]],
        ).partition([len(r[1]) for r in rows]),  # a frame without a label: an empty row, no box shown
    )
    maps = [r[3] for r in rows if r[3] is not None]
    if maps or s._saliency_shown:  # nothing to take down and nothing to show: no rows
        rec.send_columns(
            f"{WRIST}/saliency",
            indexes=idx,
            columns=rr.EncodedImage.columns(
                blob=maps,
                media_type=["image/jpeg"] * len(maps),
                opacity=[SALIENCY_OPACITY] * len(maps),
                draw_order=[-5.0] * len(maps),
            ).partition([int(r[3] is not None) for r in rows]),  # an empty row: the map taken down
        )
        s._saliency_shown = rows[-1][3] is not None


def _saliency(s: _Recorder, d: str, name: str, roi: dict) -> bytes | None:
    """The saliency map the frame's own label was made from (saliency/NNNN.png) as a JPEG heat map
    at the wrist camera's resolution; None for a frame whose label is not a saliency one."""
    import cv2

    own = [lab for lab in roi.get("labels", []) if lab.get("own")]
    png = os.path.join(d, "saliency", name[:-5] + ".png")
    m = None
    if own and own[0].get("method") in s.saliency_methods and os.path.exists(png):
        m = cv2.imread(png, cv2.IMREAD_GRAYSCALE)
    if m is None:
        return None
    if s._wrist_size is None:
        with open(os.path.join(d, "camera_info.json")) as fh:
            info = json.load(fh)
        s._wrist_size = (int(info["width"]), int(info["height"]))
    heat = cv2.applyColorMap(cv2.resize(m, s._wrist_size, interpolation=cv2.INTER_LINEAR), cv2.COLORMAP_JET)
    ok, jpg = cv2.imencode(".jpg", heat, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])  # BGR in, as cv2 wants
    return jpg.tobytes() if ok else None


def _on_progress(s: _Recorder, prog, vals, t):
    hist = prog["history"]  # the epochs the tick saw, not those added since (_SLIM)
    rr = s.rr
    if len(hist) < s._epochs:
        s._epochs = 0  # a new training: its curve starts again
    for h in hist[s._epochs :]:
        s.rec.log("/training/loss", rr.Scalars(float(h["loss"])))
        if h.get("val_AP50") is not None:
            s.rec.log("/training/val_AP50", rr.Scalars(float(h["val_AP50"])))
    s._epochs = len(hist)


def _on_detections(s: _Recorder, dets, vals, t):
    rr = s.rr
    dets = list(dets or [])
    s.rec.log(
        "/world/body_camera/detections",
        rr.Boxes2D(
            array=[d["box"] for d in dets],
            array_format=rr.Box2DFormat.XYXY,
            labels=[f"{d.get('label', d.get('class', ''))} {d['score']:.2f}" for d in dets],
            colors=[[255, 60, 60]] * len(dets),
        )
        if dets
        else rr.Clear(recursive=False),
    )


_HANDLERS = {
    TEACH_GAZE_FRAME: _on_gaze_frame,
    TEACH_GAZE_LIVE: _on_gaze_live,
    TEACH_GAZE_POINTS: _on_gaze_points,
    TEACH_FIXATIONS: _on_fixations,
    TEACH_CALIBRATION: _on_calibration,
    TEACH_ESTIMATE: _on_estimate,
    TEACH_CLASS_NAME: _on_class_name,
    TEACH_REJECTED: _on_rejected,
    TEACH_PLAN: _on_plan,
    TEACH_LAST_VIEW: _on_last_view,
    TEACH_LABELS: _on_labels,
    DETECTOR_PROGRESS: _on_progress,
    DETECT_DETECTIONS: _on_detections,
}


def read_entities(path: str) -> dict:
    """What a recording holds: entity path -> its rows' (sim s, tick), in time order; a static
    entity's at (None, None). A killed session's file reads up to what Rerun had written."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for c in RrdReader(path).stream().to_chunks():
        rb = c.to_record_batch()
        names = rb.schema.names
        # the simulated time as integer nanoseconds (a timedelta holds microseconds only)
        sims = rb.column("sim").cast("int64").to_pylist() if "sim" in names else [None] * rb.num_rows
        ticks = rb.column("tick").to_pylist() if "tick" in names else [None] * rb.num_rows
        rows = out.setdefault(c.entity_path, [])
        for s, k in zip(sims, ticks):
            rows.append((None if s is None else round(s / 1e9, 6), k))
    return {e: sorted(r, key=lambda x: (x[0] is not None, x[0] or 0, x[1] or 0)) for e, r in out.items()}


def replay(path: str, host: str = "127.0.0.1", grpc_port: int = 9876, web_port: int = 9090) -> dict:
    """Serve a session's recording in Rerun's web viewer (a killed session's up to its last event,
    made first from its spool where the recorder was killed with it):
    the address, and the recording stream that holds the server (keep it)."""
    rr = _rerun()
    finish_orphans(os.path.dirname(os.path.abspath(path)))  # killed with its session: made from its spool
    if not os.path.exists(path):
        raise FileNotFoundError(f"no 3D recording at {path}; sessions write one unless run with --no-3d")
    from rerun.chunk import RrdReader

    rec = rr.RecordingStream("gazeteach", recording_id=os.path.basename(os.path.dirname(os.path.abspath(path))))
    gport, wport, taken = _ports(host, grpc_port, web_port)
    sink = rr.GrpcServerSink(bind_ip=host, port=gport)
    rr.serve_web_viewer(web_port=wport, open_browser=False, connect_to=sink.uri)
    rec.set_sinks(sink, default_blueprint=_blueprint(rr))
    rr.send_chunks(RrdReader(path).stream(), recording=rec)
    return {"url": _view_url(host, gport, wport), "taken": taken, "recording": rec}
