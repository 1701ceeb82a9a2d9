"""Gaze mapping by fiducial markers (IROS'20, seed-pipeline.md §1.3).

The person's head-mounted scene camera and the robot's camera both see ArUco markers lying on the
table. Corners of the markers seen in both images are matched by marker id; the homography
between the two image planes is fitted to them (at least 4 shared points, [L2163-L2166]) and gaze
pixels of the scene camera are mapped through it into the robot's image [SYN L906-L907].

A homography is exact only for points on the marker plane (the table). Gaze on a tall object
lands where its ray meets the table, behind the object as the person sees it: that parallax is
measured by ``gazeteach bench localisation`` (``homography_err_px``), the text does not discuss it.

OpenCV's aruco module does detection and drawing; ``cv2.findHomography`` with RANSAC does the fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..failures import Reason, TeachingError
from ..geometry import invert, make_pose, transform_points

# Not given by the seed (§1.3 "not specified": dictionary, size, placement). 4x4 bits, 50 ids:
# the smallest dictionary, hence the largest bits for a given marker size (our choice).
DICTIONARY = "DICT_4X4_50"
MIN_POINTS = 4  # the seed: "at least four corresponding points" [L2163-L2166]
RANSAC_REPROJ_PX = 3.0  # px; OpenCV's default reprojection threshold for RANSAC (our choice)


class MappingError(TeachingError):
    """Gaze could not be mapped into the robot's image (``reason``: a ``Reason`` member)."""


def _aruco(dictionary: str):
    import cv2

    name = getattr(cv2.aruco, dictionary, None)
    if name is None:
        raise ValueError(
            f"unknown ArUco dictionary {dictionary!r}; use one of OpenCV's DICT_* names, e.g. {DICTIONARY}"
        )
    return cv2.aruco.getPredefinedDictionary(name)


def marker_image(marker_id: int, side_px: int = 200, border_px: int = 40, dictionary: str = DICTIONARY) -> np.ndarray:
    """The printable marker (uint8 grey), with a white quiet zone of ``border_px`` around it."""
    import cv2

    img = cv2.aruco.generateImageMarker(_aruco(dictionary), int(marker_id), int(side_px))
    return cv2.copyMakeBorder(img, border_px, border_px, border_px, border_px, cv2.BORDER_CONSTANT, value=255)


def detect_markers(image: np.ndarray, dictionary: str = DICTIONARY) -> dict[int, np.ndarray]:
    """Marker id -> its 4 corners (4, 2) in pixels (OpenCV's order: the marker's own top-left first,
    clockwise). An id seen twice keeps its larger instance."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:
        raise ValueError(f"detect_markers wants an 8-bit image, got {img.dtype}")
    det = cv2.aruco.ArucoDetector(_aruco(dictionary), cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(img)
    out: dict[int, np.ndarray] = {}
    if ids is None:
        return out
    for c, i in zip(corners, ids.ravel()):
        c = np.asarray(c, float).reshape(4, 2)
        if int(i) in out and cv2.contourArea(out[int(i)].astype(np.float32)) >= cv2.contourArea(c.astype(np.float32)):
            continue
        out[int(i)] = c
    return out


@dataclass
class Homography:
    H: np.ndarray  # 3x3, maps source (scene camera) pixels to destination (robot camera) pixels
    marker_ids: list  # the markers both images saw
    n_points: int
    n_inliers: int
    rms_px: float  # reprojection error of the inlier corners

    def map(self, points) -> np.ndarray:
        return map_points(self.H, points)


def fit_homography(
    src: dict, dst: dict, min_points: int = MIN_POINTS, ransac_px: float = RANSAC_REPROJ_PX
) -> Homography:
    """Homography from the corners of the markers both detections share (matched by id)."""
    import cv2

    shared = sorted(set(src) & set(dst))
    n = 4 * len(shared)
    if n < min_points:
        raise MappingError(
            Reason.TOO_FEW_MARKERS,
            f"the scene camera and the robot camera share {len(shared)} marker(s) ({n} corners), "
            f"{min_points} corners are needed (scene camera saw {sorted(src)}, robot camera "
            f"{sorted(dst)}); put more markers where both can see them",
        )
    a = np.concatenate([src[i] for i in shared]).astype(np.float64)
    b = np.concatenate([dst[i] for i in shared]).astype(np.float64)
    H, inl = cv2.findHomography(a, b, cv2.RANSAC, ransac_px)
    if H is None or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
        raise MappingError(
            Reason.DEGENERATE_MARKERS,
            f"no homography fits the {n} shared marker corners (are the markers all in a line?)",
        )
    inl = inl.ravel().astype(bool)
    err = np.linalg.norm(map_points(H, a[inl]) - b[inl], axis=1)
    return Homography(H, shared, n, int(inl.sum()), float(np.sqrt(np.mean(err**2))) if inl.any() else float("nan"))


def camera_pose_from_markers(seen: dict, board: dict, K) -> np.ndarray | None:
    """T_board_cam of a camera from the markers it sees whose corners are known on the board
    (``board``: id -> (4, 3) corners, e.g. base_link coordinates of markers on the table);
    ``cv2.solvePnP`` on every seen corner. None with fewer than 4 known corners."""
    import cv2

    ids = sorted(set(seen) & set(board))
    if len(ids) < 1:
        return None
    obj = np.concatenate([board[i] for i in ids]).astype(np.float64)
    img = np.concatenate([seen[i] for i in ids]).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(
        obj, img, K.K, None, flags=cv2.SOLVEPNP_ITERATIVE if len(ids) > 1 else cv2.SOLVEPNP_IPPE
    )
    if not ok:
        return None
    return invert(make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel()))


def plane_homography(
    src: dict, dst: dict, board: dict, K_src, K_dst, height: float, min_points: int = MIN_POINTS
) -> Homography:
    """The homography induced by the plane ``height`` m above the marker plane (board z = 0 is the
    markers' plane, z up). With ``height`` 0 it is the seed's marker-plane homography; above it,
    each camera's pose is found from the markers (the seed's footnote [L2166-L2168]: the pose of
    each camera relative to the plane gives the pose of one relative to the other), points of
    the raised plane are projected into both images and the homography is fitted to them."""
    import cv2

    base = fit_homography(src, dst, min_points)  # also checks there is enough to work with
    if height == 0.0:
        return base
    T_s, T_d = camera_pose_from_markers(src, board, K_src), camera_pose_from_markers(dst, board, K_dst)
    if T_s is None or T_d is None:
        raise MappingError(
            Reason.MARKERS_UNKNOWN,
            "the markers seen are not on the known board; cannot raise the mapping plane (use height 0)",
        )
    pts = np.concatenate([board[i] for i in base.marker_ids]).astype(float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 5), np.linspace(lo[1], hi[1], 5))
    plane = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, pts[:, 2].mean() + height)], 1)

    def proj(T_board_cam, K):
        c = transform_points(invert(T_board_cam), plane)
        return np.stack([K.fx * c[:, 0] / c[:, 2] + K.cx, K.fy * c[:, 1] / c[:, 2] + K.cy], 1), c[:, 2]

    a, za = proj(T_s, K_src)
    b, zb = proj(T_d, K_dst)
    ok = (za > 0) & (zb > 0)
    H, _ = cv2.findHomography(a[ok], b[ok], 0)
    if H is None:
        raise MappingError(Reason.DEGENERATE_MARKERS, "no homography for the raised plane")
    return Homography(H, base.marker_ids, base.n_points, base.n_inliers, base.rms_px)


def gaze_ray_segment(src: dict, dst: dict, board: dict, K_src, K_dst, scene_px, top_m: float) -> np.ndarray:
    """(2, 2) robot-image pixels of the gaze ray's stretch between the marker plane and the plane
    ``top_m`` above it: where the gaze, looking down, could have met an object standing on the
    table. Each camera's pose comes from the markers it sees (``camera_pose_from_markers``), as for
    ``plane_homography``; a perspective camera sees a 3D segment as a 2D segment, so the two
    end points say it all. The seed's one mapped point [SYN L906-L907] is the point of this
    stretch at the mapping plane's height; the stretch is our addition for the parallax the seed
    does not discuss (the gaze on an object's top maps behind it). Raises MappingError."""
    px = np.asarray(scene_px, float).reshape(2)
    if not np.all(np.isfinite(px)):
        raise MappingError(Reason.NO_GAZE_POINTS, "the gaze pixel is not finite; look at the object again")
    T_s, T_d = camera_pose_from_markers(src, board, K_src), camera_pose_from_markers(dst, board, K_dst)
    if T_s is None or T_d is None:
        raise MappingError(
            Reason.MARKERS_UNKNOWN,
            "the camera poses cannot be found from the markers seen (none of them is on the known board)",
        )
    z0 = float(np.mean([np.asarray(c, float)[:, 2].mean() for c in board.values()]))
    o = T_s[:3, 3]
    d = T_s[:3, :3] @ np.array([(px[0] - K_src.cx) / K_src.fx, (px[1] - K_src.cy) / K_src.fy, 1.0])
    if d[2] >= -1e-9 or o[2] <= z0:
        raise MappingError(
            Reason.GAZE_NOT_ON_TABLE,
            "the gaze does not look down at the table the markers lie on; look at an object on the table",
        )
    # the ray's parameter at the marker plane and at top_m above it (the near end clipped to the eye)
    t = np.array([(z0 - o[2]) / d[2], max((z0 + max(float(top_m), 0.0) - o[2]) / d[2], 0.0)])
    c = transform_points(invert(T_d), o + t[:, None] * d)
    if np.any(c[:, 2] <= 1e-6):
        raise MappingError(
            Reason.GAZE_BEHIND_ROBOT_CAMERA,
            "the gaze ray passes behind the robot camera; look at an object the robot can see",
        )
    return np.stack([K_dst.fx * c[:, 0] / c[:, 2] + K_dst.cx, K_dst.fy * c[:, 1] / c[:, 2] + K_dst.cy], 1)


def map_points(H: np.ndarray, points) -> np.ndarray:
    """Pixels (N, 2) through the homography (``cv2.perspectiveTransform``); NaN stays NaN."""
    import cv2

    p = np.asarray(points, float).reshape(-1, 2)
    out = np.full_like(p, np.nan)
    ok = np.all(np.isfinite(p), axis=1)
    if ok.any():
        out[ok] = cv2.perspectiveTransform(p[ok].reshape(-1, 1, 2), np.asarray(H, float)).reshape(-1, 2)
    return out


def gaze_pixels(directions_headset: np.ndarray, T_headset_cam: np.ndarray, K) -> np.ndarray:
    """Gaze directions (N, 3, headset frame) as pixels of the headset's scene camera, the way a
    head-mounted eye tracker reports gaze (Pupil: 2D gaze on the world camera). The camera sits at
    the eye (no eye-camera parallax); directions behind it or outside the image give NaN."""
    d = np.asarray(directions_headset, float).reshape(-1, 3)
    R = np.asarray(T_headset_cam, float)[:3, :3]
    c = d @ R  # = (R.T @ d.T).T: into the camera's optical frame
    out = np.full((len(d), 2), np.nan)
    ok = np.all(np.isfinite(c), axis=1) & (c[:, 2] > 1e-6)
    u = K.fx * c[ok, 0] / c[ok, 2] + K.cx
    v = K.fy * c[ok, 1] / c[ok, 2] + K.cy
    inside = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    idx = np.flatnonzero(ok)[inside]
    out[idx, 0], out[idx, 1] = u[inside], v[inside]
    return out


def map_gaze(
    scene_image: np.ndarray,
    robot_image: np.ndarray,
    scene_pixels,
    dictionary: str = DICTIONARY,
    min_points: int = MIN_POINTS,
):
    """Markers in both images -> homography -> the gaze pixels in the robot image.
    Returns (robot pixels (N, 2), Homography)."""
    h = fit_homography(detect_markers(scene_image, dictionary), detect_markers(robot_image, dictionary), min_points)
    return h.map(scene_pixels), h
