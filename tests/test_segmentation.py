import numpy as np
import pytest

from gazeteach.config import SegmentConfig
from gazeteach.segmentation import SegmentationError, segment_object
from gazeteach.types import Fixation

EYE = np.array([1.3, 0.0, 0.8])


def _box(lo, hi, step=0.004):
    xs, ys, zs = (np.arange(l, h + 1e-9, step) for l, h in zip(lo, hi))
    faces = []
    for z in (hi[2],):
        X, Y = np.meshgrid(xs, ys); faces.append(np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1))
    for x in (lo[0], hi[0]):
        Y, Z = np.meshgrid(ys, zs); faces.append(np.stack([np.full(Y.size, x), Y.ravel(), Z.ravel()], 1))
    for y in (lo[1], hi[1]):
        X, Z = np.meshgrid(xs, zs); faces.append(np.stack([X.ravel(), np.full(X.size, y), Z.ravel()], 1))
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
