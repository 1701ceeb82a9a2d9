"""The PyBullet world: table, Franka Panda, body and wrist RGB-D cameras, procedural objects.

Frames: the world frame *is* ``base_link`` (the arm's base), z up, the table top at z = 0 in
front of the robot (+x). Physics runs in DIRECT mode at ``physics_hz`` and is stepped only by
``step(dt)``, i.e. on the simulated clock that the tree's ticks advance.
"""

from __future__ import annotations

import os
import pkgutil
from dataclasses import dataclass
from typing import Annotated, Literal

import cv2
import numpy as np
from pydantic import Field

from gazeteach import urdf as urdf_file
from gazeteach.config import section, setting, setting_factory
from gazeteach.geometry import Intrinsics, invert, look_at, make_pose, project, transform_points

from .meshes import write_obj
from .objects import DISTRACTORS, ObjectModel, make_object

PANDA_URDF = "franka_panda/panda.urdf"
PANDA_EE_LINK = 11  # panda_grasptarget (fixed to the hand)
# Park pose: arm swung to the robot's right (-y) and folded, out of the body camera's view of
# the table (our choice; checked by rendering the body camera).
PANDA_PARK = np.array([-1.9, 0.3, 0.0, -2.8, 0.0, 3.1, 0.785])
# Franka Panda datasheet limits (velocity from the URDF; acceleration and jerk from Franka's
# "robot and interface specifications"), used as the hard limits; trajectories use a fraction.
PANDA_VMAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
PANDA_AMAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
PANDA_JMAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])


class WorldError(ValueError):
    """A world (robot, park pose, limits) that cannot be built; the message names the setting."""


@section
class CameraSpec:
    width: int = setting(640, "px", gt=0)
    height: int = setting(480, "px", gt=0)
    vfov_deg: float = setting(50.0, "deg, vertical field of view", gt=0, lt=180)
    near: float = setting(0.1, "m, the renderer's near plane (the closest depth)", gt=0)
    far: float = setting(3.0, "m, its far plane", gt=0)

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_fov(self.width, self.height, self.vfov_deg)


Joints = tuple[float, ...] | None
Limits = tuple[Annotated[float, Field(gt=0)], ...] | None


@section
class WorldConfig:
    """The simulated world: table, cameras, the arm and what the robot does not know exactly. A
    validated section (gazeteach/config/base.py); a scenario's ``world:`` block sets the keys in
    ``sim.scenario.WORLD_KEYS``. Whether the arm's settings fit its URDF is ``SimWorld``'s check."""

    physics_hz: float = setting(240.0, "Hz, the physics step (pybullet's default, library-facts §3)", gt=0)
    table_x: tuple[float, float] = setting((0.25, 1.0), "m, the table top's extent in base_link")
    table_y: tuple[float, float] = setting((-0.55, 0.55), "m")
    table_color: tuple[float, float, float, float] = setting((0.72, 0.6, 0.45, 1.0), "RGBA in [0, 1]")
    # Body (head) camera ~1 m above the table, behind the arm, looking at the table centre
    body_eye: tuple[float, float, float] = setting(
        (-0.12, 0.0, 1.0),
        "m, base_link: the body camera, about 1 m up and 8 cm behind base_link (original system: Azure Kinect; "
        "anchors §4)",
    )
    body_target: tuple[float, float, float] = setting((0.62, 0.0, 0.0), "m, base_link: where it looks")
    body_camera: CameraSpec = setting_factory(lambda: CameraSpec(640, 480, 50.0, 0.1, 3.0), "the body camera")
    wrist_camera: CameraSpec = setting_factory(lambda: CameraSpec(320, 240, 45.0, 0.02, 2.0), "the wrist camera")
    robot_urdf: str = setting(PANDA_URDF, "any pybullet_data (or absolute) URDF of a fixed-base arm")
    arm_dof: int = setting(
        7, "the arm is the URDF's first arm_dof revolute joints (Panda, LBR iiwa: 7; xArm6: 6)", ge=1
    )
    ee_link: int | str | None = setting(
        None, "link (index or name) the wrist camera is on; None: panda_grasptarget, else the last"
    )
    park_q: Joints = setting(
        None,
        "rad; None: the Panda's (PANDA_PARK; sim/scenarios/*.yaml give other arms'); checked against the body "
        "camera's view",
    )
    ready_q: Joints = setting(
        None, "rad; hand high over the table (gazeteach.arc.ready_joints); None: the Panda's, or by IK"
    )
    joint_vmax: Limits = setting(
        None,
        "rad/s per joint; None: the Panda's datasheet, or for another arm the URDF's velocity",
    )
    joint_amax: Limits = setting(
        None, "rad/s^2 per joint; None: the Panda's, or gazeteach.kinematics.fallback_limits (a URDF has none)"
    )
    joint_jmax: Limits = setting(None, "rad/s^3 per joint; None: as joint_amax")
    renderer: Literal["tiny", "egl"] = setting("tiny", "tiny (CPU) or egl (Mesa/GPU through EGL)")
    markers: bool = setting(
        False,
        "ArUco markers flat on the table (IROS'20 gaze mapping, gazeteach.localisation.markers): off by default; "
        "`teach --segment-method proposals` and `bench localisation` put them down",
    )
    marker_size_m: float = setting(
        0.1,
        "m, the printed side incl. the white quiet zone (our choice: both cameras decode all 8 at 640x480 / "
        "800x600, measured)",
        gt=0,
    )
    # What the robot does not know exactly (issue 23; 0 = it knows its cameras exactly, the default).
    # Each is an error of this size in a direction drawn per session; the cameras render from the
    # true poses, the frames and the arm carry the estimates, and only those reach the algorithms.
    body_extrinsic_error_m: float = setting(
        0.0, "m, body camera -> base_link (imperfect: 2.1 mm, ROBOT_IMPERFECT)", ge=0
    )
    body_extrinsic_error_deg: float = setting(0.0, "deg (imperfect: 1.2 deg, ROBOT_IMPERFECT)", ge=0)
    body_calibration: Literal["independent", "shared_qr"] = setting(
        "independent",
        "independent: the body camera's estimate errs by the error above alone; shared_qr: it is also off by the "
        "headset calibration's error, as when both come from the headset seeing the QR code on the robot's base "
        "[seed L2780-2800] (the box the person sees in AR then shows only the camera's own error)",
    )
    depth_model: Literal["exact", "d435"] = setting(
        "exact",
        "the body and wrist depth images: exact (the renderer's) or d435 (RealSense D435 noise, dark-surface and "
        "edge dropouts, flying pixels; sim/depth.py)",
    )
    hand_eye_error_m: float = setting(
        0.0,
        "m, the wrist camera in the end-effector frame (imperfect: 2 mm, our choice: hand-eye calibration "
        "residuals of a few mm and tenths of a degree)",
        ge=0,
    )
    hand_eye_error_deg: float = setting(0.0, "deg (imperfect: 0.3 deg)", ge=0)


# world.preset imperfect: the robot's camera errors above, on
ROBOT_IMPERFECT = {
    # the seed's camera->robot error (3 mm, 1.7 deg [seed L2963-2979]) comes from two QR observations by the
    # headset, the base's and the camera's [seed L2780-2800]: the base's is the headset calibration's error,
    # shared (body_calibration shared_qr); the camera's own share here is half the variance (our choice)
    "body_calibration": "shared_qr",
    "body_extrinsic_error_m": 0.0021,
    "body_extrinsic_error_deg": 1.2,
    "hand_eye_error_m": 0.002,
    "hand_eye_error_deg": 0.3,
}


@dataclass
class SimObject:
    name: str
    uid: int
    class_name: str
    model: ObjectModel | None  # None for pybullet_data distractors
    distractor: bool


class SimWorld:
    def __init__(self, cfg: WorldConfig | None = None):
        import pybullet as p
        import pybullet_data

        self.p = p
        self.cfg = cfg or WorldConfig()
        self.cid = p.connect(p.DIRECT)
        self._renderer = p.ER_TINY_RENDERER
        if self.cfg.renderer == "egl":
            egl = pkgutil.get_loader("eglRenderer")
            p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.cid)
            self._renderer = p.ER_BULLET_HARDWARE_OPENGL
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.cid)
        p.setGravity(0, 0, -9.81, physicsClientId=self.cid)
        p.setTimeStep(1.0 / self.cfg.physics_hz, physicsClientId=self.cid)
        self.time = 0.0
        self._step_residual = 0.0
        self.revision = 0  # counts physics steps: equal revisions, an unchanged scene
        self._rest_poses, self._still, self._arm_cmd = None, 0, None
        self.objects: dict[str, SimObject] = {}
        self._build_static()
        try:
            self._load_arm()
        except WorldError:
            self.close()  # no client left behind by a world that could not be built
            raise
        self.set_arm(self.park_q)
        for j in self.finger_joints:
            p.resetJointState(self.robot, j, 0.02, physicsClientId=self.cid)
        # T_ee_cam: the wrist camera 1 cm in front of the grasp target, looking along the gripper
        # axis, image "down" = hand +x (library-facts §3.2).
        self.T_ee_cam = make_pose(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0, 0, 0.01])
        self.T_base_body = look_at(self.cfg.body_eye, self.cfg.body_target)
        self.markers: dict[int, np.ndarray] = {}
        if self.cfg.markers:
            self.add_markers()

    # ---------------------------------------------------------------- scene
    def _build_static(self):
        p, c = self.p, self.cid
        x0, x1 = self.cfg.table_x
        y0, y1 = self.cfg.table_y
        half = [(x1 - x0) / 2, (y1 - y0) / 2, 0.02]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=self.cfg.table_color, physicsClientId=c)
        self.table = p.createMultiBody(0, col, vis, [(x0 + x1) / 2, (y0 + y1) / 2, -0.02], physicsClientId=c)
        floor = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[3, 3, 0.01], rgbaColor=[0.45, 0.45, 0.5, 1], physicsClientId=c
        )
        self.floor = p.createMultiBody(
            0,
            p.createCollisionShape(p.GEOM_BOX, halfExtents=[3, 3, 0.01], physicsClientId=c),
            floor,
            [0, 0, -0.76],
            physicsClientId=c,
        )
        ped = [0.1, 0.1, 0.37]
        self.pedestal = p.createMultiBody(
            0,
            p.createCollisionShape(p.GEOM_BOX, halfExtents=ped, physicsClientId=c),
            p.createVisualShape(p.GEOM_BOX, halfExtents=ped, rgbaColor=[0.3, 0.3, 0.32, 1], physicsClientId=c),
            [0, 0, -0.38],
            physicsClientId=c,
        )

    @property
    def table_top_z(self) -> float:
        return 0.0

    def marker_layout(self):
        """Where the markers lie: 8 along the table's rim, clear of the arm's base (id, x, y)."""
        x0, x1 = self.cfg.table_x
        y0, y1 = self.cfg.table_y
        m = self.cfg.marker_size_m / 2 + 0.01
        xs, ys = (x0 + 0.12, (x0 + x1) / 2, x1 - m), (y0 + m, y1 - m)
        spots = [
            (xs[0], ys[0]),
            (xs[0], ys[1]),
            (xs[1], ys[0]),
            (xs[1], ys[1]),
            (xs[2], ys[0]),
            (xs[2], ys[1]),
            (xs[2], (y0 + y1) / 2 - 0.2),
            (xs[2], (y0 + y1) / 2 + 0.2),
        ]
        return [(i, x, y) for i, (x, y) in enumerate(spots)]

    def add_markers(self):
        """Textured quads (pybullet's renderers sample the texture by the OBJ's UVs) 0.5 mm above
        the table; ``self.markers`` keeps each marker's 4 corners in base_link, in OpenCV's order."""
        import cv2

        from gazeteach.localisation.markers import marker_image

        from .meshes import mesh_cache_dir

        p, c = self.p, self.cid
        s = self.cfg.marker_size_m
        quad = os.path.join(mesh_cache_dir(), f"marker_quad_{s:.4f}.obj")
        if not os.path.exists(quad):
            h = s / 2
            txt = (
                f"v {-h} {-h} 0\nv {h} {-h} 0\nv {h} {h} 0\nv {-h} {h} 0\n"
                "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n"
            )
            tmp = f"{quad}.{os.getpid()}.tmp"
            with open(tmp, "w") as fh:
                fh.write(txt)
            os.replace(tmp, quad)
        side, border = 120, 24  # texture: 6 bits of 20 px + the quiet zone
        inner = s * side / (side + 2 * border)
        for mid, x, y in self.marker_layout():
            png = os.path.join(mesh_cache_dir(), f"aruco4x4_{mid}.png")
            if not os.path.exists(png):
                tmp = f"{png}.{os.getpid()}.png"
                cv2.imwrite(tmp, cv2.cvtColor(marker_image(mid, side, border), cv2.COLOR_GRAY2RGB))
                os.replace(tmp, png)
            vis = p.createVisualShape(p.GEOM_MESH, fileName=quad, physicsClientId=c)
            uid = p.createMultiBody(0, -1, vis, [x, y, 0.0005], physicsClientId=c)
            p.changeVisualShape(
                uid,
                -1,
                textureUniqueId=p.loadTexture(png, physicsClientId=c),
                rgbaColor=[1, 1, 1, 1],
                physicsClientId=c,
            )
            h = inner / 2
            # the texture's top row lies at +y (v = 1): OpenCV's top-left corner is (-h, +h)
            self.markers[mid] = np.array(
                [[x - h, y + h, 0.0005], [x + h, y + h, 0.0005], [x + h, y - h, 0.0005], [x - h, y - h, 0.0005]]
            )

    def add_object(self, name: str, class_name: str, instance: int, xy, yaw: float = 0.0, model=None) -> SimObject:
        """A procedural object (``model``: an ObjectModel made elsewhere, e.g. objects.rock)."""
        if name in self.objects:
            raise ValueError(f"object name {name!r} is used twice in the scene")
        p, c = self.p, self.cid
        model = model if model is not None else make_object(class_name, instance)
        files = [write_obj(m) for m in model.visual]
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_MESH] * len(files),
            fileNames=files,
            rgbaColors=[list(col) for col in model.colors],
            physicsClientId=c,
        )
        cfiles = [write_obj(m) for m in model.collision]
        col = p.createCollisionShapeArray(shapeTypes=[p.GEOM_MESH] * len(cfiles), fileNames=cfiles, physicsClientId=c)
        orn = p.getQuaternionFromEuler([0, 0, yaw])
        uid = p.createMultiBody(model.mass, col, vis, [xy[0], xy[1], 0.001], orn, physicsClientId=c)
        p.changeDynamics(uid, -1, lateralFriction=0.9, rollingFriction=0.002, spinningFriction=0.002, physicsClientId=c)
        if model.specular:  # glossy in the image too (its depth has no return: sim/depth.py)
            p.changeVisualShape(uid, -1, specularColor=[1.0, 1.0, 1.0], physicsClientId=c)
        obj = SimObject(name, uid, class_name, model, False)
        self.objects[name] = obj
        return obj

    def add_distractor(self, name: str, kind: str, xy, yaw: float = 0.0) -> SimObject:
        if kind not in DISTRACTORS:
            raise KeyError(f"unknown distractor {kind!r}; known: {', '.join(sorted(DISTRACTORS))}")
        p, c = self.p, self.cid
        f, scale = DISTRACTORS[kind]
        uid = p.loadURDF(
            f, [xy[0], xy[1], 0.05], p.getQuaternionFromEuler([0, 0, yaw]), globalScaling=scale, physicsClientId=c
        )
        lo, hi = p.getAABB(uid, physicsClientId=c)
        pos, orn = p.getBasePositionAndOrientation(uid, physicsClientId=c)
        p.resetBasePositionAndOrientation(uid, [pos[0], pos[1], pos[2] - lo[2] + 0.001], orn, physicsClientId=c)
        obj = SimObject(name, uid, f"distractor:{kind}", None, True)
        self.objects[name] = obj
        return obj

    def settle(self, seconds: float = 0.5):
        """Let dropped objects come to rest (not on the session clock)."""
        for _ in range(int(seconds * self.cfg.physics_hz)):
            self.p.stepSimulation(physicsClientId=self.cid)

    # ---------------------------------------------------------------- time
    # A world at rest is not integrated: once every object has moved less than these speeds for
    # REST_STEPS physics steps with the arm holding still, step() advances the clock and poses the arm
    # but steps no physics, as long as the arm stays REST_CLEARANCE_M clear of every object (the arm
    # is posed kinematically: what it does not touch stays where it lies). This is Bullet's own
    # sleeping with far stricter thresholds (its default: 0.8 m/s). Integrating such a world changes
    # nothing and cost 0.23-0.36 ms a step (measured), a core's 9 % at 10 ticks/s, taken from the
    # training and rendering beside it. The arm coming near an object, an object added, or one moved
    # from outside (a pose that differs) wakes it.
    REST_LIN_M_S = 1e-3
    REST_ANG_RAD_S = 1e-2
    REST_STEPS = 24  # 0.1 s at 240 Hz
    REST_CLEARANCE_M = 0.03  # beyond Bullet's contact breaking threshold (0.02 m)

    def step(self, dt: float, arm_q_at=None):
        """Advance the world by dt seconds. ``arm_q_at(t)`` gives commanded arm joints at sim time t."""
        h = 1.0 / self.cfg.physics_hz
        self._step_residual += dt
        if self._rest_poses is not None and self._rest_poses != self._object_poses():
            self._wake()  # someone moved an object by hand
        while self._step_residual >= h - 1e-12:
            self._step_residual -= h
            self.time += h
            q = arm_q_at(self.time) if arm_q_at is not None else None
            moved = q is not None and (self._arm_cmd is None or not np.array_equal(q, self._arm_cmd))
            if moved:
                self._arm_cmd = np.array(q, float)
                self.set_arm(self._arm_cmd)
                self.revision += 1
            if self._rest_poses is not None:
                if not moved or self._arm_clear():
                    continue
                self._wake()
            elif q is not None and not moved:
                self.set_arm(self._arm_cmd)  # held where commanded while physics runs
            self.p.stepSimulation(physicsClientId=self.cid)
            self.revision += 1
            self._still = self._still + 1 if not moved and self._objects_still() else 0
            if self._still >= self.REST_STEPS:
                self._rest_poses = self._object_poses()

    def _arm_clear(self) -> bool:
        p, c, d = self.p, self.cid, self.REST_CLEARANCE_M
        return not any(p.getClosestPoints(self.robot, o.uid, d, physicsClientId=c) for o in self.objects.values())

    def _object_poses(self) -> list:
        p, c = self.p, self.cid
        return [p.getBasePositionAndOrientation(o.uid, physicsClientId=c) for o in self.objects.values()]

    def _objects_still(self) -> bool:
        p, c = self.p, self.cid
        for o in self.objects.values():
            v, w = p.getBaseVelocity(o.uid, physicsClientId=c)
            if np.linalg.norm(v) > self.REST_LIN_M_S or np.linalg.norm(w) > self.REST_ANG_RAD_S:
                return False
        return True

    def _wake(self):
        self._rest_poses, self._still = None, 0

    @property
    def at_rest(self) -> bool:
        """True while the world is not integrated (nothing moves)."""
        return self._rest_poses is not None

    # ---------------------------------------------------------------- arm
    @property
    def is_panda(self) -> bool:
        return self.cfg.robot_urdf == PANDA_URDF

    def _load_arm(self):
        """The robot, its arm joints, wrist link, park pose and joint limits, each checked."""
        p, c, cfg = self.p, self.cid, self.cfg
        try:
            self.robot = urdf_file.load(p, c, cfg.robot_urdf)
        except p.error as e:
            raise WorldError(f"cannot load world.robot_urdf {cfg.robot_urdf!r} ({e}); give a URDF file") from None
        info = urdf_file.joints(p, c, self.robot)
        revolute = [j for j in info if j.kind == "revolute"]
        if len(revolute) < cfg.arm_dof or cfg.arm_dof < 6:
            raise WorldError(
                f"{cfg.robot_urdf} has {len(revolute)} revolute joints; world.arm_dof is {cfg.arm_dof} (an arm "
                "needs 6 or more to point its wrist camera)"
            )
        arm = revolute[: cfg.arm_dof]
        self.arm_joints = [j.index for j in arm]
        self.joint_names = [j.name for j in arm]
        self.finger_joints = [j.index for j in info if j.kind == "prismatic"]
        links = urdf_file.links(info)
        ee = cfg.ee_link if cfg.ee_link is not None else (PANDA_EE_LINK if self.is_panda else info[-1].index)
        if isinstance(ee, str):
            if ee not in links:
                raise WorldError(f"world.ee_link {ee!r} is not a link of {cfg.robot_urdf}; it has {sorted(links)}")
            ee = links[ee]
        if not 0 <= int(ee) < len(info):
            raise WorldError(f"world.ee_link {ee} is not a link index of {cfg.robot_urdf} (0..{len(info) - 1})")
        self.ee_link = int(ee)
        self.lower = np.array([j.lower for j in arm])
        self.upper = np.array([j.upper for j in arm])

        def per_joint(v, name):
            v = np.asarray(v, float)
            if v.shape != (cfg.arm_dof,) or not np.all(np.isfinite(v)):
                raise WorldError(
                    f"world.{name} needs {cfg.arm_dof} finite numbers (one per arm joint), got {v.tolist()}"
                )
            return v

        if cfg.park_q is None and not self.is_panda:
            raise WorldError(
                f"world.park_q is not set for {cfg.robot_urdf}: give the arm's park pose ({cfg.arm_dof} joint "
                "angles, rad), back and up, out of the body camera's view of the table"
            )
        self.park_q = per_joint(cfg.park_q if cfg.park_q is not None else PANDA_PARK, "park_q")
        for name, q in (("park_q", self.park_q), ("ready_q", cfg.ready_q)):
            if q is None:
                continue
            q = per_joint(q, name)
            out = np.flatnonzero((q < self.lower - 1e-6) | (q > self.upper + 1e-6))
            if len(out):
                raise WorldError(
                    f"world.{name} leaves the joint limits of {[self.joint_names[k] for k in out]} "
                    f"({np.round(self.lower[out], 3).tolist()} .. {np.round(self.upper[out], 3).tolist()})"
                )
        self.ready_q = per_joint(cfg.ready_q, "ready_q") if cfg.ready_q is not None else None
        from gazeteach.kinematics import fallback_limits

        datasheet = self.is_panda and cfg.arm_dof == 7 and cfg.joint_vmax is None
        vmax = (
            per_joint(cfg.joint_vmax, "joint_vmax")
            if cfg.joint_vmax is not None
            else (PANDA_VMAX if datasheet else np.array([j.max_velocity for j in arm], float))
        )
        if np.any(vmax <= 0):
            raise WorldError(
                f"{cfg.robot_urdf} gives no velocity limit for some of {self.joint_names}: set world.joint_vmax"
            )
        amax, jmax = (PANDA_AMAX, PANDA_JMAX) if datasheet else fallback_limits(vmax)
        amax = per_joint(cfg.joint_amax, "joint_amax") if cfg.joint_amax is not None else amax
        jmax = per_joint(cfg.joint_jmax, "joint_jmax") if cfg.joint_jmax is not None else jmax
        if np.any(amax <= 0) or np.any(jmax <= 0):
            raise WorldError("world.joint_amax and world.joint_jmax must be positive")
        self.vmax, self.amax, self.jmax = vmax.copy(), amax.copy(), jmax.copy()

    def set_arm(self, q):
        for j, v in zip(self.arm_joints, q):
            self.p.resetJointState(self.robot, j, float(v), physicsClientId=self.cid)

    def arm_q(self) -> np.ndarray:
        # one call for all joints: 6 us where a getJointState per joint took 20 us (measured), every tick
        states = self.p.getJointStates(self.robot, self.arm_joints, physicsClientId=self.cid)
        return np.array([s[0] for s in states])

    def link_pose(self, link: int) -> np.ndarray:
        s = self.p.getLinkState(self.robot, link, computeForwardKinematics=True, physicsClientId=self.cid)
        R = np.array(self.p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        return make_pose(R, s[4])

    def wrist_camera_pose(self) -> np.ndarray:
        return self.link_pose(self.ee_link) @ self.T_ee_cam

    # ---------------------------------------------------------------- rendering
    def scene_key(self) -> bytes:
        """What a render depends on besides the camera: every body's pose and joint angles, to a
        micrometre and a microradian (a pixel at 1 m spans 1.9 mm). Equal keys render alike."""
        p, c = self.p, self.cid
        parts = []
        for i in range(p.getNumBodies(physicsClientId=c)):
            uid = p.getBodyUniqueId(i, physicsClientId=c)
            pos, orn = p.getBasePositionAndOrientation(uid, physicsClientId=c)
            n = p.getNumJoints(uid, physicsClientId=c)
            q = [st[0] for st in p.getJointStates(uid, range(n), physicsClientId=c)] if n else []
            parts.append(np.round(np.array([uid, *pos, *orn, *q], float), 6).tobytes())
        return b"".join(parts)

    def render(self, T_base_cam: np.ndarray, spec: CameraSpec):
        """RGB (H,W,3 uint8), metric z-depth (H,W float32; 0 = beyond far), segmentation (uids)."""
        p = self.p
        K = spec.intrinsics
        W, H, n, f = spec.width, spec.height, spec.near, spec.far
        # pybullet samples pixel (i, j) half a pixel off our Intrinsics, which put pixel (i, j)'s centre at
        # (i + 0.5, j + 0.5) (backproject, mask_box): this principal point, shifted by (-0.5, +0.5) (image y
        # runs against OpenGL's), makes them agree. Measured on a rolled 64x48 view of the table
        # (tests/test_world_render.py): back-projected table pixels now 0 mm off its top, 2.3 mm (max)
        # unshifted; the headset's 4.5 cm spatial mesh had had the table 1.5 cm high.
        cx, cy = K.cx - 0.5, K.cy + 0.5
        proj = [
            2 * K.fx / W,
            0,
            0,
            0,
            0,
            2 * K.fy / H,
            0,
            0,
            1 - 2 * cx / W,
            2 * cy / H - 1,
            -(f + n) / (f - n),
            -1,
            0,
            0,
            -2 * f * n / (f - n),
            0,
        ]
        # OpenGL camera: looks down -z with y up = our optical frame rotated by diag(1,-1,-1).
        T_gl = T_base_cam @ np.diag([1.0, -1.0, -1.0, 1.0])
        view = invert(T_gl).T.reshape(-1).tolist()
        _, _, rgba, zbuf, seg = p.getCameraImage(
            W,
            H,
            view,
            proj,
            renderer=self._renderer,
            flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
            physicsClientId=self.cid,
        )
        rgba = np.asarray(rgba, np.uint8).reshape(H, W, 4)
        zbuf = np.asarray(zbuf, np.float64).reshape(H, W)
        depth = (f * n / (f - (f - n) * zbuf)).astype(np.float32)
        depth[zbuf >= 1.0 - 1e-7] = 0.0
        seg = np.asarray(seg, np.int64).reshape(H, W)
        uid = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        return np.ascontiguousarray(rgba[:, :, :3]), depth, uid

    def arm_occlusion(self) -> tuple[float, dict]:
        """What the arm, as it stands now, hides from the body camera: the share of the table top's
        image (its projected outline) that shows the robot, and per scene object the share of its
        image box that does."""
        spec = self.cfg.body_camera
        _, _, seg = self.render(self.T_base_body, spec)
        x0, x1 = self.cfg.table_x
        y0, y1 = self.cfg.table_y
        corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
        px, _ = project(transform_points(invert(self.T_base_body), corners), spec.intrinsics)
        table = np.zeros(seg.shape, np.uint8)
        cv2.fillPoly(table, [np.round(px).astype(np.int32)], 1)
        robot = seg == self.robot
        share = float((robot & table.astype(bool)).sum() / max(int(table.sum()), 1))
        per_object = {}
        for name in self.objects:
            lo, hi = self.object_aabb(name)
            box = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
            q, _ = project(transform_points(invert(self.T_base_body), box), spec.intrinsics)
            c0, r0 = np.clip(np.floor(q.min(0)).astype(int), 0, [seg.shape[1], seg.shape[0]])
            c1, r1 = np.clip(np.ceil(q.max(0)).astype(int), 0, [seg.shape[1], seg.shape[0]])
            area = max((r1 - r0) * (c1 - c0), 1)
            per_object[name] = float(robot[r0:r1, c0:c1].sum() / area)
        return share, per_object

    # ---------------------------------------------------------------- ground truth
    def object_pose(self, name: str) -> np.ndarray:
        pos, orn = self.p.getBasePositionAndOrientation(self.objects[name].uid, physicsClientId=self.cid)
        return make_pose(np.array(self.p.getMatrixFromQuaternion(orn)).reshape(3, 3), pos)

    def object_points(self, name: str) -> np.ndarray:
        """Exact model vertices in base_link (procedural objects only)."""
        obj = self.objects[name]
        if obj.model is None:
            raise ValueError(f"{name} is a distractor without a procedural model")
        return transform_points(self.object_pose(name), obj.model.points)

    def object_aabb(self, name: str):
        obj = self.objects[name]
        if obj.model is None:
            lo, hi = self.p.getAABB(obj.uid, physicsClientId=self.cid)
            return np.array(lo), np.array(hi)
        pts = self.object_points(name)
        return pts.min(axis=0), pts.max(axis=0)

    def move_object(self, name: str, xy) -> None:
        """Put an object elsewhere on the table (as a person does by hand), keeping its yaw."""
        p, uid = self.p, self.objects[name].uid
        pos, orn = p.getBasePositionAndOrientation(uid, physicsClientId=self.cid)
        p.resetBasePositionAndOrientation(uid, [float(xy[0]), float(xy[1]), pos[2]], orn, physicsClientId=self.cid)

    def uid_to_name(self) -> dict[int, str]:
        return {o.uid: n for n, o in self.objects.items()}

    def specular_mask(self, seg: np.ndarray) -> np.ndarray:
        """The pixels of a segmentation image (render's) that show a glossy object (ObjectModel.specular)."""
        uids = [o.uid for o in self.objects.values() if o.model is not None and o.model.specular]
        return np.isin(seg, uids) if uids else np.zeros(np.shape(seg), bool)

    def close(self):
        try:
            self.p.disconnect(physicsClientId=self.cid)
        except Exception:
            pass
