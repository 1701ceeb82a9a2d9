"""The headset: its calibration to the robot, the box it draws in AR, its scene camera and its
spatial mesh (where its own gaze rays hit the world).

Everything it reports is in its world frame, the head's rest pose (``Head.T_base_headset``); the
calibration maps that frame to base_link with an error drawn per session.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from gazeteach.geometry import axis_angle, box_corners, look_at, make_pose, transform_points

from ..world import CameraSpec, SimWorld
from .config import PersonConfig
from .head import Head

SPATIAL_MESH_SUPERSAMPLE = 4  # renders per mesh cell and axis, averaged (Headset._spatial_mesh)


def calibration_error(cfg: PersonConfig, rng: np.random.Generator) -> np.ndarray:
    """The calibration's error, a pose of ``calibration_error_m`` and ``calibration_error_deg`` in
    directions drawn from ``rng``."""
    axis = rng.normal(size=3)
    terr = rng.normal(size=3)
    return make_pose(
        axis_angle(axis, np.radians(cfg.calibration_error_deg)), cfg.calibration_error_m * terr / np.linalg.norm(terr)
    )


class Headset:
    def __init__(self, world: SimWorld, cfg: PersonConfig, head: Head, T_calibration_error: np.ndarray):
        self.world, self.cfg, self.head = world, cfg, head
        self.T_calibration_error = T_calibration_error
        # scene camera in the headset frame (x fwd, y left, z up): optical z along the pitched-down
        # forward direction, image x to the right (-y), image y down
        a = np.radians(cfg.scene_camera_pitch_deg)
        zc = np.array([np.cos(a), 0.0, -np.sin(a)])
        xc = np.array([0.0, -1.0, 0.0])
        self.T_headset_scene = make_pose(np.stack([xc, np.cross(zc, xc), zc], 1), [0.0, 0.0, 0.0])
        self._mesh = None  # (time built, world revision, the ray-casting scene)

    @property
    def T_base_headset(self) -> np.ndarray:
        return self.head.T_base_headset

    # ------------------------------------------------------------ calibration and AR
    @property
    def W_calibration(self) -> np.ndarray:
        """The calibration's error as a motion of base_link: its estimate of base_link is
        W^-1 x the true one (T_base_headset_est = W T_base_headset)."""
        return self.T_base_headset @ self.T_calibration_error @ np.linalg.inv(self.T_base_headset)

    def calibration(self, now: float):
        """(T_base_headset estimate, stamp) once the calibration is done, else None."""
        if now < self.cfg.calibration_delay_s:
            return None
        stamp = np.floor(now * self.cfg.calibration_rate_hz) / self.cfg.calibration_rate_hz
        return self.T_base_headset @ self.T_calibration_error, float(stamp)

    def box_in_ar(self, lo, hi):
        """Where the person sees a base_link box the headset draws: the headset places it by its
        calibration estimate, so the true base_link sees it moved by W^-1 (its corners' AABB)."""
        seen = transform_points(np.linalg.inv(self.W_calibration), box_corners(lo, hi))
        return seen.min(0), seen.max(0)

    # ------------------------------------------------------------ scene camera
    def scene_view(self):
        """The headset scene camera's image now: (rgb, depth, seg, intrinsics, T_headset_cam, T_base_cam).
        Depth and seg are for benchmarks' ground truth only."""
        spec = self.cfg.scene_camera
        T_headset_cam = self.head.pose(self.world.time) @ self.T_headset_scene
        T = self.T_base_headset @ T_headset_cam
        rgb, depth, seg = self.world.render(T, spec)
        return rgb, depth, seg, spec.intrinsics, T_headset_cam, T

    # ------------------------------------------------------------ spatial mesh
    def _spatial_mesh(self, now: float):
        """The headset's spatial mesh (a DepthMeshScene in base_link), rebuilt every
        ``spatial_mesh_update_s`` when the scene changed: a depth image from the head's rest pose at
        one pixel per mesh cell, triangulated."""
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

    def scene_hits(self, base_o, base_d, now: float):
        """Where the headset finds the reported rays (base_link) meeting its spatial mesh, in the
        headset frame (NaN: no hit, or an invalid sample); None without a mesh."""
        if not self.cfg.spatial_mesh_tris_per_m3:
            return None
        o, d = np.asarray(base_o, float), np.asarray(base_d, float)
        hit = np.full(o.shape, np.nan)
        ok = np.all(np.isfinite(d), axis=1)
        if ok.any():
            hit[ok] = self._spatial_mesh(now).cast(o[ok], d[ok])
        return transform_points(np.linalg.inv(self.T_base_headset), hit)
