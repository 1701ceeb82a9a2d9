"""Fault injection for the simulated robot, driven by a scenario's ``faults:`` block.

Each fault wraps one port of the sim backend (the tree sees only the ports, as ever) or the disk:

    faults:
      gaze_nan_rate: 0.2            # fraction of gaze samples that come as NaN (flagged valid, as a bad driver does)
      gaze_dropouts: [[3, 5]]       # sim-time windows [s] with no gaze samples at all
      calibration_stuck_after_s: 8  # the calibration stops updating then (its stamp ages)
      calibration_lag_s: 0.5        # every calibration arrives this late
      camera_drop_rate: 0.3         # captures (body and wrist) that return nothing
      camera_delay_rate: 0.2        # captures that return the previous frame again (its own stamp and pose)
      push_during_record_m: 0.05    # the object is pushed this far, 2 s into the first recording sweep
      ik_fail_rate: 0.3             # IK calls that find no solution
      arm_stop_motions: [2]         # these motions (counted from 1 per session: 1 the approach, 2 the sweep, ...)
      arm_stop_at: 0.5              # stop there (fraction of the motion) with a protective stop
      disk_quota_mb: 2              # writes beyond this fail with "No space left on device"
      seed: 0

Person faults (rejecting, silence, invalid names) are the scenario's ``teach:`` items (``rejects``,
``silent``, ``name: [...]``); the process being killed is done from outside (``bench.faults``).
"""

from __future__ import annotations

import errno
from typing import Annotated

import numpy as np
from pydantic import Field

from gazeteach import storage
from gazeteach.config import ConfigError, make, section, setting, setting_factory
from gazeteach.ports import BackendView
from gazeteach.types import GazeBatch, MotionState


class FaultError(ConfigError):
    """A faults block that cannot be used; the message names the fault and why."""


Rate = Annotated[float, Field(ge=0, le=1)]


@section
class FaultConfig:
    gaze_nan_rate: Rate = setting(0.0, "fraction of gaze samples that come as NaN (flagged valid)")
    gaze_dropouts: list[tuple[float, float]] = setting_factory(list, "sim-time windows [start, end] s with no gaze")
    calibration_stuck_after_s: Annotated[float, Field(allow_inf_nan=True)] = setting(
        float("inf"), "s; the calibration stops updating then (inf: never)", ge=0
    )
    calibration_lag_s: float = setting(0.0, "s; every calibration arrives this late", ge=0)
    camera_drop_rate: Rate = setting(0.0, "captures (body and wrist) that return nothing")
    camera_delay_rate: Rate = setting(0.0, "captures that return the previous frame again")
    push_during_record_m: float = setting(0.0, "m the object is pushed, 2 s into the first recording sweep", ge=0)
    ik_fail_rate: Rate = setting(0.0, "IK calls that find no solution")
    arm_stop_motions: list[Annotated[int, Field(ge=1)]] = setting_factory(
        list, "these motions (counted from 1 per session) stop with a protective stop"
    )
    arm_stop_at: float = setting(0.5, "the fraction of the motion where it stops", gt=0, le=1)
    disk_quota_mb: float = setting(0.0, "MB; writes beyond this fail with 'No space left on device' (0: none)", ge=0)
    seed: int = setting(0, "the faults' own random stream", ge=0)

    @staticmethod
    def from_dict(d: dict, where: str = "faults") -> "FaultConfig":
        c = make(FaultConfig, d, where, error=FaultError)
        for w in c.gaze_dropouts:
            if not w[0] < w[1]:
                raise FaultError(f"{where}: gaze_dropouts: windows [start, end] in seconds, start first; got {list(w)}")
        return c

    def any(self) -> bool:
        return self != FaultConfig(seed=self.seed)


class _Wrap:
    def __init__(self, inner):
        self._inner = inner

    def __getattr__(self, name):
        return getattr(self._inner, name)


class FaultyGaze(_Wrap):
    def __init__(self, inner, cfg: FaultConfig, rng):
        super().__init__(inner)
        self.cfg, self.rng = cfg, rng
        self.samples = self.nan_samples = 0  # what was delivered, and how much of it was NaN flagged valid

    def read(self) -> GazeBatch:
        batch = self._inner.read()
        keep = np.ones(len(batch), bool)
        for a, b in self.cfg.gaze_dropouts:
            keep &= ~((batch.t >= a) & (batch.t < b))
        b = batch.select(keep)
        nan = self.rng.random(len(b)) < self.cfg.gaze_nan_rate
        b.direction[nan] = np.nan
        if b.hit is not None:
            b.hit[nan] = np.nan
        b.valid[nan] = True  # a driver that flags NaN as valid: the tree must not trust the flag
        self.samples += len(b)
        self.nan_samples += int(nan.sum())
        return b


class FaultyCalibration(_Wrap):
    def __init__(self, inner, cfg: FaultConfig, clock):
        super().__init__(inner)
        self.cfg, self.clock, self._stuck = cfg, clock, None

    def headset_to_base(self):
        now = self.clock.now()
        if now >= self.cfg.calibration_stuck_after_s:
            return self._stuck
        est = self._inner.headset_to_base()
        if est is not None and self.cfg.calibration_lag_s > 0:
            est.stamp -= self.cfg.calibration_lag_s
        self._stuck = est
        return est


class FaultyCamera(_Wrap):
    def __init__(self, inner, cfg: FaultConfig, rng):
        super().__init__(inner)
        self.cfg, self.rng, self._last = cfg, rng, None
        self.drops = self.repeats = 0  # captures that returned nothing, and the previous frame again

    def capture(self):
        r = self.rng.random()
        if r < self.cfg.camera_drop_rate:
            self.drops += 1
            return None
        if r < self.cfg.camera_drop_rate + self.cfg.camera_delay_rate and self._last is not None:
            self.repeats += 1
            return self._last
        self._last = self._inner.capture()
        return self._last


class FaultyArm(_Wrap):
    """IK failures, protective stops part way, and a push of the object during the first sweep."""

    PUSH_AFTER_S = 2.0

    def __init__(self, inner, cfg: FaultConfig, rng, world, clock, target):
        super().__init__(inner)
        self.cfg, self.rng, self.world, self.clock, self.target = cfg, rng, world, clock, target
        self._motions, self._stopped = 0, None
        self.stops = 0
        self._push_at, self.pushed = None, False

    def ik(self, T_base_ee, seed, restarts: int = 10):
        if self.rng.random() < self.cfg.ik_fail_rate:
            return None
        return self._inner.ik(T_base_ee, seed, restarts)

    def execute(self, trajectory):
        self._motions += 1
        self._stopped = None
        if self._motions == 2 and self.cfg.push_during_record_m > 0 and not self.pushed:
            self._push_at = self.clock.now() + self.PUSH_AFTER_S  # the second motion of a dialogue: the sweep
        return self._inner.execute(trajectory)

    def motion(self) -> MotionState:
        if self._stopped is not None:
            return self._stopped
        m = self._inner.motion()
        if self._push_at is not None and self.clock.now() >= self._push_at:
            self._push_at, self.pushed = None, True
            name = self.target()
            if name is not None:
                push_object(self.world, name, self.cfg.push_during_record_m, self.rng)
        if m.running and self._motions in self.cfg.arm_stop_motions and m.progress >= self.cfg.arm_stop_at:
            self.stops += 1
            self.cfg.arm_stop_motions = [k for k in self.cfg.arm_stop_motions if k != self._motions]
            self._inner.cancel()
            self._stopped = MotionState(
                False,
                m.progress,
                error=f"protective stop at {100 * m.progress:.0f} % of the motion (joint 4 torque limit)",
            )
            return self._stopped
        return m

    def cancel(self):
        self._stopped = None
        return self._inner.cancel()


def push_object(world, name: str, distance_m: float, rng):
    p = world.p
    uid = world.objects[name].uid
    pos, orn = p.getBasePositionAndOrientation(uid, physicsClientId=world.cid)
    a = rng.uniform(0, 2 * np.pi)
    p.resetBasePositionAndOrientation(
        uid, [pos[0] + distance_m * np.cos(a), pos[1] + distance_m * np.sin(a), pos[2]], orn, physicsClientId=world.cid
    )


class DiskQuota:
    """Every write of the session directory counted; past the quota they fail as a full disk does."""

    def __init__(self, limit_bytes: int):
        self.limit, self.used = int(limit_bytes), 0

    def __call__(self, path: str, n: int):
        if self.used + n > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device (fault injection)", path)
        self.used += n


def with_faults(backend, cfg: FaultConfig):
    """``backend`` seen through the faults ``cfg`` names (a gazeteach.ports.BackendView; the
    backend itself when it names none). Pushing the object needs the sim's ground truth."""
    rng = np.random.default_rng(cfg.seed)
    ports = {}
    if cfg.gaze_nan_rate > 0 or cfg.gaze_dropouts:
        ports["gaze"] = FaultyGaze(backend.gaze, cfg, rng)
    if cfg.calibration_stuck_after_s < float("inf") or cfg.calibration_lag_s > 0:
        ports["calibration"] = FaultyCalibration(backend.calibration, cfg, backend.clock)
    if cfg.camera_drop_rate > 0 or cfg.camera_delay_rate > 0:
        ports["body_camera"] = FaultyCamera(backend.body_camera, cfg, rng)
        ports["wrist_camera"] = FaultyCamera(backend.wrist_camera, cfg, rng)
    if cfg.ik_fail_rate > 0 or cfg.arm_stop_motions or cfg.push_during_record_m > 0:
        truth = backend.capability("ground_truth")
        if truth is None and cfg.push_during_record_m > 0:
            raise FaultError("faults.push_during_record_m moves a simulated object: the backend has no ground_truth")
        ports["arm"] = FaultyArm(
            backend.arm,
            cfg,
            rng,
            truth and truth.world,
            backend.clock,
            lambda: truth.intended_object(truth.person.index),
        )
    on_close = None
    if cfg.disk_quota_mb > 0:
        storage.set_write_check(DiskQuota(int(cfg.disk_quota_mb * 2**20)))

        def on_close():
            storage.set_write_check(None)  # a disk-quota fault ends with its session

    return BackendView(backend, on_close=on_close, **ports) if ports or on_close else backend
