"""Random table scenes shared by the benchmarks and the tests: 3-6 procedural objects (and
sometimes a pybullet_data distractor) at random places, in about 40 % of them a neighbour pushed
against the target until they touch, and one gaze window of a simulated person looking at the
target (``gazeteach bench segmentation`` and ``localisation`` measure on them; tests pick a few)."""

from __future__ import annotations

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.depth import fuse_depth
from gazeteach.gaze import DepthMeshScene, fixations_from_gaze
from gazeteach.types import GazeBatch, RGBDFrame

from .objects import FAMILIES, INSTANCES_PER_CLASS, make_object
from .person import SimPerson, TeachItem
from .world import SimWorld

# Sampled ranges (uniform). Offset and jitter: around the defaults (1.5 deg, 0.3 deg);
# HoloLens 2 eye tracking is specified at ~1.5 deg. Calibration: HRI'22 measured 2-4.5 mm and
# 1.6-1.9 deg medians for its marker calibration [seed L2963]; we draw up to those.
OFFSET_DEG = (0.5, 2.0)
JITTER_DEG = (0.2, 0.5)
CALIB_ERR_M = (0.0, 0.005)
CALIB_ERR_DEG = (0.0, 1.5)
HEAD_X, HEAD_Y, HEAD_Z = (1.25, 1.45), (-0.3, 0.3), (0.7, 0.9)
# Placement: the body camera's view of the table that the arm also reaches (m, base_link).
AREA_X, AREA_Y = (0.35, 0.78), (-0.38, 0.38)
TOUCHING_FRACTION = 0.4  # of scenes with a neighbour against the target
TOUCH_GAP_M = (0.0, 0.004)  # closest-point gap of "touching" neighbours (below DBSCAN's 1 cm eps)
DISTRACTOR_FRACTION = 0.3


def _radius(model) -> float:
    return float(np.linalg.norm(model.points[:, :2], axis=1).max())


def _place(rng, placed, r, tries=200):
    for _ in range(tries):
        xy = np.array([rng.uniform(*AREA_X), rng.uniform(*AREA_Y)])
        if all(np.linalg.norm(xy - q) >= r + rq + 0.03 for q, rq in placed):
            return xy
    return None


def _push_to_contact(world: SimWorld, mover: str, anchor: str, direction, gap: float):
    """Slide ``mover`` along ``direction`` towards ``anchor`` until their closest gap is ``gap``."""
    p, c = world.p, world.cid
    a, b = world.objects[mover].uid, world.objects[anchor].uid
    pos, orn = p.getBasePositionAndOrientation(a, physicsClientId=c)
    pos = np.array(pos)
    d = np.append(np.asarray(direction, float), 0.0)

    def gap_at(s):
        p.resetBasePositionAndOrientation(a, (pos + s * d).tolist(), orn, physicsClientId=c)
        pts = p.getClosestPoints(a, b, 1.0, physicsClientId=c)
        return min(q[8] for q in pts) if pts else 1.0

    lo, hi = 0.0, float(gap_at(0.0))
    if hi <= gap:
        return gap_at(0.0)
    for _ in range(30):  # bisection on the slide distance
        mid = (lo + hi) / 2
        if gap_at(mid) > gap:
            lo = mid
        else:
            hi = mid
    return gap_at(lo)


def build_scene(rng, index: int, world_cfg=None):
    """A world with 3-6 objects; returns (world, target name, adjacent flag)."""
    world = SimWorld(world_cfg)
    n = int(rng.integers(3, 7))
    classes = list(FAMILIES)
    placed, names = [], []
    adjacent = rng.uniform() < TOUCHING_FRACTION
    for k in range(n):
        cls = classes[int(rng.integers(len(classes)))]
        inst = int(rng.integers(INSTANCES_PER_CLASS))
        r = _radius(make_object(cls, inst))
        xy = _place(rng, placed, r)
        if xy is None:
            continue
        name = f"{cls}_{k}"
        world.add_object(name, cls, inst, xy, float(rng.uniform(-np.pi, np.pi)))
        placed.append((xy, r))
        names.append(name)
    target = names[0]
    touched = False
    if adjacent and len(names) > 1:
        # the neighbour comes from a random side, slid against the target
        t_xy = placed[0][0]
        ang = rng.uniform(0, 2 * np.pi)
        other = names[1]
        r_o = placed[1][1]
        start = t_xy + (placed[0][1] + r_o + 0.05) * np.array([np.cos(ang), np.sin(ang)])
        p, c = world.p, world.cid
        uid = world.objects[other].uid
        _, orn = p.getBasePositionAndOrientation(uid, physicsClientId=c)
        p.resetBasePositionAndOrientation(uid, [start[0], start[1], 0.001], orn, physicsClientId=c)
        g = _push_to_contact(
            world, other, target, -np.array([np.cos(ang), np.sin(ang)]), float(rng.uniform(*TOUCH_GAP_M))
        )
        touched = g < 0.01
        # the neighbour may now overlap a third object; move those out of the way
        o_xy = np.array(p.getBasePositionAndOrientation(uid, physicsClientId=c)[0][:2])
        for k in range(2, len(names)):
            if np.linalg.norm(placed[k][0] - o_xy) < placed[k][1] + r_o + 0.02:
                world.p.removeBody(world.objects[names[k]].uid, physicsClientId=c)
                del world.objects[names[k]]
    if rng.uniform() < DISTRACTOR_FRACTION:
        from sim.objects import DISTRACTORS

        kind = sorted(DISTRACTORS)[int(rng.integers(len(DISTRACTORS)))]
        occupied = [
            (np.array(world.p.getBasePositionAndOrientation(o.uid, physicsClientId=world.cid)[0][:2]), 0.1)
            for o in world.objects.values()
        ]
        xy = _place(rng, occupied, 0.06)
        if xy is not None:
            world.add_distractor("distractor", kind, xy, float(rng.uniform(-np.pi, np.pi)))
    return world, target, touched


def _body_frame(world: SimWorld, seed: int = 0, frames: int = 1, min_share: float = 0.25):
    """(frame, instance mask) of the body camera; with the D435 model and ``frames`` > 1, the
    fusion of that many frames of the still scene, each with its own noise, as Track Gaze fuses
    them (segment.depth_frames). Exact depth is the same every frame: one is enough."""
    spec = world.cfg.body_camera
    rgb, depth, seg = world.render(world.T_base_body, spec)
    if world.cfg.depth_model == "d435":
        from .depth import d435

        rng, specular = np.random.default_rng([seed, 26]), world.specular_mask(seg)
        depths = [d435(depth, rgb, spec.intrinsics.fx, rng, specular) for _ in range(max(1, frames))]
        depth = depths[0] if len(depths) == 1 else fuse_depth(depths, min_share)
    return RGBDFrame(rgb, depth, spec.intrinsics, world.T_base_body, 0.0, "body_camera_optical"), seg


def gaze_fixations(world, target, rng, cfg: SessionConfig, seed: int, with_person: bool = False, person: str = "ideal"):
    """One gaze window of the simulated person (extended by 1 s steps, as Track Gaze does,
    until min_fixations land on the scene or the timeout). ``with_person`` also returns the
    person and the calibration estimate the fixations were mapped with. ``person``: ideal (errors
    drawn from the ranges above, head still) or imperfect (PersonConfig.imperfect: its own
    per-person draws, head motion, 30 Hz with latency and jitter, centre / outline fixations)."""
    from .scenario import PERSON_PRESETS

    pcfg = PERSON_PRESETS[person](
        offset_deg=float(rng.uniform(*OFFSET_DEG)),
        jitter_deg=float(rng.uniform(*JITTER_DEG)),
        calibration_error_m=float(rng.uniform(*CALIB_ERR_M)),
        calibration_error_deg=float(rng.uniform(*CALIB_ERR_DEG)),
        head_position=(float(rng.uniform(*HEAD_X)), float(rng.uniform(*HEAD_Y)), float(rng.uniform(*HEAD_Z))),
        calibration_delay_s=0.0,
    )
    p = SimPerson(world, pcfg, [TeachItem(target, [target])], seed=seed)
    p.begin_object(0)
    frame, seg = _body_frame(world, seed, cfg.segment.depth_frames, cfg.segment.depth_min_share)
    scene = DepthMeshScene(frame)
    T_est, _ = p.calibration(0.0)
    batches, t, window, lag = [], 0.0, cfg.gaze.window_s, pcfg.latency_s
    fixes = []
    while t < cfg.gaze.timeout_s:
        batches.append(p.gaze(max(t - lag, 0.0), t + window - lag))  # what has arrived by t + window
        t += window
        fixes = fixations_from_gaze(GazeBatch.concat(batches), T_est, scene, cfg.gaze)
        if sum(f.point is not None for f in fixes) >= cfg.gaze.min_fixations:
            break
        window = 1.0
    if with_person:
        return frame, seg, fixes, p, T_est
    return frame, seg, fixes
