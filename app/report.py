"""The session's report: per taught object its phases, frames and label IoU against the ground
truth; the detector's mAP on unseen instances of the taught classes (in simulation); the
summary picture and the summary table."""

from __future__ import annotations

import os

import numpy as np

from gazeteach.geometry import box_iou
from gazeteach.storage import complete_frames, read_json


def label_iou_for(obj_dir: str, gt_name: str, min_gt_pixels: int = 50):
    """Per-frame IoU of the object's own label with the rendered ground-truth box."""
    ious = []
    for i in complete_frames(obj_dir):
        gt_p, roi_p = os.path.join(obj_dir, "gt", f"{i:04d}.json"), os.path.join(obj_dir, "roi", f"{i:04d}.json")
        if not os.path.exists(gt_p):
            continue
        gt = read_json(gt_p)
        gbox = gt["boxes"].get(gt_name) if gt["pixels"].get(gt_name, 0) >= min_gt_pixels else None
        lab = None
        if os.path.exists(roi_p):
            lab = next((l["box"] for l in read_json(roi_p)["labels"] if l["own"]), None)
        if gbox is None and lab is None:
            continue
        ious.append(box_iou(lab, gbox))
    return ious


def write_summary(store, results, unseen: list, report: dict, views_per_object: int = 3) -> str:
    """summary.png in the session directory (gazeteach.summary.contact_sheet): per taught object the
    body image with the confirmed box and a few recorded views with their labels; the detector on
    unseen instances (``unseen``: heldout_evaluation's views with its detections)."""
    from gazeteach.storage import load_rgb
    from gazeteach.summary import contact_sheet, write_sheet

    objects = []
    for r in results:
        d = r.get("object_dir")
        if r.get("outcome") != "SUCCESS" or not d or not os.path.exists(os.path.join(d, "object.json")):
            continue
        meta = read_json(os.path.join(d, "object.json"))
        body = os.path.join(d, "body.png")
        frames = complete_frames(d)
        views = []
        for i in (
            np.unique(np.linspace(0, len(frames) - 1, min(views_per_object, len(frames))).round().astype(int))
            if frames
            else []
        ):
            k = frames[i]
            roi = os.path.join(d, "roi", f"{k:04d}.json")
            lab = next((l["box"] for l in read_json(roi)["labels"] if l["own"]), None) if os.path.exists(roi) else None
            views.append((load_rgb(os.path.join(d, "rgb", f"{k:04d}.png")), lab))
        objects.append(
            {
                "class": meta["class"],
                "body": load_rgb(body) if os.path.exists(body) else None,
                "box": meta.get("box2d"),
                "views": views,
            }
        )
    names = {c["id"]: c["name"] for c in ((report.get("detector") or {}).get("categories") or [])}
    if not names:
        coco = store.path("dataset", "coco.json")
        names = {c["id"]: c["name"] for c in read_json(coco)["categories"]} if os.path.exists(coco) else {}
    return write_sheet(store.path("summary.png"), contact_sheet(objects, unseen, names))


def phase_timing(results, tree_s: float | None, awaited: dict | None = None) -> dict:
    """Wall-clock seconds per phase over all objects (from each record's ``wall_s``), the wait for
    the last background training at the end (``awaited``: Await Training) and, with the tree's own
    wall time, each one's share of it."""
    phases: dict = {}
    for r in results:
        for k, v in (r.get("wall_s") or {}).items():
            phases[k] = round(phases.get(k, 0.0) + v, 2)
    if awaited:
        phases["Await Training"] = round(awaited["wall_s"], 2)
    out = {"phases_s": phases}
    if tree_s:
        out["tree_s"] = round(tree_s, 2)
        out["share_of_tree"] = {k: round(v / tree_s, 3) for k, v in phases.items()}
    return out


def build_report(backend, results, det, cfg, store) -> dict:
    truth = backend.capability("ground_truth")  # None on ROS: no label IoU, no held-out set
    objects = []
    for r in results:
        o = {
            "class": None,
            "phases": r["phases"],
            "frames": r.get("frames", 0),
            "label_iou_mean": None,
            "attempts": r.get("attempts", {}),
            "outcome": r.get("outcome"),
            "reachable_fraction": r.get("reachable_fraction"),
            "failure": r.get("failure"),
            "train_failure": r.get("train_failure"),
            "wall_s": r.get("wall_s", {}),
        }
        d = r.get("object_dir")
        if d and os.path.exists(os.path.join(d, "object.json")):
            meta = read_json(os.path.join(d, "object.json"))
            o["class"] = meta["class"]
            o["object_dir"] = os.path.relpath(d, store.root)
            o["source"] = meta.get("source")  # what boxed it: cloud (segmented), gaze, proposal
            if "depth_returns" in r:  # segment.method auto: the share Depth Returns? saw
                o["depth_returns"] = r["depth_returns"]
            reg = meta.get("wrist_registration")
            if reg:  # where the wrist saw the object against the segmented cloud (gazeteach/registration.py)
                o["wrist_registration"] = {k: reg.get(k) for k in ("shift_m", "applied", "why", "matched")}
            gt_name = truth.intended_object(r["index"]) if truth is not None else None
            if gt_name:
                ious = label_iou_for(d, gt_name)
                if ious:
                    o["label_iou_mean"] = round(float(np.mean(ious)), 4)
                    o["label_iou_median"] = round(float(np.median(ious)), 4)
                    o["label_frames_compared"] = len(ious)
        objects.append(o)
    detector = None
    if det is not None:
        detector = {
            "model": cfg.train.model,
            "model_path": os.path.relpath(det["model_path"], store.root),
            "best_epoch": det["best_epoch"],
            "train_images": det["train_images"],
            "val_images": det["val_images"],
            "val_AP50": det["val"].get("AP50"),
            "val_AP": det["val"].get("AP"),
            "device": det["device"],
        }
        if truth is not None:
            detector.update(heldout_evaluation(truth, results, det, store))
    out = {"objects": objects, "detector": detector}
    if truth is not None:  # the simulated person's errors this session (sim/person/; drawn per person or set)
        out["person"] = truth.person.draws
        out["robot_errors"] = truth.robot_errors
    return out


def heldout_evaluation(truth, results, det, store) -> dict:
    """The trained detector on **unseen instances** of the taught classes (other instances of
    their SimOMD families, none of which was on the table: the seed's test set), and apart, on
    other views of the taught objects themselves."""
    from gazeteach.detector import DetectionSet, coco_evaluate, load_model, predict
    from gazeteach.prototypes import PrototypeRecogniser, newest_bank, rescore
    from sim.heldout import heldout_views, instance_views, unseen_instances

    cats = det["categories"]
    cid = {c["name"]: c["id"] for c in cats}
    taught = []
    for r in results:
        d = r.get("object_dir")
        if r.get("outcome") == "SUCCESS" and d:
            taught.append((truth.intended_object(r["index"]), read_json(os.path.join(d, "object.json"))["class"]))
    taught = [t for t in taught if t[1] in cid]
    n = truth.scenario.heldout.views_per_object
    model, meta = load_model(det["model_path"])
    objs = truth.world.objects
    scene = [(o.class_name, o.model.instance) for o in objs.values() if o.model is not None and not o.distractor]
    family_cat = {objs[name].class_name: cid[cls] for name, cls in taught}  # the family seen -> the name given
    unseen = unseen_instances(scene, sorted(family_cat), truth.scenario.heldout.unseen_per_class)
    imgs, boxes, labels = instance_views(unseen, family_cat, n, seed=truth.scenario.seed)
    ds = DetectionSet(imgs, boxes, labels)
    preds = predict(model, imgs)
    m = coco_evaluate(ds, preds, cats)
    rescored = None
    bank = newest_bank(store.root)
    if bank is not None:  # what redetection uses where learn.rescore is on: the boxes re-scored by the newest bank
        r = coco_evaluate(ds, rescore(PrototypeRecogniser(bank), imgs, preds), cats)
        rescored = {"mAP50": r["AP50"], "mAP": r["AP"], "mAP75": r["AP75"], "bank": os.path.relpath(bank, store.root)}
    out = {
        "mAP50": m["AP50"],
        "mAP": m["AP"],
        "mAP75": m["AP75"],
        "mAR1": m["AR1"],
        "mAR10": m["AR10"],
        "mAR100": m["AR100"],
        "per_class": m["per_class"],
        "heldout_images": len(imgs),
        "heldout_boxes": int(sum(len(b) for b in boxes)),
        "unseen_instances": [{"class": c, "instance": i} for c, i in unseen],
        "rescored": rescored,
    }
    # for the summary picture: a dozen of those views, spread over the instances
    per = len(imgs) // max(len(unseen), 1)
    pick = np.unique(np.linspace(0, len(imgs) - 1, min(12, len(imgs))).round().astype(int)) if imgs else []
    out["_sheet"] = [
        {
            "image": imgs[i],
            "true_boxes": boxes[i],
            "true_labels": labels[i],
            "boxes": preds[i]["boxes"],
            "labels": preds[i]["labels"],
            "scores": preds[i]["scores"],
            "what": "unseen {} #{}".format(*unseen[min(i // max(per, 1), len(unseen) - 1)]),
        }
        for i in pick
    ]
    imgs, boxes, labels = heldout_views(truth.world, taught, cid, n, seed=truth.scenario.seed)
    t = coco_evaluate(DetectionSet(imgs, boxes, labels), predict(model, imgs), cats)
    out["taught_objects_other_views"] = {"mAP50": t["AP50"], "mAP": t["AP"], "images": len(imgs)}
    return out


def summary_table(report: dict) -> str:
    rows = [f"{'#':>2} {'class':<12} {'outcome':<8} {'frames':>6} {'label IoU':>9}  failed phase / reason"]
    for k, o in enumerate(report["objects"]):
        fail = o.get("failure") or {}
        rows.append(
            f"{k + 1:>2} {str(o['class'] or '-'):<12} {str(o['outcome'] or '-'):<8} {o['frames']:>6} "
            f"{(o['label_iou_mean'] if o['label_iou_mean'] is not None else float('nan')):>9.3f}  "
            f"{(fail.get('phase', '') + ': ' + fail.get('reason', '')) if fail else ''}"
        )
    d = report.get("detector")
    if d:
        rows.append(
            f"detector {d['model']}: unseen-instance mAP50 {d.get('mAP50', float('nan')):.3f}, "
            f"mAP {d.get('mAP', float('nan')):.3f} on {d.get('heldout_images', 0)} views of "
            f"{len(d.get('unseen_instances', []))} instances never taught; val AP50 {d['val_AP50']:.3f} "
            f"(best epoch {d['best_epoch']})"
        )
        rs = d.get("rescored")
        if rs:
            rows.append(
                f"         re-scored by the prototype bank {rs['bank']} (redetection, learn.rescore): "
                f"mAP50 {rs['mAP50']:.3f}, mAP {rs['mAP']:.3f}"
            )
        tv = d.get("taught_objects_other_views")
        if tv:
            rows.append(
                f"         other views of the taught objects themselves: mAP50 {tv['mAP50']:.3f}, "
                f"mAP {tv['mAP']:.3f} on {tv['images']} views"
            )
    t = report.get("timing") or {}
    if t.get("share_of_tree"):
        top = sorted(t["phases_s"].items(), key=lambda kv: -kv[1])
        rows.append(
            "wall time by phase: "
            + ", ".join(f"{k} {v:.0f} s" for k, v in top if v >= 0.5)
            + f"; setup {t.get('setup_s', 0):.0f} s, report {t.get('report_s', 0):.0f} s"
        )
    rows.append(
        f"wall {report['wall_s']:.0f} s, simulated {report['sim_s']:.0f} s, {report['ticks']} ticks, "
        f"final {report['final_status']}"
    )
    return "\n".join(rows)
