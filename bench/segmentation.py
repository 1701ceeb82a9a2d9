"""``gazeteach bench segmentation``: gaze -> 3D segmentation on random sim scenes, against the truth.

Each scene: 3-6 procedural objects (and sometimes a pybullet_data distractor) at random places on
the table, in about 40 % of scenes a neighbour pushed against the target until they touch; a
simulated person with gaze offset, jitter and calibration error drawn from the ranges below looks
at the target for one gaze window. The pipeline is the one the tree runs (fixations -> ray cast
on the body camera's depth mesh -> segment_object); the truth is the target's model AABB (3D)
and the box of its rendered instance mask (2D). Latency is one 640x480 body frame from depth
image to box (cloud, crop, voxel, plane, clusters, split, choice, boxes), wall-clock, after one
warm-up scene. Two ablations run on the same input in the same process: without the
adjacent-object split, and with per-fixation votes instead of the silhouette likelihood.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.geometry import aabb_iou, box_iou, invert, mask_box, project, transform_points
from gazeteach.segmentation import SegmentationError, segment_object
from gazeteach.storage import atomic_write_json
from sim.scenes import build_scene, gaze_fixations
from sim.world import WorldConfig


@dataclass
class SceneResult:
    scene: int
    target_class: str
    n_objects: int
    adjacent: bool
    iou3d: float
    iou2d: float
    iou3d_nosplit: float
    latency_ms: float
    iou3d_vote: float = 0.0
    reason: str = ""
    gaze_on_target: float = float("nan")  # fraction of fixation hits on the target's body-camera mask


def _hits_on(frame, seg, uid, fixes) -> float:
    """Which share of the fixations' scene points lie on the target (its rendered mask, 2 px slack):
    tells a segmentation miss from gaze that landed on a neighbour."""
    import cv2

    pts = np.array([f.point for f in fixes if f.point is not None]).reshape(-1, 3)
    if not len(pts):
        return 0.0
    uv, z = project(transform_points(invert(frame.T_base_cam), pts), frame.intrinsics)
    mask = cv2.dilate((seg == uid).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    h, w = mask.shape
    c = np.clip(uv.astype(int), 0, [w - 1, h - 1])
    return float(np.mean(mask[c[:, 1], c[:, 0]] & (z > 0)))


def run_scene(index: int, seed: int, cfg: SessionConfig, person: str = "ideal", depth: str = "exact") -> SceneResult:
    rng = np.random.default_rng([seed, index])
    world, target, adjacent = build_scene(rng, index, WorldConfig(depth_model=depth))
    try:
        frame, seg, fixes = gaze_fixations(world, target, rng, cfg, seed * 1000 + index, person=person)
        uid = world.objects[target].uid
        gt_lo, gt_hi = world.object_aabb(target)
        gt_2d = mask_box(seg == uid)
        on_target = _hits_on(frame, seg, uid, fixes)
        n_obj = len(world.objects)
        cls = world.objects[target].class_name
    finally:
        world.close()
    res = SceneResult(index, cls, n_obj, adjacent, 0.0, 0.0, 0.0, float("nan"), gaze_on_target=on_target)
    # the configured pipeline, and two ablations on the same input: without the adjacent-object
    # split, and with per-fixation votes instead of the silhouette likelihood
    for variant in ("main", "nosplit", "vote"):
        scfg = cfg.segment
        if variant == "nosplit":
            scfg = replace(scfg, split=replace(scfg.split, adjacent=False))
        elif variant == "vote":
            scfg = replace(scfg, choose="vote")
        t0 = time.perf_counter()
        try:
            pts, rgb = frame.colored_cloud(stride=scfg.cloud_stride)
            est = segment_object(pts, fixes, scfg, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics, colors=rgb)
        except SegmentationError as e:
            if variant == "main":
                res.reason = e.reason
            continue
        finally:
            dt = (time.perf_counter() - t0) * 1000
        iou3 = aabb_iou(est.aabb_min, est.aabb_max, gt_lo, gt_hi)
        if variant == "main":
            res.iou3d, res.iou2d, res.latency_ms = iou3, box_iou(est.box2d, gt_2d), dt
        elif variant == "nosplit":
            res.iou3d_nosplit = iou3
        else:
            res.iou3d_vote = iou3
    return res


def _mean(xs):
    return float(np.mean(xs)) if len(xs) else float("nan")


def summarise(results: list[SceneResult]) -> dict:
    i3 = np.array([r.iou3d for r in results])
    lat = np.array([r.latency_ms for r in results if np.isfinite(r.latency_ms)])
    adj = [r for r in results if r.adjacent]
    return {
        "scenes": len(results),
        "iou3d_mean": _mean(i3),
        "recall3d_at_0_5": float(np.mean(i3 >= 0.5)) if len(i3) else float("nan"),
        "iou2d_mean": _mean([r.iou2d for r in results]),
        "latency_ms_p50": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
        "latency_ms_p95": float(np.percentile(lat, 95)) if len(lat) else float("nan"),
        "adjacent_iou3d_mean": _mean([r.iou3d for r in adj]),
        # the same scenes without the adjacent-object split (measured in the same run)
        "adjacent_scenes": len(adj),
        "adjacent_iou3d_mean_nosplit": _mean([r.iou3d_nosplit for r in adj]),
        "separate_iou3d_mean": _mean([r.iou3d for r in results if not r.adjacent]),
        "separate_iou3d_mean_nosplit": _mean([r.iou3d_nosplit for r in results if not r.adjacent]),
        "iou3d_mean_vote": _mean([r.iou3d_vote for r in results]),
        "recall3d_at_0_5_vote": float(np.mean([r.iou3d_vote >= 0.5 for r in results])) if results else float("nan"),
        "failures": sum(1 for r in results if r.reason),
        # scenes where most fixation hits fell on another object (the gaze itself pointed elsewhere)
        "gaze_mostly_off_target": sum(1 for r in results if r.gaze_on_target < 0.5),
    }


TARGETS = {
    "iou3d_mean": (">=", 0.80),
    "recall3d_at_0_5": (">=", 0.98),
    "iou2d_mean": (">=", 0.85),
    "latency_ms_p50": ("<=", 30.0),
}
SEED_FIGURES = {"iou3d_mean": 0.69, "iou2d_mean": 0.81, "recall3d_at_0_5": 1.0}  # HRI'22 [seed L3004-L3030]


def table(metrics: dict, results: list[SceneResult]) -> str:
    from .table import target_text, verdict

    lines = [f"{'metric':28s} {'value':>9s}  {'target':>9s}  {'seed (HRI22)':>12s}"]
    for k, v in metrics.items():
        tgt = TARGETS.get(k)
        t, ok = target_text(tgt), verdict(v, tgt)
        s = SEED_FIGURES.get(k)
        lines.append(f"{k:28s} {v:9.3f}  {t:>9s}  {'' if s is None else f'{s:12.2f}'}{ok}")
    by_cls: dict[str, list] = {}
    for r in results:
        by_cls.setdefault(r.target_class, []).append(r.iou3d)
    lines.append(
        "per target class (3D IoU): "
        + ", ".join(f"{c} {np.mean(v):.2f} (n={len(v)})" for c, v in sorted(by_cls.items()))
    )
    fails = [f"scene {r.scene} {r.target_class}: {r.reason}" for r in results if r.reason]
    if fails:
        lines.append("failed: " + "; ".join(fails))
    return "\n".join(lines)


def run_bench(
    quick: bool = False,
    seed: int = 0,
    scenes: int | None = None,
    cfg: SessionConfig | None = None,
    progress=print,
    person: str = "ideal",
    depth: str = "exact",
) -> dict:
    cfg = cfg or SessionConfig()
    n = scenes or (12 if quick else 60)
    results = []
    t0 = time.perf_counter()
    run_scene(0, seed, cfg, person, depth)  # warm-up, not counted: open3d's first calls cost ~0.4 s once per process
    for i in range(n):
        r = run_scene(i, seed, cfg, person, depth)
        results.append(r)
        if progress:
            progress(
                f"[{i + 1}/{n}] {r.target_class:7s} objects={r.n_objects} adjacent={int(r.adjacent)} "
                f"iou3d={r.iou3d:.2f} (no split {r.iou3d_nosplit:.2f}, vote {r.iou3d_vote:.2f}) iou2d={r.iou2d:.2f} "
                f"{r.latency_ms:.0f} ms gaze_on_target={r.gaze_on_target:.2f} {r.reason}"
            )
    metrics = summarise(results)
    out = {
        "bench": "segmentation",
        "metrics": metrics,
        "seed": seed,
        "person": person,
        "depth": depth,
        "quick": quick,
        "wall_s": time.perf_counter() - t0,
        "scenes": [r.__dict__ for r in results],
    }
    return out


def main(args) -> int:
    depth = getattr(args, "depth", None) or "exact"
    out = run_bench(args.quick, args.seed, args.scenes, cfg=getattr(args, "cfg", None), person=args.person, depth=depth)
    print(f"person: {args.person}, depth: {depth}")
    print(table(out["metrics"], [SceneResult(**r) for r in out["scenes"]]))
    print(f"wall {out['wall_s']:.1f} s")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
