"""The simulated person: a head across the table, an eye tracker, and answers to the robot.

Gaze model (issue 2): fixations of 150-600 ms on visible surface points of the intended object,
saccades between them, a systematic angular offset (default 1.5 deg), per-sample jitter (default
0.3 deg) and blinks (invalid samples). Samples are gaze rays in the ``headset`` frame (x forward,
y left, z up), as an AR headset's eye tracker reports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gazeteach.geometry import aabb_iou, axis_angle, backproject, look_at, make_pose, transform_points
from gazeteach.types import GazeBatch

from .world import CameraSpec, SimWorld


@dataclass
class PersonConfig:
    head_position: tuple = (1.35, 0.0, 0.8)  # m, base_link: standing across the table
    gaze_rate_hz: float = 50.0  # issue 2: 30-60 Hz (HoloLens 2: 59 Hz [seed L2861])
    fixation_s: tuple = (0.15, 0.6)  # issue 2: fixations of 150-600 ms
    saccade_s: tuple = (0.03, 0.06)  # typical saccade durations (our choice)
    offset_deg: float = 1.5  # issue 2: systematic eye-tracker offset
    jitter_deg: float = 0.3  # issue 2: per-sample noise (std)
    blink_rate_hz: float = 0.25  # ~15 blinks/min (our choice)
    blink_s: tuple = (0.1, 0.3)
    off_target_prob: float = 0.1  # a glance elsewhere between fixations
    calibration_delay_s: float = 2.0  # HRI'22 took 15-40 s by hand; shortened for the sim
    calibration_error_m: float = 0.003  # HRI'22 median translation error 2-4.5 mm [seed L2963]
    calibration_error_deg: float = 1.0  # HRI'22 medians 1.6-1.9 deg were camera->robot; ours: headset
    calibration_rate_hz: float = 10.0  # republished like the original's TF publishers (10 Hz)
    confirm_iou: float = 0.5  # issue 2: confirm when 3D IoU with the truth >= 0.5
    reaction_s: float = 1.0  # time to confirm / reject a shown box
    typing_s: float = 2.0  # time to type a class name
    # the person's eye view, rendered to find the visible surface of the object looked at (1 Hz);
    # 160x120 is ~4 mm per pixel at 1 m, plenty to pick fixation targets from, and 4x cheaper than 320x240
    view: CameraSpec = field(default_factory=lambda: CameraSpec(160, 120, 60.0, 0.05, 3.0))
    # the headset's scene (world) camera, at the eye, pitched down at the table (IROS'20 mapped gaze
    # from it by markers). 800x600 at 55 deg decodes all 8 table markers (measured); our choice.
    scene_camera: CameraSpec = field(default_factory=lambda: CameraSpec(800, 600, 55.0, 0.05, 4.0))
    scene_camera_pitch_deg: float = 45.0  # head bent down at the table (our choice)


@dataclass
class TeachItem:
    object: str  # scene object name
    names: list  # what the person types, in order, when asked for a class name
    rejects: int = 0  # reject this many correct boxes first (a mis-click: the box is then excluded)
    silent: bool = False  # never answers
    glances: dict = field(default_factory=dict)  # other object -> share of fixations on it (eyes that wander)
    move_to: tuple | None = None  # where the person puts the object when asked to move it closer (None: never)


class SimPerson:
    def __init__(self, world: SimWorld, cfg: PersonConfig, teach: list[TeachItem], seed: int = 0):
        self.world, self.cfg, self.teach = world, cfg, teach
        self.rng = np.random.default_rng(seed)
        head = np.asarray(cfg.head_position, float)
        R = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])  # facing the robot (-x)
        self.T_base_headset = make_pose(R, head)
        # systematic offset: a fixed direction in the (yaw, pitch) plane
        a = self.rng.uniform(0, 2 * np.pi)
        self._offset = np.radians(cfg.offset_deg) * np.array([np.cos(a), np.sin(a)])
        axis = self.rng.normal(size=3)
        terr = self.rng.normal(size=3)
        self.T_calibration_error = make_pose(
            axis_angle(axis, np.radians(cfg.calibration_error_deg)),
            cfg.calibration_error_m * terr / np.linalg.norm(terr),
        )
        # scene camera in the headset frame (x fwd, y left, z up): optical z along the pitched-down
        # forward direction, image x to the right (-y), image y down
        a = np.radians(cfg.scene_camera_pitch_deg)
        zc = np.array([np.cos(a), 0.0, -np.sin(a)])
        xc = np.array([0.0, -1.0, 0.0])
        self.T_headset_scene = make_pose(np.stack([xc, np.cross(zc, xc), zc], 1), [0.0, 0.0, 0.0])
        self.index = -1
        self.messages: list[tuple[float, str, str]] = []  # (time, level, text) the robot told us
        self.progress: list[tuple[float, str, float]] = []
        self.shown: list[dict] = []
        self._answer = None
        self._move_due = None
        self._names_left: list = []
        self._name_due = None
        self._rejects_left = 0
        self._t_next_sample = 0.0
        self._fix_target = None
        self._fix_end = -1.0
        self._saccade = None
        self._blink_until = -1.0
        self._visible_cache: dict = {}

    # ------------------------------------------------------------ dialogue
    @property
    def item(self) -> TeachItem | None:
        return self.teach[self.index] if 0 <= self.index < len(self.teach) else None

    def begin_object(self, index: int):
        self.index = index
        it = self.item
        self._rejects_left = it.rejects if it else 0
        self._names_left = list(it.names) if it else []
        self._answer = None
        self._move_due = None
        self._fix_end = -1.0

    def more_objects(self) -> bool:
        return self.index + 1 < len(self.teach)

    def show_box(self, est, now: float):
        it = self.item
        if getattr(est, "source", "cloud") == "proposals":
            # a 2D proposal is judged as the person sees it drawn on the robot's camera image
            iou = self._box2d_iou(it.object, est.box2d) if it else 0.0
        else:
            truth = self.world.object_aabb(it.object) if it else None
            iou = aabb_iou(est.aabb_min, est.aabb_max, *truth) if truth is not None else 0.0
        ok = iou >= self.cfg.confirm_iou
        if ok and self._rejects_left > 0:
            self._rejects_left -= 1
            ok = False
        self.shown.append(
            {
                "t": now,
                "iou2d" if getattr(est, "source", "cloud") == "proposals" else "iou3d": iou,
                "answer": ok,
                "aabb": [np.asarray(est.aabb_min).tolist(), np.asarray(est.aabb_max).tolist()],
                "box2d": None if est.box2d is None else list(est.box2d),
            }
        )
        self._answer = None if (it is None or it.silent) else (now + self.cfg.reaction_s, ok)

    def _box2d_iou(self, name: str, box) -> float:
        from gazeteach.geometry import box_iou, mask_box

        spec = self.world.cfg.body_camera
        _, _, seg = self.world.render(self.world.T_base_body, spec)
        return box_iou(tuple(box) if box is not None else None, mask_box(seg == self.world.objects[name].uid))

    def confirmation(self, now: float):
        if self._answer and now >= self._answer[0]:
            ok = self._answer[1]
            self._answer = None
            return ok
        return None

    def request_class_name(self, now: float):
        it = self.item
        self._name_due = None if (it is None or it.silent) else now + self.cfg.typing_s

    def class_name(self, now: float):
        if self._name_due is None or now < self._name_due:
            return None
        self._name_due = None
        if not self._names_left:
            return None
        return self._names_left.pop(0) if len(self._names_left) > 1 else self._names_left[0]

    def request_move(self, now: float):
        """Asked to move the object closer: a scenario item with ``move_to`` puts it there after the
        reaction time and says done; without one the person does nothing."""
        it = self.item
        self._move_due = None if (it is None or it.silent or it.move_to is None) else now + 2 * self.cfg.reaction_s

    def moved(self, now: float):
        if self._move_due is None or now < self._move_due:
            return None
        self._move_due = None
        self.world.move_object(self.item.object, self.item.move_to)
        self._visible_cache.clear()
        return True

    # ------------------------------------------------------------ gaze
    def _visible_points(self, now: float, name: str | None = None) -> np.ndarray | None:
        """Surface points of an object (default: the intended one) visible from the head (rendered,
        refreshed 1 Hz)."""
        it = self.item
        if name is None:
            name = it.object if it else None
        t_cached, pts = self._visible_cache.get(name, (-1e9, None))
        if now - t_cached < 1.0:
            return pts
        if name is None:
            pts = None
        else:
            center = np.mean(self.world.object_aabb(name), axis=0)
            T_base_eye = look_at(self.T_base_headset[:3, 3], center)
            rgb, depth, seg = self.world.render(T_base_eye, self.cfg.view)
            mask = seg == self.world.objects[name].uid
            if mask.sum() < 5:
                pts = None
            else:
                p_cam, _ = backproject(depth, self.cfg.view.intrinsics, mask)
                pts = transform_points(T_base_eye, p_cam)
        self._visible_cache[name] = (now, pts)
        return pts

    def _new_target(self, now: float):
        it = self.item
        if it is not None and it.glances:
            u, acc = self.rng.uniform(), 0.0
            for other, share in it.glances.items():
                acc += share
                if u < acc:
                    pts = self._visible_points(now, other)
                    if pts is not None:
                        return pts[self.rng.integers(len(pts))]
                    break
        pts = self._visible_points(now)
        if pts is None or self.rng.uniform() < self.cfg.off_target_prob:
            x0, x1 = self.world.cfg.table_x
            y0, y1 = self.world.cfg.table_y
            return np.array([self.rng.uniform(x0, x1), self.rng.uniform(y0, y1), 0.0])
        return pts[self.rng.integers(len(pts))]

    def gaze(self, t0: float, t1: float) -> GazeBatch:
        """Samples with stamps in [t0, t1)."""
        cfg = self.cfg
        dt = 1.0 / cfg.gaze_rate_hz
        if self._t_next_sample < t0:
            self._t_next_sample = t0
        ts, dirs, valid = [], [], []
        eye = self.T_base_headset[:3, 3]
        while self._t_next_sample < t1:
            t = self._t_next_sample
            self._t_next_sample += dt
            if t >= self._fix_end:
                start = self._fix_target
                self._fix_target = self._new_target(t)
                sacc = self.rng.uniform(*cfg.saccade_s) if start is not None else 0.0
                self._saccade = (start, t, t + sacc)
                self._fix_end = t + sacc + self.rng.uniform(*cfg.fixation_s)
            start, ts0, ts1 = self._saccade
            if start is not None and t < ts1:
                a = (t - ts0) / max(ts1 - ts0, 1e-6)
                target = (1 - a) * start + a * self._fix_target
            else:
                target = self._fix_target
            if t >= self._blink_until and self.rng.uniform() < cfg.blink_rate_hz * dt:
                self._blink_until = t + self.rng.uniform(*cfg.blink_s)
            d_base = target - eye
            d_h = self.T_base_headset[:3, :3].T @ (d_base / np.linalg.norm(d_base))
            yaw, pitch = np.arctan2(d_h[1], d_h[0]), np.arcsin(np.clip(d_h[2], -1, 1))
            yaw += self._offset[0] + self.rng.normal(0, np.radians(cfg.jitter_deg))
            pitch += self._offset[1] + self.rng.normal(0, np.radians(cfg.jitter_deg))
            ok = t >= self._blink_until
            d = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
            ts.append(t)
            dirs.append(d if ok else np.full(3, np.nan))
            valid.append(ok)
        n = len(ts)
        if n == 0:
            return GazeBatch.empty()
        return GazeBatch(np.array(ts), np.zeros((n, 3)), np.array(dirs), np.array(valid, bool))

    def scene_view(self):
        """The headset scene camera's image now: (rgb, depth, seg, intrinsics, T_headset_cam, T_base_cam).
        Depth and seg are for benchmarks' ground truth only."""
        spec = self.cfg.scene_camera
        T = self.T_base_headset @ self.T_headset_scene
        rgb, depth, seg = self.world.render(T, spec)
        return rgb, depth, seg, spec.intrinsics, self.T_headset_scene.copy(), T

    def calibration(self, now: float):
        """(T_base_headset estimate, stamp) once the calibration is done, else None."""
        if now < self.cfg.calibration_delay_s:
            return None
        stamp = np.floor(now * self.cfg.calibration_rate_hz) / self.cfg.calibration_rate_hz
        return self.T_base_headset @ self.T_calibration_error, float(stamp)
