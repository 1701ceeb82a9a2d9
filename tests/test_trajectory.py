import numpy as np
import pytest

from gazeteach.trajectory import Limits, TrajectoryError, plan_through


def _lim(n):
    return Limits(np.full(n, 1.0), np.full(n, 3.0), np.full(n, 30.0))


def test_chain_passes_every_waypoint_within_limits():
    wps = np.array([[0, 0, 0], [0.3, 0.2, -0.1], [0.6, 0.3, -0.3], [0.8, 0.1, -0.2], [1.0, 0.0, 0.0]])
    tr = plan_through(wps, _lim(3))
    for t, q in zip(tr.waypoint_times, wps):
        assert np.allclose(tr.sample(t), q, atol=1e-6)
    ts = np.linspace(0, tr.duration, 400)
    v = np.array([tr.sample_state(t)[1] for t in ts])
    assert np.abs(v).max() <= 1.0 + 1e-6
    assert np.abs(tr.sample_state(tr.waypoint_times[2])[1]).max() > 0.05  # blended, not stop-and-go
    assert np.allclose(tr.sample_state(tr.duration)[1], 0, atol=1e-9)


def test_blending_is_faster_than_stopping():
    wps = np.array([[0.0], [0.3], [0.6], [0.9]])
    assert plan_through(wps, _lim(1)).duration < plan_through(wps, _lim(1), blend=False).duration


def test_ruckig_boundary_case_is_handled():
    # library-facts §2.4: 1.9 -> 2.0 with these limits raises in ruckig 0.19.4 without the jerk retry
    tr = plan_through([[1.9], [2.0]], Limits(np.array([1.305]), np.array([5.0]), np.array([50.0])))
    assert np.isclose(tr.sample(tr.duration)[0], 2.0)


def test_joint_limits_and_bad_input():
    with pytest.raises(TrajectoryError, match="joint limits"):
        plan_through([[0.0], [1.0]], _lim(1), np.array([-0.5]), np.array([0.5]))
    with pytest.raises(TrajectoryError, match="NaN"):
        plan_through([[0.0], [np.nan]], _lim(1))


def test_a_joint_that_would_overshoot_a_waypoint_at_its_limit_passes_it_at_rest():
    # joint 2 rises fast to 0.98 and must stop at 0.99, 1 cm below its limit 1.0: with its via velocity it
    # would overshoot (checked below); joint 1 moves on at speed throughout
    wps = np.array([[0.0, 0.0], [0.4, 0.98], [0.8, 0.99], [1.2, 0.5]])
    lower, upper = np.array([-2.0, -2.0]), np.array([2.0, 1.0])
    free = plan_through(wps, _lim(2))
    assert free.position_bounds()[1][1] > 1.0 + 1e-3  # without the limit the chain overshoots
    tr = plan_through(wps, _lim(2), lower, upper)
    lo, hi = tr.position_bounds()
    assert np.all(lo >= lower - 1e-6) and np.all(hi <= upper + 1e-6)
    for t, q in zip(tr.waypoint_times, wps):
        assert np.allclose(tr.sample(t), q, atol=1e-6)
    v = tr.sample_state(tr.waypoint_times[1])[1]
    assert abs(v[1]) < 1e-9 and abs(v[0]) > 0.05  # only the joint at its limit stops; the other still blends
