"""The seed's earlier localisation systems (IROS'20 markers + proposals, IRC'22 gaze-only) and the
tree's --segment-method proposals."""

import numpy as np
import pytest

from gazeteach.config import SessionConfig
from gazeteach.geometry import Intrinsics, box_iou, invert, look_at, project, transform_points
from gazeteach.localisation import gazeonly
from gazeteach.localisation.markers import (
    MappingError,
    detect_markers,
    fit_homography,
    gaze_pixels,
    gaze_ray_segment,
    map_points,
    marker_image,
    plane_homography,
)
from gazeteach.localisation.proposals import (
    distil,
    distil_segment,
    estimate_from_box,
    gaze_point,
    lift_box_to_table,
    lifted_size,
    plausible,
    proposal_metrics,
    selective_search,
)

from conftest import scenario_from
from fakes import FakeBackend, FakeCamera, FakeTeacher, leaf_blackboard, run_until


def _board_image(ids, size=(480, 640)):
    img = np.full(size, 255, np.uint8)
    corners = {}
    for k, i in enumerate(ids):
        m = marker_image(i, 60, 10)
        y, x = 40 + (k // 3) * 150, 40 + (k % 3) * 200
        img[y : y + 80, x : x + 80] = m
        corners[i] = np.array([[x + 10, y + 10], [x + 70, y + 10], [x + 70, y + 70], [x + 10, y + 70]], float)
    return img, corners


def test_homography_is_recovered_from_known_marker_corners():
    import cv2

    src, truth = _board_image([0, 1, 2, 3, 4, 5])
    H_true = np.array([[0.9, 0.12, 25.0], [-0.05, 0.8, 40.0], [1e-4, 2e-4, 1.0]])
    dst = cv2.warpPerspective(src, H_true, (640, 480), borderValue=255)
    ds, dd = detect_markers(src), detect_markers(dst)
    assert sorted(ds) == [0, 1, 2, 3, 4, 5] and len(dd) >= 4
    for i, c in ds.items():  # the detector finds the printed corners
        assert np.abs(c - truth[i]).max() < 1.5
    h = fit_homography(ds, dd)
    assert h.n_points == 4 * len(set(ds) & set(dd)) and h.rms_px < 1.0
    probe = np.array([[100.0, 100.0], [320.0, 240.0], [500.0, 400.0]])
    assert np.abs(map_points(h.H, probe) - map_points(H_true, probe)).max() < 1.5
    # NaN gaze stays NaN instead of becoming a pixel
    assert np.isnan(map_points(h.H, [[np.nan, 3.0]])).all()


def test_too_few_shared_markers_is_a_clear_error():
    src, _ = _board_image([0, 1])
    dst, _ = _board_image([2, 3])
    with pytest.raises(MappingError) as e:
        fit_homography(detect_markers(src), detect_markers(dst))
    assert e.value.reason == "too_few_markers" and "share 0 marker" in str(e.value)
    with pytest.raises(MappingError):
        fit_homography({}, {})


def test_gaze_pixels_project_headset_directions():
    K = Intrinsics.from_fov(800, 600, 55.0)
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical z = headset x
    px = gaze_pixels(np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [np.nan, 0, 0], [1.0, -0.1, 0.0]]), T, K)
    assert np.allclose(px[0], [400.0, 300.0])
    assert np.isnan(px[1]).all() and np.isnan(px[2]).all()  # behind the camera, invalid
    assert px[3, 0] > 400.0  # to the right (-y) is image +x


def test_distillation_keeps_order_and_only_boxes_holding_the_gaze():
    boxes = np.array([[0, 0, 10, 10], [5, 5, 20, 20], [30, 30, 40, 40], [0, 0, 100, 100], [10, 10, 11, 11]], float)
    kept = distil(boxes, (10, 10))
    assert kept.tolist() == [0, 1, 3, 4]  # bounds inclusive, original order
    assert distil(boxes, (35, 35)).tolist() == [2, 3]
    assert distil(boxes, (np.nan, 1)).tolist() == []
    assert distil(boxes, (500, 500)).tolist() == []


def test_distillation_by_a_gaze_segment_keeps_order_and_the_boxes_it_crosses():
    boxes = np.array(
        [[40, 40, 60, 60], [40, 0, 60, 10], [0, 45, 5, 55], [90, 0, 99, 100], [120, 40, 130, 60], [10, 10, 20, 20]],
        float,
    )
    # neither end lies in box 0 or box 3, the segment crosses both; box 1 is above it, box 4 beyond its end
    assert distil_segment(boxes, (0, 50), (100, 50)).tolist() == [0, 2, 3]
    assert distil_segment(boxes, (100, 50), (0, 50)).tolist() == [0, 2, 3]  # direction does not matter
    assert distil_segment(boxes, (50, 0), (50, 100)).tolist() == [0, 1]  # vertical
    assert distil_segment(boxes, (0, 0), (30, 30)).tolist() == [5]  # diagonal through a corner box
    for p in [(50, 50), (15, 15), (200, 200)]:  # a point: the seed's rule
        assert distil_segment(boxes, p, p).tolist() == distil(boxes, p).tolist()
    assert distil_segment(boxes, (np.nan, 0), (1, 1)).tolist() == []


def _two_cameras_over_a_board():
    K = Intrinsics.from_fov(640, 480, 50.0)
    T_robot = look_at([-0.1, 0.0, 0.9], [0.6, 0.0, 0.0])
    T_head = look_at([1.3, 0.4, 0.6], [0.6, 0.0, 0.05])
    board = {}
    for i, (x, y) in enumerate([(0.4, -0.3), (0.4, 0.3), (0.8, -0.3), (0.8, 0.3)]):
        board[i] = np.array([[x, y, 0.0], [x + 0.05, y, 0.0], [x + 0.05, y + 0.05, 0.0], [x, y + 0.05, 0.0]])

    def seen(T):
        return {i: project(transform_points(invert(T), c), K)[0] for i, c in board.items()}

    return K, T_robot, T_head, board, seen(T_head), seen(T_robot)


def test_the_gaze_segment_runs_from_the_table_to_the_top_plane_through_the_looked_at_point():
    K, T_robot, T_head, board, s_seen, r_seen = _two_cameras_over_a_board()
    p = np.array([0.6, 0.05, 0.1])  # the top of a 10 cm object
    gaze = project(transform_points(invert(T_head), p[None]), K)[0][0]
    seg = gaze_ray_segment(s_seen, r_seen, board, K, K, gaze, 0.2)
    d = p - T_head[:3, 3]
    want = [T_head[:3, 3] + d * (T_head[2, 3] - z) / (T_head[2, 3] - p[2]) for z in (0.0, 0.2)]
    uv_want = project(transform_points(invert(T_robot), np.array(want)), K)[0]
    assert np.abs(seg - uv_want).max() < 1.0  # the ray's points at 0 and 0.2 m, as seen
    uv_p = project(transform_points(invert(T_robot), p[None]), K)[0][0]
    a, b = seg
    off = abs((b - a)[0] * (uv_p - a)[1] - (b - a)[1] * (uv_p - a)[0]) / np.linalg.norm(b - a)
    assert off < 1.0 and np.linalg.norm(uv_p - a) > 10.0  # it passes through the object's top ...
    flat = plane_homography(s_seen, r_seen, board, K, K, 0.0).map(gaze[None])[0]
    assert np.linalg.norm(flat - a) < 1.0  # ... and starts at the seed's marker-plane point
    box = [uv_p[0] - 5, uv_p[1] - 5, uv_p[0] + 5, uv_p[1] + 5]
    assert distil_segment(np.array([box]), a, b).tolist() == [0] and distil(np.array([box]), flat).tolist() == []
    T_level = look_at([1.3, 0.4, 0.6], [0.0, 0.0, 0.65])  # a head looking a little up
    level_seen = {i: project(transform_points(invert(T_level), c), K)[0] for i, c in board.items()}
    with pytest.raises(MappingError) as e:  # a gaze above the horizon never meets the table
        gaze_ray_segment(level_seen, r_seen, board, K, K, (320.0, 240.0), 0.2)
    assert e.value.reason == "gaze_not_on_table" and "look at an object on the table" in str(e.value)
    with pytest.raises(MappingError):
        gaze_ray_segment(s_seen, r_seen, board, K, K, (np.nan, 1.0), 0.2)
    with pytest.raises(MappingError) as e:
        gaze_ray_segment({7: s_seen[0]}, r_seen, board, K, K, gaze, 0.2)
    assert e.value.reason == "markers_unknown"


def test_near_duplicate_boxes_go_and_the_order_stays():
    from gazeteach.localisation.proposals import dedup

    b = np.array([[0, 0, 10, 10], [50, 50, 60, 60], [0, 0, 10, 10.2], [20, 20, 40, 40], [50, 50, 60.1, 60]], float)
    assert dedup(b, 0.9).tolist() == [[0, 0, 10, 10], [50, 50, 60, 60], [20, 20, 40, 40]]
    assert len(dedup(b, 1.0)) == 5


def test_proposal_metrics_are_the_seeds_definitions():
    truth = (0.0, 0.0, 10.0, 10.0)
    boxes = np.array([[50, 50, 60, 60], [0, 0, 10, 10], [0, 0, 9, 10], [0, 0, 40, 40], [60, 0, 70, 5]], float)
    kept = distil(boxes, (5, 5))  # -> 1, 2, 3
    m = proposal_metrics(boxes, kept, truth, first_k=2)
    assert m["proposals_before"] == 5 and m["proposals_after"] == 3
    assert m["best_index_before"] == 2 and m["best_index_after"] == 1
    assert m["best_of_k_iou"] == pytest.approx(1.0)
    assert m["first_sufficient_after"] == 1
    assert m["precision_before"] == pytest.approx(2 / 5) and m["precision_after"] == pytest.approx(2 / 3)
    assert m["recall_after"] == pytest.approx(1.0)


def test_gaze_point_is_a_weighted_median_and_ignores_a_stray_glance():
    p = np.array([[10, 10], [12, 11], [11, 12], [300, 300], [np.nan, 1]])
    assert np.allclose(gaze_point(p), [12, 12]) or np.allclose(gaze_point(p), [11, 11])
    assert np.allclose(gaze_point(p, [5, 1, 1, 1, 1]), [10, 10])
    assert np.isnan(gaze_point(np.full((2, 2), np.nan))).all()


def test_a_box_on_the_table_is_lifted_back_to_its_place():
    K = Intrinsics.from_fov(640, 480, 50.0)
    T = look_at([-0.12, 0.0, 1.0], [0.62, 0.0, 0.0])
    lo, hi = np.array([0.55, -0.04, 0.0]), np.array([0.63, 0.04, 0.08])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv, _ = project(transform_points(invert(T), corners), K)
    box = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max())
    got = lift_box_to_table(box, T, K)
    assert got is not None
    c_true, c_got = (lo + hi) / 2, (got[0] + got[1]) / 2
    assert np.linalg.norm(c_true[:2] - c_got[:2]) < 0.03
    assert abs((got[1] - got[0])[1] - 0.08) < 0.02 and 0.04 < got[1][2] < 0.14
    est = estimate_from_box(box, T, K)
    assert est.source == "proposals" and len(est.points) > 100
    uv2, _ = project(transform_points(invert(T), est.points), K)
    assert box_iou((uv2[:, 0].min(), uv2[:, 1].min(), uv2[:, 0].max(), uv2[:, 1].max()), box) > 0.6
    # a box above the horizon cannot stand on the table
    assert lift_box_to_table((300, 0, 340, 5), look_at([0, 0, 1.0], [2.0, 0, 1.2]), K) is None


def test_boxes_no_object_can_fill_are_dropped_in_order():
    K = Intrinsics.from_fov(640, 480, 50.0)
    T = look_at([-0.12, 0.0, 1.0], [0.62, 0.0, 0.0])

    def box_of(lo, hi):
        c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        uv, _ = project(transform_points(invert(T), c), K)
        return [uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()]

    mug = box_of([0.58, -0.04, 0.0], [0.66, 0.04, 0.1])  # 8 x 8 x 10 cm
    row = box_of([0.5, -0.35, 0.0], [0.7, 0.35, 0.12])  # 70 cm of table
    small = box_of([0.60, -0.01, 0.0], [0.62, 0.01, 0.02])
    sky = [300.0, 0.0, 340.0, 5.0]  # above the horizon: never on the table
    boxes = np.array([row, mug, sky, small, row])
    assert 0.07 < lifted_size(mug, T, K) < 0.16 and lifted_size(row, T, K) > 0.6
    assert lifted_size(sky, look_at([0, 0, 1.0], [2.0, 0, 1.2]), K) == float("inf")
    kept = plausible(boxes, np.array([0, 1, 3, 4]), T, K, 0.0, 0.4)
    assert kept.tolist() == [1, 3]  # order kept, the 70 cm boxes gone
    assert plausible(boxes, np.array([0, 1, 4]), T, K, 0.0, 0.0).tolist() == [0, 1, 4]  # 0: the seed's rule
    assert plausible(boxes, np.zeros(0, int), T, K, 0.0, 0.4).tolist() == []


def test_selective_search_gives_ordered_boxes_and_rejects_bad_images():
    from gazeteach.localisation.proposals import ProposalError

    img = np.full((120, 160, 3), 200, np.uint8)
    img[40:80, 50:100] = (200, 30, 30)
    boxes = selective_search(img, "fast")
    assert boxes.ndim == 2 and boxes.shape[1] == 4 and len(boxes) > 1
    assert max(box_iou(tuple(b), (50, 40, 100, 80)) for b in boxes) > 0.9
    with pytest.raises(ProposalError):
        selective_search(np.zeros((10, 10), np.uint8))


def test_heatmap_feature_is_a_distribution_over_the_grid():
    f = gazeonly.heatmap_feature(np.array([[0, 0], [799, 599], [400, 300], [np.nan, 1]]), None, (800, 600), 10)
    assert f.shape == (100,) and f.sum() == pytest.approx(1.0)
    assert f[0] == pytest.approx(1 / 3) and f[99] == pytest.approx(1 / 3) and f[5 * 10 + 5] == pytest.approx(1 / 3)
    f3 = gazeonly.heatmap_feature(np.array([[0, 0]]), np.array([10.0]), (800, 600), 4)
    assert f3.shape == (64,) and f3[3] == 1.0  # deeper than R_z: the last depth cell
    f3 = gazeonly.heatmap_feature(np.array([[0, 0]]), np.array([1.0]), (800, 600), 4, max_depth=2.0, grid_z=8)
    assert f3.shape == (128,) and f3[4] == 1.0
    assert not gazeonly.heatmap_feature(np.zeros((0, 2)), None, (800, 600), 5).any()  # empty window: zeros


def _synthetic_recording(seed):
    """A scene camera looking at a table (depth grows towards the top of the image) with 3 boxes
    standing on it (nearer than the table behind them)."""
    from sim import gaze_windows

    rng = np.random.default_rng(seed)
    H, W = 600, 800
    rows = np.arange(H)[:, None] * np.ones((1, W))
    depth = 1.6 - rows / H * 0.8
    seg = np.zeros((H, W), int)
    for k in range(3):
        x, y = rng.integers(50, 650), rng.integers(150, 450)
        w, h = rng.integers(60, 140), rng.integers(60, 140)
        seg[y : y + h, x : x + w] = k + 1
        depth[y : y + h, x : x + w] = depth[min(y + h, H - 1), x] - 0.12
    K = Intrinsics.from_fov(W, H, 55.0)
    return gaze_windows.record((seg, depth), K, rng, 30.0, object_ids=[1, 2, 3])


def test_gaze_only_classifier_and_box_regressor_beat_chance_on_held_out_scenes():
    recs = [_synthetic_recording(s) for s in range(6)]
    ws = gazeonly.concat_windows(
        [gazeonly.cut_windows(t, px, d, tg, bx, 0.25, (800, 600), g) for g, (t, px, d, tg, bx) in enumerate(recs)]
    )
    assert 0.3 < ws.looked.mean() < 0.7 and len(ws.looked) > 500
    r = gazeonly.cross_validate(ws, 5, True, clf="knn", reg="bagged_trees", folds=3)
    majority = max(ws.looked.mean(), 1 - ws.looked.mean())
    assert r["accuracy"] > max(0.7, majority + 0.1)  # scenes held out: the split is by scene
    # the box from gaze alone: better than always answering the mean box
    assert r["box_err_mean_pct"] < 10.0
    with pytest.raises(ValueError):
        gazeonly.classifier("magic")


def test_sim_markers_are_seen_by_both_cameras_where_the_world_says(tmp_path):
    from sim.person import PersonConfig, SimPerson
    from sim.world import SimWorld, WorldConfig

    w = SimWorld(WorldConfig(markers=True))
    try:
        person = SimPerson(w, PersonConfig(), [])
        rgb, _, _ = w.render(w.T_base_body, w.cfg.body_camera)
        body = detect_markers(rgb)
        srgb, _, _, K, T_hc, T_bc = person.scene_view()
        scene = detect_markers(srgb)
        assert len(body) >= 6 and len(scene) >= 6
        for i, c in body.items():
            uv, _ = project(transform_points(invert(w.T_base_body), w.markers[i]), w.cfg.body_camera.intrinsics)
            assert np.abs(uv - c).max() < 3.0
        # the raised mapping plane maps a point 5 cm above the table better than the table's own homography
        p = np.array([[0.6, 0.1, 0.05]])
        s_uv, _ = project(transform_points(invert(T_bc), p), K)
        b_uv, _ = project(transform_points(invert(w.T_base_body), p), w.cfg.body_camera.intrinsics)
        flat = plane_homography(scene, body, w.markers, K, w.cfg.body_camera.intrinsics, 0.0).map(s_uv)
        raised = plane_homography(scene, body, w.markers, K, w.cfg.body_camera.intrinsics, 0.05).map(s_uv)
        assert np.linalg.norm(raised - b_uv) < 3.0 < np.linalg.norm(flat - b_uv)
    finally:
        w.close()


@pytest.mark.slow
def test_teaching_with_proposals_on_an_rgb_camera(tmp_path):
    from app.session import run_session

    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.update({"segment": {"method": "proposals"}, "tree": {"train": False}})
    rep = run_session("sim", sc, str(tmp_path / "s"), cfg, quiet=True)
    assert rep["final_status"] == "SUCCESS", rep
    o = rep["objects"][0]
    assert o["outcome"] == "SUCCESS" and o["frames"] > 20 and o["label_iou_mean"] > 0.3
    import json

    meta = json.load(open(next((tmp_path / "s").rglob("object.json"))))
    assert meta["source"] == "proposals"


@pytest.mark.slow
def test_a_rejected_proposal_is_not_shown_again(tmp_path):
    """The person rejects the right box once: the next search leaves it (and anything overlapping
    it by segment.reject_iou2d) out, so the second box shown is another one (without the exclusion,
    reject_iou2d 1.1, the re-gaze showed the same box again: IoU 0.92, measured)."""
    from app.session import build_session, finish_session
    from gazeteach.geometry import box_iou

    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug", "rejects": 1}])
    cfg = SessionConfig()
    cfg.update({"segment": {"method": "proposals"}, "tree": {"train": False, "gaze_attempts": 2}})
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    run_until(h, lambda h: len(h.truth.person.shown) >= 2, 120)
    shown = h.truth.person.shown
    finish_session(h, h.tree.root.status, 0)
    assert len(shown) == 2 and not shown[0]["answer"]
    assert box_iou(tuple(shown[0]["box2d"]), tuple(shown[1]["box2d"])) < 0.5


def test_proposals_on_a_backend_without_a_headset_camera_fail_at_setup():
    """ROS has no headset scene camera: the tree refuses at setup, naming the capability and the setting."""
    from behaviours.segment import ProposeBox, Segment
    from gazeteach.ports import BackendError

    cfg = SessionConfig()
    cfg.update({"segment": {"method": "proposals"}})
    leaf_blackboard(FakeBackend(), cfg)
    with pytest.raises(BackendError, match="'headset_camera' capability.*segment.method: cloud"):
        ProposeBox("Segment").setup()
    Segment("Segment").setup()  # the cloud method's leaf needs no headset camera


def test_proposals_without_a_headset_view_say_so():
    from py_trees.common import Status

    from behaviours.segment import ProposeBox
    from gazeteach.types import Fixation, RGBDFrame

    cfg = SessionConfig()
    cfg.update({"segment": {"method": "proposals"}})
    K = Intrinsics.from_fov(64, 48, 50.0)
    leaf_blackboard(
        FakeBackend({"headset_camera": FakeCamera(None, "headset_camera_optical")}),
        cfg,
        teach__gaze_frame=RGBDFrame(np.zeros((48, 64, 3), np.uint8), None, K, np.eye(4), 0.0, "body"),
        teach__fixations=[Fixation(0, 0.3, np.zeros(3), np.array([1.0, 0, 0]), None, 15)],
        teach__headset_view=None,
        teach__calibration=None,
        teach__rejected=None,
        teach__record=None,
        session__results=None,
    )
    leaf = ProposeBox("Segment")
    leaf.setup()
    leaf.tick_once()
    assert leaf.status == Status.FAILURE
    assert "headset" in leaf.feedback_message and "segment.method cloud" in leaf.feedback_message


def test_a_rejection_is_remembered_and_the_next_segment_excludes_it():
    from py_trees.common import Status

    from behaviours.confirm import AwaitConfirm, BoxConfirmed

    bb = leaf_blackboard(
        FakeBackend(teacher=FakeTeacher(confirmations=[None, False])),
        SessionConfig(),
        teach__estimate="first",
        teach__rejected=[],
        teach__record=None,
        session__results=None,
    )
    leaf, confirmed = AwaitConfirm("Await Confirm"), BoxConfirmed("Box Confirmed?")
    leaf.tick_once()
    assert leaf.status == Status.RUNNING
    leaf.tick_once()
    assert leaf.status == Status.SUCCESS and bb.get("/teach/rejected") == ["first"]
    confirmed.tick_once()
    assert confirmed.status == Status.FAILURE and "rejected" in confirmed.feedback_message
