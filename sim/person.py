"""The simulated person: a head across the table, an eye tracker, and answers to the robot.

Gaze model (issue 2): fixations of 150-600 ms on visible surface points of the intended object,
saccades between them, a systematic angular offset (default 1.5 deg), per-sample jitter (default
0.3 deg) and blinks (invalid samples). Samples are gaze rays in the ``headset`` frame (x forward,
y left, z up): the headset's own world frame, fixed where the head stood at the start, as a
HoloLens reports gaze in its spatial coordinate system [seed L2775]. The calibration maps that
frame to base_link.

The defaults are the ideal person every benchmark target was first met with: a head that never
moves, no latency, exactly these errors, fixation targets drawn uniformly over the silhouette.
``PersonConfig.imperfect()`` (scenario ``person: {preset: imperfect}``) is a person as imperfect
as a real one (issue 23): head sway and turns toward the object, 30 Hz samples with latency and
interval jitter, per-person draws of the errors, and fixation targets biased to the object's centre
and its edges. Each person's draws are in ``SimPerson.draws`` (the session report keeps them).
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from gazeteach.config import section, setting, setting_factory
from gazeteach.geometry import aabb_iou, axis_angle, backproject, box_corners, look_at, make_pose, transform_points
from gazeteach.types import GazeBatch

from .world import CameraSpec, SimWorld

SPATIAL_MESH_SUPERSAMPLE = 4  # renders per mesh cell and axis, averaged (_spatial_mesh)


@section
class PersonConfig:
    """The simulated person: the gaze, the headset, the answers. One validated section, as the
    session's settings are (gazeteach/config/base.py): strict types, the ranges below, and
    ``validate()`` for the pairs (a range of durations, of draws)."""

    head_position: tuple[float, ...] = setting(
        (1.35, 0.0, 0.8),
        doc="m, base_link: standing across the table",
    )
    gaze_rate_hz: float = setting(
        50.0,
        gt=0,
        doc="issue 2: 30-60 Hz (HoloLens 2: 59 Hz [seed L2861])",
    )
    fixation_s: tuple[float, ...] = setting(
        (0.15, 0.6),
        doc="issue 2: fixations of 150-600 ms",
    )
    saccade_s: tuple[float, ...] = setting(
        (0.03, 0.06),
        doc="typical saccade durations (our choice)",
    )
    offset_deg: float = setting(
        1.5,
        ge=0,
        le=90,
        doc="issue 2: systematic eye-tracker offset",
    )
    jitter_deg: float = setting(
        0.3,
        ge=0,
        le=90,
        doc="issue 2: per-sample noise (std)",
    )
    blink_rate_hz: float = setting(
        0.25,
        ge=0,
        doc="~15 blinks/min (our choice)",
    )
    blink_s: tuple[float, ...] = setting(
        (0.1, 0.3),
        doc="s; how long a blink lasts, drawn from this range (our choice)",
    )
    off_target_prob: float = setting(
        0.1,
        ge=0,
        le=1,
        doc="a glance elsewhere between fixations",
    )
    calibration_delay_s: float = setting(
        2.0,
        ge=0,
        doc="HRI'22 took 15-40 s by hand; shortened for the sim",
    )
    calibration_error_m: float = setting(
        0.003,
        ge=0,
        doc="HRI'22 median translation error 2-4.5 mm [seed L2963]",
    )
    calibration_error_deg: float = setting(
        1.0,
        ge=0,
        le=180,
        doc="HRI'22 medians 1.6-1.9 deg were camera->robot; ours: headset",
    )
    calibration_rate_hz: float = setting(
        10.0,
        gt=0,
        doc="republished like the original's TF publishers (10 Hz)",
    )
    confirm_iou: float = setting(
        0.5,
        ge=0,
        le=1,
        doc="issue 2: confirm when 3D IoU with the truth >= 0.5",
    )
    judge_box: Literal["truth", "ar", "ar_view"] = setting(
        "truth",
        doc=(
            'what that IoU is of: "truth", the box in base_link against the object (the ideal person); '
            '"ar", the box as the headset draws it (placed through the calibration\'s estimate of '
            "base_link, as the seed's AR interface does [seed L2790-2800]) against the object where it "
            'stands, in 3D; "ar_view", that drawn box against the object\'s own box as the person sees '
            "both from the eye: the 2D IoU of their outlines in the eye's view (the imperfect person). "
            "A person judges a hologram by eye: a shift along the line of sight barely shows, one "
            "across it does (our model; the seed states no criterion [seed L3229])"
        ),
    )
    reaction_s: float = setting(
        1.0,
        ge=0,
        doc="time to confirm / reject a shown box",
    )
    typing_s: float = setting(
        2.0,
        ge=0,
        doc="time to type a class name",
    )
    view: CameraSpec = setting_factory(
        lambda: CameraSpec(160, 120, 60.0, 0.05, 3.0),
        doc=(
            "the person's eye view, rendered to find the visible surface of the object looked at (1 "
            "Hz); 160x120 is ~4 mm per pixel at 1 m, plenty to pick fixation targets from, and 4x "
            "cheaper than 320x240"
        ),
    )
    scene_camera: CameraSpec = setting_factory(
        lambda: CameraSpec(800, 600, 55.0, 0.05, 4.0),
        doc=(
            "the headset's scene (world) camera, at the eye, pitched down at the table (IROS'20 mapped "
            "gaze from it by markers). 800x600 at 55 deg decodes all 8 table markers (measured); our "
            "choice."
        ),
    )
    scene_camera_pitch_deg: float = setting(
        45.0,
        ge=-90,
        le=90,
        doc="head bent down at the table (our choice)",
    )
    spatial_mesh_tris_per_m3: float = setting(
        1000.0,
        ge=0,
        doc=(
            "the headset's own scene hits (GazeBatch.hit): each ray cast against its spatial mesh, a "
            "coarse surface mesh the HoloLens builds of the room. Its density: 1000 triangles per cubic "
            "metre, the default of Microsoft's holographic spatial mapping sample "
            "(m_maxTrianglesPerCubicMeter); a surface crossing a cubic metre then has square cells of "
            "sqrt(2 / 1000) = 4.5 cm. Refreshed every 3.5 s when the scene changed (HoloToolkit's "
            "SpatialMappingObserver.TimeBetweenUpdates). 0: no hits."
        ),
    )
    spatial_mesh_update_s: float = setting(
        3.5,
        gt=0,
        doc="s between the spatial mesh's refreshes when the scene changed (above)",
    )
    spatial_mesh_fov_deg: float = setting(
        90.0,
        gt=0,
        le=180,
        doc="the view the mesh is built from, from the head's rest pose (our choice)",
    )
    # ---- the imperfect person (all off by default; PersonConfig.imperfect() turns them on)
    head_sway_m: float = setting(
        0.0,
        ge=0,
        doc='std of the head\'s position about its rest (imperfect: 1 cm, our choice: "a few cm")',
    )
    head_sway_deg: float = setting(
        0.0,
        ge=0,
        doc="std of its yaw / pitch about the rest (imperfect: 1 deg, our choice)",
    )
    head_sway_period_s: tuple[float, ...] = setting(
        (3.0, 8.0),
        doc="sway periods drawn from this range (slow postural sway, our choice)",
    )
    head_turn_fraction: float = setting(
        0.0,
        ge=0,
        le=1,
        doc="share of the gaze direction to the object the head turns (imperfect: 0.3)",
    )
    head_turn_tau_s: float = setting(
        0.4,
        ge=0,
        doc="time constant of that turn (our choice)",
    )
    latency_s: float = setting(
        0.0,
        ge=0,
        doc="stamp -> delivery of a gaze sample (imperfect: 0.1 s, our choice: tracker + Wi-Fi)",
    )
    gaze_interval_jitter: float = setting(
        0.0,
        ge=0,
        doc="std of a sample interval, share of the period (imperfect: 0.2)",
    )
    per_person: bool = setting(
        False,
        doc="draw offset, jitter, calibration error and stray share from the ranges below",
    )
    offset_deg_range: tuple[float, ...] = setting(
        (0.5, 2.5),
        doc="HoloLens 2: ~1.5 deg around the target (Microsoft's eye-tracking docs)",
    )
    jitter_deg_range: tuple[float, ...] = setting(
        (0.1, 0.5),
        doc="per-sample noise std (our choice, around the 0.3 deg default)",
    )
    calibration_error_m_range: tuple[float, ...] = setting(
        (0.002, 0.0045),
        doc="HRI'22 median translation errors 2-4.5 mm [seed L2963]",
    )
    calibration_error_deg_range: tuple[float, ...] = setting(
        (0.5, 1.9),
        doc="HRI'22 medians up to 1.6-1.9 deg [seed L2963]",
    )
    off_target_prob_range: tuple[float, ...] = setting(
        (0.05, 0.2),
        doc="stray glances (our choice, around the 0.1 default)",
    )
    fixation_targets: Literal["uniform", "centre_edges"] = setting(
        "uniform",
        doc=(
            "where fixations land: uniform over the visible silhouette (what the segmentation's part "
            "chooser assumes), or centre_edges: near the object's centre (the preferred viewing "
            "location, Nuthmann & Henderson 2010, J. Vision 10(8):20) and on its outline (edges attract "
            "fixations, Tatler, Baddeley & Gilchrist 2005, Vision Research 45)"
        ),
    )
    fixation_centre_sd: float = setting(
        0.25,
        gt=0,
        doc="centre_edges: Gaussian sd, share of the silhouette's extent (our choice)",
    )
    fixation_edge_share: float = setting(
        0.3,
        ge=0,
        le=1,
        doc="centre_edges: share of fixations on the outline (our choice)",
    )

    @classmethod
    def imperfect(cls, **overrides) -> "PersonConfig":
        """A person as imperfect as a real one (issue 23); values and sources above."""
        values = dict(
            gaze_rate_hz=30.0,  # HoloLens 2's eye-tracking API: ~30 Hz (Microsoft's docs; HRI'22: 59 Hz [seed L2861])
            head_sway_m=0.01,
            head_sway_deg=1.0,
            head_turn_fraction=0.3,
            latency_s=0.1,
            gaze_interval_jitter=0.2,
            per_person=True,
            fixation_targets="centre_edges",
            judge_box="ar_view",
        )
        return cls(**(values | overrides))

    def validate(self):
        """The checks across values that the fields' own ranges cannot make: each range of the
        person's draws or durations is a pair (low, high) of numbers at least 0, low first; the head
        stands somewhere (x, y, z)."""
        if len(self.head_position) != 3:
            raise ValueError(f"person.head_position needs x, y, z (m), got {self.head_position}")
        for k in (
            "fixation_s",
            "saccade_s",
            "blink_s",
            "head_sway_period_s",
            "offset_deg_range",
            "jitter_deg_range",
            "calibration_error_m_range",
            "calibration_error_deg_range",
            "off_target_prob_range",
        ):
            v = getattr(self, k)
            if len(v) != 2 or not 0 <= v[0] <= v[1]:
                raise ValueError(f"person.{k} must be a pair (low, high) with 0 <= low <= high, got {v}")


FIXATION_TARGETS = ("uniform", "centre_edges")
JUDGE_BOX = ("truth", "ar", "ar_view")


@section
class TeachItem:
    """One object the person teaches, and how they answer (a scenario's ``teach:`` item)."""

    object: str = setting(..., "the scene object's name")
    names: list[str] = setting(..., "what the person types, in order, when asked for a class name")
    rejects: int = setting(0, "reject this many correct boxes first (a mis-click: the box is then excluded)", ge=0)
    silent: bool = setting(False, "never answers")
    glances: dict[str, Annotated[float, Field(ge=0, le=1)]] = setting_factory(
        dict, "another object -> the share of the fixations on it (eyes that wander); together at most 1"
    )
    move_to: tuple[float, float] | None = setting(
        None, "m, base_link: where the person puts the object when asked to move it closer (None: never)"
    )


class SimPerson:
    def __init__(self, world: SimWorld, cfg: PersonConfig, teach: list[TeachItem], seed: int = 0):
        cfg.validate()
        # the imperfect person's draws come from a stream of their own: the ideal person's are unchanged
        extra = np.random.default_rng([seed, 23])
        self.draws = {}
        if cfg.per_person:
            cfg = replace(
                cfg,
                offset_deg=float(extra.uniform(*cfg.offset_deg_range)),
                jitter_deg=float(extra.uniform(*cfg.jitter_deg_range)),
                calibration_error_m=float(extra.uniform(*cfg.calibration_error_m_range)),
                calibration_error_deg=float(extra.uniform(*cfg.calibration_error_deg_range)),
                off_target_prob=float(extra.uniform(*cfg.off_target_prob_range)),
            )
        self.world, self.cfg, self.teach = world, cfg, teach
        self.rng = np.random.default_rng(seed)
        head = np.asarray(cfg.head_position, float)
        R = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])  # facing the robot (-x)
        self.T_base_headset = make_pose(R, head)  # the headset's world frame: the head's rest pose
        # sway: per axis (x, y, z, yaw, pitch) a sinusoid of a drawn period and phase, amplitude sqrt(2) std
        self._sway_w = 2 * np.pi / extra.uniform(*cfg.head_sway_period_s, size=5)
        self._sway_phase = extra.uniform(0, 2 * np.pi, size=5)
        self._sway_amp = np.sqrt(2) * np.array([cfg.head_sway_m] * 3 + [np.radians(cfg.head_sway_deg)] * 2)
        self._turn = (0.0, np.zeros(2), np.zeros(2))  # (start time, from, to) yaw / pitch of the head's turn
        self._interval_rng = np.random.default_rng([seed, 24])
        # systematic offset: a fixed direction in the (yaw, pitch) plane
        a = self._offset_dir = self.rng.uniform(0, 2 * np.pi)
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
        self._select_due = None
        self._names_left: list = []
        self._name_due = None
        self._rejects_left = 0
        self._t_next_sample = 0.0
        self._fix_target = None
        self._fix_end = -1.0
        self._saccade = None
        self._blink_until = -1.0
        self._visible_cache: dict = {}
        self._mesh = None  # (time built, world revision, the ray-casting scene)
        self.target_log: deque = deque(maxlen=20000)  # (time chosen, point): where the person meant to look
        self.draws = {
            k: getattr(cfg, k)
            for k in (
                "offset_deg",
                "jitter_deg",
                "calibration_error_m",
                "calibration_error_deg",
                "off_target_prob",
                "gaze_rate_hz",
                "latency_s",
                "gaze_interval_jitter",
                "head_sway_m",
                "head_sway_deg",
                "head_turn_fraction",
                "fixation_targets",
            )
        } | {"offset_direction_deg": float(np.degrees(self._offset_dir))}

    # ------------------------------------------------------------ head
    def _head_angles(self, t: float) -> np.ndarray:
        """The head's (yaw, pitch) about its rest, rad: sway plus the lagged turn toward the object."""
        t0, a_from, a_to = self._turn
        k = 1.0 - np.exp(-max(t - t0, 0.0) / max(self.cfg.head_turn_tau_s, 1e-6))
        sway = self._sway_amp[3:] * np.sin(self._sway_w[3:] * t + self._sway_phase[3:])
        return a_from + k * (a_to - a_from) + sway

    def head_pose(self, t: float) -> np.ndarray:
        """T_headset_head at time ``t``: identity for the ideal person."""
        if not (self._sway_amp.any() or self.cfg.head_turn_fraction):
            return np.eye(4)
        yaw, pitch = self._head_angles(t)
        R = axis_angle([0.0, 0.0, 1.0], yaw) @ axis_angle([0.0, -1.0, 0.0], pitch)  # pitch > 0 looks up
        p = self._sway_amp[:3] * np.sin(self._sway_w[:3] * t + self._sway_phase[:3])
        return make_pose(R, p)

    def eye(self, t: float) -> np.ndarray:
        """The eye's position in base_link at time ``t``."""
        return transform_points(self.T_base_headset, self.head_pose(t)[:3, 3][None])[0]

    def _turn_toward(self, name: str | None, t: float):
        """Start turning the head to ``head_turn_fraction`` of the direction to object ``name``."""
        f = self.cfg.head_turn_fraction
        if not f or name is None:
            return
        c = np.mean(self.world.object_aabb(name), axis=0)
        d = self.T_base_headset[:3, :3].T @ (c - self.T_base_headset[:3, 3])
        aim = np.array([np.arctan2(d[1], d[0]), np.arctan2(d[2], np.hypot(d[0], d[1]))])
        now = self._head_angles(t) - self._sway_amp[3:] * np.sin(self._sway_w[3:] * t + self._sway_phase[3:])
        self._turn = (t, now, f * aim)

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
        self._select_due = None
        self._fix_end = -1.0
        self._turn_toward(it.object if it else None, self._t_next_sample)

    def more_objects(self) -> bool:
        return self.index + 1 < len(self.teach)

    def show_box(self, est, now: float):
        it = self.item
        seen = None  # the box as the person sees it in AR (judge_box ar / ar_view, a 3D box)
        iou_view = None  # judge_box ar_view: the 2D IoU in the eye's view, which decides
        truth = None
        if getattr(est, "source", "cloud") == "proposals":
            # a 2D proposal is judged as the person sees it drawn on the robot's camera image
            iou = self._box2d_iou(it.object, est.box2d) if it else 0.0
        else:
            truth = self.world.object_aabb(it.object) if it else None
            seen = self.box_in_ar(est.aabb_min, est.aabb_max) if self.cfg.judge_box != "truth" else None
            lo, hi = seen if seen is not None else (est.aabb_min, est.aabb_max)
            iou = aabb_iou(lo, hi, *truth) if truth is not None else 0.0
            if truth is not None and self.cfg.judge_box == "ar_view":
                iou_view = self._view_iou((lo, hi), truth, now)
        ok = (iou if iou_view is None else iou_view) >= self.cfg.confirm_iou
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
                # the object's true box now (bench localisation: it may be moved closer later)
                **({"truth_aabb": [np.asarray(v).tolist() for v in truth]} if truth is not None else {}),
                **({"seen_aabb": [np.asarray(v).tolist() for v in seen]} if seen is not None else {}),
                **({"iou_view": iou_view} if iou_view is not None else {}),
            }
        )
        self._answer = None if (it is None or it.silent) else (now + self.cfg.reaction_s, ok)

    @property
    def W_calibration(self) -> np.ndarray:
        """The calibration's error as a motion of base_link: its estimate of base_link is
        W^-1 x the true one (T_base_headset_est = W T_base_headset)."""
        return self.T_base_headset @ self.T_calibration_error @ np.linalg.inv(self.T_base_headset)

    def box_in_ar(self, lo, hi):
        """Where the person sees a base_link box the headset draws: the headset places it by its
        calibration estimate, so the true base_link sees it moved by W^-1 (its corners' AABB)."""
        corners = box_corners(lo, hi)
        seen = transform_points(np.linalg.inv(self.W_calibration), corners)
        return seen.min(0), seen.max(0)

    def _view_iou(self, box, truth, now: float) -> float:
        """2D IoU, in the eye's view of the object, of the outlines of two base_link boxes (lo, hi)."""
        from gazeteach.geometry import box_iou, project

        T_base_eye = look_at(self.eye(now), np.mean(truth, axis=0))
        T_eye_base = np.linalg.inv(T_base_eye)

        def outline(lo, hi):
            corners = box_corners(lo, hi)
            uv, z = project(transform_points(T_eye_base, corners), self.cfg.view.intrinsics)
            if (z <= 0).any():
                return None
            return (*uv.min(0), *uv.max(0))

        return box_iou(outline(*box), outline(*truth))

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

    def request_select(self, now: float):
        """Say "select" a reaction time after the prompt (a silent person never does)."""
        it = self.item
        self._select_due = None if (it is None or it.silent) else now + self.cfg.reaction_s

    def selected(self, now: float):
        if self._select_due is not None and now >= self._select_due:
            self._select_due = None
            return True
        return None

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
    def _visible(self, now: float, name: str | None):
        """Surface points of object ``name`` visible from the eye (rendered, refreshed 1 Hz), and their
        probabilities as fixation targets (None: uniform)."""
        t_cached, pts, w, seen = self._visible_cache.get(name, (-1e9, None, None, None))
        if now - t_cached < 1.0:
            return pts, w
        eye, rev = self.eye(now), getattr(self.world, "revision", None)
        if seen is not None and rev is not None and seen[0] == rev and np.array_equal(seen[1], eye):
            self._visible_cache[name] = (now, pts, w, seen)  # the same eye on the same scene sees the same
            return pts, w
        seen = (rev, eye)
        pts = w = None
        if name is not None:
            center = np.mean(self.world.object_aabb(name), axis=0)
            T_base_eye = look_at(eye, center)
            rgb, depth, seg = self.world.render(T_base_eye, self.cfg.view)
            mask = seg == self.world.objects[name].uid
            if mask.sum() >= 5:
                p_cam, pix = backproject(depth, self.cfg.view.intrinsics, mask)
                pts = transform_points(T_base_eye, p_cam)
                if self.cfg.fixation_targets == "centre_edges" and len(pts):
                    w = _centre_edge_weights(mask, pix, self.cfg.fixation_centre_sd, self.cfg.fixation_edge_share)
        self._visible_cache[name] = (now, pts, w, seen)
        return pts, w

    def _pick(self, pts: np.ndarray, w) -> np.ndarray:
        return pts[self.rng.integers(len(pts))] if w is None else pts[self.rng.choice(len(pts), p=w)]

    def _new_target(self, now: float):
        it = self.item
        if it is not None and it.glances:
            u, acc = self.rng.uniform(), 0.0
            for other, share in it.glances.items():
                acc += share
                if u < acc:
                    pts, w = self._visible(now, other)
                    if pts is not None:
                        return self._pick(pts, w)
                    break
        pts, w = self._visible(now, it.object if it else None)
        if pts is None or self.rng.uniform() < self.cfg.off_target_prob:
            x0, x1 = self.world.cfg.table_x
            y0, y1 = self.world.cfg.table_y
            return np.array([self.rng.uniform(x0, x1), self.rng.uniform(y0, y1), 0.0])
        return self._pick(pts, w)

    def gaze(self, t0: float, t1: float) -> GazeBatch:
        """Samples with stamps in [t0, t1)."""
        cfg = self.cfg
        dt = 1.0 / cfg.gaze_rate_hz
        if self._t_next_sample < t0:
            self._t_next_sample = t0
        ts, origins, dirs, valid = [], [], [], []
        base_o, base_d = [], []  # the reported rays in base_link, for the headset's scene hits
        moving = bool(self._sway_amp.any() or cfg.head_turn_fraction)
        eye, T_headset_head = self.T_base_headset[:3, 3], np.eye(4)
        while self._t_next_sample < t1:
            t = self._t_next_sample
            step = dt
            if cfg.gaze_interval_jitter:  # sample intervals vary (HoloLens 2: Aziz & Komogortsev 2022, ETRA)
                step = dt * max(0.2, 1.0 + cfg.gaze_interval_jitter * self._interval_rng.normal())
            self._t_next_sample += step
            if moving:
                T_headset_head = self.head_pose(t)
                eye = transform_points(self.T_base_headset, T_headset_head[:3, 3][None])[0]
            if t >= self._fix_end:
                start = self._fix_target
                self._fix_target = self._new_target(t)
                self.target_log.append((t, self._fix_target.copy()))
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
            # the tracker's errors are in the head's frame; the sample is reported in the headset's world frame
            R_base_head = self.T_base_headset[:3, :3] @ T_headset_head[:3, :3]
            d_h = R_base_head.T @ (d_base / np.linalg.norm(d_base))
            yaw, pitch = np.arctan2(d_h[1], d_h[0]), np.arcsin(np.clip(d_h[2], -1, 1))
            yaw += self._offset[0] + self.rng.normal(0, np.radians(cfg.jitter_deg))
            pitch += self._offset[1] + self.rng.normal(0, np.radians(cfg.jitter_deg))
            ok = t >= self._blink_until
            d = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
            d = T_headset_head[:3, :3] @ d
            ts.append(t)
            origins.append(T_headset_head[:3, 3])
            dirs.append(d if ok else np.full(3, np.nan))
            valid.append(ok)
            base_o.append(eye)
            base_d.append(self.T_base_headset[:3, :3] @ d if ok else np.full(3, np.nan))
        n = len(ts)
        if n == 0:
            return GazeBatch.empty()
        return GazeBatch(
            np.array(ts), np.array(origins), np.array(dirs), np.array(valid, bool), self._scene_hits(base_o, base_d, t1)
        )

    def _spatial_mesh(self, now: float):
        """The headset's spatial mesh (a DepthMeshScene in base_link), rebuilt every
        ``spatial_mesh_update_s`` when the scene changed: a depth image from the head's rest pose at
        one pixel per mesh cell, triangulated."""
        from types import SimpleNamespace

        from gazeteach.gaze import DepthMeshScene

        cfg, rev = self.cfg, getattr(self.world, "revision", None)
        if self._mesh is not None and (now - self._mesh[0] < cfg.spatial_mesh_update_s or self._mesh[1] == rev):
            return self._mesh[2]
        cell = np.sqrt(2.0 / cfg.spatial_mesh_tris_per_m3)
        eye = self.T_base_headset[:3, 3]
        centre = np.array([np.mean(self.world.cfg.table_x), np.mean(self.world.cfg.table_y), 0.0])
        dist = float(np.linalg.norm(centre - eye))
        w = max(8, int(np.ceil(2 * dist * np.tan(np.radians(cfg.spatial_mesh_fov_deg) / 2) / cell)))
        # each vertex is the mean depth over its cell, of a render SPATIAL_MESH_SUPERSAMPLE times finer:
        # the headset fuses many depth frames into its surface, it does not point-sample. One sample per
        # 4.5 cm cell missed a 7 cm shuttlecock altogether, and every gaze ray went through it (measured)
        k = SPATIAL_MESH_SUPERSAMPLE
        spec = CameraSpec(w, w, cfg.spatial_mesh_fov_deg, 0.05, 4.0)
        T = look_at(eye, centre)
        _, fine, _ = self.world.render(T, CameraSpec(w * k, w * k, cfg.spatial_mesh_fov_deg, 0.05, 4.0))
        cells = fine.reshape(w, k, w, k)
        seen = (cells > 0).sum(axis=(1, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            depth = np.where(seen > 0, cells.sum(axis=(1, 3)) / seen, 0.0)
        mesh = DepthMeshScene(SimpleNamespace(depth=depth, intrinsics=spec.intrinsics, T_base_cam=T), stride=1)
        self._mesh = (now, rev, mesh)
        return mesh

    def _scene_hits(self, base_o, base_d, now: float):
        """Where the headset finds the reported rays meeting its spatial mesh, in the headset frame
        (NaN: no hit, or an invalid sample); None without a mesh."""
        if not self.cfg.spatial_mesh_tris_per_m3:
            return None
        o, d = np.asarray(base_o, float), np.asarray(base_d, float)
        hit = np.full(o.shape, np.nan)
        ok = np.all(np.isfinite(d), axis=1)
        if ok.any():
            hit[ok] = self._spatial_mesh(now).cast(o[ok], d[ok])
        return transform_points(np.linalg.inv(self.T_base_headset), hit)

    def true_target(self, t: float) -> np.ndarray | None:
        """The point the person meant to look at, at time ``t`` (base_link; the truth for benchmarks)."""
        best = None
        for t0, p in self.target_log:
            if t0 > t:
                break
            best = p
        return best

    def scene_view(self):
        """The headset scene camera's image now: (rgb, depth, seg, intrinsics, T_headset_cam, T_base_cam).
        Depth and seg are for benchmarks' ground truth only."""
        spec = self.cfg.scene_camera
        T_headset_cam = self.head_pose(self.world.time) @ self.T_headset_scene
        T = self.T_base_headset @ T_headset_cam
        rgb, depth, seg = self.world.render(T, spec)
        return rgb, depth, seg, spec.intrinsics, T_headset_cam, T

    def calibration(self, now: float):
        """(T_base_headset estimate, stamp) once the calibration is done, else None."""
        if now < self.cfg.calibration_delay_s:
            return None
        stamp = np.floor(now * self.cfg.calibration_rate_hz) / self.cfg.calibration_rate_hz
        return self.T_base_headset @ self.T_calibration_error, float(stamp)


def _centre_edge_weights(mask: np.ndarray, pix: np.ndarray, centre_sd: float, edge_share: float) -> np.ndarray:
    """Probabilities of the visible pixels ``pix`` (row, col) as fixation targets: a Gaussian about
    the silhouette's centroid (sd ``centre_sd`` of its extent) mixed with a uniform share
    ``edge_share`` over its outline (a pixel with a neighbour outside the mask)."""
    import cv2

    r, c = pix[:, 0], pix[:, 1]
    rows, cols = np.nonzero(mask)
    extent = max(np.ptp(rows), np.ptp(cols), 1)
    sd = max(centre_sd * extent, 1.0)
    centre = np.exp(-0.5 * (((r - rows.mean()) / sd) ** 2 + ((c - cols.mean()) / sd) ** 2))
    inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    edge = (~inner[r, c]).astype(float)
    w = (1 - edge_share) * centre / centre.sum()
    if edge.sum():
        w = w + edge_share * edge / edge.sum()
    return w / w.sum()
