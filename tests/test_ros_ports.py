"""The ROS backend's ports, fed with real Jazzy messages (rosbags) through their callbacks: TF,
stamps, camera sync, malformed and silent inputs, the arm's action outcomes, the headset's answers;
and the parameters file."""

import json
import os

import numpy as np
import pytest
import yaml

from gazeteach.geometry import Intrinsics
from gazeteach.ros import convert as C
from gazeteach.ros.msgs import RosbagsFlavour
from gazeteach.ros.params import DEFAULT_FILE, ParamsError, RosParams, load_params, params_to_dict
from gazeteach.ros.ports import Problems, RosArm, RosCalibration, RosCamera, RosGazeSource, RosTeacher, TfTree
from gazeteach.types import ObjectEstimate

F = RosbagsFlavour()


class Clock:
    def __init__(self, t=10.0):
        self.t = t

    def now(self):
        return self.t


def wire(msg):
    return F.deserialize(F.serialize(msg), msg.__msgtype__)


def tf_msg(T, parent, child, t):
    return wire(C.tf_message(F, [C.matrix_to_transform_stamped(F, T, parent, child, t)]))


def trans(x, y, z):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


# ------------------------------------------------------------------------------------ params


def test_shipped_params_files_are_the_defaults(tmp_path):
    assert params_to_dict(load_params(DEFAULT_FILE)) == params_to_dict(RosParams())
    from sim.ros_bridge import sim_params

    sim_file = os.path.join(os.path.dirname(DEFAULT_FILE), "sim.yaml")
    assert params_to_dict(load_params(sim_file)) == params_to_dict(sim_params(RosParams()))


def test_params_errors_name_the_key(tmp_path):
    def write(d):
        p = tmp_path / "p.yaml"
        p.write_text(yaml.safe_dump(d))
        return str(p)

    assert load_params(write({"base_frame": "root"})).base_frame == "root"  # a plain mapping works too
    with pytest.raises(ParamsError, match="unknown setting bogus"):
        load_params(write({"bogus": 1}))
    with pytest.raises(ParamsError, match=r"wrist_camera\.qos\.reliability = 'sometimes'"):
        load_params(write({"wrist_camera": {"qos": {"reliability": "sometimes"}}}))
    with pytest.raises(ParamsError, match="tf_timeout_s = 'fast'.*valid number"):
        load_params(write({"tf_timeout_s": "fast"}))
    with pytest.raises(ParamsError, match="max_velocity: 6 positive numbers"):
        load_params(write({"max_velocity": [1.0, 2.0]}))
    # ranges from the physics, strict types, NaN refused; each names the key
    with pytest.raises(ParamsError, match="tf_timeout_s = -0.1.*greater than 0"):
        load_params(write({"tf_timeout_s": -0.1}))
    with pytest.raises(ParamsError, match=r"gaze_qos\.depth = 0"):
        load_params(write({"gaze_qos": {"depth": 0}}))
    with pytest.raises(ParamsError, match="calibration_static = 'yes'"):
        load_params(write({"calibration_static": "yes"}))
    with pytest.raises(ParamsError, match=r"gaze_qos\.depth = 2.5"):
        load_params(write({"gaze_qos": {"depth": 2.5}}))
    with pytest.raises(ParamsError, match="max_jerk"):
        load_params(write({"max_jerk": [1, 1, 1, 1, 1, -1]}))
    with pytest.raises(ParamsError, match="action_timeout_s = nan"):
        load_params(write({"action_timeout_s": float("nan")}))
    with pytest.raises(ParamsError, match="table_min.*below the maximum"):
        load_params(write({"table_min": [0, 0, 0], "table_max": [1, 1, 0]}))
    # one key of a camera changes that key only: its topics keep their defaults
    p = load_params(write({"wrist_camera": {"stale_s": 0.3}}))
    assert p.wrist_camera.stale_s == 0.3 and p.wrist_camera.image == RosParams().wrist_camera.image
    with pytest.raises(ParamsError, match="both empty"):
        load_params(write({"gaze_ray_topic": "", "gaze_hitpoint_topic": ""}))
    with pytest.raises(ParamsError, match="does not exist"):
        load_params(str(tmp_path / "missing.yaml"))
    (tmp_path / "bad.yaml").write_text("a: [1,\n")
    with pytest.raises(ParamsError, match="not valid YAML"):
        load_params(str(tmp_path / "bad.yaml"))


# ---------------------------------------------------------------------------------------- TF


def test_tf_tree_chains_interpolates_and_refuses_gaps():
    tf = TfTree(extrapolate_s=0.1)
    tf.on_tf(tf_msg(trans(1, 0, 0), "base_link", "odom", 0.0), static=True)
    tf.on_tf(tf_msg(trans(0, 0, 0), "odom", "unity_world", 1.0))
    tf.on_tf(tf_msg(trans(0, 2, 0), "odom", "unity_world", 2.0))
    T, stamp = tf.lookup("base_link", "unity_world", 1.5)
    assert np.allclose(T[:3, 3], [1, 1, 0]) and stamp == 1.5
    T, stamp = tf.lookup("base_link", "unity_world", None)
    assert np.allclose(T[:3, 3], [1, 2, 0]) and stamp == 2.0
    T, _ = tf.lookup("unity_world", "base_link", 2.0)
    assert np.allclose(T[:3, 3], [-1, -2, 0])
    assert tf.lookup("base_link", "unity_world", 5.0) is None  # too far past the newest
    assert tf.lookup("base_link", "nowhere", None) is None
    T, stamp = tf.lookup("base_link", "odom", 3.0)
    assert stamp is None and np.allclose(T[:3, 3], [1, 0, 0])  # static: no stamp


def test_calibration_waits_for_the_transform_and_reports_its_stamp():
    p, clock, tf = RosParams(), Clock(10.0), TfTree()
    cal = RosCalibration(tf, clock, p)
    assert cal.headset_to_base() is None  # never arrived: the leaf times out
    tf.on_tf(tf_msg(trans(0.1, 0, 0.5), "base_link", p.headset_frame, 7.0))
    est = cal.headset_to_base()
    assert est.stamp == 7.0 and np.allclose(est.T_base_headset[:3, 3], [0.1, 0, 0.5])  # 3 s old: the leaf decides
    p.calibration_static = True
    assert cal.headset_to_base().stamp == 10.0


# -------------------------------------------------------------------------------------- gaze


def test_gaze_rays_nan_and_mis_stamped_samples():
    p, clock, tf = RosParams(), Clock(10.0), TfTree()
    probs = Problems()
    g = RosGazeSource(tf, clock, p, probs)
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 1.6], [1, 0, -0.5], p.headset_frame, 9.9)))
    nan = C.gaze_ray_pose(F, [0, 0, 0], [1, 0, 0], p.headset_frame, 9.95)
    nan.pose.position.x = float("nan")
    g.on_ray(wire(nan))
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 0], [1, 0, 0], p.headset_frame, 12.0)))  # future
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 0], [1, 0, 0], p.headset_frame, 1.0)))  # stale
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 0], [1, 0, 0], "somewhere", 9.9)))  # no TF
    b = g.read()
    assert len(b) == 2 and b.valid.tolist() == [True, False]
    assert np.allclose(b.direction[0], np.array([1, 0, -0.5]) / np.linalg.norm([1, 0, -0.5]))
    assert any("future" in r for r in probs.counts) and any("in the past" in r for r in probs.counts)
    assert any("no transform" in r for r in probs.counts)
    assert len(g.read()) == 0  # read empties


def test_gaze_hit_points_use_the_eye():
    p, clock, tf = RosParams(gaze_hitpoint_topic="/hit"), Clock(10.0), TfTree()
    probs = Problems()
    g = RosGazeSource(tf, clock, p, probs)
    hit = wire(C.point_stamped(F, [2.0, 0.0, 1.0], p.headset_frame, 9.9))
    g.on_hitpoint(hit)  # no eye yet: dropped, with a reason
    assert len(g.read()) == 0 and any("eye position" in r for r in probs.counts)
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 1.0], [1, 0, 0], p.headset_frame, 9.9)))
    g.read()
    g.on_hitpoint(hit)
    b = g.read()
    assert b.valid.all() and np.allclose(b.origin[0], [0, 0, 1]) and np.allclose(b.direction[0], [1, 0, 0])
    assert np.allclose(b.hit[0], [2.0, 0.0, 1.0])  # the hit itself is kept (segment.method gaze)
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 1.0], [1, 0, 0], p.headset_frame, 9.95)))
    g.on_hitpoint(hit)
    mixed = g.read()  # a ray without a hit beside a hit: its row is NaN
    assert mixed.hit.shape == (2, 3) and np.allclose(mixed.hit[0], [2, 0, 1]) and np.isnan(mixed.hit[1]).all()
    g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 1.0], [1, 0, 0], p.headset_frame, 9.96)))
    assert g.read().hit is None  # rays only: no hits at all
    # a ray and a hit with one stamp, in either order: one sample, the ray's direction and the hit
    for first, second in (("ray", "hit"), ("hit", "ray")):
        for what in (first, second):
            if what == "ray":
                g.on_ray(wire(C.gaze_ray_pose(F, [0, 0, 1.0], [0, 1, 0], p.headset_frame, 9.97)))
            else:
                g.on_hitpoint(wire(C.point_stamped(F, [0.0, 3.0, 1.0], p.headset_frame, 9.97)))
        b = g.read()
        assert len(b) == 1 and np.allclose(b.direction[0], [0, 1, 0]) and np.allclose(b.hit[0], [0, 3, 1])
    p.eye_frame = "head"
    tf.on_tf(tf_msg(trans(0, 1, 1), p.headset_frame, "head", 9.9))
    g.on_hitpoint(hit)
    b = g.read()
    assert np.allclose(b.origin[0], [0, 1, 1]) and np.allclose(b.direction[0], np.array([2, -1, 0]) / np.sqrt(5))


# ----------------------------------------------------------------------------------- cameras


def _camera(depth_topic=True):
    p, clock, tf = RosParams(), Clock(10.0), TfTree()
    probs = Problems()
    topics = p.wrist_camera
    if not depth_topic:
        topics.depth, topics.cloud = "", "/cloud"
    cam = RosCamera("wrist_camera", tf, clock, topics, p.base_frame, probs)
    return cam, tf, clock, probs


def _frame_msgs(t, K=None, frame="cam"):
    K = K or Intrinsics(8, 6, 10.0, 10.0, 4.0, 3.0)
    rgb = np.full((K.height, K.width, 3), 100, np.uint8)
    depth = np.full((K.height, K.width), 0.8, np.float32)
    return (
        wire(C.rgb_to_image(F, rgb, t, frame)),
        wire(C.depth_to_image(F, depth, t, frame)),
        wire(C.intrinsics_to_camera_info(F, K, t, frame)),
    )


def test_camera_matches_stamps_and_poses_at_the_image_stamp():
    cam, tf, clock, probs = _camera()
    assert cam.capture() is None  # nothing yet
    im, dm, info = _frame_msgs(9.9)
    cam.on_info(info)
    cam.on_image(im)
    assert cam.capture() is None  # depth missing
    cam.on_depth(wire(C.depth_to_image(F, np.ones((6, 8), np.float32), 9.5, "cam")))
    assert cam.capture() is None  # depth 0.4 s apart: not one frame
    cam.on_depth(dm)
    assert cam.capture() is None and any("no transform" in r for r in probs.counts)
    tf.on_tf(tf_msg(trans(0, 0, 0), "base_link", "cam", 9.8))
    tf.on_tf(tf_msg(trans(0.2, 0, 0), "base_link", "cam", 10.0))
    fr = cam.capture()
    assert fr.stamp == pytest.approx(9.9) and np.allclose(fr.T_base_cam[:3, 3], [0.1, 0, 0])
    assert fr.depth.shape == (6, 8) and np.allclose(fr.depth, 0.8, atol=1e-3) and fr.frame_id == "cam"
    clock.t = 12.0  # the camera went silent
    assert cam.capture() is None and any("still publishing" in r for r in probs.counts)


def test_camera_refuses_mismatched_or_malformed_frames():
    cam, tf, clock, probs = _camera()
    tf.on_tf(tf_msg(trans(0, 0, 0), "base_link", "cam", 9.9), static=True)
    im, dm, info = _frame_msgs(9.9)
    cam.on_info(info)
    cam.on_image(im)
    cam.on_depth(wire(C.depth_to_image(F, np.ones((3, 4), np.float32), 9.9, "cam")))
    assert cam.capture() is None and any("registered to colour" in r for r in probs.counts)
    bad = wire(C.rgb_to_image(F, np.zeros((6, 8, 3), np.uint8), 9.95, "cam"))
    bad.encoding = "yuv422"
    cam.on_image(bad)
    cam.on_depth(wire(C.depth_to_image(F, np.ones((6, 8), np.float32), 9.95, "cam")))
    assert cam.capture() is None and any("yuv422" in r for r in probs.counts)


def test_camera_from_an_organised_cloud():
    cam, tf, clock, probs = _camera(depth_topic=False)
    tf.on_tf(tf_msg(trans(0, 0, 0), "base_link", "cam", 0.0), static=True)
    K = Intrinsics(4, 3, 5.0, 5.0, 2.0, 1.5)
    pts = np.zeros((3, 4, 3), np.float32)
    pts[..., 2] = 0.7
    pts[0, 0] = np.nan
    cam.on_info(wire(C.intrinsics_to_camera_info(F, K, 9.9, "cam")))
    cam.on_image(wire(C.rgb_to_image(F, np.zeros((3, 4, 3), np.uint8), 9.9, "cam")))
    cam.on_cloud(wire(C.points_to_cloud(F, pts.reshape(-1, 3), 9.9, "cam", height=3)))
    fr = cam.capture()
    assert fr.depth[0, 0] == 0.0 and np.allclose(fr.depth[1:], 0.7)


# ---------------------------------------------------------------------------------------- arm


class FakeKin:
    lower, upper = -np.ones(2), np.ones(2)
    max_velocity = np.array([1.0, 1.0])

    def fk(self, q):
        return trans(q[0], q[1], 0)

    def verify(self, q, T, pos_tol, orn_tol):
        return np.allclose(self.fk(q)[:3, 3], T[:3, 3], atol=pos_tol)

    def ik(self, T, seed, pos_tol, orn_tol, restarts):
        return T[:3, 3][:2].copy()


class FakeAction:
    def __init__(self, fail=None):
        self.sent, self.fail = [], fail

    def send(self, msg, on_accepted, on_result):
        if self.fail:
            raise RuntimeError(self.fail)
        h = type("H", (), {"cancelled": False, "cancel": lambda self: setattr(self, "cancelled", True)})()
        self.sent.append((msg, on_accepted, on_result, h))
        return h


def _arm(action=None, ik_service=None):
    p = RosParams(joint_names=["j1", "j2"], action_timeout_s=2.0)
    clock = Clock(0.0)
    arm = RosArm(p, clock, FakeKin(), action or FakeAction(), F, np.eye(4), Problems(), ik_service=ik_service)
    return arm, clock


def _traj():
    from gazeteach.trajectory import Limits, plan_through

    return plan_through(np.array([[0.0, 0.0], [0.5, -0.5]]), Limits(np.ones(2), np.full(2, 4.0), np.full(2, 40.0)))


def test_arm_follows_and_reports_success():
    arm, clock = _arm()
    with pytest.raises(RuntimeError, match="no joint states"):
        arm.joint_positions()
    arm.on_joint_state(wire(C.joint_state(F, ["finger", "j2", "j1"], [0.3, 0.2, 0.1], 0.0)))
    assert arm.joint_positions().tolist() == [0.1, 0.2]
    arm.on_joint_state(wire(C.joint_state(F, ["j1"], [0.1], 0.0)))  # a bad state is dropped, not fatal
    assert arm.joint_positions().tolist() == [0.1, 0.2] and any("lacks" in r for r in arm.problems.counts)
    traj = _traj()
    arm.execute(traj)
    assert arm.motion().running  # running before the server answers
    msg, accepted, result, _ = arm.action.sent[0]
    assert list(msg.joint_names) == ["j1", "j2"] and len(msg.points) > 2
    accepted(True)
    clock.t = traj.duration / 2
    assert 0.4 < arm.motion().progress < 0.6
    result(4, 0, "")
    m = arm.motion()
    assert not m.running and m.error is None and m.progress == 1.0


@pytest.mark.parametrize(
    "outcome,expect",
    [
        ("reject", "rejected the trajectory"),
        ("abort", "ABORTED (PATH_TOLERANCE_VIOLATED): joint j2 left its path"),
        ("silent", "did not accept the trajectory within 2.0 s"),
        ("no_server", "cannot send the trajectory: server down"),
    ],
)
def test_arm_failures_are_motion_errors(outcome, expect):
    arm, clock = _arm(FakeAction(fail="server down" if outcome == "no_server" else None))
    arm.execute(_traj())
    if outcome == "reject":
        arm.action.sent[0][1](False)
    elif outcome == "abort":
        arm.action.sent[0][1](True)
        arm.action.sent[0][2](6, -4, "joint j2 left its path")
    elif outcome == "silent":
        clock.t = 3.0
    m = arm.motion()
    assert not m.running and expect in m.error


def test_arm_cancel_and_late_results_of_old_goals():
    arm, clock = _arm()
    arm.execute(_traj())
    _, accepted, result, handle = arm.action.sent[0]
    accepted(True)
    arm.cancel()
    assert handle.cancelled and arm.motion().cancelled and not arm.motion().running
    result(5, 0, "")  # the controller's late answer
    assert arm.motion().error is None and arm.motion().cancelled
    arm.execute(_traj())
    arm.action.sent[1][1](True)
    result(6, -4, "old goal")  # a result of the cancelled goal
    assert arm.motion().running


def test_arm_ik_prefers_the_service_but_verifies_it():
    calls = []

    def service(T, seed):
        calls.append(1)
        return np.array([0.9, 0.9])  # a wrong answer

    arm, _ = _arm(ik_service=service)
    q = arm.ik(trans(0.3, 0.2, 0), np.zeros(2))
    assert calls and np.allclose(q, [0.3, 0.2]) and any("does not confirm" in r for r in arm.problems.counts)


def test_a_callback_that_raises_drops_its_message_and_keeps_the_spin_alive():
    from gazeteach.ros.ports import guarded

    probs = Problems()
    cb = guarded(TfTree().on_tf, probs)
    bad = tf_msg(np.eye(4), "base_link", "cam", 1.0)
    bad.transforms[0].transform.rotation.w = float("nan")
    cb(bad)  # raises inside: MessageError
    assert any("TFMessage dropped: MessageError" in r for r in probs.counts)


# ------------------------------------------------------------------------------------ teacher


def test_teacher_publishes_and_takes_only_fresh_answers():
    sent = []
    clock = Clock(5.0)
    t = RosTeacher(lambda key, msg: sent.append((key, wire(msg))), clock, RosParams(), F)
    t.on_confirm(wire(F.new("std_msgs/msg/Bool", data=True)))  # a "yes" from before the question
    pts = np.array([[0.5, 0, 0], [0.6, 0.1, 0.1]])
    clock.t = 6.0
    t.show_box(ObjectEstimate(pts, pts.min(0), pts.max(0), pts.mean(0), np.ptp(pts, 0), 0.0, None))
    assert [k for k, _ in sent] == ["box", "markers"] and t.confirmation() is None
    clock.t = 7.0
    t.on_confirm(wire(F.new("std_msgs/msg/Bool", data=False)))
    assert t.confirmation() is False
    t.request_class_name("what is it?")
    assert t.class_name() is None
    clock.t = 8.0
    t.on_class_name(wire(C.string_msg(F, "mug")))
    assert t.class_name() == "mug"
    last = json.loads(sent[-1][1].data)
    assert last == {"level": "prompt", "text": "what is it?", "ask": "class_name"}
    assert t.more_objects() is False
    t.on_more_objects(wire(F.new("std_msgs/msg/Bool", data=True)))
    assert t.more_objects() is True
    t.progress("Record", 0.1)
    t.progress("Record", 0.2)  # throttled
    t.progress("Record", 1.0)  # the end always goes out
    assert [float(m.value) for k, m in sent if k == "progress"] == [0.1, 1.0]
    # asked to move the object closer: only a confirm after the request is "done"
    clock.t = 9.0
    t.request_move("please move it closer")
    assert json.loads(sent[-1][1].data) == {"level": "prompt", "text": "please move it closer", "ask": "move"}
    assert t.moved() is None  # the "no" of 7 s is older
    clock.t = 10.0
    t.on_confirm(wire(F.new("std_msgs/msg/Bool", data=True)))
    assert t.moved() is True
