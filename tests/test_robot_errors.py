"""The robot's camera errors (sim/world.py, world.preset imperfect): the cameras render from the
true poses, and the frames and the arm carry only the estimates."""

import numpy as np
import pytest

from gazeteach.geometry import invert
from sim.backend import SimBackend
from sim.scenario import ScenarioError, parse_scenario

BASE = {
    "seed": 5,
    "objects": [{"name": "m", "class": "mug", "xy": [0.5, 0.1]}],
    "teach": [{"object": "m"}],
}


def error_of(T_est, T_true):
    E = invert(T_true) @ T_est
    angle = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(E[:3, 3])), float(angle)


@pytest.fixture(scope="module")
def backends():
    ideal = SimBackend(parse_scenario(BASE, "ideal"))
    bad = SimBackend(parse_scenario(BASE | {"world": {"preset": "imperfect"}}, "imperfect"))
    yield ideal, bad
    ideal.close()
    bad.close()


def test_ideal_robot_knows_its_cameras(backends):
    ideal, _ = backends
    f = ideal.body_camera.capture()
    assert np.allclose(f.T_base_cam, ideal.world.T_base_body)
    assert np.allclose(ideal.arm.T_ee_camera, ideal.world.T_ee_cam)
    assert ideal.truth.robot_errors["hand_eye_error_m"] == 0.0


def test_imperfect_robot_sees_the_truth_but_carries_estimates(backends):
    ideal, bad = backends
    fi, fb = ideal.body_camera.capture(), bad.body_camera.capture()
    assert np.array_equal(fi.rgb, fb.rgb)  # the same image: the camera did not move
    # shared_qr: the camera's own error (2.1 mm, 1.2 deg) behind the headset calibration's
    m, deg = error_of(fb.T_base_cam, bad.person.W_calibration @ bad.world.T_base_body)
    assert m == pytest.approx(0.0021) and deg == pytest.approx(1.2)
    m, deg = error_of(fb.T_base_cam, bad.world.T_base_body)
    assert deg > 1.2  # in all, more than either (1.9 deg with this person's draw)
    m, deg = error_of(bad.arm.T_ee_camera, bad.world.T_ee_cam)
    assert m == pytest.approx(0.002) and deg == pytest.approx(0.3)
    w = bad.wrist_camera.capture()
    assert np.allclose(w.T_base_cam, bad.world.link_pose(bad.world.ee_link) @ bad.arm.T_ee_camera)
    assert not np.allclose(w.T_base_cam, bad.world.wrist_camera_pose())
    assert bad.truth.robot_errors == {
        "body_calibration": "shared_qr",
        "body_extrinsic_error_m": 0.0021,
        "body_extrinsic_error_deg": 1.2,
        "hand_eye_error_m": 0.002,
        "hand_eye_error_deg": 0.3,
    }


def test_world_preset_is_checked():
    with pytest.raises(ScenarioError, match="world.preset"):
        parse_scenario(BASE | {"world": {"preset": "shaky"}}, "t")
    sc = parse_scenario(BASE | {"world": {"preset": "imperfect", "hand_eye_error_m": 0.01}}, "t")
    assert sc.world.hand_eye_error_m == 0.01 and sc.world.body_extrinsic_error_deg == 1.2


def test_a_park_pose_that_blocks_the_body_camera_is_refused_at_start_up():
    from sim.backend import ParkPoseError

    blocking = [0, 0.3, 0, -1.0, 0, 1.3, 0.8]  # the Panda reaching over the table (hides 34 % of it, measured)
    with pytest.raises(ParkPoseError, match=r"park pose .* stands between the body camera and the table"):
        SimBackend(parse_scenario(BASE | {"world": {"park_q": blocking}}, "blocking"))
    b = SimBackend(parse_scenario(BASE, "default park"))  # the Panda's own park pose hides 3.5 % of the table
    try:
        table, per_object = b.world.arm_occlusion()
        assert table < SimBackend.PARK_MAX_TABLE_HIDDEN and max(per_object.values()) < 0.05
    finally:
        b.close()


def _estimated_box(backend, name):
    """The object's box as the robot estimates it: seen by the body camera (true pose), placed in
    base_link by the camera's estimated pose."""
    lo, hi = backend.world.object_aabb(name)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    T = backend.body_camera.capture().T_base_cam @ invert(backend.world.T_base_body)
    est = corners @ T[:3, :3].T + T[:3, 3]
    return est.min(0), est.max(0)


def test_with_a_shared_qr_calibration_the_person_sees_only_the_cameras_own_error_in_ar():
    """[seed L2780-2800]: the headset's view of the base's QR code is in both the gaze calibration
    and the camera->robot transform, so the box the headset draws is off by the camera's share alone;
    with independent calibrations the person sees both errors."""
    world = {"preset": "imperfect"}
    person = {"preset": "imperfect"}
    shared = SimBackend(parse_scenario(BASE | {"world": world, "person": person}, "s"))
    indep = SimBackend(
        parse_scenario(BASE | {"world": world | {"body_calibration": "independent"}, "person": person}, "i")
    )
    try:
        assert shared.person.cfg.judge_box == "ar_view"
        lo, hi = (np.asarray(v) for v in shared.world.object_aabb("m"))
        c = np.append((lo + hi) / 2, 1.0)
        for b, sees in ((shared, lambda Wb, Wc: Wc), (indep, lambda Wb, Wc: invert(Wb) @ Wc)):
            Wb = b.person.W_calibration
            E = (
                invert(b.world.T_base_body) @ b.body_camera.capture().T_base_cam
            )  # what the robot believes, camera frame
            if b is shared:
                E = invert(b.world.T_base_body) @ invert(Wb) @ b.body_camera.capture().T_base_cam
            Wc = b.world.T_base_body @ E @ invert(b.world.T_base_body)  # the camera's own error in base_link
            s_lo, s_hi = b.person.box_in_ar(*_estimated_box(b, "m"))
            assert np.allclose((s_lo + s_hi) / 2, (sees(Wb, Wc) @ c)[:3], atol=1e-9)
            assert np.degrees(np.arccos((np.trace(Wb[:3, :3]) - 1) / 2)) > 0.4  # the headset's error is there
    finally:
        shared.close()
        indep.close()


@pytest.mark.slow
@pytest.mark.parametrize("register", [False, True])
def test_an_object_the_robot_places_off_is_registered_by_the_wrist_or_not_called_moved(tmp_path, register):
    """The imperfect robot on the recording benchmark's seed-0 vase: its body camera error puts the
    segmented cloud beside the thin vase, so every wrist frame shows empty space there. Without the
    wrist registration Label says the calibration may be off, not only that the object moved; with
    it, the cloud is moved onto the vase and the labels fit."""
    import time

    from app.report import label_iou_for
    from app.session import build_session, finish_session
    from bench.recording import bench_scenario
    from gazeteach.config import SessionConfig

    sc = bench_scenario(np.random.default_rng([0, 2]), 2, 0, "imperfect", "imperfect")
    cfg = SessionConfig()
    cfg.tree.train, cfg.record.views, cfg.label.register.wrist = False, 36, register  # as the benchmark records
    h = build_session("sim", sc, str(tmp_path / "s"), cfg, overwrite=True)
    report = finish_session(h, h.loop.run(max_sim_s=600.0), time.time())
    o = report["objects"][0]
    if not register:
        assert o["failure"]["reason"] == "object_moved"
        assert "all 36 recorded frames show empty space" in o["failure"]["message"]
        assert "calibration" in o["failure"]["message"]
    else:
        assert o["outcome"] == "SUCCESS"
        obj = h.store.root + "/" + o["object_dir"]
        assert np.mean(label_iou_for(obj, "target")) > 0.9  # 0.95 measured; 0.71 without the registration
