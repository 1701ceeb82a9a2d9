"""Plan Arc, trajectories, projection labels and a resumed recording (issue: multiperspective recording)."""

import os

import numpy as np
import pytest
from py_trees.common import Status

from app.report import label_iou_for
from app.session import build_session, finish_session
from gazeteach.arc import PlanningError, arc_radius, circle_camera_poses, plan_arc
from gazeteach.config import SessionConfig
from gazeteach.geometry import box_iou, mask_box
from gazeteach.labels import projection_roi
from gazeteach.segmentation import mirrored
from gazeteach.storage import complete_frames, read_json
from gazeteach.trajectory import limit_violations
from gazeteach.types import ObjectEstimate

from conftest import scenario_from
from fakes import run_until


def test_arc_camera_poses_look_at_the_centre_from_the_ring():
    c = np.array([0.5, 0.1, 0.05])
    az, poses = circle_camera_poses(c, 0.3, 45.0, 36, start_az=0.3)
    assert len(poses) == 36 and np.allclose(np.diff(az), 2 * np.pi / 36)
    for T in poses:
        to_c = c - T[:3, 3]
        assert np.isclose(np.linalg.norm(to_c), 0.3)
        assert np.allclose(T[:3, 2], to_c / 0.3, atol=1e-9)  # optical axis on the centre
        assert np.isclose(np.degrees(np.arcsin(-to_c[2] / 0.3)), 45.0)  # elevation
    # the original's radius 2 * max(0.2, diagonal), with our factor and minimum term
    cfg = SessionConfig().arc
    assert arc_radius([0.05, 0.05, 0.05], cfg) == pytest.approx(cfg.radius_factor * cfg.radius_min_term_m)
    assert arc_radius([0.2, 0.0, 0.15], cfg) == pytest.approx(cfg.radius_factor * 0.25)
    # no wider than radius_max_m: 1.5 x a 0.5 m diagonal would be 0.75 m
    assert cfg.radius_max_m < cfg.radius_factor * 0.5
    assert arc_radius([0.3, 0.0, 0.4], cfg) == pytest.approx(cfg.radius_max_m)


def _estimate(world, name):
    lo, hi = world.object_aabb(name)
    pts = world.object_points(name)
    c, e = (lo + hi) / 2, hi - lo
    return ObjectEstimate(pts, lo, hi, c, e, 0.0, None)


@pytest.fixture
def backend():
    from sim.backend import SimBackend

    sc = scenario_from(
        "quick",
        objects=[
            {"name": "mug", "class": "mug", "instance": 0, "xy": [0.5, 0.1]},
            {"name": "far", "class": "box", "instance": 0, "xy": [0.95, -0.45]},
        ],
        distractors=[],
        teach=[{"object": "mug", "name": "mug"}],
    )
    b = SimBackend(sc)
    yield b
    b.close()


def test_plan_arc_keeps_reachable_verified_waypoints_in_order(backend):
    arm, cfg = backend.arm, SessionConfig()
    est = _estimate(backend.world, "mug")
    plan = plan_arc(arm, est, cfg.arc, cfg.trajectory, arm.joint_positions(), cfg.record.speed_scale)
    assert plan.fraction >= cfg.arc.min_reachable and len(plan.joints) == plan.reachable.sum()
    steps = np.mod(np.diff(plan.azimuths), 2 * np.pi)
    assert np.all(steps > 0) and steps.sum() < 2 * np.pi  # one way round, never back
    for q, T_cam in zip(plan.joints, plan.camera_poses):
        assert np.all(q >= arm.limits.lower - 1e-6) and np.all(q <= arm.limits.upper + 1e-6)
        T = arm.fk(q) @ arm.T_ee_camera  # FK-verified pose
        assert np.linalg.norm(T[:3, 3] - T_cam[:3, 3]) < 0.006
        axis = est.center - T[:3, 3]
        assert np.degrees(np.arccos(T[:3, 2] @ axis / np.linalg.norm(axis))) < 3.5
        assert not arm.in_collision(q, 0.0)
    # the trajectories: at rest at both ends, continuous, within the planned limits
    from gazeteach.arc import motion_limits

    lim, rec = motion_limits(arm, cfg.trajectory, cfg.record.speed_scale)
    for tr, L in ((plan.approach, lim), (plan.sweep, rec), (plan.retreat, lim)):
        v = limit_violations(tr, L, dt=0.002)
        assert v["velocity"] == v["acceleration"] == v["jerk"] == 0
        _, v0, a0 = tr.sample_state(0.0)
        _, v1, a1 = tr.sample_state(tr.duration)
        assert np.allclose(v0, 0, atol=1e-9) and np.allclose(v1, 0, atol=1e-9)
    for t in plan.sweep.waypoint_times[1:-1]:  # no jump where segments meet
        before, after = plan.sweep.sample_state(t - 1e-6), plan.sweep.sample_state(t + 1e-6)
        assert np.allclose(before[0], after[0], atol=1e-5) and np.allclose(before[1], after[1], atol=1e-3)
    assert np.allclose(plan.approach.sample(plan.approach.duration), plan.sweep.sample(0.0), atol=1e-6)


def test_unreachable_object_fails_with_the_reachable_share(backend):
    arm, cfg = backend.arm, SessionConfig()
    with pytest.raises(PlanningError) as e:
        plan_arc(arm, _estimate(backend.world, "far"), cfg.arc, cfg.trajectory, arm.joint_positions())
    assert e.value.reason == "unreachable" and e.value.fraction < cfg.arc.min_reachable
    assert "%" in str(e.value)


def test_a_gaze_box_out_of_reach_tightens_the_arc_to_the_objects_own_size(backend, monkeypatch):
    """A gaze box is 1.5x the object: where its arc is out of reach, Plan Arc circles at the
    object's own size (object_extent) before it asks the person to move the object."""
    from dataclasses import replace

    arm, cfg = backend.arm, SessionConfig()
    lo, hi = backend.world.object_aabb("mug")
    c = (lo + hi) / 2
    big = np.array([1.5, 1.5, 1.0]) * (hi - lo)  # as a 3 x IQR box drawn around the mug
    box = ObjectEstimate(backend.world.object_points("mug"), c - big / 2, c + big / 2, c, big, 0.0, None)
    est = replace(box, object_extent=hi - lo)
    r_box, r_own = arc_radius(est.extent, cfg.arc), arc_radius(est.object_extent, cfg.arc)
    assert r_own < r_box - 0.03
    real_ik = arm.ik

    def ik(T, seed, restarts=10):  # the arm reaches no camera pose further than r_own + 1 cm from the mug
        if np.linalg.norm((T @ arm.T_ee_camera)[:3, 3] - c) > r_own + 0.01:
            return None
        return real_ik(T, seed, restarts)

    monkeypatch.setattr(arm, "ik", ik)
    plan = plan_arc(arm, est, cfg.arc, cfg.trajectory, arm.joint_positions(), cfg.record.speed_scale)
    assert plan.radius == pytest.approx(r_own) and plan.fraction >= cfg.arc.min_reachable
    with pytest.raises(PlanningError) as e:  # a box with no size of its own: no tighter arc to try
        plan_arc(arm, box, cfg.arc, cfg.trajectory, arm.joint_positions())
    assert e.value.reason == "unreachable"


def test_limit_check_catches_a_violation():
    from gazeteach.trajectory import Limits, plan_through

    tr = plan_through([[0.0], [1.0]], Limits(np.array([1.0]), np.array([2.0]), np.array([20.0])))
    assert limit_violations(tr, Limits(np.array([1.0]), np.array([2.0]), np.array([20.0])))["velocity"] == 0
    tight = limit_violations(tr, Limits(np.array([0.5]), np.array([2.0]), np.array([20.0])))
    assert tight["velocity"] > 0


def test_projection_label_matches_the_rendered_object(backend):
    """Wrist views around the mug: the projection of the model's points (and of what the body
    camera sees of it, mirrored) against the box of the rendered instance mask."""
    w = backend.world
    cam = backend.wrist_camera
    lo, hi = w.object_aabb("mug")
    c = (lo + hi) / 2
    pts = w.object_points("mug")
    body = backend.body_camera.capture()
    near_side = body.cloud(body.extras["gt_mask"] == w.objects["mug"].uid)  # the side the robot sees
    _, poses = circle_camera_poses(c, 0.25, 45.0, 8)
    K = cam.spec.intrinsics
    ious, ious_mirror = [], []
    for T in poses:
        rgb, depth, seg = w.render(T, cam.spec)
        gt = mask_box(seg == w.objects["mug"].uid)
        box, _ = projection_roi(pts, T, K, depth, 20, 0.2)
        ious.append(box_iou(box, gt))
        box2, _ = projection_roi(mirrored(near_side), T, K, depth, 20, 0.2)
        ious_mirror.append(box_iou(box2, gt))
    assert min(ious) > 0.85 and np.mean(ious) > 0.9
    assert np.mean(ious_mirror) > 0.85


@pytest.mark.slow
def test_a_halted_recording_resumes_from_its_last_complete_frame(tmp_path):
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    rec = h.leaf("Record")
    assert run_until(h, lambda h: rec.status == Status.RUNNING and rec.rec.stage == "sweep" and rec.rec.index >= 4, 200)
    obj_dir = rec.rec.dir
    rec.stop(Status.INVALID)  # a parent pausing the recording: the arm stops
    assert h.backend.arm.motion().cancelled
    for _ in range(10):  # the pause lasts a second
        h.backend.step(0.1)
    before = complete_frames(obj_dir)
    assert read_json(os.path.join(obj_dir, "object.json"))["status"] == "halted"
    run_until(h, lambda h: False, 300)  # the parent ticks Record again: it resumes
    meta = read_json(os.path.join(obj_dir, "object.json"))
    frames = complete_frames(obj_dir)
    assert h.tree.root.status == Status.SUCCESS
    assert meta["status"] == "complete" and meta["resumed"] == 1 and meta["frames"] == len(frames)
    assert frames == list(range(len(frames))) and len(frames) > len(before) and frames[: len(before)] == before
    assert len(os.listdir(os.path.join(tmp_path, "s", "dataset", "mug"))) == 1  # the same directory
    assert np.mean(label_iou_for(obj_dir, "mug")) > 0.8
    finish_session(h, Status.SUCCESS, 0)


@pytest.mark.slow
def test_a_full_disk_stops_the_recording_and_keeps_the_complete_frames(tmp_path, monkeypatch):
    from gazeteach import storage

    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    rec = h.leaf("Record")
    assert run_until(
        h, lambda h: rec.status == Status.RUNNING and rec.rec.index >= 3 and len(complete_frames(rec.rec.dir)) >= 3, 200
    )
    real = storage.atomic_write_bytes

    def full(path, data):
        if "/rgb/" in path or "/depth/" in path or "/pose/" in path or "/gt/" in path:
            raise storage.StorageError(f"could not write {path}: No space left on device; free disk space")
        return real(path, data)

    monkeypatch.setattr(storage, "atomic_write_bytes", full)
    obj_dir = rec.rec.dir
    run_until(h, lambda h: rec.status == Status.FAILURE, 100)
    r = h.results()[0]
    assert r["phases"]["Record"] == "FAILURE" and r["failure"]["reason"] == "storage"
    assert "free disk space" in r["failure"]["message"] and "complete frames are kept" in r["failure"]["message"]
    m = h.backend.arm.motion()
    assert m.cancelled and not m.running  # the sweep was stopped, not left to run out
    frames = complete_frames(obj_dir)
    assert len(frames) >= 3 and frames == list(range(len(frames)))
    assert not [f for _, _, fs in os.walk(obj_dir) for f in fs if f.endswith(".tmp")]
    monkeypatch.setattr(storage, "atomic_write_bytes", real)
    meta = read_json(os.path.join(obj_dir, "object.json"))  # object.json itself could still be written
    assert meta["status"] == "stopped" and meta["frames"] == len(frames) and "No space left" in meta["error"]
    finish_session(h, Status.FAILURE, 0)


def test_ik_failures_mid_arc_split_the_sweep_into_runs(backend, monkeypatch):
    """Waypoints 8-10 of the ring cannot be solved: the sweep keeps the rest, in order, comes to
    rest at the gap and goes on past it, within the limits."""
    arm, cfg = backend.arm, SessionConfig()
    cfg.arc.fallback_elevations_deg = ()
    est = _estimate(backend.world, "mug")
    az, _ = circle_camera_poses(
        est.center,
        arc_radius(est.extent, cfg.arc),
        45.0,
        cfg.arc.waypoints,
        float(np.arctan2(-est.center[1], -est.center[0])),
    )
    real_ik = arm.ik
    bad = [az[k] for k in (8, 9, 10)]

    def ik(T, seed, restarts=10):
        cam = T @ arm.T_ee_camera
        a = np.arctan2(cam[1, 3] - est.center[1], cam[0, 3] - est.center[0])
        if any(abs(np.angle(np.exp(1j * (a - b)))) < np.radians(4) for b in bad):
            return None
        return real_ik(T, seed, restarts)

    monkeypatch.setattr(arm, "ik", ik)
    plan = plan_arc(arm, est, cfg.arc, cfg.trajectory, arm.joint_positions(), cfg.record.speed_scale)
    assert not plan.reachable[8:11].any() and plan.reachable.sum() == len(plan.joints)
    assert plan.stops, "a gap in the ring makes the sweep stop and re-orient"
    from gazeteach.arc import motion_limits

    _, rec = motion_limits(arm, cfg.trajectory, cfg.record.speed_scale)
    v = limit_violations(plan.sweep, rec, dt=0.002)
    assert v["velocity"] == v["acceleration"] == v["jerk"] == 0
    for q, t in zip(plan.sweep.waypoints, plan.sweep.waypoint_times):
        assert np.allclose(plan.sweep.sample(t), q, atol=1e-6)


def test_extra_rings_add_views_from_other_elevations(backend):
    arm, cfg = backend.arm, SessionConfig()
    cfg.arc.extra_rings_deg = (65.0,)
    est = _estimate(backend.world, "mug")
    plan = plan_arc(arm, est, cfg.arc, cfg.trajectory, arm.joint_positions(), cfg.record.speed_scale)
    el = plan.elevations
    assert (el == 65.0).sum() >= 0.6 * cfg.arc.waypoints and (el != 65.0).sum() == plan.reachable.sum()
    first_extra = int(np.flatnonzero(el == 65.0)[0])
    assert first_extra - 1 in plan.stops  # at rest between the rings
    for T in plan.camera_poses:
        axis = est.center - T[:3, 3]
        assert np.isclose(np.linalg.norm(axis), plan.radius, atol=1e-6)


@pytest.mark.slow
def test_every_frame_carries_the_gaze_points_seen_from_it(tmp_path):
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    run_until(h, lambda h: False, 300)
    assert h.tree.root.status == Status.SUCCESS
    obj_dir = h.results()[0]["object_dir"]
    near, total = 0, 0
    for i in complete_frames(obj_dir):
        pose = read_json(os.path.join(obj_dir, "pose", f"{i:04d}.json"))
        gt = read_json(os.path.join(obj_dir, "gt", f"{i:04d}.json"))["boxes"].get("mug")
        assert "gaze_px" in pose
        for u, v, z in pose["gaze_px"]:
            assert 0 <= u < 320 and 0 <= v < 240 and z > 0
            total += 1
            if gt and gt[0] - 30 <= u <= gt[2] + 30 and gt[1] - 30 <= v <= gt[3] + 30:
                near += 1
    assert total > 0 and near / total > 0.7  # they fall on (or next to) the object
    finish_session(h, Status.SUCCESS, 0)
