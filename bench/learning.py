"""``gazeteach bench learning``: SimOMD, the sim's analogue of the seed's OMD dataset
[seed-pipeline §3.6], and how well the robot's own labels teach a detector.

SimOMD: the 10 procedural classes (sim/objects.py) x 4 instances that differ in shape and
colour. Instances 0 and 1 of each class are taught one at a time through the full tree with the
simulated person (gaze, segmentation, confirmation, class name, arc, recording, labelling; no
Train), 36 views each; instances 2 and 3 appear only in the test set: each alone on the table
with a distractor, rendered from random wrist-camera viewpoints (elevations 25-70 deg, so the
recording's 45 deg ring is among them, and distances of 1.2-2.6 object diagonals), ground
truth from the instance mask. Those instances were never recorded; the viewpoints are not kept
apart from the recording's.

Detectors trained on the same recorded frames (the default model and train.transfer, TL-F):
``auto`` on the labels the robot made, ``gt`` on the rendered ground-truth boxes of those frames
(the upper bound); then, on the robot's labels, the seed's other training variants TL-U and S
[seed L3428-3450], and TL-F and S without their feature caches. All are evaluated on the test set with
faster-coco-eval and printed like the seed's tables, with the seed's three curves as a PNG.
The default run's every epoch is also scored on the test set, to show how the validation AP
that picks the best epoch tracks the test AP.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import replace

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.detector import (
    DetectionSet,
    TrainingError,
    coco_evaluate,
    evaluation_table,
    predict,
    train_detector,
)
from gazeteach.memory import peak_rss_mb, reset_peak_rss
from gazeteach.progress import Progress
from gazeteach.storage import atomic_write_json, complete_frames, load_rgb, read_json
from sim.objects import CLASS_SETS
from sim.scenario import parse_scenario

TRAIN_INSTANCES, TEST_INSTANCES = (0, 1), (2, 3)
TARGETS = {
    "ratio_map50": (">=", 0.95),
    "map50_auto": (">=", 0.74),
    "train_s": ("<=", 300.0),
    "peak_rss_mb": ("<=", 6000.0),
    "detect_ms_p50": ("<=", 250.0),
}
# The seed's Faster R-CNN (ResNet-50-FPN) on OMD's test set, S / TL-U / TL-F, % [seed L3428-3450]
SEED_TABLE = {"mAP50": (62.8, 68.8, 66.9), "mAP75": (9.8, 7.5, 31.4), "mAP": (22.8, 23.6, 33.6)}
VARIANTS = ("tlf", "tlu", "s")
NOCACHE = ("tlf-nocache", "s-nocache")  # the same without the frozen-feature cache: what it saves


def _on_table(cls: str, inst: int, r: float, b: float) -> list:
    """(x, y) at distance ``r`` and bearing ``b`` from the base, moved out along x as far as the
    object's footprint needs to stay on the table (a 27 cm frisbee)."""
    from sim.objects import make_object
    from sim.world import WorldConfig

    lo, hi = make_object(cls, inst).local_aabb
    rad = float(np.linalg.norm(np.maximum(np.abs(lo[:2]), np.abs(hi[:2]))))
    return [max(r * float(np.cos(b)), WorldConfig().table_x[0] + rad + 0.005), r * float(np.sin(b))]


def teach_scenario(
    cls: str,
    inst: int,
    k: int,
    seed: int,
    rng,
    person: str = "ideal",
    robot: str = "ideal",
    depth: str = "exact",
    move_closer: bool = False,
):
    """One object to teach at 0.45-0.6 m, bearing +-25 deg. ``move_closer``: when the robot cannot
    reach around it and asks, the person moves it to 0.4 m on the same bearing (the dialogue's Move
    It Closer; bench --pipelines, where OMD's 27 cm frisbee needs it)."""
    b = np.radians(rng.uniform(-25, 25))
    r = rng.uniform(0.45, 0.6)
    item = {"object": "target", "name": cls}
    if move_closer:
        item["move_to"] = _on_table(cls, inst, 0.4, b)
    data = {
        "name": f"simomd-{cls}{inst}",
        "seed": int(seed * 1000 + k),
        "objects": [
            {
                "name": "target",
                "class": cls,
                "instance": inst,
                "xy": _on_table(cls, inst, r, b),
                "yaw": float(rng.uniform(-np.pi, np.pi)),
            }
        ],
        "distractors": [],
        "teach": [item],
        "heldout": {"views_per_object": 0},
        "person": {"preset": person},
        "world": {"preset": robot, "depth_model": depth},
    }
    return parse_scenario(data, source=f"SimOMD {cls} {inst}")


def teach_all(
    classes,
    seed,
    cfg,
    root,
    progress=print,
    person: str = "ideal",
    robot: str = "ideal",
    depth="exact",
    rows=None,
    move_closer: bool = False,
) -> list[dict]:
    """Teach instances 0 and 1 of every class, one session each; ``rows``: a list that gets each
    session's run_object figures."""
    from .recording import run_object

    rng = np.random.default_rng(seed + 5)
    taught = []
    for k, (cls, inst) in enumerate((c, i) for c in classes for i in TRAIN_INSTANCES):
        r = run_object(
            k, seed, cfg, root, scenario=teach_scenario(cls, inst, k, seed, rng, person, robot, depth, move_closer)
        )
        sess = os.path.join(root, f"object{k:02d}", "dataset")
        dirs = [
            dp
            for dp, _, fs in os.walk(sess)
            if "object.json" in fs and read_json(os.path.join(dp, "object.json")).get("status") == "complete"
        ]
        if rows is not None:  # label.refine multiview: whether the one shape was made, or why not
            hull = read_json(os.path.join(dirs[0], "object.json")).get("hull") if dirs else None
            rows.append(r | {"instance": inst, "multiview": hull})
        taught += [{"class": cls, "instance": inst, "dir": d, "dataset": sess} for d in dirs]
        if progress:
            iou = np.mean(r["label_ious"]) if r["label_ious"] else float("nan")
            progress(
                f"taught {k + 1}/{len(classes) * len(TRAIN_INSTANCES)}: {cls} #{inst} {r['outcome']}, "
                f"{r['frames']} frames, label IoU {iou:.3f}"
            )
    return taught


def training_sets(taught, cat_id, max_side, val_fraction):
    """(auto train, auto val, gt train, gt val): the same frames, the robot's labels or the
    rendered boxes; validation frames one contiguous stretch of every object's sweep, as Train
    (dataset.validation_stretch)."""
    from gazeteach.dataset import validation_stretch

    sets = {
        ("auto", "train"): ([], [], []),
        ("auto", "val"): ([], [], []),
        ("gt", "train"): ([], [], []),
        ("gt", "val"): ([], [], []),
    }
    import cv2

    for t in taught:
        d = t["dir"]
        frames = complete_frames(d)
        val_idx = set(validation_stretch(len(frames), val_fraction))
        for k, i in enumerate(frames):
            roi_p, gt_p = os.path.join(d, "roi", f"{i:04d}.json"), os.path.join(d, "gt", f"{i:04d}.json")
            auto = (
                next((l["box"] for l in read_json(roi_p)["labels"] if l["own"]), None)
                if os.path.exists(roi_p)
                else None
            )
            gt = read_json(gt_p) if os.path.exists(gt_p) else {"boxes": {}, "pixels": {}}
            gbox = gt["boxes"].get("target") if gt["pixels"].get("target", 0) >= 50 else None
            if auto is None and gbox is None:
                continue
            img = load_rgb(os.path.join(d, "rgb", f"{i:04d}.png"))
            s = min(1.0, max_side / max(img.shape[:2]))
            if s < 1.0:
                img = cv2.resize(img, (round(img.shape[1] * s), round(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
            split = "val" if k in val_idx else "train"
            for kind, box in (("auto", auto), ("gt", gbox)):
                ims, bxs, lbs = sets[(kind, split)]
                ims.append(img)
                bxs.append(
                    np.array([box], np.float32).reshape(-1, 4) * s if box is not None else np.zeros((0, 4), np.float32)
                )
                lbs.append(np.array([cat_id[t["class"]]] if box is not None else [], np.int64))
    return {k: DetectionSet(*v) for k, v in sets.items()}


def test_set(classes, cat_id, views: int, seed: int):
    from sim.heldout import instance_views

    return DetectionSet(*instance_views([(c, i) for c in classes for i in TEST_INSTANCES], cat_id, views, seed))


def detect_timing(model_path: str, seed: int, classes, repeats: int = 15) -> dict:
    """Redetection's cost: the detector on one 640x480 body-camera frame of a SimOMD scene (and on
    the Detect leaf's window of it), median of ``repeats`` after one warm-up, 2 threads."""
    import torch

    from behaviours.detect import crop_window
    from gazeteach.detector import load_model
    from sim.world import SimWorld

    rng = np.random.default_rng(seed + 7)
    w = SimWorld()
    try:
        for k, cls in enumerate(classes[:4]):
            w.add_object(
                f"o{k}", cls, TEST_INSTANCES[0], [0.45 + 0.1 * (k % 2), -0.2 + 0.13 * k], float(rng.uniform(-3, 3))
            )
        w.settle(0.5)
        frame, _, _ = w.render(w.T_base_body, w.cfg.body_camera)
    finally:
        w.close()
    model, _ = load_model(model_path)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    out = {}
    try:
        x0, y0, x1, y1 = crop_window(frame.shape, (frame.shape[1] / 2, frame.shape[0] / 2))
        for name, img in (
            ("detect_ms_p50", frame),
            ("detect_window_ms_p50", np.ascontiguousarray(frame[y0:y1, x0:x1])),
        ):
            predict(model, [img])
            times = []
            for _ in range(repeats):
                t = time.perf_counter()
                predict(model, [img])
                times.append(1000 * (time.perf_counter() - t))
            out[name] = float(np.median(times))
    finally:
        torch.set_num_threads(threads)
    return out


def epoch_test_ap(model_dir: str, history, test, cats, score_threshold: float, transfer: str) -> list[float]:
    """Test AP50 of every epoch's checkpoint of a run (the frozen layers' output on the test
    images computed once)."""
    import torch

    from gazeteach.detector import apply_transfer, load_model, predict_cached
    from gazeteach.featcache import FeatureCache

    cache, out, model = FeatureCache(), [], None
    for h in history:
        path = os.path.join(model_dir, f"epoch_{h['epoch']:03d}.pt")
        if model is None:
            model, _ = load_model(path)
            apply_transfer(model, transfer)  # what was frozen: its output on the test images is computed once
        else:
            model.load_state_dict(torch.load(path, map_location="cpu", weights_only=False)["state_dict"])
        out.append(coco_evaluate(test, predict_cached(model, test, cache, score_threshold), cats)["AP50"])
    return out


def run_bench(
    quick: bool = False,
    seed: int = 0,
    cfg: SessionConfig | None = None,
    keep: str | None = None,
    n_classes: int | None = None,
    progress=print,
    variants=None,
    person: str = "ideal",
    robot: str = "ideal",
    classes_set: str = "simomd",
    depth: str = "exact",
) -> dict:
    """``variants``: the training variants to compare on the robot's labels besides the default
    one (default: TL-U and S and TL-F without its cache in the full run; none with ``quick``)."""
    from gazeteach.detector import detector_weights, load_model

    cfg = (cfg or SessionConfig()).copy()
    classes = sorted(CLASS_SETS[classes_set])[: (n_classes or (4 if quick else 10))]
    if quick:
        cfg.record.views = cfg.record.views or 24
    extra = [
        v
        for v in (variants if variants is not None else ([] if quick else list(VARIANTS + NOCACHE)))
        if v != cfg.train.transfer
    ]
    bad = [v for v in extra if v not in VARIANTS + NOCACHE]
    if bad:
        raise ValueError(f"unknown training variant(s) {bad}; choose from {', '.join(VARIANTS + NOCACHE)}")
    root = keep or tempfile.mkdtemp(prefix="gazeteach-bench-learning-")
    t0 = time.perf_counter()
    cats = [{"id": k + 1, "name": c, "supercategory": "object"} for k, c in enumerate(classes)]
    cat_id = {c: k + 1 for k, c in enumerate(classes)}
    log = progress or (lambda s: None)
    try:
        taught = teach_all(classes, seed, cfg, root, progress, person, robot, depth)
        t_teach = time.perf_counter() - t0
        tc = cfg.train
        sets = training_sets(taught, cat_id, int(tc.image_size * 4 / 3), tc.val_fraction)
        test = test_set(classes, cat_id, 6 if quick else 12, seed)
        from sim.pretrain import pretrained_weights, weights_path

        pre_cached = os.path.exists(weights_path(tc.model, tc.image_size))
        t1 = time.perf_counter()
        weights = None  # made once and cached (like the seed's COCO weights): timed apart from train_s
        if tc.transfer != "s" or any(not v.startswith("s") for v in extra):
            weights = detector_weights(replace(tc, transfer="tlf"), pretrained_weights, log=log)
        t_pre = time.perf_counter() - t1
        runs, peak = {}, 0.0

        def run(name, kind, tcfg):
            reset_peak_rss()
            t1 = time.perf_counter()
            out_dir = os.path.join(root, f"model_{name}")
            diverged = []
            while True:  # a variant that diverges is trained again at half the learning rate, and says so
                try:
                    bar = Progress(f"[{name}] training") if progress else None
                    r = train_detector(
                        sets[(kind, "train")],
                        sets[(kind, "val")],
                        cats,
                        tcfg,
                        out_dir,
                        log=lambda s: log(f"[{name}] {s.strip()}"),
                        weights_path=weights,
                        progress=bar,
                    )
                    break
                except TrainingError as e:
                    if "diverged" not in str(e) or len(diverged) >= 2:
                        raise
                    diverged.append(tcfg.lr)
                    log(f"[{name}] diverged at lr {tcfg.lr:g}; again at {tcfg.lr / 2:g}")
                    shutil.rmtree(out_dir, ignore_errors=True)
                    tcfg = replace(tcfg, lr=tcfg.lr / 2)
                    t1 = time.perf_counter()
            train_s = time.perf_counter() - t1
            rss = peak_rss_mb()
            model, _ = load_model(r["model_path"])
            m = coco_evaluate(test, predict(model, test.images, score_threshold=tcfg.score_threshold), cats)
            runs[name] = {
                "metrics": m,
                "train_s": train_s,
                "best_epoch": r["best_epoch"],
                "history": r["history"],
                "train_images": r["train_images"],
                "val_images": r["val_images"],
                "peak_rss_mb": rss,
                "feature_cache": r.get("feature_cache"),
                "transfer": tcfg.transfer,
                "lr": tcfg.lr,
                "diverged_at_lr": diverged,
                "model_path": r["model_path"],
                "model_dir": out_dir,
            }
            return rss or 0.0  # 0: not measured (no /proc here)

        peak = max(peak, run("auto", "auto", tc))
        peak = max(peak, run("gt", "gt", tc))
        for v in extra:
            tv = replace(
                tc,
                transfer=v.split("-")[0],
                cache_augmentations=0 if v.endswith("-nocache") else tc.cache_augmentations,
            )
            peak = max(peak, run(v, "auto", tv))
        a, g = runs["auto"]["metrics"], runs["gt"]["metrics"]
        test_ap = epoch_test_ap(
            runs["auto"]["model_dir"], runs["auto"]["history"], test, cats, tc.score_threshold, tc.transfer
        )
        val_ap = [h["val_AP50"] for h in runs["auto"]["history"]]
        from scipy.stats import spearmanr

        rho = spearmanr(val_ap, test_ap).statistic if len(set(val_ap)) > 1 and len(set(test_ap)) > 1 else float("nan")
        track = {
            "val_ap50_by_epoch": val_ap,
            "test_ap50_by_epoch": test_ap,
            "val_test_spearman": float(rho),
            "test_map50_best_epoch": float(max(test_ap)),
            "best_test_epoch": int(np.argmax(test_ap)) + 1,
        }
        metrics = {
            "classes": len(classes),
            "taught_objects": len(taught),
            "test_images": len(test),
            "train_images": runs["auto"]["train_images"],
            "val_images": runs["auto"]["val_images"],
            "map50_auto": a["AP50"],
            "map_auto": a["AP"],
            "map75_auto": a["AP75"],
            "mar100_auto": a["AR100"],
            "map50_gt": g["AP50"],
            "map_gt": g["AP"],
            "map75_gt": g["AP75"],
            "ratio_map50": a["AP50"] / g["AP50"] if g["AP50"] > 0 else float("nan"),
            "ratio_map": a["AP"] / g["AP"] if g["AP"] > 0 else float("nan"),
            "train_s": runs["auto"]["train_s"],
            "train_s_gt": runs["gt"]["train_s"],
            "teach_s": t_teach,
            "pretrain_s": t_pre,
            "pretrain_was_cached": pre_cached,
            "peak_rss_mb": peak,
            "best_epoch_auto": runs["auto"]["best_epoch"],
        }
        for v in VARIANTS + NOCACHE:
            name = "auto" if v == tc.transfer else v
            if name in runs:
                key = v.replace("-", "_")
                m = runs[name]["metrics"]
                metrics.update(
                    {
                        f"map50_{key}": m["AP50"],
                        f"map75_{key}": m["AP75"],
                        f"map_{key}": m["AP"],
                        f"train_s_{key}": runs[name]["train_s"],
                    }
                )
        metrics.update(track)
        metrics.update(detect_timing(runs["auto"]["model_path"], seed, classes))
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    for r in runs.values():
        r.pop("model_dir", None)
        if keep is None:
            r.pop("model_path", None)
    return {
        "bench": "learning",
        "metrics": metrics,
        "quick": quick,
        "seed": seed,
        "classes": classes,
        "label_method": cfg.label.method,
        "model": cfg.train.model,
        "transfer": cfg.train.transfer,
        "weights": weights,
        "hue_jitter": cfg.train.hue_jitter,
        "grayscale": cfg.train.grayscale,
        "cache_augmentations": cfg.train.cache_augmentations,
        "runs": runs,
        "auto": runs["auto"],
        "gt": runs["gt"],
        "wall_s": time.perf_counter() - t0,
    }


def variant_table(out: dict) -> str:
    """The seed's comparison of training variants: per class AP (%) for S / TL-U / TL-F on the
    robot's labels, the class means, and the seed's own means (OMD, Faster R-CNN R50-FPN)."""
    names = {"s": "S", "tlu": "TL-U", "tlf": "TL-F"}
    cols = [(v, "auto" if v == out["transfer"] else v) for v in ("s", "tlu", "tlf")]
    cols = [(v, r) for v, r in cols if r in out["runs"]]
    lines = [
        "training variants on the robot's labels, SimOMD test set, AP %",
        f"{'class':14s} " + " ".join(f"{names[v]:>6s}" for v, _ in cols),
    ]
    for c in out["classes"]:
        lines.append(
            f"{c:14s} " + " ".join(f"{100 * out['runs'][r]['metrics']['per_class'][c]['AP']:6.1f}" for _, r in cols)
        )
    lines.append(f"{'lr':14s} " + " ".join(f"{out['runs'][r]['lr']:6g}" for _, r in cols))
    for key, _seed_i in (("AP50", 0), ("AP75", 1), ("AP", 2)):
        label = {"AP50": "mAP50", "AP75": "mAP75", "AP": "mAP"}[key]
        ours = " ".join(f"{100 * out['runs'][r]['metrics'][key]:6.1f}" for _, r in cols)
        seeds = " ".join(f"{SEED_TABLE[label][('s', 'tlu', 'tlf').index(v)]:6.1f}" for v, _ in cols)
        lines.append(f"{label:14s} {ours}   seed (OMD): {seeds}")
    return "\n".join(lines)


def main(args) -> int:
    if getattr(args, "pipelines", None):
        raise ValueError("--pipelines is bench/pipelines.py's: run it through `gazeteach bench learning --pipelines`")
    variants = getattr(args, "variants", None)
    depth = getattr(args, "depth", None) or "exact"
    out = run_bench(
        args.quick,
        args.seed,
        getattr(args, "cfg", None),
        keep=getattr(args, "keep", None),
        n_classes=args.scenes,
        variants=variants.split(",") if variants else None,
        person=args.person,
        robot=args.robot,
        classes_set=getattr(args, "classes", None) or "simomd",
        depth=depth,
    )
    print(f"person: {args.person}, robot: {args.robot}, depth: {depth}, classes: {', '.join(out['classes'])}")
    print(evaluation_table(out["auto"]["metrics"], "trained on the robot's labels (auto), SimOMD test set, %"))
    print(evaluation_table(out["gt"]["metrics"], "trained on ground-truth boxes of the same frames (gt), %"))
    if len(out["runs"]) > 2:
        print(variant_table(out))
    m = out["metrics"]
    if "test_ap50_by_epoch" in m:
        print("epoch   val AP50  test AP50   (the best validation epoch is the model)")
        for k, (v, t) in enumerate(zip(m["val_ap50_by_epoch"], m["test_ap50_by_epoch"])):
            print(f"{k + 1:5d}   {v:8.3f}  {t:9.3f}" + ("   <- chosen" if k + 1 == m["best_epoch_auto"] else ""))
    from .plots import plot_curves
    from .table import metric_lines

    shown = {k: v for k, v in m.items() if not isinstance(v, list)}
    print("\n".join(metric_lines(shown, TARGETS, width=22, fmt="10.4f")))
    print(f"wall {out['wall_s']:.0f} s")
    png = (os.path.splitext(args.json)[0] + ".png") if args.json else "bench-learning.png"
    plot_curves(out["auto"]["metrics"], png, "SimOMD test set, trained on the robot's labels")
    print(f"plot: {png}")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
