import numpy as np

from gazeteach.geometry import (
    Intrinsics,
    aabb_iou,
    backproject,
    box_iou,
    clip_box,
    invert,
    look_at,
    mask_box,
    project,
    transform_points,
)


def test_look_at_is_an_optical_frame():
    T = look_at([0, 0, 1], [1, 0, 0])
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
    z = R[:, 2]
    assert np.allclose(z, np.array([1, 0, -1]) / np.sqrt(2))
    assert R[2, 1] < 0  # image y (down) points down in the world
    assert np.allclose(invert(T) @ T, np.eye(4))


def test_project_backproject_round_trip_synthetic():
    K = Intrinsics(64, 48, 50.0, 52.0, 31.0, 25.0)
    depth = np.random.default_rng(0).uniform(0.5, 2.0, (48, 64))
    pts, rc = backproject(depth, K)
    uv, z = project(pts, K)
    assert np.allclose(z, depth[rc[:, 0], rc[:, 1]])
    assert np.allclose(uv, rc[:, ::-1] + 0.5)


def test_round_trip_against_rendered_depth(world):
    """Back-projected rendered depth lands on the table (z=0) and on the object; projecting the
    points back gives the same pixels."""
    world.add_object("mug", "mug", 0, (0.45, 0.1))
    world.settle(0.3)
    spec = world.cfg.body_camera
    rgb, depth, seg = world.render(world.T_base_body, spec)
    K = spec.intrinsics
    table = seg == world.table
    pts, rc = backproject(depth, K, table)
    base = transform_points(world.T_base_body, pts)
    assert abs(np.median(base[:, 2])) < 0.002 and np.percentile(np.abs(base[:, 2]), 95) < 0.004
    mug = seg == world.objects["mug"].uid
    p_mug, rc_mug = backproject(depth, K, mug)
    b_mug = transform_points(world.T_base_body, p_mug)
    lo, hi = world.object_aabb("mug")
    inside = np.all((b_mug >= lo - 0.005) & (b_mug <= hi + 0.005), axis=1)
    assert inside.mean() > 0.97
    uv, _ = project(transform_points(invert(world.T_base_body), b_mug), K)
    assert np.allclose(uv, rc_mug[:, ::-1] + 0.5, atol=1e-6)


def test_ground_truth_box_from_mask(world):
    world.add_object("box", "box", 1, (0.5, -0.05))
    world.settle(0.3)
    spec = world.cfg.body_camera
    _, _, seg = world.render(world.T_base_body, spec)
    gt = mask_box(seg == world.objects["box"].uid)
    uv, _ = project(transform_points(invert(world.T_base_body), world.object_points("box")), spec.intrinsics)
    proj = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max())
    assert box_iou(gt, proj) > 0.9


def test_mask_box_and_ious():
    m = np.zeros((10, 20), bool)
    m[2:5, 3:9] = True
    assert mask_box(m) == (3.0, 2.0, 9.0, 5.0)
    assert mask_box(np.zeros((4, 4), bool)) is None
    assert box_iou((0, 0, 2, 2), (1, 1, 3, 3)) == 1 / 7
    assert box_iou(None, (0, 0, 1, 1)) == 0.0
    assert aabb_iou([0, 0, 0], [1, 1, 1], [0, 0, 0], [1, 1, 2]) == 0.5
    assert clip_box((-5, -5, 3, 3), 10, 10) == (0, 0, 3, 3)
    assert clip_box((20, 20, 30, 30), 10, 10) is None
