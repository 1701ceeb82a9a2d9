"""``gazeteach bench learning``: SimOMD, the sim's analogue of the seed's OMD dataset
[seed-pipeline §3.6], and how well the robot's own labels teach a detector.

SimOMD: the 10 procedural classes (sim/objects.py) x 4 instances that differ in shape and
colour. Instances 0 and 1 of each class are taught one at a time through the full tree with the
simulated person (gaze, segmentation, confirmation, class name, arc, recording, labelling; no
Train), 36 views each; instances 2 and 3 appear only in the test set: each alone on the table
with a distractor, rendered from wrist-camera viewpoints at elevations and distances the
recording does not use, ground truth from the instance mask.

Two detectors train on the same recorded frames: ``auto`` on the labels the robot made, ``gt``
on the rendered ground-truth boxes of those frames (the upper bound). Both are evaluated on the
test set with faster-coco-eval and printed like the seed's tables, with the seed's three
curves as a PNG.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.detector import DetectionSet, coco_evaluate, evaluation_table, plot_curves, predict, train_detector
from gazeteach.storage import atomic_write_json, complete_frames, load_rgb, read_json

from .objects import FAMILIES
from .scenario import parse_scenario

TRAIN_INSTANCES, TEST_INSTANCES = (0, 1), (2, 3)
TARGETS = {"ratio_map50": (">=", 0.95), "map50_auto": (">=", 0.74), "train_s": ("<=", 300.0)}


def teach_scenario(cls: str, inst: int, k: int, seed: int, rng):
    b = np.radians(rng.uniform(-25, 25))
    r = rng.uniform(0.45, 0.6)
    data = {"name": f"simomd-{cls}{inst}", "seed": int(seed * 1000 + k),
            "objects": [{"name": "target", "class": cls, "instance": inst, "xy": [r * float(np.cos(b)), r * float(np.sin(b))],
                         "yaw": float(rng.uniform(-np.pi, np.pi))}],
            "distractors": [], "teach": [{"object": "target", "name": cls}], "heldout": {"views_per_object": 0}}
    return parse_scenario(data, source=f"SimOMD {cls} {inst}")


def teach_all(classes, seed, cfg, root, progress=print) -> list[dict]:
    from .bench_recording import run_object
    rng = np.random.default_rng(seed + 5)
    taught = []
    for k, (cls, inst) in enumerate((c, i) for c in classes for i in TRAIN_INSTANCES):
        r = run_object(k, seed, cfg, root, scenario=teach_scenario(cls, inst, k, seed, rng))
        sess = os.path.join(root, f"object{k:02d}", "dataset")
        dirs = [dp for dp, _, fs in os.walk(sess) if "object.json" in fs
                and read_json(os.path.join(dp, "object.json")).get("status") == "complete"]
        taught += [{"class": cls, "instance": inst, "dir": d} for d in dirs]
        if progress:
            iou = np.mean(r["label_ious"]) if r["label_ious"] else float("nan")
            progress(f"taught {k + 1}/{len(classes) * len(TRAIN_INSTANCES)}: {cls} #{inst} {r['outcome']}, "
                     f"{r['frames']} frames, label IoU {iou:.3f}")
    return taught


def training_sets(taught, cat_id, max_side, val_fraction):
    """(auto train, auto val, gt train, gt val): the same frames, the robot's labels or the
    rendered boxes; validation frames evenly spaced in every object's sequence."""
    sets = {("auto", "train"): ([], [], []), ("auto", "val"): ([], [], []),
            ("gt", "train"): ([], [], []), ("gt", "val"): ([], [], [])}
    import cv2
    for t in taught:
        d = t["dir"]
        frames = complete_frames(d)
        n_val = int(round(len(frames) * val_fraction))
        val_idx = set(np.linspace(0, len(frames) - 1, n_val + 2)[1:-1].round().astype(int).tolist()) if n_val else set()
        for k, i in enumerate(frames):
            roi_p, gt_p = os.path.join(d, "roi", f"{i:04d}.json"), os.path.join(d, "gt", f"{i:04d}.json")
            auto = next((l["box"] for l in read_json(roi_p)["labels"] if l["own"]), None) if os.path.exists(roi_p) else None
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
                bxs.append(np.array([box], np.float32).reshape(-1, 4) * s if box is not None else np.zeros((0, 4), np.float32))
                lbs.append(np.array([cat_id[t["class"]]] if box is not None else [], np.int64))
    return {k: DetectionSet(*v) for k, v in sets.items()}


def test_set(classes, cat_id, views: int, seed: int):
    from .pretrain import views_around
    from .world import SimWorld
    rng = np.random.default_rng(seed + 99)
    imgs, boxes, labels = [], [], []
    for cls in classes:
        for inst in TEST_INSTANCES:
            w = SimWorld()
            try:
                b = np.radians(rng.uniform(-30, 30))
                r = rng.uniform(0.42, 0.65)
                w.add_object("target", cls, inst, [r * np.cos(b), r * np.sin(b)], float(rng.uniform(-np.pi, np.pi)))
                w.add_distractor("other", ["duck", "lego", "jenga", "cube", "teddy"][int(rng.integers(5))],
                                 [r * np.cos(b) + 0.18, r * np.sin(b) + float(rng.choice([-0.15, 0.15]))], 0.0)
                w.settle(0.5)
                ims, bxs = views_around(w, ["target"], rng, views, el_deg=(25, 70), dist=(1.2, 2.6))
            finally:
                w.close()
            for im, bx in zip(ims, bxs):
                imgs.append(im)
                boxes.append(np.array([bx["target"]], np.float32).reshape(-1, 4) if "target" in bx else np.zeros((0, 4), np.float32))
                labels.append(np.array([cat_id[cls]] if "target" in bx else [], np.int64))
    return DetectionSet(imgs, boxes, labels)


def run_bench(quick: bool = False, seed: int = 0, cfg: SessionConfig | None = None, keep: str | None = None,
              n_classes: int | None = None, progress=print) -> dict:
    cfg = SessionConfig().update((cfg or SessionConfig()).to_dict())
    classes = sorted(FAMILIES)[: (n_classes or (4 if quick else 10))]
    if quick:
        cfg.record.views = cfg.record.views or 24
    root = keep or tempfile.mkdtemp(prefix="gazeteach-bench-learning-")
    t0 = time.perf_counter()
    cats = [{"id": k + 1, "name": c, "supercategory": "object"} for k, c in enumerate(classes)]
    cat_id = {c: k + 1 for k, c in enumerate(classes)}
    try:
        taught = teach_all(classes, seed, cfg, root, progress)
        t_teach = time.perf_counter() - t0
        tc = cfg.train
        sets = training_sets(taught, cat_id, int(tc.image_size * 4 / 3), tc.val_fraction)
        test = test_set(classes, cat_id, 6 if quick else 12, seed)
        t_pre, pre_cached = 0.0, None
        if tc.weights == "pretrain":          # made once and cached (like the seed's COCO weights): timed apart from train_s
            from sim.pretrain import pretrained_weights, weights_path
            pre_cached = os.path.exists(weights_path(tc.model, tc.image_size))
            t1 = time.perf_counter()
            tc.weights = pretrained_weights(tc.model, tc.image_size, log=progress or (lambda s: None))
            t_pre = time.perf_counter() - t1
        res, models = {}, {}
        for kind in ("auto", "gt"):
            t1 = time.perf_counter()
            r = train_detector(sets[(kind, "train")], sets[(kind, "val")], cats, tc, os.path.join(root, f"model_{kind}"),
                               log=(lambda s, k=kind: progress(f"[{k}] {s.strip()}")) if progress else (lambda s: None))
            train_s = time.perf_counter() - t1
            from gazeteach.detector import load_model
            model, _ = load_model(r["model_path"])
            m = coco_evaluate(test, predict(model, test.images, score_threshold=tc.score_threshold), cats)
            res[kind], models[kind] = {"metrics": m, "train_s": train_s, "best_epoch": r["best_epoch"],
                                       "train_images": r["train_images"]}, r["model_path"]
        a, g = res["auto"]["metrics"], res["gt"]["metrics"]
        metrics = {"classes": len(classes), "taught_objects": len(taught), "test_images": len(test),
                   "train_images": res["auto"]["train_images"],
                   "map50_auto": a["AP50"], "map_auto": a["AP"], "map75_auto": a["AP75"], "mar100_auto": a["AR100"],
                   "map50_gt": g["AP50"], "map_gt": g["AP"], "map75_gt": g["AP75"],
                   "ratio_map50": a["AP50"] / g["AP50"] if g["AP50"] > 0 else float("nan"),
                   "ratio_map": a["AP"] / g["AP"] if g["AP"] > 0 else float("nan"),
                   "train_s": res["auto"]["train_s"], "train_s_gt": res["gt"]["train_s"], "teach_s": t_teach,
                   "pretrain_s": t_pre, "pretrain_was_cached": pre_cached}
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    return {"bench": "learning", "metrics": metrics, "quick": quick, "seed": seed, "classes": classes,
            "label_method": cfg.label.method, "model": cfg.train.model, "weights": cfg.train.weights or None,
            "hue_jitter": cfg.train.hue_jitter, "grayscale": cfg.train.grayscale,
            "auto": {k: v for k, v in res["auto"].items()}, "gt": {k: v for k, v in res["gt"].items()},
            "wall_s": time.perf_counter() - t0}


def main(args) -> int:
    out = run_bench(args.quick, args.seed, getattr(args, "cfg", None), keep=getattr(args, "keep", None),
                    n_classes=args.scenes)
    print(evaluation_table(out["auto"]["metrics"], "trained on the robot's labels (auto), SimOMD test set, %"))
    print(evaluation_table(out["gt"]["metrics"], "trained on ground-truth boxes of the same frames (gt), %"))
    from .benchtable import metric_lines
    print("\n".join(metric_lines(out["metrics"], TARGETS, width=18, fmt="10.4f")))
    print(f"wall {out['wall_s']:.0f} s")
    png = (os.path.splitext(args.json)[0] + ".png") if args.json else "bench-learning.png"
    plot_curves(out["auto"]["metrics"], png, "SimOMD test set, trained on the robot's labels")
    print(f"plot: {png}")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
