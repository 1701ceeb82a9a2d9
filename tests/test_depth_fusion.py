"""Temporal depth fusion (gazeteach/depth.py, segment.depth_frames): the median of a still
camera's frames has less noise, outvotes a frame's flying pixel or dropout, and never fuses frames
of a camera that moved."""

from dataclasses import replace

import numpy as np
import pytest

from gazeteach.depth import depth_returns, fuse_depth, fuse_frames
from gazeteach.geometry import Intrinsics
from gazeteach.types import RGBDFrame
from sim.depth import axial_sigma, d435

FX = 514.7  # px: the body camera


def test_sixteen_d435_frames_of_a_plane_have_a_third_of_one_frames_noise():
    depth = np.full((120, 160), 1.0, np.float32)
    grey = np.full((120, 160, 3), 128, np.uint8)
    rng = np.random.default_rng(0)
    frames = [d435(depth, grey, FX, rng) for _ in range(16)]
    one, fused = frames[0].std(), fuse_depth(frames).std()
    assert one == pytest.approx(axial_sigma(1.0, FX), rel=0.1)
    assert fused < 0.4 * one  # the median of 16: about 1.25 / 4 of it
    assert abs(float(fuse_depth(frames).mean()) - 1.0) < 2e-4  # and no bias


def test_a_frames_outlier_is_outvoted_and_a_pixel_with_too_few_returns_has_none():
    stack = [np.full((4, 4), 1.0, np.float32) for _ in range(4)]
    stack[0][0, 0] = 1.5  # a flying pixel in one frame
    for k in range(3):
        stack[k][1, 1] = 0.0  # returns in 1 of 4 frames
    for k in range(2):
        stack[k][2, 2] = np.nan  # returns in 2 of 4: the median of the two
    stack[2][2, 2], stack[3][2, 2] = 0.9, 1.1
    fused = fuse_depth(stack, min_share=0.5)
    assert fused[0, 0] == 1.0 and fused[1, 1] == 0.0 and fused[2, 2] == pytest.approx(1.0)
    assert fuse_depth(stack, min_share=0.25)[1, 1] == 1.0  # one return in four is enough at a quarter
    with pytest.raises(ValueError, match="min_share"):
        fuse_depth(stack, min_share=0.0)


def _frame(depth, t, T=None):
    K = Intrinsics(4, 4, 3.0, 3.0, 2.0, 2.0)
    return RGBDFrame(np.zeros((4, 4, 3), np.uint8), depth, K, np.eye(4) if T is None else T, t, "cam")


def test_frames_of_a_camera_that_moved_are_not_fused():
    a = _frame(np.full((4, 4), 1.0, np.float32), 0.0)
    b = _frame(np.full((4, 4), 1.2, np.float32), 0.1)
    c = _frame(np.full((4, 4), 1.2, np.float32), 0.2)
    moved = np.eye(4)
    moved[0, 3] = 0.01
    assert np.all(fuse_frames([a, b, c]).depth == np.float32(1.2))  # the median of 1.0, 1.2, 1.2
    out = fuse_frames([a, replace(b, T_base_cam=moved), replace(c, T_base_cam=moved)])
    assert out is a  # only the first frame's view is left: nothing to fuse
    assert fuse_frames([a]) is a
    with pytest.raises(ValueError, match="no frames"):
        fuse_frames([None])


@pytest.mark.slow
@pytest.mark.parametrize("depth_model", ["d435", "exact"])
def test_track_gaze_fuses_the_body_frames_of_its_window_and_stops_where_the_depth_does_not_change(
    tmp_path, depth_model
):
    """A D435 gives Track Gaze segment.depth_frames frames to fuse, and the box is the true one's;
    the exact depth is the same every frame, so the collecting stops at the second."""
    from py_trees.common import Status

    from app.session import build_session
    from gazeteach.config import SessionConfig
    from gazeteach.geometry import aabb_iou

    from conftest import scenario_from
    from fakes import run_until

    cfg = SessionConfig().set_from_strings(["tree.lockstep=true", "tree.train=false"])
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}], world={"depth_model": depth_model})
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)  # closed by conftest
    leaf = next(n for n in h.tree.root.iterate() if n.name == "Track Gaze")
    seg = next(n for n in h.tree.root.iterate() if n.name == "Segment")
    assert run_until(h, lambda h: seg.status == Status.SUCCESS, max_sim_s=120)
    if depth_model == "d435":
        assert len(leaf.frames) == cfg.segment.depth_frames and leaf.frame.extras["fused"] == len(leaf.frames)
    else:
        assert len(leaf.frames) == 1 and "fused" not in leaf.frame.extras
    est = seg.bb.get("/teach/estimate")
    truth = h.backend.capability("ground_truth").world.object_aabb("mug")
    assert aabb_iou(est.aabb_min, est.aabb_max, *(np.asarray(v) for v in truth)) > 0.6


def test_depth_returns_counts_the_gaze_points_the_camera_sees_at_their_depth():
    """segment.method auto's measure: of the hit points in view, those with a return at their own
    depth; no return, the table behind, NaN and out-of-view points are not counted as seen."""
    K = Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0)
    depth = np.full((48, 64), 1.0, np.float32)  # a wall 1 m ahead of a camera at the origin, looking along +z
    depth[:, :32] = 0.0  # the left half returns nothing (a black surface)
    f = RGBDFrame(np.zeros((48, 64, 3), np.uint8), depth, K, np.eye(4), 0.0, "body")
    right = [[0.1, 0.0, 1.0], [0.2, 0.1, 1.01]]  # seen, within the tolerance
    left = [[-0.1, 0.0, 1.0]]  # no return at its pixel
    nearer = [[0.1, 0.0, 0.8]]  # the depth there is the wall behind it
    ignored = [[np.nan, 0.0, 1.0], [0.1, 0.0, -1.0], [5.0, 0.0, 1.0]]  # NaN, behind the camera, outside
    r = depth_returns(np.array(right + left + nearer + ignored), f, 0.03)
    assert r == {"in_view": 4, "returned": 2, "share": 0.5}
    assert depth_returns(np.zeros((0, 3)), f, 0.03)["share"] is None
    assert depth_returns(None, f, 0.03) == {"in_view": 0, "returned": 0, "share": None}
