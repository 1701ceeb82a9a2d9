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

``SimPerson`` is the facade the sim backend's ports talk to; behind it, one module per part:
``config`` (the settings and presets, the teach items), ``head`` (standing, sway, turns),
``gaze_model`` (fixations, saccades, blinks, the tracker's errors), ``headset`` (calibration, AR,
scene camera, spatial mesh) and ``respondent`` (the answers). A person is a function of the seed:
the parts draw from the same streams in the same order as one object did.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gazeteach.types import GazeBatch

from ..world import SimWorld
from .config import PersonConfig, TeachItem
from .gaze_model import GazeModel
from .head import Head
from .headset import Headset, calibration_error
from .respondent import Respondent

__all__ = ["GazeModel", "Head", "Headset", "PersonConfig", "Respondent", "SimPerson", "TeachItem"]

# what the session report keeps of a person (their draws and the settings that make them imperfect)
DRAWS = (
    *("offset_deg", "jitter_deg", "calibration_error_m", "calibration_error_deg", "off_target_prob"),
    *("gaze_rate_hz", "latency_s", "gaze_interval_jitter", "head_sway_m", "head_sway_deg", "head_turn_fraction"),
    "fixation_targets",
)


class SimPerson:
    """The simulated person: a head, its eyes, its headset and its answers, on one seed."""

    def __init__(self, world: SimWorld, cfg: PersonConfig, teach: list[TeachItem], seed: int = 0):
        cfg.validate()
        # the imperfect person's draws come from a stream of their own: the ideal person's are unchanged
        extra = np.random.default_rng([seed, 23])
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
        rng = np.random.default_rng(seed)
        self.head = Head(cfg, extra)
        # the order of the draws from rng: the gaze offset's direction, then the calibration's error
        self.gaze_model = GazeModel(world, cfg, self.head, rng, np.random.default_rng([seed, 24]))
        self.headset = Headset(world, cfg, self.head, calibration_error(cfg, rng))
        self.respondent = Respondent(world, cfg, teach, self.head, self.headset)
        self.draws = {k: getattr(cfg, k) for k in DRAWS} | {
            "offset_direction_deg": float(np.degrees(self.gaze_model.offset_dir))
        }

    # ------------------------------------------------------------ the dialogue
    def begin_object(self, index: int):
        self.respondent.begin_object(index)
        it = self.respondent.item
        self.gaze_model.look_at_item(it)
        if it is not None:
            self.head.turn_toward(np.mean(self.world.object_aabb(it.object), axis=0), self.gaze_model.next_sample_t)

    def moved(self, now: float):
        done = self.respondent.moved(now)
        if done:
            self.gaze_model.forget_views()
        return done

    def __getattr__(self, name):
        # the rest of the dialogue (show_box, confirmation, class_name, ...) and what the robot told
        # the person (messages, progress, shown) are the respondent's
        if name in _RESPONDENT:
            return getattr(self.__dict__["respondent"], name)
        raise AttributeError(f"{type(self).__name__!s} has no attribute {name!r}")

    # ------------------------------------------------------------ the eyes and the headset
    def gaze(self, t0: float, t1: float) -> GazeBatch:
        """Samples with stamps in [t0, t1), with the headset's own hits on its spatial mesh."""
        (ts, origins, dirs, valid), (base_o, base_d) = self.gaze_model.samples(t0, t1)
        if not ts:
            return GazeBatch.empty()
        return GazeBatch(
            np.array(ts),
            np.array(origins),
            np.array(dirs),
            np.array(valid, bool),
            self.headset.scene_hits(base_o, base_d, t1),
        )

    def true_target(self, t: float) -> np.ndarray | None:
        return self.gaze_model.true_target(t)

    def head_pose(self, t: float) -> np.ndarray:
        return self.head.pose(t)

    def eye(self, t: float) -> np.ndarray:
        return self.head.eye(t)

    @property
    def T_base_headset(self) -> np.ndarray:
        return self.head.T_base_headset

    @property
    def W_calibration(self) -> np.ndarray:
        return self.headset.W_calibration

    def calibration(self, now: float):
        return self.headset.calibration(now)

    def box_in_ar(self, lo, hi):
        return self.headset.box_in_ar(lo, hi)

    def scene_view(self):
        return self.headset.scene_view()


_RESPONDENT = {
    *("index", "item", "more_objects", "show_box", "confirmation", "request_class_name", "class_name"),
    *("request_select", "selected", "request_move", "messages", "progress", "shown"),
}
