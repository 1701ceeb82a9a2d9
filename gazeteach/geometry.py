"""Frames, poses, pinhole projection and boxes.

Conventions: SI units; poses are 4x4 homogeneous matrices ``T_a_b`` that map points
from frame b into frame a (``p_a = T_a_b @ p_b``); camera frames are optical (z forward, x right,
y down). Pixel (u, v) = (column, row); the pixel with index i covers [i, i+1), its centre is i+0.5.
2D boxes are ``(x0, y0, x1, y1)`` in those continuous pixel coordinates.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an undistorted (rectified) camera."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "Intrinsics":
        return Intrinsics(
            int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"])
        )

    @staticmethod
    def from_fov(width: int, height: int, vfov_deg: float) -> "Intrinsics":
        fy = 0.5 * height / np.tan(np.radians(vfov_deg) / 2.0)
        return Intrinsics(width, height, fy, fy, width / 2.0, height / 2.0)


def make_pose(R: np.ndarray | None = None, t=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ t
    return Ti


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=float)
    return pts @ T[:3, :3].T + T[:3, 3]


def rotate_vectors(T: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) @ T[:3, :3].T


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose of an optical camera frame at ``eye`` whose z axis points at ``target``.

    The image's "up" (-y) is as close to ``up`` as the viewing direction allows.
    """
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z /= n
    up = np.asarray(up, float)
    x = np.cross(z, up)  # right = forward x up  (y down = -up)
    if np.linalg.norm(x) < 1e-6:  # looking straight along up: pick any right vector
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.stack([x, y, z], axis=1), eye)


def project(points_cam: np.ndarray, K: Intrinsics):
    """Project camera-frame points. Returns (uv (N,2), z (N,)); points with z<=0 get NaN uv."""
    p = np.asarray(points_cam, float).reshape(-1, 3)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.fx * p[:, 0] / z + K.cx
        v = K.fy * p[:, 1] / z + K.cy
    uv = np.stack([u, v], axis=1)
    uv[z <= 0] = np.nan
    return uv, z


def backproject(depth: np.ndarray, K: Intrinsics, mask: np.ndarray | None = None):
    """Depth image (metres along the optical axis; 0/NaN = no return) -> camera-frame points.

    Returns (points (N,3), pixel indices (N,2) as (row, col)).
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols]
    x = (cols + 0.5 - K.cx) * z / K.fx
    y = (rows + 0.5 - K.cy) * z / K.fy
    return np.stack([x, y, z], axis=1), np.stack([rows, cols], axis=1)


def mask_box(mask: np.ndarray):
    """Tight box (x0, y0, x1, y1) around the True pixels, or None when the mask is empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return (float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1))


def clip_box(box, width: int, height: int):
    """Clip a box to the image; None when nothing of it is left."""
    x0, y0, x1, y1 = box
    x0, x1 = max(0.0, min(width, x0)), max(0.0, min(width, x1))
    y0, y1 = max(0.0, min(height, y0)), max(0.0, min(height, y1))
    if x1 - x0 <= 0 or y1 - y0 <= 0:
        return None
    return (x0, y0, x1, y1)


def box_iou(a, b) -> float:
    """IoU of two (x0, y0, x1, y1) boxes; 0 when either is None."""
    if a is None or b is None:
        return 0.0
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    ua = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / ua) if ua > 0 else 0.0


def aabb_iou(a_min, a_max, b_min, b_max) -> float:
    """Volumetric IoU of two axis-aligned 3D boxes."""
    a_min, a_max, b_min, b_max = map(lambda x: np.asarray(x, float), (a_min, a_max, b_min, b_max))
    inter = np.prod(np.clip(np.minimum(a_max, b_max) - np.maximum(a_min, b_min), 0, None))
    va, vb = np.prod(a_max - a_min), np.prod(b_max - b_min)
    u = va + vb - inter
    return float(inter / u) if u > 0 else 0.0


def rotation_angle(R: np.ndarray) -> float:
    """Angle (rad) of a rotation matrix (axis-angle magnitude)."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def axis_angle(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s, C = np.cos(angle), np.sin(angle), 1 - np.cos(angle)
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def box_corners(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def circle_camera_poses(center, radius: float, elevation_deg: float, n: int, start_az: float = 0.0):
    """n camera poses on a horizontal circle, elevation above the centre, optical axis on it."""
    el = np.radians(elevation_deg)
    az = start_az + np.arange(n) * 2 * np.pi / n
    c = np.asarray(center, float)
    poses = [
        look_at(c + radius * np.array([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)]), c) for a in az
    ]
    return az, poses
