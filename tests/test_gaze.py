import numpy as np

from gazeteach.config import GazeConfig
from gazeteach.gaze import detect_fixations, fixations_from_gaze, ray_cloud_hit
from gazeteach.types import GazeBatch


def _dir(yaw_deg, pitch_deg):
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    return np.array([np.cos(p) * np.cos(y), np.cos(p) * np.sin(y), np.sin(p)])


def _stream(rng, jitter=0.3, blink=None):
    t = np.arange(0, 1.5, 0.02)
    yaw = np.where(t < 0.6, 0.0, np.where(t < 0.66, (t - 0.6) / 0.06 * 10.0, 10.0))
    d = np.array([_dir(a + rng.normal(0, jitter), rng.normal(0, jitter) - 30) for a in yaw])
    valid = np.ones(len(t), bool)
    if blink is not None:
        valid[blink] = False
        d[blink] = np.nan
    return t, d, valid


def test_idt_finds_two_fixations_around_a_saccade():
    t, d, v = _stream(np.random.default_rng(0))
    fx = detect_fixations(t, d, v, 2.5, 0.1)
    assert len(fx) == 2
    (a0, a1), (b0, b1) = fx
    assert t[a0] < 0.05 and 0.5 < t[a1 - 1] <= 0.62
    assert 0.64 <= t[b0] < 0.75 and t[b1 - 1] > 1.3


def test_blink_splits_and_nan_does_not_crash():
    t, d, v = _stream(np.random.default_rng(1), blink=slice(45, 50))  # 0.90-0.98 s, inside the 2nd fixation
    fx = detect_fixations(t, d, v, 2.5, 0.1)
    assert all(not (i0 <= k < i1) for i0, i1 in fx for k in range(45, 50))
    assert any(0.64 <= t[i0] and t[i1 - 1] < 0.9 for i0, i1 in fx)  # before the blink
    assert any(t[i0] >= 0.98 and t[i1 - 1] > 1.3 for i0, i1 in fx)  # after it


def test_no_and_invalid_gaze():
    assert detect_fixations(np.zeros(0), np.zeros((0, 3)), np.zeros(0, bool), 2.5, 0.1) == []
    t = np.arange(0, 1, 0.02)
    d = np.full((len(t), 3), np.nan)
    assert detect_fixations(t, d, np.ones(len(t), bool), 2.5, 0.1) == []
    b = GazeBatch(t, np.zeros((len(t), 3)), d, np.zeros(len(t), bool))
    assert fixations_from_gaze(b, np.eye(4), None, GazeConfig()) == []
    assert fixations_from_gaze(GazeBatch.empty(), np.eye(4), None, GazeConfig()) == []


def test_ray_cloud_hit_takes_the_first_surface():
    pts = np.array([[1.0, 0, 0], [2.0, 0, 0], [1.5, 0.5, 0]])
    assert np.allclose(ray_cloud_hit([0, 0, 0], [1, 0, 0], pts, 0.01), [1, 0, 0])
    assert ray_cloud_hit([0, 0, 0], [-1, 0, 0], pts, 0.01) is None
    assert ray_cloud_hit([0, 0, 0], [np.nan, 0, 0], pts, 0.01) is None
    assert ray_cloud_hit([0, 0, 0], [1, 0, 0], np.zeros((0, 3)), 0.01) is None
