"""Round trips of every ROS message conversion through rosbags' real Jazzy definitions: build the
message, serialise it to CDR (the bytes a ROS 2 node sends), read it back, convert back."""

import numpy as np
import pytest

from gazeteach.geometry import Intrinsics, look_at
from gazeteach.ros import convert as C
from gazeteach.ros.msgs import RosbagsFlavour
from gazeteach.types import ObjectEstimate

F = RosbagsFlavour()


def wire(msg):
    """Through CDR and back, as a subscriber would receive it."""
    return F.deserialize(F.serialize(msg), msg.__msgtype__)


def test_time_and_transform_round_trip():
    for t in (0.0, 1.5, 1765000000.123456789):
        assert C.stamp_to_s(wire(C.header(F, t, "x")).stamp) == pytest.approx(t, abs=1e-9)
    T = look_at(np.array([0.3, -0.2, 1.1]), np.array([0.6, 0.1, 0.0]))
    back, parent, child, t = C.transform_stamped_to_matrix(
        wire(C.matrix_to_transform_stamped(F, T, "base_link", "cam", 2.0))
    )
    assert np.allclose(back, T, atol=1e-9) and (parent, child, t) == ("base_link", "cam", 2.0)
    assert np.allclose(C.pose_to_matrix(wire(C.matrix_to_pose(F, T))), T, atol=1e-9)
    tf = wire(C.tf_message(F, [C.matrix_to_transform_stamped(F, T, "a", "b", 0.5)]))
    assert tf.transforms[0].child_frame_id == "b"
    with pytest.raises(C.MessageError, match="not finite|negative"):
        C.s_to_stamp(F, float("nan"))


def test_bad_quaternion_is_a_clear_error():
    msg = C.matrix_to_pose(F, np.eye(4))
    msg.orientation.w = 0.0
    with pytest.raises(C.MessageError, match="not a rotation"):
        C.pose_to_matrix(msg)


def test_gaze_hitpoint_and_ray():
    T_h_src = look_at(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    p = np.array([0.2, 0.1, 1.5])
    pt, frame, t = C.point_from_msg(wire(C.point_stamped(F, p, "unity_world", 3.25)))
    assert np.allclose(pt, p) and frame == "unity_world" and t == 3.25
    o, d, ok = C.gaze_from_hitpoint(np.eye(4), pt)
    assert ok and np.allclose(o, 0) and np.allclose(d, p / np.linalg.norm(p))
    o, d, ok = C.gaze_from_hitpoint(np.eye(4), np.array([np.nan, 0, 0]))
    assert not ok  # the tracker's "no gaze": an invalid sample, not a crash
    for axis in ("x", "z"):
        msg = wire(C.gaze_ray_pose(F, [0.1, 0.0, 0.05], [0.0, 0.6, 0.8], "headset", 1.0, axis=axis))
        o, d, ok = C.gaze_from_ray_pose(np.eye(4), msg.pose, axis=axis)
        assert ok and np.allclose(o, [0.1, 0.0, 0.05]) and np.allclose(d, [0.0, 0.6, 0.8])
    o, d, ok = C.gaze_from_ray_pose(T_h_src, C.gaze_ray_pose(F, [0, 0, 0], [0, 0, 1], "h", 0.0).pose)
    assert ok and np.allclose(np.linalg.norm(d), 1.0)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_colour_image_round_trip(encoding):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (7, 9, 3), dtype=np.uint8)
    assert np.array_equal(C.image_to_rgb(wire(C.rgb_to_image(F, rgb, 1.0, "cam", encoding))), rgb)


def test_colour_encodings_with_row_padding_and_alpha():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    for enc, arr in [
        ("rgba8", np.concatenate([rgb, np.full((2, 3, 1), 255, np.uint8)], 2)),
        ("bgra8", np.concatenate([rgb[:, :, ::-1], np.full((2, 3, 1), 9, np.uint8)], 2)),
    ]:
        step = 3 * 4 + 4  # 4 padding bytes per row
        data = np.zeros((2, step), np.uint8)
        data[:, :12] = arr.reshape(2, 12)
        msg = F.new(
            "sensor_msgs/msg/Image",
            header=C.header(F, 0.0, "c"),
            height=2,
            width=3,
            encoding=enc,
            is_bigendian=0,
            step=step,
            data=F.u8(data),
        )
        assert np.array_equal(C.image_to_rgb(wire(msg)), rgb)
    mono = F.new(
        "sensor_msgs/msg/Image",
        header=C.header(F, 0.0, "c"),
        height=1,
        width=2,
        encoding="mono8",
        is_bigendian=0,
        step=2,
        data=F.u8(np.array([7, 200], np.uint8)),
    )
    assert C.image_to_rgb(mono).tolist() == [[[7, 7, 7], [200, 200, 200]]]


@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_depth_image_round_trip(encoding):
    d = np.array([[0.0, 0.5, 1.234], [2.0, 0.001, 10.0]], np.float32)
    back = C.image_to_depth(wire(C.depth_to_image(F, d, 0.0, "cam", encoding)))
    assert np.allclose(back, d, atol=5e-4 if encoding == "16UC1" else 0)


def test_big_endian_depth_and_nan():
    d = np.array([[1.5, np.nan]], ">f4")
    msg = F.new(
        "sensor_msgs/msg/Image",
        header=C.header(F, 0.0, "c"),
        height=1,
        width=2,
        encoding="32FC1",
        is_bigendian=1,
        step=8,
        data=F.u8(d),
    )
    assert C.image_to_depth(wire(msg)).tolist() == [[1.5, 0.0]]
    mm = np.array([[1000, 250]], ">u2")
    msg = F.new(
        "sensor_msgs/msg/Image",
        header=C.header(F, 0.0, "c"),
        height=1,
        width=2,
        encoding="mono16",
        is_bigendian=1,
        step=4,
        data=F.u8(mm),
    )
    assert np.allclose(C.image_to_depth(msg), [[1.0, 0.25]])


def test_malformed_images_say_what_is_wrong():
    good = C.rgb_to_image(F, np.zeros((4, 4, 3), np.uint8), 0.0, "c")
    good.encoding = "bayer_rggb8"
    with pytest.raises(C.MessageError, match="encoding 'bayer_rggb8'"):
        C.image_to_rgb(good)
    short = C.rgb_to_image(F, np.zeros((4, 4, 3), np.uint8), 0.0, "c")
    short.data = short.data[:10]
    with pytest.raises(C.MessageError, match="bytes"):
        C.image_to_rgb(short)
    bad_step = C.rgb_to_image(F, np.zeros((4, 4, 3), np.uint8), 0.0, "c")
    bad_step.step = 5
    with pytest.raises(C.MessageError, match="step"):
        C.image_to_rgb(bad_step)
    with pytest.raises(C.MessageError, match="depth image encoding"):
        C.image_to_depth(C.rgb_to_image(F, np.zeros((2, 2, 3), np.uint8), 0.0, "c"))


def test_camera_info_round_trip_and_distortion():
    K = Intrinsics(640, 480, 525.0, 524.0, 319.5, 241.0)
    back = C.camera_info_to_intrinsics(wire(C.intrinsics_to_camera_info(F, K, 0.0, "cam")))
    assert back == K
    msg = C.intrinsics_to_camera_info(F, K, 0.0, "cam")
    msg.d = F.f64seq([0.1, 0, 0, 0, 0])
    with pytest.raises(C.MessageError, match="rectified"):
        C.camera_info_to_intrinsics(msg)
    assert C.camera_info_to_intrinsics(msg, require_rectified=False) == K
    msg.k = F.f64fixed(np.zeros(9))
    with pytest.raises(C.MessageError, match="focal"):
        C.camera_info_to_intrinsics(msg, require_rectified=False)


@pytest.mark.parametrize("with_rgb", [False, True])
def test_pointcloud2_round_trip(with_rgb):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (50, 3), dtype=np.uint8) if with_rgb else None
    back, brgb = C.cloud_to_points(wire(C.points_to_cloud(F, pts, 0.0, "cam", rgb=rgb)))
    assert np.allclose(back, pts)
    assert (brgb is None) if not with_rgb else np.array_equal(brgb, rgb)


def test_pointcloud2_organised_padded_big_endian_and_nan():
    # 2 x 3 organised cloud, x y z float32 at 0/4/8, rgb at 16, point_step 20, row padding 4 bytes, big endian
    h, w, step, row = 2, 3, 20, 64
    z = np.array([[1.0, np.nan, 2.0], [0.5, 0.75, 1.25]], np.float32)
    data = np.zeros((h, row), np.uint8)
    for r in range(h):
        for c in range(w):
            rec = np.zeros(
                1,
                dtype=np.dtype(
                    {
                        "names": ["x", "y", "z", "rgb"],
                        "formats": [">f4", ">f4", ">f4", ">u4"],
                        "offsets": [0, 4, 8, 16],
                        "itemsize": step,
                    }
                ),
            )
            rec["x"], rec["y"], rec["z"], rec["rgb"] = c * 0.1, r * 0.1, z[r, c], (10 * c << 16) | (5 << 8) | r
            data[r, c * step : (c + 1) * step] = np.frombuffer(rec.tobytes(), np.uint8)
    fields = [
        F.new("sensor_msgs/msg/PointField", name=n, offset=o, datatype=d, count=1)
        for n, o, d in [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("rgb", 16, 6)]
    ]
    msg = wire(
        F.new(
            "sensor_msgs/msg/PointCloud2",
            header=C.header(F, 0.0, "cam"),
            height=h,
            width=w,
            fields=fields,
            is_bigendian=True,
            point_step=step,
            row_step=row,
            data=F.u8(data),
            is_dense=False,
        )
    )
    pts, rgb = C.cloud_to_points(msg)
    assert len(pts) == 5 and np.allclose(sorted(pts[:, 2]), sorted(z[np.isfinite(z)]))
    assert rgb[0].tolist() == [0, 5, 0]
    rgb_img, depth = C.organised_cloud_to_rgbd(msg)
    assert depth.shape == (2, 3) and depth[0, 1] == 0.0 and depth[1, 2] == pytest.approx(1.25)
    assert rgb_img[1, 2].tolist() == [20, 5, 1]
    with pytest.raises(C.MessageError, match="unorganised"):
        C.organised_cloud_to_rgbd(C.points_to_cloud(F, np.zeros((3, 3)), 0.0, "c"))
    no_z = F.new(
        "sensor_msgs/msg/PointCloud2",
        header=C.header(F, 0.0, "cam"),
        height=1,
        width=1,
        fields=fields[:2],
        is_bigendian=False,
        point_step=8,
        row_step=8,
        data=F.u8(np.zeros(8, np.uint8)),
        is_dense=True,
    )
    with pytest.raises(C.MessageError, match="x, y and z"):
        C.cloud_to_points(no_z)


def _estimate():
    pts = np.array([[0.5, 0.0, 0.0], [0.6, 0.1, 0.12]])
    return ObjectEstimate(
        pts, pts.min(0), pts.max(0), np.array([0.55, 0.05, 0.06]), np.array([0.1, 0.08, 0.12]), 0.3, (10, 20, 30, 40)
    )


def test_detection3d_and_markers():
    det = wire(C.estimate_to_detection3d(F, _estimate(), 4.0, "base_link", class_id="mug", score=0.9))
    c, size, yaw = C.detection3d_to_box(det)
    assert np.allclose(c, [0.55, 0.05, 0.06]) and np.allclose(size, [0.1, 0.08, 0.12]) and yaw == pytest.approx(0.3)
    assert det.results[0].hypothesis.class_id == "mug" and det.header.frame_id == "base_link"
    ma = wire(C.estimate_to_markers(F, _estimate(), 4.0, "base_link", text="mug?"))
    assert [m.type for m in ma.markers] == [1, 9] and ma.markers[1].text == "mug?"
    fx = wire(C.fixations_to_markers(F, [[0.5, 0, 0.1], [0.6, 0.1, 0.1]], 1.0, "base_link"))
    assert len(fx.markers[0].points) == 2
    det.bbox.size.x = -1.0
    with pytest.raises(C.MessageError, match="positive"):
        C.detection3d_to_box(det)


def test_joint_state_reorders_and_checks():
    names = ["a", "b", "c"]
    msg = wire(C.joint_state(F, ["c", "finger", "a", "b"], [3.0, 9.0, 1.0, 2.0], 1.0))
    assert C.joint_state_to_q(msg, names).tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(C.MessageError, match="lacks joints"):
        C.joint_state_to_q(msg, ["a", "d"])
    msg.position = F.f64seq([1.0, 2.0])
    with pytest.raises(C.MessageError, match="names but"):
        C.joint_state_to_q(msg, names)


def test_trajectory_round_trip():
    from gazeteach.trajectory import Limits, plan_through

    lim = Limits(np.full(3, 1.0), np.full(3, 3.0), np.full(3, 30.0))
    wps = np.array([[0.0, 0.0, 0.0], [0.5, -0.3, 0.2], [0.8, 0.1, -0.4]])
    traj = plan_through(wps, lim)
    msg = wire(C.trajectory_to_msg(F, traj, ["a", "b", "c"], dt=0.05))
    assert C.stamp_to_s(msg.header.stamp) == 0.0 and len(msg.points) == int(np.ceil(traj.duration / 0.05)) + 1
    assert C.duration_to_s(msg.points[-1].time_from_start) == pytest.approx(traj.duration, abs=1e-9)
    back = C.SampledTrajectory(msg, ["a", "b", "c"])
    ts = np.linspace(0, traj.duration, 97)
    err = max(np.abs(back.sample(t) - traj.sample(t)).max() for t in ts)
    assert err < 1e-4  # Hermite with the sampled velocities
    assert np.allclose(back.sample(traj.duration), wps[-1], atol=1e-9)
    swapped = C.SampledTrajectory(msg, ["c", "a", "b"])
    assert np.allclose(swapped.sample(traj.duration), wps[-1][[2, 0, 1]])
    with pytest.raises(C.MessageError, match="do not include"):
        C.SampledTrajectory(msg, ["a", "x"])


def test_result_codes_and_feedback_messages():
    assert C.follow_result_error(4, 0) is None
    assert "ABORTED (PATH_TOLERANCE_VIOLATED): joint 2" in C.follow_result_error(6, -4, "joint 2")
    assert "CANCELED" in C.follow_result_error(5, 0)
    import json

    assert json.loads(wire(C.message_msg(F, "hello", "warning")).data) == {"level": "warning", "text": "hello"}
    kv = wire(C.progress_msg(F, "Record", 0.25))
    assert (kv.key, float(kv.value)) == ("Record", 0.25)
    assert json.loads(wire(C.status_msg(F, {"tick": 3, "s": "RS"})).data)["tick"] == 3
