"""The teaching in 3D, live and afterwards: a Rerun recording of every session (``scene.rrd`` next
to report.json) and, beside the dashboard, Rerun's web viewer on it while the session runs.

Why Rerun (measured here, 2026-12-22; see bench/README "the teaching in 3D"): its recordings keep a
timeline that a person scrubs, a test reads them back (``rerun.chunk.RrdReader``), a killed
session's file opens up to its last chunk, its web viewer renders in headless Chromium with the
software rasteriser, and it loads the robot's URDF itself (``rerun.urdf.UrdfTree``). viser
(three.js, 9 MB) has no readable recording format; Foxglove already opens the session's MCAP bag.
Its cost: rerun-sdk and pyarrow take 660 MB of the venv.

The tick loop's only cost is ``Scene3D.on_tick``: the simulated time, the arm's joints and a
reference to each watched blackboard value go on a queue. A thread of its own turns what changed
into Rerun entities, logged at the simulated time (timeline ``sim``) and tick (``tick``) they
were seen at; a wrist frame at its own stamp, so each label lands on the frame it labels:

    /panda/...                     the URDF (static) and its joints' transforms (/tf/<joint>)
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
import json
import os
import socket
import threading
import time

import numpy as np
from py_trees.blackboard import Blackboard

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

RECORDING = "scene.rrd"  # in the session directory, next to report.json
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
RAYS_SHOWN = 30  # the newest gaze rays drawn (a ray every 1/60 s: half a second of gaze)
RAY_M = 1.5  # m, how far a gaze ray is drawn from the headset
JPEG_QUALITY = 75  # the cameras' images (measured: a 320 x 240 wrist frame 3.4 kB; the body depth, raw 16-bit, 615 kB)
IMAGE_PLANE_M = 0.08  # m, the drawn frustum's depth
SALIENCY_METHODS = ("ga-gbvs", "dga-gbvs")  # the labels made from a saliency map (gazeteach/labels.py)
SALIENCY_OPACITY = 0.45  # the map over the wrist frame (drawn above the image, under the boxes): both seen
# s of wall time between two sends of the joints' columns: the live arm lags by at most this; sent
# every tick, 14 calls into Rerun a tick cost the session ~1 ms of wall a tick on 2 cores (measured)
JOINTS_EVERY_S = 0.5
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


def _serve(rr, host: str, grpc_port: int, web_port: int) -> dict:
    """A gRPC sink on ``host`` (the data; loopback by default) and Rerun's web viewer (its page's
    assets only: it binds every address, and holds no data) pointed at it."""
    gport, gtaken = free_port(host, grpc_port)
    wport, wtaken = free_port("0.0.0.0", web_port)
    sink = rr.GrpcServerSink(bind_ip=host, port=gport)
    rr.serve_web_viewer(web_port=wport, open_browser=False, connect_to=sink.uri)
    from urllib.parse import quote

    h = host if ":" not in host else f"[{host}]"
    return {
        "sink": sink,
        "url": f"http://{h}:{wport}/?url={quote(sink.uri, safe='')}",
        "taken": [p for p in (gtaken, wtaken) if p is not None],
    }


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


class Scene3D:
    """The 3D recording of one session (module docstring). ``start`` opens it, ``on_tick`` is the
    loop's hook, ``stop`` drains the queue and closes the file."""

    def __init__(self, loop, backend, path: str, live: bool = False, host="127.0.0.1", grpc_port=9876, web_port=9090):
        self.loop, self.backend, self.path = loop, backend, path
        self.live, self.host, self.grpc_port, self.web_port = live, host, grpc_port, web_port
        self.url = None  # the live view's address
        self.taken: list[int] = []  # ports asked for that were in use
        self.logged = 0  # queue items turned into entities
        self.errors: list[str] = []  # the first values that could not be logged (the session went on)
        self._q: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._stop = False
        self._thread = None
        self._seen: dict = {}  # key -> the version last logged
        self._last_q = None
        self._joint_rows: list = []  # (tick, sim s, q) not yet sent
        self._joints_sent = 0.0  # monotonic s of the last send
        self._true_headset = None
        self._path_pts: list = []
        self._path_at = None  # (sim s, tick) of the newest wrist frame whose path is not logged yet
        self._tick = 0  # the tick being logged
        self._epochs = 0
        self._wrist_size = None  # (w, h) of the wrist camera, read with the first saliency map
        self.truth = backend.capability("ground_truth")
        self.joints: list = []  # the URDF's moving joints (read by the logging thread first)
        self._pinholes: dict = {}  # camera entity -> the intrinsics last logged

    # ---------------------------------------------------------------- opening
    def start(self) -> Scene3D:
        rr = _rerun()
        self.rr = rr
        rec = rr.RecordingStream("gazeteach", recording_id=os.path.basename(os.path.dirname(self.path)) or None)
        sinks = [rr.FileSink(self.path)]
        if self.live:
            served = _serve(rr, self.host, self.grpc_port, self.web_port)
            sinks.append(served["sink"])
            self.url, self.taken = served["url"], served["taken"]
        rec.set_sinks(*sinks, default_blueprint=_blueprint(rr))
        self.rec = rec
        self._thread = threading.Thread(target=self._run, name="scene3d", daemon=True)
        self._thread.start()
        return self

    def _static(self):
        rr, rec = self.rr, self.rec
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        urdf = _urdf_of(self.backend)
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
        if self.truth is not None:
            wc = self.truth.world.cfg
            (x0, x1), (y0, y1), z = wc.table_x, wc.table_y, self.truth.world.table_top_z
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

    # ---------------------------------------------------------------- tick side
    def on_tick(self, loop):
        """The loop's hook: the time, the joints and references, queued (module docstring)."""
        st = Blackboard.storage
        vals = {k: st.get(k) for k in WATCHED}
        live = vals[TEACH_GAZE_LIVE]
        gaze_n = len(live["batches"]) if live else 0
        prog = vals[DETECTOR_PROGRESS]
        epochs = len(prog.get("history") or []) if prog else 0
        head = None
        if self.truth is not None:
            head = np.array(self.truth.person.T_base_headset, float)
        # deque.append is atomic: no lock, and no wake-up per tick (the thread looks every DRAIN_S)
        self._q.append(
            (loop.ticks, self.backend.clock.now(), self.backend.arm.joint_positions(), vals, gaze_n, epochs, head)
        )

    # ---------------------------------------------------------------- the logging thread
    def _run(self):
        try:  # the URDF read and sent here, not on the loop's thread
            self._static()
        except Exception as e:  # no robot in the view; the rest is still logged
            self._error(f"static: {type(e).__name__}: {e}")
        while True:
            with self._cv:
                if not self._stop:
                    self._cv.wait(DRAIN_S)
                if not self._q and self._stop:
                    self._send_joints()
                    return
            items = [self._q.popleft() for _ in range(len(self._q))]
            for it in items:
                try:
                    self._log_item(*it)
                except Exception as e:  # a bad value costs its entity, never the session
                    self._error(f"tick {it[0]}: {type(e).__name__}: {e}")
                self.logged += 1
            self._log_path()
            if self._stop or time.monotonic() - self._joints_sent >= JOINTS_EVERY_S:
                try:
                    self._send_joints()
                except Exception as e:
                    self._error(f"joints: {type(e).__name__}: {e}")

    def _log_path(self):
        """The wrist camera's path so far, at the tick of its newest frame: the whole strip is
        re-sent each time, so once per look at the queue (DRAIN_S) and not once per frame."""
        if self._path_at is None:
            return
        (t, tick), self._path_at = self._path_at, None
        if not self._path_pts:
            return
        try:
            self.rec.set_time("tick", sequence=tick)
            self.rec.set_time("sim", duration=t)
            strip = self.rr.LineStrips3D([np.array(self._path_pts)], colors=[[255, 255, 255]], radii=0.002)
            self.rec.log("/world/arc/wrist_path", strip)
        except Exception as e:
            self._error(f"wrist path: {type(e).__name__}: {e}")

    def _error(self, text):
        if len(self.errors) < 20:
            self.errors.append(text)

    def _send_joints(self):
        """The joints of every tick the arm moved since the last call, one column per joint: a
        Transform3D logged per joint per tick cost 16 ms of this thread's time a tick (measured)."""
        rows, self._joint_rows = self._joint_rows, []
        self._joints_sent = time.monotonic()
        if not rows:
            return
        rr = self.rr
        idx = [
            rr.TimeColumn("tick", sequence=[r[0] for r in rows]),
            rr.TimeColumn("sim", duration=[r[1] for r in rows]),
        ]
        q = np.array([r[2] for r in rows])
        for k, j in enumerate(self.joints[: q.shape[1]]):
            self.rec.send_columns(f"/tf/{j.name}", indexes=idx, columns=j.compute_transform_columns(q[:, k].tolist()))

    def _changed(self, key, value, version) -> bool:
        old = self._seen.get(key, (None, 0))  # a key still unset logs nothing
        if old[0] is value and old[1] == version:
            return False
        self._seen[key] = (value, version)  # the reference keeps the object, so an id is never reused
        return True

    def _log_item(self, tick, t, q, vals, gaze_n, epochs, head):
        if q is not None and self.joints and (self._last_q is None or not np.array_equal(q, self._last_q)):
            self._joint_rows.append((tick, t, np.array(q, float)))  # sent in columns (_send_joints)
            self._last_q = self._joint_rows[-1][2]
        # a value's version: the list lengths the tick saw (the gaze batches and the epochs grow in place)
        version = {TEACH_GAZE_LIVE: gaze_n, DETECTOR_PROGRESS: epochs}
        changed = [k for k in WATCHED if self._changed(k, vals[k], version.get(k, 0))]
        new_head = head is not None and (self._true_headset is None or not np.array_equal(head, self._true_headset))
        if not changed and not new_head:
            return  # most ticks: only the joints moved
        self._tick = tick
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("sim", duration=t)
        if new_head:
            self._pose("/world/headset/true", head, axes=0.12)
            self._true_headset = head
            self._calibration_error(vals[TEACH_CALIBRATION])
        for key in changed:
            handler = _HANDLERS.get(key)
            if handler is not None:
                handler(self, vals[key], vals, version.get(key, 0), t)

    # ---------------------------------------------------------------- entities
    def _pose(self, path, T, axes=None):
        rr = self.rr
        T = np.asarray(T, float)
        self.rec.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if axes:
            self.rec.log(path, rr.TransformAxes3D(axis_length=axes))

    def _camera(self, path, frame, depth=False):
        rr, rec = self.rr, self.rec
        K = frame.intrinsics
        self._pose(path, frame.T_base_cam)
        if self._pinholes.get(path) != K:  # a camera's intrinsics hold until they change (Rerun's latest-at)
            self._pinholes[path] = K
            rec.log(
                path,
                rr.Pinhole(
                    focal_length=[K.fx, K.fy],
                    principal_point=[K.cx, K.cy],
                    resolution=[K.width, K.height],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=IMAGE_PLANE_M,
                ),
            )
        import cv2  # its encoder lets go of the interpreter; Rerun's compress() goes through PIL

        bgr = np.ascontiguousarray(frame.rgb[:, :, ::-1])
        ok, jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if ok:
            rec.log(f"{path}/rgb", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
        if depth:
            mm = np.round(np.nan_to_num(frame.depth, nan=0.0, posinf=0.0) * 1000.0).clip(0, 65535).astype(np.uint16)
            rec.log(f"{path}/depth", rr.DepthImage(mm, meter=1000.0))  # 16-bit mm, as the session stores it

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

    def close(self, timeout: float = 60.0) -> dict:
        """Log what is queued, then close the file (its footer) and the live server; what the
        report says of the recording."""
        if self._thread is not None:
            with self._cv:
                self._stop = True
                self._cv.notify()
            self._thread.join(timeout)
            self._thread = None
            self.rec.flush()
            self.rec.disconnect()
        size = os.path.getsize(self.path) if os.path.exists(self.path) else 0
        return {"path": self.path, "bytes": size, "ticks_logged": self.logged, "errors": list(self.errors)}


# ------------------------------------------------------------------ one handler per watched key
def _on_gaze_frame(s: Scene3D, f, vals, n, t):
    if f is not None:
        s._camera("/world/body_camera", f, depth=True)


def _on_gaze_live(s: Scene3D, live, vals, n, t):
    rr = s.rr
    if not live or live.get("T_base_headset") is None or not n:
        s.rec.log("/world/gaze/rays", rr.Clear(recursive=False))
        return
    from gazeteach.types import GazeBatch

    b = GazeBatch.concat(list(live["batches"])[max(0, n - 4) : n])  # the tick's newest batches
    ok = b.valid & np.all(np.isfinite(b.direction), 1) & np.all(np.isfinite(b.origin), 1)
    o, d = b.origin[ok][-RAYS_SHOWN:], b.direction[ok][-RAYS_SHOWN:]
    T = np.asarray(live["T_base_headset"], float)
    o, d = o @ T[:3, :3].T + T[:3, 3], d @ T[:3, :3].T
    s.rec.log("/world/gaze/rays", rr.Arrows3D(origins=o, vectors=RAY_M * d, colors=[[255, 200, 0, 120]], radii=0.002))


def _on_gaze_points(s: Scene3D, pts, vals, n, t):
    rr = s.rr
    p = np.asarray(pts if pts is not None else np.zeros((0, 3)), float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), 1)]
    s.rec.log("/world/gaze/hits", rr.Points3D(p, colors=[[255, 140, 0]], radii=0.003))


def _on_fixations(s: Scene3D, fixes, vals, n, t):
    rr = s.rr
    p = [x.point for x in (fixes or ()) if getattr(x, "point", None) is not None]
    s.rec.log(
        "/world/gaze/fixations",
        rr.Points3D(np.asarray(p, float).reshape(-1, 3), colors=[[255, 0, 200]], radii=0.008),
    )


def _on_calibration(s: Scene3D, cal, vals, n, t):
    if cal is None:
        s.rec.log("/world/headset/calibrated", s.rr.Clear(recursive=True))
        return
    s._pose("/world/headset/calibrated", cal.T_base_headset, axes=0.08)
    s._calibration_error(cal)


def _on_estimate(s: Scene3D, est, vals, n, t):
    rr = s.rr
    if est is None:
        for p in ("/world/object/cloud", "/world/object/box"):
            s.rec.log(p, rr.Clear(recursive=False))
        return
    pts = np.asarray(est.points, float).reshape(-1, 3)
    s.rec.log("/world/object/cloud", rr.Points3D(pts, colors=[[30, 144, 255]], radii=0.002))
    s.rec.log("/world/object/box", s._box(est, [0, 200, 255], f"estimate ({est.source})"))


def _on_class_name(s: Scene3D, name, vals, n, t):
    est = vals[TEACH_ESTIMATE]
    if name and est is not None:
        s.rec.log("/world/object/box", s._box(est, [0, 220, 0], f"confirmed: {name}"))


def _on_rejected(s: Scene3D, rejected, vals, n, t):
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


def _on_plan(s: Scene3D, plan, vals, n, t):
    rr = s.rr
    s._path_pts = []
    if plan is None:
        for p in ("/world/arc/kept", "/world/arc/unreachable", "/world/arc/wrist_path"):
            s.rec.log(p, rr.Clear(recursive=False))
        return
    from gazeteach.arc import circle_camera_poses

    kept = np.array([np.asarray(T)[:3, 3] for T in plan.camera_poses]).reshape(-1, 3)
    s.rec.log("/world/arc/kept", rr.Points3D(kept, colors=[[0, 200, 0]], radii=0.008))
    est = vals[TEACH_ESTIMATE]
    if est is not None:
        c = est.center
        _, ring = circle_camera_poses(
            c, plan.radius, plan.primary_elevation, len(plan.reachable), float(np.arctan2(-c[1], -c[0]))
        )
        out = np.array([T[:3, 3] for T, ok in zip(ring, plan.reachable) if not ok]).reshape(-1, 3)
        s.rec.log("/world/arc/unreachable", rr.Points3D(out, colors=[[230, 40, 40]], radii=0.008))


def _on_last_view(s: Scene3D, f, vals, n, t):
    if f is None:
        return
    rr, rec = s.rr, s.rec
    rec.set_time("sim", duration=f.stamp)  # the frame at its own stamp: its label lands on it
    s._camera("/world/wrist_camera", f)
    est = vals[TEACH_ESTIMATE]
    if est is not None and len(est.points):
        from gazeteach.labels import projection_roi

        box, _ = projection_roi(est.points, f.T_base_cam, f.intrinsics, None, 20)
        if box is not None:
            rec.log(
                "/world/wrist_camera/roi",
                rr.Boxes2D(array=[box], array_format=rr.Box2DFormat.XYXY, colors=[[0, 200, 255]], labels=["projected"]),
            )
    s._path_pts.append(np.asarray(f.T_base_cam)[:3, 3])
    s._path_at = (t, s._tick)  # the path is logged once per look at the queue (_log_path), not per frame
    rec.set_time("sim", duration=t)


def _on_labels(s: Scene3D, labels, vals, n, t):
    """Label's boxes, each logged on the wrist frame it labels (at that frame's stamp)."""
    d = vals[TEACH_OBJECT_DIR]
    if labels is None or not d or not os.path.isdir(os.path.join(d, "roi")):
        return
    rr, rec = s.rr, s.rec
    for roi_path in sorted(glob.glob(os.path.join(d, "roi", "*.json"))):
        name = os.path.basename(roi_path)
        try:
            with open(roi_path) as fh:
                roi = json.load(fh)
            with open(os.path.join(d, "pose", name)) as fh:
                stamp = float(json.load(fh)["stamp"])
        except (OSError, ValueError, KeyError):
            continue  # a frame cut short: its label is not shown
        boxes = [lab["box"] for lab in roi.get("labels", []) if lab.get("box") is not None]
        names = [f"{lab.get('class', '')} {lab.get('method', roi.get('method', ''))}".strip() for lab in roi["labels"]]
        rec.set_time("sim", duration=stamp)
        _saliency(s, d, name, roi)
        rec.log(
            "/world/wrist_camera/label",
            rr.Boxes2D(array=boxes, array_format=rr.Box2DFormat.XYXY, colors=[[0, 230, 0]], labels=names[: len(boxes)])
            if boxes
            else rr.Clear(recursive=False),
        )
    rec.set_time("sim", duration=t)


def _saliency(s: Scene3D, d: str, name: str, roi: dict):
    """The saliency map the frame's own label was made from (saliency/NNNN.png), over the wrist
    frame at the camera's resolution; cleared on a frame whose label is not a saliency one."""
    import cv2

    rr, rec = s.rr, s.rec
    own = [lab for lab in roi.get("labels", []) if lab.get("own")]
    png = os.path.join(d, "saliency", name[:-5] + ".png")
    m = None
    if own and own[0].get("method") in SALIENCY_METHODS and os.path.exists(png):
        m = cv2.imread(png, cv2.IMREAD_GRAYSCALE)
    if m is None:
        rec.log("/world/wrist_camera/saliency", rr.Clear(recursive=False))
        return
    if s._wrist_size is None:
        with open(os.path.join(d, "camera_info.json")) as fh:
            info = json.load(fh)
        s._wrist_size = (int(info["width"]), int(info["height"]))
    heat = cv2.applyColorMap(cv2.resize(m, s._wrist_size, interpolation=cv2.INTER_LINEAR), cv2.COLORMAP_JET)
    ok, jpg = cv2.imencode(".jpg", heat, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])  # BGR in, as cv2 wants
    if ok:
        rec.log(
            "/world/wrist_camera/saliency",
            rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg", opacity=SALIENCY_OPACITY, draw_order=-5.0),
        )


def _on_progress(s: Scene3D, prog, vals, n, t):
    hist = list((prog or {}).get("history") or [])[:n]  # the epochs the tick saw, not those added since
    rr = s.rr
    if len(hist) < s._epochs:
        s._epochs = 0  # a new training: its curve starts again
    for h in hist[s._epochs :]:
        s.rec.log("/training/loss", rr.Scalars(float(h["loss"])))
        if h.get("val_AP50") is not None:
            s.rec.log("/training/val_AP50", rr.Scalars(float(h["val_AP50"])))
    s._epochs = len(hist)


def _on_detections(s: Scene3D, dets, vals, n, t):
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
        sims = rb.column("sim").to_pylist() if "sim" in names else [None] * rb.num_rows
        ticks = rb.column("tick").to_pylist() if "tick" in names else [None] * rb.num_rows
        rows = out.setdefault(c.entity_path, [])
        for s, k in zip(sims, ticks):
            rows.append((None if s is None else round(s.total_seconds(), 6), k))
    return {e: sorted(r, key=lambda x: (x[0] is not None, x[0] or 0, x[1] or 0)) for e, r in out.items()}


def replay(path: str, host: str = "127.0.0.1", grpc_port: int = 9876, web_port: int = 9090) -> dict:
    """Serve a session's recording in Rerun's web viewer (a killed session's up to its last chunk):
    the address, and the recording stream that holds the server (keep it)."""
    rr = _rerun()
    if not os.path.exists(path):
        raise FileNotFoundError(f"no 3D recording at {path}; sessions write one unless run with --no-3d")
    from rerun.chunk import RrdReader

    rec = rr.RecordingStream("gazeteach", recording_id=os.path.basename(os.path.dirname(os.path.abspath(path))))
    served = _serve(rr, host, grpc_port, web_port)
    rec.set_sinks(served["sink"], default_blueprint=_blueprint(rr))
    rr.send_chunks(RrdReader(path).stream(), recording=rec)
    return {"url": served["url"], "taken": served["taken"], "recording": rec}
