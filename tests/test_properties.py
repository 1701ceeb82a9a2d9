"""Property-based tests of the input boundaries (hypothesis): whatever arrives, the answer is a
valid value or the module's own clear error, never another exception."""

import copy
import json
import os

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gazeteach.gaze import detect_fixations
from gazeteach.names import MAX_CLASS_NAME_LEN, ClassNameError, safe_dirname, validate_class_name
from gazeteach.ros import convert as C
from gazeteach.ros.msgs import RosbagsFlavour
from gazeteach.storage import verify_frames
from sim.scenario import SCENARIO_DIR, ScenarioError, parse_scenario

F = RosbagsFlavour()
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FAST
@given(st.one_of(st.text(), st.none(), st.integers(), st.binary()))
def test_class_names_are_valid_or_refused_with_a_reason(raw):
    try:
        name = validate_class_name(raw)
    except ClassNameError as e:
        assert str(e)
        return
    assert 0 < len(name) <= MAX_CLASS_NAME_LEN and name == name.strip() and "/" not in name and "\\" not in name
    d = safe_dirname(name)
    assert d and os.path.basename(d) == d and d not in (".", "..")
    assert validate_class_name(name) == name  # normalising is idempotent


with open(os.path.join(SCENARIO_DIR, "quick.yaml")) as fh:
    QUICK = yaml.safe_load(fh)

junk = st.one_of(
    st.none(),
    st.integers(-5, 5),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.lists(st.floats(-2, 2), max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


@FAST
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [
                    "name",
                    "seed",
                    "objects",
                    "distractors",
                    "teach",
                    "person",
                    "session",
                    "heldout",
                    "world",
                    "faults",
                    "extra",
                ]
            ),
            junk,
        ),
        max_size=3,
    ),
    st.integers(0, 2),
    st.sampled_from(["xy", "class", "instance", "yaw", "name"]),
    junk,
    st.sampled_from(["gaze_rate_hz", "fixation_s", "blink_s", "reaction_s", "view", "offset_deg"]),
    junk,
)
def test_scenario_files_load_or_say_what_is_wrong(top, k, field, value, person_key, person_value):
    data = copy.deepcopy(QUICK)
    for key, v in top:
        data[key] = v
    data["person"] = {person_key: person_value}
    if isinstance(data.get("objects"), list) and len(data["objects"]) > k and isinstance(data["objects"][k], dict):
        data["objects"][k][field] = value
    try:
        parse_scenario(data, source="fuzz")
    except ScenarioError as e:
        assert str(e)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=32)


@FAST
@pytest.mark.filterwarnings("error::RuntimeWarning")  # hostile gaze is handled, not warned about
@given(
    arrays(np.float64, st.tuples(st.integers(0, 60), st.just(3)), elements=finite_or_not),
    arrays(np.float64, st.integers(0, 60), elements=finite_or_not),
    st.data(),
)
def test_gaze_streams_with_nan_inf_and_disorder_never_break_fixations(direction, t, data):
    n = min(len(direction), len(t))
    direction, t = direction[:n], np.sort(t[:n]) if data.draw(st.booleans()) else t[:n]
    valid = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)), bool)
    ranges = detect_fixations(t, direction, valid, 2.5, 0.1)
    for i0, i1 in ranges:
        assert 0 <= i0 < i1 <= n
        seg = direction[i0:i1]
        assert np.any(np.all(np.isfinite(seg), axis=1))


@FAST
@given(
    st.sampled_from(["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "16UC1", "32FC1", "yuv422", ""]),
    st.integers(0, 6),
    st.integers(0, 6),
    st.integers(0, 40),
    st.binary(max_size=200),
    st.booleans(),
)
def test_image_messages_convert_or_say_what_is_wrong(encoding, h, w, step, data, big):
    msg = F.new(
        "sensor_msgs/msg/Image",
        header=C.header(F, 0.0, "c"),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=int(big),
        step=step,
        data=F.u8(np.frombuffer(data, np.uint8)),
    )
    for fn in (C.image_to_rgb, C.image_to_depth):
        try:
            out = fn(F.deserialize(F.serialize(msg), msg.__msgtype__))
        except C.MessageError as e:
            assert str(e)
            continue
        assert out.shape[:2] == (h, w)
        assert fn is C.image_to_rgb or np.all(np.isfinite(out))


@FAST
@given(
    st.lists(
        st.tuples(st.sampled_from(["x", "y", "z", "rgb", "intensity"]), st.integers(0, 24), st.integers(0, 9)),
        max_size=5,
    ),
    st.integers(0, 4),
    st.integers(0, 4),
    st.integers(0, 32),
    st.integers(0, 160),
    st.binary(max_size=300),
)
def test_pointclouds_convert_or_say_what_is_wrong(fields, h, w, point_step, row_step, data):
    pf = [F.new("sensor_msgs/msg/PointField", name=n, offset=o, datatype=d, count=1) for n, o, d in fields]
    msg = F.new(
        "sensor_msgs/msg/PointCloud2",
        header=C.header(F, 0.0, "c"),
        height=h,
        width=w,
        fields=pf,
        is_bigendian=False,
        point_step=point_step,
        row_step=row_step,
        data=F.u8(np.frombuffer(data, np.uint8)),
        is_dense=False,
    )
    try:
        pts, rgb = C.cloud_to_points(msg)
    except C.MessageError as e:
        assert str(e)
        return
    assert pts.ndim == 2 and pts.shape[1] == 3 and np.all(np.isfinite(pts))
    assert rgb is None or len(rgb) == len(pts)


@FAST
@given(
    st.dictionaries(
        st.sampled_from(["0000", "0001", "0002"]),
        st.tuples(
            st.binary(max_size=40),
            st.binary(max_size=40),
            st.one_of(
                st.binary(max_size=60),
                st.builds(
                    lambda d: json.dumps(d).encode(),
                    st.dictionaries(st.sampled_from(["sha256", "stamp"]), junk, max_size=2),
                ),
            ),
        ),
        max_size=3,
    )
)
def test_frame_files_of_any_content_verify_without_crashing(tmp_path_factory, frames):
    d = tmp_path_factory.mktemp("obj")
    for sub in ("rgb", "depth", "pose"):
        (d / sub).mkdir()
    for name, (rgb, depth, pose) in frames.items():
        (d / "rgb" / f"{name}.png").write_bytes(rgb)
        (d / "depth" / f"{name}.png").write_bytes(depth)
        (d / "pose" / f"{name}.json").write_bytes(pose)
    v = verify_frames(str(d))
    assert sorted(v["complete"] + v["corrupt"]) == sorted(int(n) for n in frames)


def test_a_pose_file_with_the_wrong_checksum_type_is_corrupt(tmp_path):
    for sub in ("rgb", "depth", "pose"):
        (tmp_path / sub).mkdir()
    (tmp_path / "rgb" / "0000.png").write_bytes(b"x")
    (tmp_path / "depth" / "0000.png").write_bytes(b"y")
    (tmp_path / "pose" / "0000.json").write_text(json.dumps({"sha256": "not a dict"}))
    assert verify_frames(str(tmp_path))["corrupt"] == [0]


@pytest.mark.parametrize(
    "text", ["{", "", "\xff\xfe", "[]", "null", '{"images": 3}', '{"images": [], "annotations": [{}]}']
)
def test_coco_files_of_any_shape_are_dataset_errors(tmp_path, text):
    """A coco.json cut short, not UTF-8, or of another shape: a DatasetError that says to relabel,
    from the file (what Train and `gazeteach train` read) and, where it is JSON, from the dict."""
    from gazeteach.detector import DatasetError, DetectionSet

    path = tmp_path / "coco.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(DatasetError, match="relabel the session"):
        DetectionSet.read_coco(str(path))
    try:
        coco = json.loads(text)
    except ValueError:
        return  # not JSON: read_coco above is where it is caught
    with pytest.raises(DatasetError, match="relabel the session"):
        DetectionSet.from_coco(coco, str(tmp_path))
