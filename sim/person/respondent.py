"""The person's answers to the robot: judging the box it shows, typing a class name, saying
"select", moving the object closer; and what the robot told them (messages, progress).

A box is judged as the person sees it: in AR through the headset's calibration (``judge_box``
ar / ar_view), or on the robot's camera image for a 2D proposal. The answers come a reaction time
later; a silent person never answers.
"""

from __future__ import annotations

import numpy as np

from gazeteach.geometry import aabb_iou, box_corners, look_at, transform_points

from ..world import SimWorld
from .config import PersonConfig, TeachItem
from .head import Head
from .headset import Headset


class Respondent:
    def __init__(self, world: SimWorld, cfg: PersonConfig, teach: list[TeachItem], head: Head, headset: Headset):
        self.world, self.cfg, self.teach, self.head, self.headset = world, cfg, teach, head, headset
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

    def more_objects(self) -> bool:
        return self.index + 1 < len(self.teach)

    # ------------------------------------------------------------ the box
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
            seen = self.headset.box_in_ar(est.aabb_min, est.aabb_max) if self.cfg.judge_box != "truth" else None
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

    def _view_iou(self, box, truth, now: float) -> float:
        """2D IoU, in the eye's view of the object, of the outlines of two base_link boxes (lo, hi)."""
        from gazeteach.geometry import box_iou, project

        T_eye_base = np.linalg.inv(look_at(self.head.eye(now), np.mean(truth, axis=0)))

        def outline(lo, hi):
            uv, z = project(transform_points(T_eye_base, box_corners(lo, hi)), self.cfg.view.intrinsics)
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

    # ------------------------------------------------------------ the name, "select", moving it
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
        """True once the person has put the object where they were asked (None until then)."""
        if self._move_due is None or now < self._move_due:
            return None
        self._move_due = None
        self.world.move_object(self.item.object, self.item.move_to)
        return True
