"""Small data types passed between the ports, the algorithms and the tree."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import Intrinsics, backproject, transform_points


@dataclass
class RGBDFrame:
    """One registered RGB-D frame with its camera model and the camera pose at its own stamp."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres along the optical axis, 0 = no return
    intrinsics: Intrinsics
    T_base_cam: np.ndarray  # optical frame -> base_link, at `stamp`
    stamp: float  # seconds, backend clock
    frame_id: str  # e.g. "body_camera_optical"
    extras: dict[str, Any] = field(default_factory=dict)  # backend-specific (sim: ground truth)

    def cloud(self, mask: np.ndarray | None = None) -> np.ndarray:
        """The frame's points in base_link, (N, 3)."""
        pts, _ = backproject(self.depth, self.intrinsics, mask)
        return transform_points(self.T_base_cam, pts)

    def colored_cloud(self, mask: np.ndarray | None = None, stride: int = 1):
        """The frame's points in base_link (N, 3) and their RGB (N, 3) uint8; ``stride`` keeps
        every stride-th pixel in both directions (sliced before back-projection: cheap)."""
        s = max(1, int(stride))
        depth = self.depth[::s, ::s]
        valid = np.isfinite(depth) & (depth > 0)
        if mask is not None:
            valid &= mask[::s, ::s]
        rows, cols = np.nonzero(valid)
        z = depth[rows, cols].astype(np.float64)
        K = self.intrinsics
        pts = np.stack([(cols * s + 0.5 - K.cx) * z / K.fx, (rows * s + 0.5 - K.cy) * z / K.fy, z], axis=1)
        return transform_points(self.T_base_cam, pts), self.rgb[rows * s, cols * s]


@dataclass
class GazeBatch:
    """Gaze samples in the headset frame. Invalid samples (blinks, tracking loss) have valid=False.
    ``hit``: where the headset itself found each ray meeting the scene (its spatial mesh, as the
    HoloLens gives it), headset frame, NaN rows where it found none; None when the source sends no hits."""

    t: np.ndarray  # (N,) seconds
    origin: np.ndarray  # (N, 3) eye origin, headset frame
    direction: np.ndarray  # (N, 3) unit gaze direction, headset frame
    valid: np.ndarray  # (N,) bool
    hit: np.ndarray | None = None  # (N, 3) the headset's own scene hit points, headset frame

    @staticmethod
    def empty() -> "GazeBatch":
        return GazeBatch(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def hits(self) -> np.ndarray:
        """``hit``, or all-NaN rows when the source sent none."""
        return self.hit if self.hit is not None else np.full((len(self), 3), np.nan)

    def select(self, keep: np.ndarray) -> "GazeBatch":
        """The samples where ``keep`` (a mask or indices), copied."""
        return GazeBatch(
            self.t[keep],
            self.origin[keep].copy(),
            self.direction[keep].copy(),
            self.valid[keep].copy(),
            None if self.hit is None else self.hit[keep].copy(),
        )

    @staticmethod
    def concat(batches: list["GazeBatch"]) -> "GazeBatch":
        batches = [b for b in batches if len(b)]
        if not batches:
            return GazeBatch.empty()
        return GazeBatch(
            np.concatenate([b.t for b in batches]),
            np.concatenate([b.origin for b in batches]),
            np.concatenate([b.direction for b in batches]),
            np.concatenate([b.valid for b in batches]),
            np.concatenate([b.hits() for b in batches]) if any(b.hit is not None for b in batches) else None,
        )


@dataclass
class CalibrationEstimate:
    T_base_headset: np.ndarray  # headset -> base_link
    stamp: float  # when it was estimated (backend clock)


@dataclass
class Fixation:
    t_start: float
    t_end: float
    origin: np.ndarray  # base_link
    direction: np.ndarray  # base_link, unit
    point: np.ndarray | None = None  # where the ray meets the scene (base_link), None when it misses
    n_samples: int = 0

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass
class ObjectEstimate:
    """The segmented object: its cloud and boxes (base_link, z up = the table normal)."""

    points: np.ndarray  # (N, 3) segmented cloud, base_link
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    obb_center: np.ndarray  # gravity-aligned oriented box: centre, extent, yaw about z
    obb_extent: np.ndarray
    obb_yaw: float
    box2d: tuple | None  # projection into the body camera, (x0, y0, x1, y1)
    votes: int = 0
    table_z: float = 0.0
    parts: int = 1  # footprint parts the chosen cluster had (> 1: touching objects were split)
    source: str = "cloud"  # cloud: segmented from depth (HRI'22); proposals: a 2D box lifted onto the table
    # (IROS'20 proposals, RGB only): ``points`` then sample the lifted box, not a surface
    object_extent: np.ndarray | None = None  # the object's own size where the box is drawn larger (gaze:
    # 2 x IQR inside the 3 x IQR box): the "larger than one object" test, and the tighter arc Plan Arc
    # tries where the box's arc is out of reach

    @property
    def center(self) -> np.ndarray:
        return (self.aabb_min + self.aabb_max) / 2.0

    @property
    def extent(self) -> np.ndarray:
        return self.aabb_max - self.aabb_min

    def to_dict(self) -> dict:
        return {
            "aabb_min": self.aabb_min.tolist(),
            "aabb_max": self.aabb_max.tolist(),
            "obb_center": self.obb_center.tolist(),
            "obb_extent": self.obb_extent.tolist(),
            "obb_yaw": float(self.obb_yaw),
            "box2d": list(self.box2d) if self.box2d else None,
            "votes": int(self.votes),
            "parts": int(self.parts),
            "n_points": int(len(self.points)),
            "table_z": float(self.table_z),
            "source": self.source,
            **({"object_extent": np.asarray(self.object_extent).tolist()} if self.object_extent is not None else {}),
        }


@dataclass
class HeadsetView:
    """One image of the headset's scene (world) camera: what the person's head sees. Gaze
    directions in the headset frame become its pixels through ``T_headset_cam``."""

    rgb: np.ndarray  # (H, W, 3) uint8
    intrinsics: Intrinsics
    T_headset_cam: np.ndarray  # optical frame of the scene camera in the headset frame
    stamp: float


@dataclass
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray


@dataclass
class MotionState:
    running: bool
    progress: float  # 0..1 of the trajectory's duration
    error: str | None = None
    cancelled: bool = False
