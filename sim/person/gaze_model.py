"""The person's eyes: fixations of 150-600 ms on visible surface points of the object they mean,
saccades between them, blinks, a systematic angular offset and per-sample jitter (issue 2).

Samples are gaze rays in the headset frame (x forward, y left, z up), as the eye tracker reports
them; the tracker's errors are in the head's frame.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from gazeteach.geometry import backproject, look_at, transform_points

from ..world import SimWorld
from .config import PersonConfig, TeachItem
from .head import Head


class GazeModel:
    def __init__(
        self,
        world: SimWorld,
        cfg: PersonConfig,
        head: Head,
        rng: np.random.Generator,
        interval_rng: np.random.Generator,
    ):
        """``rng``: the person's stream (the offset's direction now, then the fixations, saccades,
        blinks and jitter, in sample order); ``interval_rng``: the sample intervals' own."""
        self.world, self.cfg, self.head = world, cfg, head
        self.rng, self._interval_rng = rng, interval_rng
        # systematic offset: a fixed direction in the (yaw, pitch) plane
        a = self.offset_dir = self.rng.uniform(0, 2 * np.pi)
        self._offset = np.radians(cfg.offset_deg) * np.array([np.cos(a), np.sin(a)])
        self.item: TeachItem | None = None  # what the person means to look at (and glance away from)
        self.next_sample_t = 0.0
        self.fix_target = None
        self._fix_end = -1.0
        self._saccade = None
        self._blink_until = -1.0
        self._visible_cache: dict = {}
        self.target_log: deque = deque(maxlen=20000)  # (time chosen, point): where the person meant to look

    def look_at_item(self, item: TeachItem | None):
        """From the next sample on, fixate ``item``'s object (None: anywhere on the table)."""
        self.item = item
        self._fix_end = -1.0

    def forget_views(self):
        """The scene changed (an object was moved): render the visible points again."""
        self._visible_cache.clear()

    # ------------------------------------------------------------ fixation targets
    def _visible(self, now: float, name: str | None):
        """Surface points of object ``name`` visible from the eye (rendered, refreshed 1 Hz), and their
        probabilities as fixation targets (None: uniform)."""
        t_cached, pts, w, seen = self._visible_cache.get(name, (-1e9, None, None, None))
        if now - t_cached < 1.0:
            return pts, w
        eye, rev = self.head.eye(now), getattr(self.world, "revision", None)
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
                    w = centre_edge_weights(mask, pix, self.cfg.fixation_centre_sd, self.cfg.fixation_edge_share)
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

    def true_target(self, t: float) -> np.ndarray | None:
        """The point the person meant to look at, at time ``t`` (base_link; the truth for benchmarks)."""
        best = None
        for t0, p in self.target_log:
            if t0 > t:
                break
            best = p
        return best

    # ------------------------------------------------------------ samples
    def samples(self, t0: float, t1: float):
        """The samples stamped in [t0, t1): (t, origin, direction, valid) in the headset frame, and
        each reported ray in base_link (eye, direction; NaN when invalid) for the headset's hits."""
        cfg, head = self.cfg, self.head
        T_base_headset = head.T_base_headset
        dt = 1.0 / cfg.gaze_rate_hz
        if self.next_sample_t < t0:
            self.next_sample_t = t0
        ts, origins, dirs, valid = [], [], [], []
        base_o, base_d = [], []
        moving = head.moving
        eye, T_headset_head = T_base_headset[:3, 3], np.eye(4)
        while self.next_sample_t < t1:
            t = self.next_sample_t
            step = dt
            if cfg.gaze_interval_jitter:  # sample intervals vary (HoloLens 2: Aziz & Komogortsev 2022, ETRA)
                step = dt * max(0.2, 1.0 + cfg.gaze_interval_jitter * self._interval_rng.normal())
            self.next_sample_t += step
            if moving:
                T_headset_head = head.pose(t)
                eye = transform_points(T_base_headset, T_headset_head[:3, 3][None])[0]
            if t >= self._fix_end:
                start = self.fix_target
                self.fix_target = self._new_target(t)
                self.target_log.append((t, self.fix_target.copy()))
                sacc = self.rng.uniform(*cfg.saccade_s) if start is not None else 0.0
                self._saccade = (start, t, t + sacc)
                self._fix_end = t + sacc + self.rng.uniform(*cfg.fixation_s)
            start, ts0, ts1 = self._saccade
            if start is not None and t < ts1:
                a = (t - ts0) / max(ts1 - ts0, 1e-6)
                target = (1 - a) * start + a * self.fix_target
            else:
                target = self.fix_target
            if t >= self._blink_until and self.rng.uniform() < cfg.blink_rate_hz * dt:
                self._blink_until = t + self.rng.uniform(*cfg.blink_s)
            d_base = target - eye
            # the tracker's errors are in the head's frame; the sample is reported in the headset's world frame
            R_base_head = T_base_headset[:3, :3] @ T_headset_head[:3, :3]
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
            base_d.append(T_base_headset[:3, :3] @ d if ok else np.full(3, np.nan))
        return (ts, origins, dirs, valid), (base_o, base_d)


def centre_edge_weights(mask: np.ndarray, pix: np.ndarray, centre_sd: float, edge_share: float) -> np.ndarray:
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
