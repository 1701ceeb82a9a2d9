from dataclasses import replace

import numpy as np
import pytest

from gazeteach.config import SegmentConfig
from gazeteach.config.segment import SplitConfig
from gazeteach.segmentation import SegmentationError, segment_object
from gazeteach.types import Fixation

EYE = np.array([1.3, 0.0, 0.8])


def _box(lo, hi, step=0.004):
    xs, ys, zs = (np.arange(l, h + 1e-9, step) for l, h in zip(lo, hi))
    faces = []
    for z in (hi[2],):
        X, Y = np.meshgrid(xs, ys)
        faces.append(np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1))
    for x in (lo[0], hi[0]):
        Y, Z = np.meshgrid(ys, zs)
        faces.append(np.stack([np.full(Y.size, x), Y.ravel(), Z.ravel()], 1))
    for y in (lo[1], hi[1]):
        X, Z = np.meshgrid(xs, zs)
        faces.append(np.stack([X.ravel(), np.full(X.size, y), Z.ravel()], 1))
    return np.concatenate(faces)


def _scene():
    X, Y = np.meshgrid(np.arange(0.2, 1.0, 0.003), np.arange(-0.4, 0.4, 0.003))
    table = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    a = _box([0.45, 0.05, 0.0], [0.53, 0.13, 0.10])
    b = _box([0.60, -0.15, 0.0], [0.66, -0.09, 0.06])
    return np.concatenate([table, a, b]), (np.array([0.45, 0.05, 0.0]), np.array([0.53, 0.13, 0.10]))


def _fix(target, n=5, jitter=0.005, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        p = np.asarray(target, float) + rng.normal(0, jitter, 3)
        d = (p - EYE) / np.linalg.norm(p - EYE)
        out.append(Fixation(k, k + 0.3, EYE.copy(), d, p, 15))
    return out


def test_picks_the_object_under_the_gaze():
    pts, (lo, hi) = _scene()
    est = segment_object(pts, _fix([0.49, 0.09, 0.1]), SegmentConfig())
    assert np.allclose(est.aabb_min, lo, atol=0.01) and np.allclose(est.aabb_max, hi, atol=0.01)
    assert est.votes >= 4
    est2 = segment_object(pts, _fix([0.63, -0.12, 0.06]), SegmentConfig())
    assert est2.center[0] > 0.58 and est2.center[1] < -0.05


def test_votes_beat_a_single_stray_fixation():
    pts, _ = _scene()
    fx = _fix([0.49, 0.09, 0.1], n=4) + _fix([0.63, -0.12, 0.06], n=1, seed=3)
    est = segment_object(pts, fx, SegmentConfig())
    assert est.center[1] > 0.0


def test_a_rejected_box_is_excluded_from_the_next_segmentation():
    pts, (lo, hi) = _scene()
    fx = _fix([0.49, 0.09, 0.1], n=4) + _fix([0.63, -0.12, 0.06], n=1, seed=3)
    first = segment_object(pts, fx, SegmentConfig())
    assert first.center[1] > 0.0  # the voted-for box
    second = segment_object(pts, fx, SegmentConfig(), exclude=[(first.aabb_min, first.aabb_max)])
    assert second.center[0] > 0.58 and second.center[1] < -0.05  # the other one the gaze touched
    with pytest.raises(SegmentationError, match="rejected every object") as e:
        segment_object(
            pts, fx, SegmentConfig(), exclude=[(first.aabb_min, first.aabb_max), (second.aabb_min, second.aabb_max)]
        )
    assert e.value.reason == "all_rejected"
    # a box that only clips a part's edge does not exclude it
    clip = (first.aabb_min, first.aabb_min + 0.02)
    assert segment_object(pts, fx, SegmentConfig(), exclude=[clip]).center[1] > 0.0


def test_segmentation_stops_when_its_job_is_cancelled():
    pts, _ = _scene()

    def cancelled():
        raise KeyboardInterrupt("cancelled")

    with pytest.raises(KeyboardInterrupt):
        segment_object(pts, _fix([0.49, 0.09, 0.1]), SegmentConfig(), check=cancelled)


def test_empty_and_nan_clouds():
    with pytest.raises(SegmentationError) as e:
        segment_object(np.zeros((0, 3)), _fix([0.5, 0, 0]), SegmentConfig())
    assert e.value.reason == "empty_cloud"
    with pytest.raises(SegmentationError) as e:
        segment_object(np.full((5000, 3), np.nan), _fix([0.5, 0, 0]), SegmentConfig())
    assert e.value.reason == "empty_cloud"
    pts, _ = _scene()
    noisy = pts.copy()
    noisy[::3] = np.nan
    est = segment_object(noisy, _fix([0.49, 0.09, 0.1]), SegmentConfig())
    assert est.center[1] > 0.0


def test_gaze_on_the_table_or_nowhere():
    pts, _ = _scene()
    with pytest.raises(SegmentationError) as e:
        segment_object(pts, _fix([0.85, 0.3, 0.0], jitter=0.0), SegmentConfig())
    assert e.value.reason == "gaze_on_table"
    with pytest.raises(SegmentationError) as e:
        segment_object(pts, [], SegmentConfig())
    assert e.value.reason == "no_gaze_points"


def _cylinder(cx, cy, r, h, step=0.004):
    th = np.arange(0, 2 * np.pi, step / r)
    zs = np.arange(0, h + 1e-9, step)
    T, Z = np.meshgrid(th, zs)
    side = np.stack([cx + r * np.cos(T.ravel()), cy + r * np.sin(T.ravel()), Z.ravel()], 1)
    X, Y = np.meshgrid(np.arange(cx - r, cx + r, step), np.arange(cy - r, cy + r, step))
    inside = (X - cx) ** 2 + (Y - cy) ** 2 <= r * r
    top = np.stack([X[inside], Y[inside], np.full(inside.sum(), h)], 1)
    return np.concatenate([side, top])


def _touching_scene():
    """A red box and a blue cylinder (r 4 cm) whose side touches the box's +y face: as wide as
    the box, so the footprint has no neck; only the colour tells them apart."""
    X, Y = np.meshgrid(np.arange(0.2, 1.0, 0.003), np.arange(-0.4, 0.4, 0.003))
    table = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    box_lo, box_hi = np.array([0.45, 0.05, 0.0]), np.array([0.53, 0.13, 0.10])
    box = _box(box_lo, box_hi)
    cyl = _cylinder(0.49, 0.13 + 0.04 + 0.002, 0.04, 0.07)
    rgb = np.concatenate(
        [
            np.tile([180, 150, 110], (len(table), 1)),
            np.tile([200, 30, 30], (len(box), 1)),
            np.tile([30, 60, 200], (len(cyl), 1)),
        ]
    ).astype(np.uint8)
    return np.concatenate([table, box, cyl]), rgb, (box_lo, box_hi)


def test_touching_objects_of_two_colours_are_split_and_the_looked_at_one_kept():
    pts, rgb, (lo, hi) = _touching_scene()
    for choose in ("likelihood", "vote"):
        cfg = SegmentConfig(choose=choose)
        merged = segment_object(
            pts, _fix([0.49, 0.09, 0.1]), SegmentConfig(choose=choose, split=SplitConfig(adjacent=False)), colors=rgb
        )
        assert merged.aabb_max[1] > 0.2  # without the split, DBSCAN merges the two
        est = segment_object(pts, _fix([0.49, 0.09, 0.1]), cfg, colors=rgb)
        assert est.parts == 2
        assert np.allclose(est.aabb_min, lo, atol=0.012) and np.allclose(est.aabb_max, hi, atol=0.012)
        cyl = segment_object(pts, _fix([0.49, 0.172, 0.07]), cfg, colors=rgb)
        assert cyl.aabb_min[1] > 0.12 and cyl.aabb_max[1] < 0.22 and cyl.extent[2] < 0.08


def test_touching_objects_of_one_colour_are_split_at_the_neck():
    X, Y = np.meshgrid(np.arange(0.2, 1.0, 0.003), np.arange(-0.4, 0.4, 0.003))
    table = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    a = _cylinder(0.50, 0.00, 0.04, 0.08)
    b = _cylinder(0.50, 0.082, 0.035, 0.06)  # 2 mm gap: one DBSCAN cluster
    pts = np.concatenate([table, a, b])
    merged = segment_object(pts, _fix([0.50, 0.08, 0.06]), SegmentConfig(split=SplitConfig(adjacent=False)))
    assert merged.extent[1] > 0.14
    est = segment_object(pts, _fix([0.50, 0.08, 0.06]), SegmentConfig())
    assert est.parts == 2 and est.aabb_min[1] > 0.035 and est.extent[2] < 0.07


def test_a_ring_or_a_bar_is_not_cut_up():
    X, Y = np.meshgrid(np.arange(0.2, 1.0, 0.003), np.arange(-0.4, 0.4, 0.003))
    table = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    th = np.linspace(0, 2 * np.pi, 400)
    ring = []
    for rr in np.arange(0.035, 0.065, 0.004):  # a flat ring 3 cm wide, 3 cm high
        for z in np.arange(0.0, 0.03, 0.004):
            ring.append(np.stack([0.6 + rr * np.cos(th), rr * np.sin(th), np.full_like(th, z)], 1))
    ring = np.concatenate(ring)
    bar = _box([0.40, -0.30, 0.0], [0.60, -0.27, 0.03])
    pts = np.concatenate([table, ring, bar])
    est = segment_object(pts, _fix([0.6, 0.05, 0.03]), SegmentConfig())
    assert est.parts == 1 and est.extent[0] > 0.12 and est.extent[1] > 0.12
    est = segment_object(pts, _fix([0.45, -0.285, 0.03]), SegmentConfig())
    assert est.parts == 1 and est.extent[0] > 0.19


def _bar_footprint(w_end: int, w_neck: int, cell: float) -> np.ndarray:
    """Points, one per footprint cell, of a bar 40 cells long: w_end cells wide at both ends and
    w_neck cells wide in its middle 12."""
    pts = [
        [x * cell + cell / 2, (y - w / 2) * cell + cell / 2, 0.01]
        for x in range(40)
        for w in [w_neck if 14 <= x < 26 else w_end]
        for y in range(w)
    ]
    return np.array(pts)


def test_a_thin_bar_one_cell_narrower_in_the_middle_is_one_object():
    """What one camera sees of a bent banana on its side: a bar 2.5-3 cm wide, one 5 mm cell
    narrower in its middle. The ratio test alone (neck / part 0.67-0.71 < 0.75) cut it in two;
    a neck two cells narrower than a 4 cm bar is still a neck."""
    from gazeteach.segmentation import split_footprint

    cfg = SegmentConfig()
    for w_end, w_neck in ((6, 4), (5, 4), (6, 5)):
        assert split_footprint(_bar_footprint(w_end, w_neck, cfg.split.cell_m), cfg).max() == 0
    assert split_footprint(_bar_footprint(8, 4, cfg.split.cell_m), cfg).max() == 1


def test_the_table_band_is_measured_from_the_frames_own_noise():
    """segment.plane_band measured: sigma = a z^2 from the table's residuals, band 3 sigma, never
    under the fixed 5 mm; exact depth keeps 5 mm."""
    from gazeteach.segmentation import _plane_band

    cfg = SegmentConfig()
    rng = np.random.default_rng(0)
    cam = np.array([-0.12, 0.0, 1.0])
    xy = rng.uniform([0.3, -0.4], [1.0, 0.4], (20000, 2))
    flat = np.column_stack([xy, np.zeros(len(xy))])
    z2 = np.sum((flat - cam) ** 2, axis=1)
    a = 0.0031  # a D435's 3.1 mm at 1 m (sim/depth.py)
    noisy = flat + np.column_stack([np.zeros((len(xy), 2)), rng.normal(size=len(xy)) * a * z2])
    T = np.eye(4)
    T[:3, 3] = cam
    band, sigma = _plane_band(noisy, noisy[:, 2], T, cfg)
    far, near = np.array([[1.0, 0.0, 0.0]]), np.array([[0.3, 0.0, 0.0]])
    assert sigma(far)[0] == pytest.approx(a * np.sum((far - cam) ** 2), rel=0.05)
    assert band(far)[0] == pytest.approx(3 * sigma(far)[0], rel=1e-9) and band(far)[0] > 0.01
    assert band(near)[0] >= cfg.plane_distance_m
    band, sigma = _plane_band(flat, flat[:, 2], T, cfg)  # exact depth
    assert np.all(band(far) == cfg.plane_distance_m) and sigma(far)[0] == 0.0
    fixed, _ = _plane_band(noisy, noisy[:, 2], T, replace(cfg, plane_band="fixed"))
    assert fixed(far) == cfg.plane_distance_m


def test_the_table_plane_repeats_on_two_threads():
    """open3d's RANSAC is unseeded and its threads share one generator: a noisy table with clutter
    gave 30 planes in 30 calls unseeded, 3 seeded on two threads. Every call must give the same plane."""
    import open3d as o3d

    from gazeteach.segmentation import ransac_plane

    rng = np.random.default_rng(0)
    pts = np.r_[np.c_[rng.uniform(-0.5, 0.5, (6000, 2)), rng.normal(0, 0.004, 6000)], rng.uniform(-0.5, 0.5, (1500, 3))]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(2)
    try:
        fits = {(tuple(m), tuple(inl)) for m, inl in (ransac_plane(cloud, 0.006, 200, 0.9999) for _ in range(12))}
        assert o3d.utility.get_max_threads() == 2  # the caller's setting is given back
    finally:
        o3d.utility.set_max_threads(threads)
    assert len(fits) == 1
    ((model, inliers),) = fits
    assert abs(model[2]) > 0.99 and len(inliers) > 5000  # it is still the table
