"""The simulated person, ideal and imperfect (sim/person/): head motion, tracker latency and
sample-interval jitter, per-person draws, and fixation targets biased to the centre and outline."""

from dataclasses import replace

import numpy as np
import pytest

from gazeteach.geometry import transform_points
from sim.person import PersonConfig, SimPerson, TeachItem
from sim.person.gaze_model import centre_edge_weights
from sim.scenario import ScenarioError, load_scenario, parse_scenario
from sim.world import SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    w.add_object("mug", "mug", 0, (0.5, 0.1))
    w.settle(0.3)
    yield w
    w.close()


def samples(person, t1, step=0.05):
    """Gaze in small windows, each sample with the fixation target it was aimed at."""
    out, t = [], 0.0
    while t < t1:
        b = person.gaze(t, t + step)
        for k in range(len(b)):
            out.append((b.t[k], b.origin[k], b.direction[k], b.valid[k], person.gaze_model.fix_target.copy()))
        t += step
    return out


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_ideal_person_keeps_its_head_still(world):
    p = SimPerson(world, PersonConfig(), [TeachItem("mug", ["mug"])], seed=1)
    p.begin_object(0)
    s = samples(p, 2.0)
    assert np.allclose(p.head_pose(1.3), np.eye(4))
    assert all(np.allclose(o, 0) for _, o, _, _, _ in s)
    assert np.allclose(np.diff([t for t, *_ in s]), 1 / 50)


def test_imperfect_person_moves_its_head_and_samples_at_30_hz_with_jitter(world):
    cfg = PersonConfig.imperfect(off_target_prob_range=(0.0, 0.0), blink_rate_hz=0.0)
    p = SimPerson(world, cfg, [TeachItem("mug", ["mug"])], seed=2)
    p.begin_object(0)
    s = samples(p, 20.0)
    t = np.array([x[0] for x in s])
    dt = np.diff(t)
    assert 30 * 20 * 0.9 < len(t) < 30 * 20 * 1.1
    assert 0.15 < dt.std() / dt.mean() < 0.25  # gaze_interval_jitter 0.2
    origins = np.array([x[1] for x in s])
    assert 0.004 < origins.std(axis=0).mean() < 0.02  # head_sway_m 0.01 (a few sway periods in 20 s)
    # the head turned toward the mug: its yaw at the end is a share of the direction to it
    c = np.mean(world.object_aabb("mug"), axis=0)
    d = p.T_base_headset[:3, :3].T @ (c - p.T_base_headset[:3, 3])
    aim = np.arctan2(d[1], d[0])
    yaw = np.arctan2(p.head_pose(20.0)[1, 0], p.head_pose(20.0)[0, 0])
    assert abs(yaw - cfg.head_turn_fraction * aim) < np.radians(3 * cfg.head_sway_deg)
    # each ray, taken in base_link from its own (moving) origin, misses its target by the person's
    # offset and jitter alone: the head's motion is in the ray, not an error
    errs = []
    for _, o, d, ok, target in s:
        if ok:
            R = p.T_base_headset[:3, :3]
            origin = transform_points(p.T_base_headset, o[None])[0]
            errs.append(angle_deg(R @ d, target - origin))
    errs = np.array(errs)
    assert abs(np.median(errs) - p.cfg.offset_deg) < 3 * p.cfg.jitter_deg + 0.3  # saccades add a tail
    # and the systematic part is the person's own offset, in its own direction: the median (yaw,
    # pitch) error in the head's frame, where the tracker's error is made. The jitter averages out of
    # it; a person without an offset gives (0, 0) here, 1.4 deg from this one's
    yp = []
    for t, o, d, ok, target in s:
        if ok:
            R_head = p.T_base_headset[:3, :3] @ p.head_pose(t)[:3, :3]
            g = R_head.T @ (p.T_base_headset[:3, :3] @ d)
            a = R_head.T @ (target - transform_points(p.T_base_headset, o[None])[0])
            a = a / np.linalg.norm(a)
            yp.append([np.arctan2(g[1], g[0]) - np.arctan2(a[1], a[0]), np.arcsin(g[2]) - np.arcsin(a[2])])
    a = np.radians(p.draws["offset_direction_deg"])
    want = p.cfg.offset_deg * np.array([np.cos(a), np.sin(a)])
    assert np.abs(np.degrees(np.median(yp, axis=0)) - want).max() < 0.25, (np.degrees(np.median(yp, axis=0)), want)
    # the truth the benchmarks measure against: where the person meant to look at each sample's time
    # (the helper gives a whole 50 ms window the target at its end, so a window that spans a new
    # fixation disagrees on its first samples)
    same = [np.allclose(p.true_target(t), target) for t, _, _, _, target in s]
    assert np.mean(same) > 0.9


def test_latency_delays_delivery(world):
    from sim.backend import SimBackend

    sc = load_scenario("quick")
    sc.person = PersonConfig.imperfect()
    b = SimBackend(sc)
    try:
        b.gaze.read()
        for _ in range(20):
            b.step(0.1)
        g = b.gaze.read()
        assert g.t[-1] <= b.clock.now() - 0.1 + 1e-9 and g.t[-1] > b.clock.now() - 0.1 - 0.1
    finally:
        b.close()


def test_per_person_draws_come_from_their_ranges_and_differ_between_people(world):
    cfg = PersonConfig(per_person=True)
    a = SimPerson(world, cfg, [], seed=1).draws
    b = SimPerson(world, cfg, [], seed=2).draws
    for k in ("offset_deg", "jitter_deg", "calibration_error_m", "calibration_error_deg", "off_target_prob"):
        lo, hi = getattr(cfg, k + "_range")
        assert lo <= a[k] <= hi and lo <= b[k] <= hi
        assert a[k] != b[k]
    # the ideal person's draws are its settings
    ideal = SimPerson(world, PersonConfig(), [], seed=1).draws
    assert ideal["offset_deg"] == 1.5 and ideal["calibration_error_m"] == 0.003


def test_centre_edge_weights_favour_centre_and_outline():
    mask = np.zeros((60, 80), bool)
    mask[10:50, 20:60] = True
    rows, cols = np.nonzero(mask)
    pix = np.stack([rows, cols], 1)
    w = centre_edge_weights(mask, pix, centre_sd=0.25, edge_share=0.3)
    assert w.sum() == pytest.approx(1.0)
    edge = (rows == 10) | (rows == 49) | (cols == 20) | (cols == 59)
    assert w[edge].sum() >= 0.3
    dist = np.hypot(rows - rows.mean(), cols - cols.mean())
    inner = ~edge
    # away from the outline the targets lie nearer the centre than uniform ones would
    assert (w[inner] * dist[inner]).sum() / w[inner].sum() < 0.8 * dist[
        inner
    ].mean()  # a Gaussian of sd 10 px in a 40 px square: 0.75


def test_scenario_person_preset():
    base = {"objects": [{"name": "m", "class": "mug", "xy": [0.5, 0.1]}], "teach": [{"object": "m"}]}
    sc = parse_scenario(base | {"person": {"preset": "imperfect", "latency_s": 0.05}}, "t")
    assert sc.person.gaze_rate_hz == 30.0 and sc.person.latency_s == 0.05 and sc.person.per_person
    assert parse_scenario(base, "t").person == PersonConfig()
    with pytest.raises(ScenarioError, match="preset"):
        parse_scenario(base | {"person": {"preset": "sleepy"}}, "t")
    with pytest.raises(ScenarioError, match="fixation_targets"):
        parse_scenario(base | {"person": {"fixation_targets": "anywhere"}}, "t")
    assert replace(PersonConfig.imperfect(), per_person=False).fixation_targets == "centre_edges"


def test_the_imperfect_person_judges_the_ar_box_by_eye(world):
    """judge_box ar_view: the drawn box against the object's own box, as outlines in the eye's view.
    A 2.5 cm shift along the line of sight barely shows; the same shift across it does, and a box
    moved clear of the object is rejected."""
    from types import SimpleNamespace

    cfg = PersonConfig(judge_box="ar_view", calibration_error_m=0.0, calibration_error_deg=0.0)
    p = SimPerson(world, cfg, [TeachItem("mug", ["mug"])], seed=3)
    p.begin_object(0)
    lo, hi = (np.asarray(v) for v in world.object_aabb("mug"))
    sight = (lo + hi) / 2 - p.eye(0.0)
    sight /= np.linalg.norm(sight)
    across = np.cross(sight, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)

    def show(shift):
        p.show_box(SimpleNamespace(aabb_min=lo + shift, aabb_max=hi + shift, box2d=None), 0.0)
        return p.shown[-1]

    exact, along, side, off = show(0.0), show(0.025 * sight), show(0.025 * across), show(0.08 * across)
    assert exact["iou_view"] == pytest.approx(1.0) and exact["answer"]
    assert along["iou_view"] > 0.85 and along["answer"]
    assert along["iou_view"] > side["iou_view"] + 0.1  # across the line of sight it shows
    assert along["iou3d"] < along["iou_view"]  # the 3D rule would judge it harsher
    assert off["iou_view"] < 0.2 and not off["answer"]
    with pytest.raises(ValueError, match="judge_box"):
        PersonConfig(judge_box="squint").validate()


def test_the_headset_hits_its_spatial_mesh_near_the_surface_it_looks_at(world):
    """Each valid sample carries where its ray met the headset's coarse mesh (headset frame); a
    blink carries NaN; a person without a mesh sends no hits."""
    cfg = PersonConfig(off_target_prob=0.0, offset_deg=0.0, jitter_deg=0.0)
    p = SimPerson(world, cfg, [TeachItem("mug", ["mug"])], seed=4)
    p.begin_object(0)
    b = p.gaze(0.0, 6.0)
    hits = transform_points(p.T_base_headset, b.hits())
    ok = np.all(np.isfinite(hits), axis=1)
    assert (ok == b.valid).all() and b.valid.sum() > 200  # a hit for each valid sample, none in a blink
    lo, hi = (np.asarray(v) for v in world.object_aabb("mug"))
    cell = np.sqrt(2.0 / cfg.spatial_mesh_tris_per_m3)
    # within a mesh cell of the mug's box: the coarse mesh blurs the surface, it does not move it
    out = np.maximum(lo - hits[ok], 0) + np.maximum(hits[ok] - hi, 0)
    assert np.median(np.linalg.norm(out, axis=1)) < 0.5 * cell and np.mean(np.linalg.norm(out, axis=1) < cell) > 0.9
    # the finer the mesh, the closer the hits (the resolution is a real parameter)
    fine = SimPerson(
        world,
        PersonConfig(off_target_prob=0.0, offset_deg=0.0, jitter_deg=0.0, spatial_mesh_tris_per_m3=8000.0),
        [TeachItem("mug", ["mug"])],
        seed=4,
    )
    fine.begin_object(0)
    fb = fine.gaze(0.0, 6.0)
    fh = transform_points(fine.T_base_headset, fb.hits())[fb.valid]
    fout = np.maximum(lo - fh, 0) + np.maximum(fh - hi, 0)
    assert np.mean(np.linalg.norm(fout, axis=1)) < np.mean(np.linalg.norm(out, axis=1))
    none = SimPerson(world, PersonConfig(spatial_mesh_tris_per_m3=0.0), [TeachItem("mug", ["mug"])], seed=4)
    none.begin_object(0)
    assert none.gaze(0.0, 1.0).hit is None
    from gazeteach.config import SegmentConfig
    from gazeteach.localisation.gazebox import gaze_box

    box = gaze_box(hits, SegmentConfig())
    assert np.linalg.norm(box.center[:2] - (lo + hi)[:2] / 2) < 0.03  # the seed's box finds the mug
