"""FK, verified IK and collision checks of a URDF arm in a private pybullet client (DIRECT, no
GUI), shared by the simulated robot and the ROS backend (which has no MoveIt FK/collision calls
to make per candidate pose: the arc planner tests dozens of poses per box).

pybullet is imported when a ``UrdfKinematics`` is built, not with this module.
"""

from __future__ import annotations

import threading

import numpy as np

from . import urdf as urdf_file
from .geometry import rotation_angle


class KinematicsError(RuntimeError):
    pass


def fallback_limits(vmax) -> tuple[np.ndarray, np.ndarray]:
    """(acceleration, jerk) limits for an arm whose description gives only velocities (a URDF has
    no acceleration or jerk limits): 2 x and 20 x the velocity limit per joint (our choice: below
    every datasheet we know, e.g. the Panda's 3.4-7.7 x and 1700-3800 x; trajectories then use a
    fraction, trajectory.*_scale)."""
    vmax = np.asarray(vmax, float)
    return 2.0 * vmax, 20.0 * vmax


class UrdfKinematics:
    """The robot (fixed base at the origin of base_link), a table box and obstacle boxes.

    ``joints``: joint names or indices (default: every revolute/prismatic joint); ``ee_link``: a
    link name or index. Thread-safe (one lock): IK runs in the planner's worker thread."""

    def __init__(self, urdf: str, joints=None, ee_link=None, table: tuple | None = None):
        import pybullet as p
        import pybullet_data

        self.p = p
        self.cid = p.connect(p.DIRECT)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.cid)
        try:
            self.robot = urdf_file.load(p, self.cid, urdf)
        except p.error as e:
            p.disconnect(physicsClientId=self.cid)
            raise KinematicsError(f"cannot load the robot URDF {urdf!r} ({e}); give a readable URDF file") from None
        info = urdf_file.joints(p, self.cid, self.robot)
        n = len(info)
        by_name = {j.name: j.index for j in info}
        links = urdf_file.links(info)
        if joints is None:
            self.joints = [j.index for j in info if j.kind in ("revolute", "prismatic")]
        else:
            missing = [j for j in joints if not isinstance(j, (int, np.integer)) and j not in by_name]
            if missing:
                raise KinematicsError(f"the URDF {urdf} has no joints {missing}; it has {sorted(by_name)}")
            self.joints = [int(j) if isinstance(j, (int, np.integer)) else by_name[j] for j in joints]
        if ee_link is None:
            self.ee_link = n - 1
        elif isinstance(ee_link, (int, np.integer)):
            self.ee_link = int(ee_link)
        elif ee_link in links:
            self.ee_link = links[ee_link]
        else:
            raise KinematicsError(f"the URDF {urdf} has no link {ee_link!r}; it has {sorted(links)}")
        # IK solves for every movable joint; remember where ours sit in that vector
        movable = [j.index for j in info if j.movable]
        self._ik_index = [movable.index(j) for j in self.joints]
        self.lower = np.array([info[j].lower for j in self.joints])
        self.upper = np.array([info[j].upper for j in self.joints])
        self.max_velocity = np.array([info[j].max_velocity for j in self.joints])
        self.table = None
        if table is not None:
            lo, hi = (np.asarray(v, float) for v in table)
            self.table = self._box(lo, hi)
        self.obstacles: dict[str, int] = {}
        self.lock = threading.Lock()

    def _box(self, lo, hi):
        p = self.p
        half = np.maximum((hi - lo) / 2, 1e-3).tolist()
        return p.createMultiBody(
            0,
            p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.cid),
            -1,
            ((lo + hi) / 2).tolist(),
            physicsClientId=self.cid,
        )

    def _set(self, q):
        for j, v in zip(self.joints, q):
            self.p.resetJointState(self.robot, j, float(v), physicsClientId=self.cid)

    def fk(self, q) -> np.ndarray:
        with self.lock:
            self._set(q)
            return self._ee()

    def _ee(self):
        s = self.p.getLinkState(self.robot, self.ee_link, computeForwardKinematics=True, physicsClientId=self.cid)
        T = np.eye(4)
        T[:3, :3] = np.array(self.p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        T[:3, 3] = s[4]
        return T

    def verify(self, q, T, pos_tol, orn_tol_rad) -> bool:
        """Does q reach T (by FK) within the tolerances and the joint limits?"""
        E = self.fk(q)
        return bool(
            np.linalg.norm(E[:3, 3] - T[:3, 3]) <= pos_tol
            and rotation_angle(E[:3, :3].T @ T[:3, :3]) <= orn_tol_rad
            and np.all(q >= self.lower - 1e-6)
            and np.all(q <= self.upper + 1e-6)
        )

    def ik(self, T, seed, pos_tol, orn_tol_rad, restarts=10):
        """pybullet's damped-least-squares IK, iterated from the seed (library-facts §3.4: 100
        iterations, 1e-5 threshold, re-seeding), then verified by FK and joint limits."""
        from scipy.spatial.transform import Rotation

        p = self.p
        pos = T[:3, 3].tolist()
        orn = Rotation.from_matrix(T[:3, :3]).as_quat().tolist()
        with self.lock:
            self._set(seed)
            for _ in range(restarts):
                sol = p.calculateInverseKinematics(
                    self.robot,
                    self.ee_link,
                    pos,
                    orn,
                    maxNumIterations=100,
                    residualThreshold=1e-5,
                    physicsClientId=self.cid,
                )
                q = np.array([sol[k] for k in self._ik_index])
                self._set(q)
                E = self._ee()
                if (
                    np.linalg.norm(E[:3, 3] - T[:3, 3]) <= pos_tol
                    and rotation_angle(E[:3, :3].T @ T[:3, :3]) <= orn_tol_rad
                    and np.all(q >= self.lower - 1e-6)
                    and np.all(q <= self.upper + 1e-6)
                ):
                    return q
        return None

    def in_collision(self, q, margin) -> bool:
        p = self.p
        with self.lock:
            self._set(q)
            bodies = ([self.table] if self.table is not None else []) + list(self.obstacles.values())
            for body in bodies:
                if p.getClosestPoints(self.robot, body, margin, physicsClientId=self.cid):
                    return True
        return False

    def set_obstacle(self, name, lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        with self.lock:
            if name in self.obstacles:
                self.p.removeBody(self.obstacles.pop(name), physicsClientId=self.cid)
            self.obstacles[name] = self._box(lo, hi)

    def clear_obstacles(self):
        with self.lock:
            for uid in self.obstacles.values():
                self.p.removeBody(uid, physicsClientId=self.cid)
            self.obstacles.clear()

    def close(self):
        try:
            self.p.disconnect(physicsClientId=self.cid)
        except Exception:
            pass


class KinematicArm:
    """The Arm port's kinematic half, shared by the simulated and the ROS arm: delegates to
    ``self.kin`` (a UrdfKinematics) with the IK tolerances ``self.ik_pos_tol``, ``self.ik_orn_tol``."""

    kin: UrdfKinematics
    ik_pos_tol: float = 0.005  # m; IK verification (overridden by the planner's config)
    ik_orn_tol: float = float(np.radians(3.0))

    def fk(self, q):
        return self.kin.fk(q)

    def local_ik(self, T_base_ee, seed, restarts: int = 10):
        return self.kin.ik(T_base_ee, np.asarray(seed, float), self.ik_pos_tol, self.ik_orn_tol, restarts)

    def in_collision(self, q, margin: float = 0.015) -> bool:
        return self.kin.in_collision(q, margin)

    def set_obstacle(self, name, lo, hi):
        self.kin.set_obstacle(name, lo, hi)

    def clear_obstacles(self):
        self.kin.clear_obstacles()
