"""``gazeteach bench localisation``: the seed's earlier systems against 3D segmentation, on the
segmentation benchmark's scenes (same seeds, same scenes, same simulated person and gaze).

Per scene, with ArUco markers on the table's rim:
- **IROS'20 mapping**: the person's headset scene camera image and the body camera image -> shared
  marker corners -> homography; the fixations' scene-camera pixels -> body-camera pixels -> one gaze
  point (weighted median). Its error is measured against where the fixation rays really hit the
  scene (the depth mesh), projected into the body camera.
- **IROS'20 distillation**: selective search ("quality") on the body RGB image; boxes holding the
  mapped gaze point, order kept; of those, the boxes that one table-top object can fill once lifted
  onto the marker plane (``segment.proposal.max_object_m``, our addition), as Segment shows them;
  the seed's figures against the target's rendered box, and (``*_seed_rule``) without that filter.
- **HRI'22 3D segmentation** on the same fixations: its 2D box's IoU (``seg3d_iou2d``).
- **IRC'22 gaze-only**: a 30 s recording of the person looking around the scene (objects and
  elsewhere) in the scene camera, cut into windows -> 2D/3D heatmaps -> classifier and box
  regressor, 5-fold cross-validated by scene, swept over window sizes, grids and models as the
  seed did; the best configuration is reported, the whole sweep is in the JSON.
"""

from __future__ import annotations

import time

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.geometry import box_iou, invert, mask_box, project, transform_points
from gazeteach.localisation import gazeonly
from gazeteach.localisation.markers import MappingError, detect_markers, gaze_pixels, gaze_ray_segment, plane_homography
from gazeteach.localisation.proposals import (
    dedup,
    distil,
    distil_segment,
    gaze_point,
    plausible,
    proposal_metrics,
    selective_search,
)
from gazeteach.segmentation import SegmentationError, segment_object
from gazeteach.storage import atomic_write_json
from sim import gaze_windows
from sim.scenes import build_scene, gaze_fixations
from sim.world import WorldConfig

RECORDING_S = 30.0  # s of free looking per scene for the gaze-only windows (our choice)
FIRST_K = 3  # the person picks among the first 3 distilled boxes (IROS'20 [L2266, L2271-L2272])

# the seed's figures (seed-pipeline.md §1.8, seed-saliency.md §5.6-§5.7) and the targets
SEED = {
    "proposals_before": 2198,
    "proposals_after": 126.8,
    "best_index_before": 1314.9,
    "best_index_after": 61.5,
    "precision_gain": 21.0,
    "best_of_3_iou": 0.7,
    "gaze_only_accuracy": 0.92,
    "gaze_only_box_err": 8.3,
}
TARGETS = {
    "proposals_after": ("<=", 126.8),
    "best_index_after": ("<=", 61.5),
    "precision_gain": (">=", 21.0),
    "best_of_3_iou": (">=", 0.7),
    "gaze_only_accuracy": (">=", 0.92),
    "gaze_only_box_err": ("<=", 8.3),
}


MAP_HEIGHTS = (0.0, 0.03, 0.05, 0.08)  # m above the table: mapping planes measured side by side


def run_scene(index: int, seed: int, cfg: SessionConfig, mode: str = "quality", person_kind: str = "ideal") -> dict:
    rng = np.random.default_rng([seed, index])
    world, target, adjacent = build_scene(rng, index, WorldConfig(markers=True))
    out = {"scene": index, "adjacent": bool(adjacent)}
    try:
        frame, seg, fixes, person, T_est = gaze_fixations(
            world, target, rng, cfg, seed * 1000 + index, with_person=True, person=person_kind
        )
        uid = world.objects[target].uid
        truth = mask_box(seg == uid)
        out["target_class"] = world.objects[target].class_name
        srgb, sdepth, sseg, sK, T_head_scene, T_base_scene = person.scene_view()
        board = dict(world.markers)
        ids = [o.uid for o in world.objects.values()]
        rec = gaze_windows.record(
            (sseg, sdepth),
            sK,
            np.random.default_rng([seed, index, 7]),
            RECORDING_S,
            offset_deg=person.cfg.offset_deg,
            jitter_deg=person.cfg.jitter_deg,
            object_ids=ids,
        )
    finally:
        world.close()
    out["recording"] = rec
    # --- IROS'20 gaze mapping: fixations (headset frame) -> scene pixels -> homography -> body pixels
    R_est = T_est[:3, :3]
    d_head = np.array([R_est.T @ f.direction for f in fixes]).reshape(-1, 3)
    w = np.array([f.n_samples for f in fixes], float)
    spx = gaze_pixels(d_head, T_head_scene, sK)
    out["markers_scene"], out["markers_body"] = 0, 0

    # references, seen by the body camera: where the person really looked (the truth: the mapping
    # error is end to end, eye tracker and calibration included), and where the pipeline's own rays,
    # mapped with the estimated calibration, met the scene (the mapping alone)
    def body_px(points):
        points = np.asarray(points, float).reshape(-1, 3)
        return (
            project(transform_points(invert(frame.T_base_cam), points), frame.intrinsics)[0]
            if len(points)
            else points[:, :2]
        )

    hit = np.array([f.point if f.point is not None else np.full(3, np.nan) for f in fixes]).reshape(-1, 3)
    ref = body_px(hit)
    aimed = [person.true_target(0.5 * (f.t_start + f.t_end)) for f in fixes]
    ref_true = body_px([a if a is not None else np.full(3, np.nan) for a in aimed])
    ds, db = detect_markers(srgb), detect_markers(frame.rgb)
    out["markers_scene"], out["markers_body"] = len(ds), len(db)
    out["mapping"] = "ok"
    mapped = {}
    for hgt in MAP_HEIGHTS:
        try:
            h = plane_homography(ds, db, board, sK, frame.intrinsics, hgt)
            mapped[hgt] = h.map(spx)
            out["homography_rms_px"] = h.rms_px
        except MappingError as e:
            mapped[hgt] = np.full_like(spx, np.nan)
            out["mapping"] = e.reason
        for name, r in (("homography_err_px", ref_true), ("homography_err_px_vs_own_rays", ref)):
            err = np.linalg.norm(mapped[hgt] - r, axis=1)
            out[f"{name}@{hgt:g}"] = float(np.nanmedian(err)) if np.isfinite(err).any() else float("nan")
    bpx = mapped[cfg.segment.proposal.map_height_m]
    for name in ("homography_err_px", "homography_err_px_vs_own_rays"):
        out[name] = out[f"{name}@{cfg.segment.proposal.map_height_m:g}"]
    g_marker = gaze_point(bpx, w)
    g_depth = gaze_point(ref, w)
    # the stretch of the gaze ray over the table (segment.proposal.gaze_top_m; 0 = the one point g_marker)
    seg = np.stack([g_marker, g_marker])
    if cfg.segment.proposal.gaze_top_m > 0:
        try:
            seg = gaze_ray_segment(
                ds, db, board, sK, frame.intrinsics, gaze_point(spx, w), cfg.segment.proposal.gaze_top_m
            )
        except MappingError as e:
            seg = np.full((2, 2), np.nan)
            out["mapping"] = e.reason
    out["gaze_in_truth"] = bool(
        np.isfinite(g_marker).all() and truth[0] <= g_marker[0] <= truth[2] and truth[1] <= g_marker[1] <= truth[3]
    )
    # --- IROS'20 proposals, distilled by the marker-mapped gaze (and, for comparison, the depth-mapped gaze)
    t0 = time.perf_counter()
    raw = selective_search(frame.rgb, mode)
    boxes = dedup(raw, cfg.segment.proposal.dedup_iou)
    out["proposal_s"] = time.perf_counter() - t0
    table_z = float(np.mean([c[:, 2].mean() for c in board.values()]))
    max_m = cfg.segment.proposal.max_object_m

    def shown(bx, kept):  # what Segment offers the person: distilled, then only boxes one object can fill
        return plausible(bx, kept, frame.T_base_cam, frame.intrinsics, table_z, max_m)

    out["proposals"] = proposal_metrics(boxes, shown(boxes, distil_segment(boxes, seg[0], seg[1])), truth, FIRST_K)
    out["proposals_point_rule"] = proposal_metrics(boxes, shown(boxes, distil(boxes, g_marker)), truth, FIRST_K)
    out["proposals_seed_rule"] = proposal_metrics(boxes, distil(boxes, g_marker), truth, FIRST_K)  # IROS'20 alone
    out["proposals_raw"] = proposal_metrics(raw, distil(raw, g_marker), truth, FIRST_K)  # ... without de-duplication
    out["proposals_depth_gaze"] = proposal_metrics(boxes, shown(boxes, distil(boxes, g_depth)), truth, FIRST_K)
    # --- HRI'22 3D segmentation on the same fixations
    try:
        pts, rgb = frame.colored_cloud(stride=cfg.segment.cloud_stride)
        est = segment_object(
            pts, fixes, cfg.segment, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics, colors=rgb
        )
        out["seg3d_iou2d"] = box_iou(est.box2d, truth)
    except SegmentationError as e:
        out["seg3d_iou2d"], out["seg3d_reason"] = 0.0, e.reason
    return out


def gaze_only_sweep(recordings: list, quick: bool, progress=print, only: dict | None = None) -> list[dict]:
    """The seed's configuration sweep (windows x grids x 2D/3D x models), cross-validated by scene;
    ``only``: just that configuration (one row of a sweep)."""
    res = (800, 600)
    rows = []
    windows = (250, 500, 1000) if quick else gazeonly.WINDOWS_MS
    models = ("knn", "svm") if quick else ("knn", "bagged_trees", "svm")
    if only is not None:
        windows, models = (only["window_ms"],), (only["model"],)
    for wms in windows:
        ws = gazeonly.concat_windows(
            [
                gazeonly.cut_windows(t, px, d, tg, bx, wms / 1000.0, res, g)
                for g, (t, px, d, tg, bx) in enumerate(recordings)
            ]
        )
        for three_d in (False, True) if only is None else (only["feature"] == "3D",):
            for grid in (gazeonly.GRIDS_3D if three_d else gazeonly.GRIDS_2D) if only is None else (only["grid"],):
                for m in models:
                    if only is None and m == "bagged_trees" and (wms < 250 or grid >= (15 if three_d else 30)):
                        continue  # minutes per fold there, and never the best (measured)
                    t0 = time.perf_counter()
                    r = gazeonly.cross_validate(ws, grid, three_d, clf=m, reg=None)
                    r.update(
                        {
                            "window_ms": wms,
                            "grid": grid,
                            "feature": "3D" if three_d else "2D",
                            "model": m,
                            "cv_s": time.perf_counter() - t0,
                        }
                    )
                    rows.append(r)
                    if progress:
                        progress(
                            f"  gaze-only {r['feature']} window {wms} ms grid {grid} {m:12s} "
                            f"accuracy {r['accuracy']:.3f} ({r['windows']} windows, {r['cv_s']:.1f} s)"
                        )
    return rows


def gaze_only_regression(
    recordings: list, best: dict, quick: bool, progress=print, only: dict | None = None
) -> list[dict]:
    """Box regression with the chosen classifier configuration ``best``, per feature and
    regressor; ``only``: just that feature and regressor."""
    res = (800, 600)
    ws = gazeonly.concat_windows(
        [
            gazeonly.cut_windows(t, px, d, tg, bx, best["window_ms"] / 1000.0, res, g)
            for g, (t, px, d, tg, bx) in enumerate(recordings)
        ]
    )
    rows = []
    for three_d in (False, True) if only is None else (only["feature"] == "3D",):
        grid = best["grid"]
        for reg in (("gp",) if quick else ("gp", "bagged_trees")) if only is None else (only["regressor"],):
            t0 = time.perf_counter()
            r = gazeonly.cross_validate(
                ws, grid, three_d, clf=best["model"], reg=reg, max_reg_train=800 if quick else 1500
            )
            r.update(
                {
                    "window_ms": best["window_ms"],
                    "grid": grid,
                    "feature": "3D" if three_d else "2D",
                    "regressor": reg,
                    "cv_s": time.perf_counter() - t0,
                }
            )
            rows.append(r)
            if progress:
                e = r["box_err_pct"]
                progress(
                    f"  box regression {r['feature']} grid {grid} {reg:12s} x {e['x']:.1f} y {e['y']:.1f} "
                    f"w {e['w']:.1f} h {e['h']:.1f} % ({r['cv_s']:.1f} s)"
                )
    return rows


def _mean(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def summarise(scenes: list[dict], clf_rows: list[dict], reg_rows: list[dict], clf_rep: dict, reg_rep: dict) -> dict:
    """``clf_rows`` / ``reg_rows``: the sweep on the selection scenes; ``clf_rep`` / ``reg_rep``:
    the chosen configuration on the other scenes (what gaze_only_accuracy / _box_err report)."""
    P = [s["proposals"] for s in scenes]
    pb, pa = _mean([p["precision_before"] for p in P]), _mean([p["precision_after"] for p in P])
    best_c = max(clf_rows, key=lambda r: r["accuracy"])
    best_r = min(reg_rows, key=lambda r: r["box_err_mean_pct"])
    return {
        "proposals_before": _mean([p["proposals_before"] for p in P]),
        "proposals_after": _mean([p["proposals_after"] for p in P]),
        "best_index_before": _mean([p["best_index_before"] for p in P]),
        "best_index_after": _mean([p["best_index_after"] for p in P if p["best_index_after"] > 0]),
        # the seed's ratio of mean precisions (0.382 / 0.018, seed-pipeline.md §1.8)
        "precision_gain": pa / pb if pb > 0 else float("nan"),
        "best_of_3_iou": _mean([p["best_of_k_iou"] for p in P]),
        "gaze_only_accuracy": clf_rep["accuracy"],
        "gaze_only_box_err": reg_rep["box_err_mean_pct"],
        "seg3d_iou2d": _mean([s["seg3d_iou2d"] for s in scenes]),
        # context, measured in the same run
        "best_of_3_iou_ge_0_7": float(np.mean([p["best_of_k_iou"] >= 0.7 for p in P])),
        "best_iou_full_set": _mean([p["best_iou"] for p in P]),
        "first_sufficient_after": _mean([p["first_sufficient_after"] for p in P if p["first_sufficient_after"] > 0]),
        "no_sufficient_box_kept": int(sum(p["first_sufficient_after"] == 0 for p in P)),
        # distilled by the one mapped gaze point (segment.proposal.gaze_top_m = 0), then the size check
        "proposals_after_point_rule": _mean([s["proposals_point_rule"]["proposals_after"] for s in scenes]),
        "precision_gain_point_rule": (
            _mean([s["proposals_point_rule"]["precision_after"] for s in scenes]) / max(pb, 1e-12)
        ),
        "best_of_3_iou_point_rule": _mean([s["proposals_point_rule"]["best_of_k_iou"] for s in scenes]),
        "no_sufficient_box_kept_point_rule": int(
            sum(s["proposals_point_rule"]["first_sufficient_after"] == 0 for s in scenes)
        ),
        # the seed's distillation alone (one gaze point, proposal.max_object_m = 0: every box holding it)
        "proposals_after_seed_rule": _mean([s["proposals_seed_rule"]["proposals_after"] for s in scenes]),
        "best_index_after_seed_rule": _mean(
            [
                s["proposals_seed_rule"]["best_index_after"]
                for s in scenes
                if s["proposals_seed_rule"]["best_index_after"] > 0
            ]
        ),
        "precision_gain_seed_rule": (
            _mean([s["proposals_seed_rule"]["precision_after"] for s in scenes]) / max(pb, 1e-12)
        ),
        "best_of_3_iou_seed_rule": _mean([s["proposals_seed_rule"]["best_of_k_iou"] for s in scenes]),
        "best_of_3_iou_ge_0_7_seed_rule": float(
            np.mean([s["proposals_seed_rule"]["best_of_k_iou"] >= 0.7 for s in scenes])
        ),
        # selective search's own list, without de-duplication (segment.proposal.dedup_iou = 1), seed rule
        "proposals_before_raw": _mean([s["proposals_raw"]["proposals_before"] for s in scenes]),
        "proposals_after_raw": _mean([s["proposals_raw"]["proposals_after"] for s in scenes]),
        "best_index_before_raw": _mean([s["proposals_raw"]["best_index_before"] for s in scenes]),
        "best_index_after_raw": _mean(
            [s["proposals_raw"]["best_index_after"] for s in scenes if s["proposals_raw"]["best_index_after"] > 0]
        ),
        "precision_gain_raw": (
            _mean([s["proposals_raw"]["precision_after"] for s in scenes])
            / max(_mean([s["proposals_raw"]["precision_before"] for s in scenes]), 1e-12)
        ),
        "best_of_3_iou_raw": _mean([s["proposals_raw"]["best_of_k_iou"] for s in scenes]),
        "best_of_3_iou_depth_gaze": _mean([s["proposals_depth_gaze"]["best_of_k_iou"] for s in scenes]),
        "homography_err_px": _mean([s["homography_err_px"] for s in scenes]),
        "homography_err_px_vs_own_rays": _mean([s["homography_err_px_vs_own_rays"] for s in scenes]),
        "mapping_failures": int(sum(s["mapping"] != "ok" for s in scenes)),
        "gaze_in_truth_box": float(np.mean([s["gaze_in_truth"] for s in scenes])),
        "proposal_s_mean": _mean([s["proposal_s"] for s in scenes]),
        # the sweep's best on the scenes it was chosen on (optimistic; what the bench reported before)
        "gaze_only_accuracy_on_selection": best_c["accuracy"],
        "gaze_only_box_err_on_selection": best_r["box_err_mean_pct"],
        "gaze_only_best": {k: best_c[k] for k in ("feature", "window_ms", "grid", "model")},
        "gaze_only_box_err_pct": reg_rep["box_err_pct"],
        "gaze_only_box_best": {k: best_r[k] for k in ("feature", "grid", "regressor")},
    }


def table(m: dict) -> str:
    from .table import target_text, verdict

    lines = [f"{'metric':28s} {'value':>9s}  {'target':>9s}  {'seed':>9s}"]
    for k, v in m.items():
        if isinstance(v, dict):
            lines.append(f"{k:28s} {v}")
            continue
        tgt = TARGETS.get(k)
        s = SEED.get(k)
        lines.append(f"{k:28s} {v:9.3f}  {target_text(tgt):>9s}  {'' if s is None else f'{s:9.3f}'}{verdict(v, tgt)}")
    return "\n".join(lines)


def run_bench(
    quick: bool = False,
    seed: int = 0,
    scenes: int | None = None,
    cfg: SessionConfig | None = None,
    progress=print,
    mode: str = "quality",
    person: str = "ideal",
) -> dict:
    cfg = cfg or SessionConfig()
    n = scenes or (12 if quick else 60)
    t0 = time.perf_counter()
    results = []
    for i in range(n):
        r = run_scene(i, seed, cfg, mode, person)
        results.append(r)
        if progress:
            p = r["proposals"]
            progress(
                f"[{i + 1}/{n}] {r.get('target_class', '?'):8s} markers {r['markers_scene']}/{r['markers_body']} "
                f"map err {r['homography_err_px']:.0f} px, proposals {p['proposals_before']} -> "
                f"{p['proposals_after']}, best index {p['best_index_before']} -> {p['best_index_after']}, "
                f"best of 3 IoU {p['best_of_k_iou']:.2f} (depth gaze "
                f"{r['proposals_depth_gaze']['best_of_k_iou']:.2f}), 3D seg 2D IoU {r['seg3d_iou2d']:.2f}"
            )
    recs = [r.pop("recording") for r in results]
    # the gaze-only configuration is chosen on the even scenes and reported on the odd ones: the
    # best of a sweep scored on the folds it was chosen on is optimistic (issue 23)
    sel, rep = recs[0::2], recs[1::2]
    clf = gaze_only_sweep(sel, quick, progress)
    best = max(clf, key=lambda r: r["accuracy"])
    reg = gaze_only_regression(sel, best, quick, progress)
    best_r = min(reg, key=lambda r: r["box_err_mean_pct"])
    if progress:
        progress(f"  gaze-only: chosen on {len(sel)} scenes, reported on the other {len(rep)}")
    clf_rep = gaze_only_sweep(rep, quick, progress, only=best)
    reg_rep = gaze_only_regression(rep, best, quick, progress, only=best_r)
    metrics = summarise(results, clf, reg, clf_rep[0], reg_rep[0])
    return {
        "bench": "localisation",
        "metrics": metrics,
        "seed": seed,
        "quick": quick,
        "mode": mode,
        "person": person,
        "wall_s": time.perf_counter() - t0,
        "scenes": results,
        "gaze_only_classification": clf,
        "gaze_only_regression": reg,
        "gaze_only_reported": {"classification": clf_rep[0], "regression": reg_rep[0]},
    }


def main(args) -> int:
    out = run_bench(args.quick, args.seed, args.scenes, cfg=getattr(args, "cfg", None), person=args.person)
    print(f"person: {args.person}")
    print(table(out["metrics"]))
    print(f"wall {out['wall_s']:.1f} s")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
