"""``gazeteach bench learning --pipelines hri23,iros23,iros23-dga``: the seed's comparison of its
last two systems (IROS'23, Table B.4.1 [seed L3884-3915]), on the same SimOMD teaching.

1. ``hri23``: the HRI'23 dialogue (gaze, depth segmentation, the box confirmed) with projection
   labels;
2. ``iros23``: the IROS'23 dialogue ("select", the gaze box of 10 s of gaze hits, no confirm)
   with GA-GBVS labels from every gaze point of the window;
3. ``iros23-dga``: the same with DGA-GBVS labels;
4. ``multiview`` (beyond the seed): the IROS'23 dialogue, every frame labelled by the object carved
   from all its wrist views (``label.refine multiview``, gazeteach/multiview.py), GA-GBVS where the
   carving falls back;
5. ``multiview-auto``: the same with the localiser that picks per object (``segment.method auto``:
   the segmentation where the body camera's depth returns on the gaze hit points, else the gaze box).

Each pipeline teaches instances 0 and 1 of every class (``--classes omd``: OMD's ten, the default
here) through its tree, trains the default detector on its own labels and is scored on the same
test set (instances 2 and 3). The per-class AP50 / AP75 / AP table is printed beside the seed's
own (Base = HRI'23's system, GA, DGA), and localisation success (a shown box with 3D IoU >= 0.5
with the true box; and one holding the object's centre) on flat, dark and glossy instances
against the rest.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import replace

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.detector import coco_evaluate, predict, train_detector
from gazeteach.progress import Progress
from sim.objects import CLASS_SETS, make_object

PIPELINES = {
    "hri23": (
        "HRI'23: segmentation + projection labels",
        ["tree.dialogue=hri23", "segment.method=cloud", "label.method=projection"],
    ),
    "iros23": (
        "IROS'23: gaze box + GA-GBVS",
        ["tree.dialogue=iros23", "segment.method=gaze", "label.method=ga-gbvs"],
    ),
    "iros23-dga": (
        "gaze box + DGA-GBVS",
        ["tree.dialogue=iros23", "segment.method=gaze", "label.method=dga-gbvs"],
    ),
    "multiview": (
        "gaze box, the object carved from every wrist view (GA-GBVS where it cannot be)",
        ["tree.dialogue=iros23", "segment.method=gaze", "label.method=ga-gbvs", "label.refine=multiview"],
    ),
    "multiview-auto": (
        "segmentation where the depth returns on the gaze, else the gaze box; then carved as multiview",
        ["tree.dialogue=iros23", "segment.method=auto", "label.method=ga-gbvs", "label.refine=multiview"],
    ),
}
SEED_COLUMN = {"hri23": "Base", "iros23": "GA", "iros23-dga": "DGA", "multiview": "-", "multiview-auto": "-"}
# the seed's Table B.4.1 (Faster R-CNN on OMD's test set), per class: AP50, AP75, AP for Base / GA / DGA
SEED_OMD = {
    "fork": ((65.5, 64.8, 68.7), (0.0, 10.4, 2.3), (18.6, 25.1, 21.8)),
    "frisbee": ((97.8, 98.4, 97.6), (61.7, 95.8, 23.0), (58.8, 72.0, 46.3)),
    "gamepad": ((98.3, 99.9, 99.5), (84.6, 94.4, 32.3), (62.6, 69.5, 49.0)),
    "hole_puncher": ((55.4, 57.9, 59.5), (8.0, 17.8, 0.1), (23.0, 28.5, 18.0)),
    "knife": ((47.9, 79.0, 78.9), (29.8, 35.1, 48.3), (27.6, 41.9, 44.7)),
    "scissors": ((17.1, 24.3, 50.1), (0.8, 1.6, 24.0), (5.1, 6.3, 27.4)),
    "shuttlecock": ((82.3, 80.1, 32.8), (62.1, 0.5, 0.0), (51.5, 20.5, 5.2)),
    "stapler": ((75.9, 63.8, 61.6), (33.3, 53.2, 52.3), (38.9, 44.1, 41.0)),
    "table_tennis_ball": ((89.0, 97.3, 91.0), (33.2, 20.5, 27.3), (44.0, 43.3, 38.1)),
    "toothbrush": ((39.9, 70.6, 66.0), (0.1, 51.7, 13.6), (6.2, 43.7, 27.7)),
}
SEED_MEAN = {"AP50": (66.9, 73.6, 70.5), "AP75": (31.4, 38.1, 22.3), "AP": (33.6, 39.5, 31.9)}
DARK = 0.08  # the D435 model's dark threshold (sim/depth.py)


def hard_for_depth(cls: str, inst: int) -> list[str]:
    """What makes the instance hard for a depth camera: flat (it lies flat, <= 2.5 cm high), dark
    (half its parts or more near-black), glossy (ObjectModel.specular)."""
    from sim.omd import FLAT

    m = make_object(cls, inst)
    kinds = []
    if cls in FLAT or np.ptp(m.points[:, 2]) <= 0.025:
        kinds.append("flat")
    if np.mean([np.mean(c[:3]) < DARK for c in m.colors]) >= 0.5:
        kinds.append("dark")
    if m.specular:
        kinds.append("glossy")
    return kinds


def pipeline_config(base: SessionConfig, name: str) -> SessionConfig:
    if name not in PIPELINES:
        raise ValueError(f"unknown pipeline {name!r}; choose from {', '.join(PIPELINES)}")
    return base.copy().set_from_strings(PIPELINES[name][1])


def localisation(rows: list[dict]) -> dict:
    """Localisation success of the first box shown per object, flat / dark / glossy instances and
    the rest: share with 3D IoU >= 0.5, share holding the centre, share taught."""
    out = {}
    groups = {"flat": [], "dark": [], "glossy": [], "hard": [], "rest": []}
    for r in rows:
        kinds = r["hard"]
        for k in kinds:
            groups[k].append(r)
        groups["hard" if kinds else "rest"].append(r)
    for g, rs in groups.items():
        if not rs:
            continue
        first = [r["located"][0] if r["located"] else None for r in rs]
        out[g] = {
            "objects": len(rs),
            "iou3d_at_0_5": float(np.mean([f is not None and f["iou3d"] >= 0.5 for f in first])),
            "centre_inside": float(np.mean([f is not None and f["centre_inside"] for f in first])),
            "iou3d_mean": float(np.mean([f["iou3d"] if f else 0.0 for f in first])),
            "taught": float(np.mean([r["outcome"] == "SUCCESS" for r in rs])),
        }
    return out


def label_ious(rows: list[dict]) -> dict:
    """The taught objects' label IoU (each object's mean over its frames): per class, over the flat
    instances, over all."""
    per = {}
    for r in rows:
        if r["outcome"] == "SUCCESS" and r["label_ious"]:
            per.setdefault(r["class"], []).append((float(np.mean(r["label_ious"])), "flat" in r.get("hard", [])))
    every = [v for vs in per.values() for v in vs]
    flat = [x for x, f in every if f]
    return {
        "per_class": {c: float(np.mean([x for x, _ in vs])) for c, vs in per.items()},
        "flat": float(np.mean(flat)) if flat else float("nan"),
        "all": float(np.mean([x for x, _ in every])) if every else float("nan"),
    }


def refined(rows: list[dict]) -> dict | None:
    """label.refine multiview: how many taught objects got the one shape, how many fell back (and
    why), the seconds it took per object, the box fits (None: the pipeline does not refine)."""
    hulls = [r["multiview"] for r in rows if r.get("multiview")]
    if not hulls:
        return None
    ok = [h for h in hulls if h["ok"]]
    fits = [h["boxes"] for h in hulls if not h["ok"] and (h.get("boxes") or {}).get("ok")]
    secs = [h["seconds"] + (h.get("boxes") or {}).get("seconds", 0.0) for h in hulls]  # the carving and the box fit
    return {
        "refined": len(ok),
        "fell_back": len(hulls) - len(ok),
        "why": sorted({h["why"].split(":")[0] for h in hulls if not h["ok"]}),
        # of those, the saliency labels made consistent by one fitted box (label.multiview.boxes)
        "box_fits": len(fits),
        "box_fit_replaced": sum(f["replaced"] for f in fits),
        "box_fit_frames": sum(f["frames"] for f in fits),
        "seconds_median": float(np.median(secs)),
        "seconds_max": float(np.max(secs)),
    }


def bank_of(datasets, cat_id: dict, path: str) -> str | None:
    """The prototype bank redetection re-scores by (learn.rescore): every taught object's labelled
    frames, as LearnPrototypes builds a session's (prototypes.build_bank with its defaults), here
    over the bench's one-object sessions (``datasets``: their dataset folders), each session's
    class mapped to the test set's id. None: no object has frames enough for a bank."""
    from gazeteach.prototypes import ProtoConfig, build_bank, save_bank
    from gazeteach.storage import read_json

    cfg = ProtoConfig()
    feats, labels, objects, too_few = [], [], [], []
    for ds in datasets:
        coco = read_json(os.path.join(ds, "coco.json"))
        names = {c["id"]: c["name"] for c in coco["categories"]}
        b = build_bank(coco, ds, cfg)
        feats.append(b["features"])
        labels += [cat_id[names[int(k)]] for k in b["labels"]]
        objects += [os.path.join(os.path.basename(os.path.dirname(ds)), o) for o in b["objects"]]
        too_few += b["too_few"]
    if not labels:
        return None
    ids = set(labels)
    bank = {
        "features": np.concatenate(feats),
        "labels": np.array(labels, np.int64),
        "categories": [{"id": k, "name": c} for c, k in cat_id.items() if k in ids],
        "objects": objects,
        "too_few": too_few,
    }
    return save_bank(path, bank, cfg)


def run_pipelines(
    pipelines,
    classes_set: str = "omd",
    quick: bool = False,
    seed: int = 0,
    cfg: SessionConfig | None = None,
    keep: str | None = None,
    n_classes: int | None = None,
    progress=print,
    person: str = "ideal",
    robot: str = "ideal",
    depth: str = "d435",
    gt=(),
) -> dict:
    """``gt``: the pipelines whose detector is also trained on the rendered boxes of their own frames
    (the labels' ceiling: what the same frames would teach with perfect labels)."""
    from gazeteach.detector import detector_weights, load_model
    from gazeteach.prototypes import PrototypeRecogniser, rescore
    from sim.pretrain import pretrained_weights

    from .learning import teach_all, test_set, training_sets

    bad = [p for p in pipelines if p not in PIPELINES]
    if bad:
        raise ValueError(f"unknown pipeline(s) {bad}; choose from {', '.join(PIPELINES)}")
    cfg = (cfg or SessionConfig()).copy()
    classes = sorted(CLASS_SETS[classes_set])[: (n_classes or (4 if quick else 10))]
    if quick:
        cfg.record.views = cfg.record.views or 24
    cats = [{"id": k + 1, "name": c, "supercategory": "object"} for k, c in enumerate(classes)]
    cat_id = {c: k + 1 for k, c in enumerate(classes)}
    root = keep or tempfile.mkdtemp(prefix="gazeteach-bench-pipelines-")
    log = progress or (lambda s: None)
    t0 = time.perf_counter()
    out = {"bench": "learning-pipelines", "seed": seed, "quick": quick, "classes": classes, "depth": depth}
    out["class_set"] = classes_set
    out.update(person=person, robot=robot, pipelines={})
    try:
        test = test_set(classes, cat_id, 6 if quick else 12, seed)
        tc = cfg.train
        weights = None if tc.transfer == "s" else detector_weights(replace(tc, transfer="tlf"), pretrained_weights)

        def score(name, kind, out_dir, what):
            """The detector trained on one pipeline's frames with the ``kind`` boxes (auto: the
            robot's labels, gt: the rendered ones), and its scores on the test set."""
            r = train_detector(
                sets[(kind, "train")],
                sets[(kind, "val")],
                cats,
                tc,
                os.path.join(root, name, out_dir),
                log=lambda s: log(f"[{name}{'' if kind == 'auto' else ' ' + kind}] {s.strip()}"),
                weights_path=weights,
                progress=Progress(f"[{name}] {what}") if progress else None,
            )
            model, _ = load_model(r["model_path"])
            preds = predict(model, test.images, score_threshold=tc.score_threshold)
            return r, coco_evaluate(test, preds, cats), preds

        for name in pipelines:
            pc = pipeline_config(cfg, name)
            rows: list[dict] = []
            t1 = time.perf_counter()
            taught = teach_all(
                classes, seed, pc, os.path.join(root, name), progress, person, robot, depth, rows, move_closer=True
            )
            teach_s = time.perf_counter() - t1
            datasets = sorted({t["dataset"] for t in taught})
            for r in rows:
                r["hard"] = hard_for_depth(r["class"], r["instance"])
            sets = training_sets(taught, cat_id, int(tc.image_size * 4 / 3), tc.val_fraction)
            t1 = time.perf_counter()
            res = {"taught": len(taught), "teach_s": teach_s, "objects": rows, "localisation": localisation(rows)}
            res["multiview"] = refined(rows)
            if len(sets[("auto", "train")]) == 0:
                res["metrics"] = None
                log(f"[{name}] nothing was taught: no detector to train")
            else:
                r, res["metrics"], preds = score(name, "auto", "model", "training")
                res["train_images"] = r["train_images"]
                t2 = time.perf_counter()  # the bank and its re-scoring, timed apart from the training
                bank = bank_of(datasets, cat_id, os.path.join(root, name, "bank.npz")) if pc.learn.rescore else None
                if bank is not None:  # what redetection finds: the detector's boxes re-scored by the bank
                    res["metrics_rescored"] = coco_evaluate(
                        test, rescore(PrototypeRecogniser(bank), test.images, preds), cats
                    )
                res["rescore_s"] = time.perf_counter() - t2
                t1 += res["rescore_s"]
            res["train_s"] = time.perf_counter() - t1
            if name in gt and len(sets[("gt", "train")]):
                res["metrics_gt"] = score(name, "gt", "model-gt", "training on the rendered boxes")[1]
            taught_rows = [x for x in rows if x["outcome"] == "SUCCESS"]
            res["sim_s_per_taught_object"] = (
                float(np.mean([x["sim_s"] for x in taught_rows])) if taught_rows else float("nan")
            )
            res["wall_s_per_taught_object"] = (
                float(np.mean([x["wall_s"] for x in taught_rows])) if taught_rows else float("nan")
            )
            out["pipelines"][name] = res
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    out["wall_s"] = time.perf_counter() - t0
    out["metrics"] = flat_metrics(out)
    return out


def flat_metrics(out: dict) -> dict:
    """The figures side by side (``--seeds`` tables them): each pipeline's mAP50 / mAP75 / mAP,
    objects taught and time per taught object, and the gaze box's lead over HRI'23."""
    m = {}
    for name, res in out["pipelines"].items():
        key = name.replace("-", "_")
        met = res["metrics"] or {"AP50": 0.0, "AP75": 0.0, "AP": 0.0}
        m[f"map50_{key}"], m[f"map75_{key}"], m[f"map_{key}"] = met["AP50"], met["AP75"], met["AP"]
        m[f"min_class_ap50_{key}"] = min((v["AP50"] for v in met.get("per_class", {}).values()), default=0.0)
        if res.get("metrics_rescored"):  # as redetection finds them (learn.rescore: re-scored by the bank)
            r = res["metrics_rescored"]
            for k in ("AP50", "AP75", "AP"):
                m[f"m{k.lower()}_{key}_rescored"] = r[k]
            m[f"min_class_ap50_{key}_rescored"] = min(v["AP50"] for v in r["per_class"].values())
        if res.get("metrics_gt"):  # --gt: the same frames with the rendered boxes
            g = res["metrics_gt"]
            m[f"map50_{key}_gt"], m[f"map75_{key}_gt"], m[f"map_{key}_gt"] = g["AP50"], g["AP75"], g["AP"]
        m[f"taught_{key}"] = res["taught"]
        m[f"sim_s_per_object_{key}"] = res["sim_s_per_taught_object"]
        m[f"wall_s_per_object_{key}"] = res["wall_s_per_taught_object"]
        ious = label_ious(res["objects"])
        m[f"label_iou_{key}"], m[f"label_iou_flat_{key}"] = ious["all"], ious["flat"]
        if res.get("multiview"):
            m[f"refined_{key}"] = res["multiview"]["refined"] / max(
                1, res["multiview"]["refined"] + res["multiview"]["fell_back"]
            )
            m[f"multiview_s_max_{key}"] = res["multiview"]["seconds_max"]
        loc = res["localisation"]
        for g in ("hard", "rest"):
            if g in loc:
                m[f"located_{g}_{key}"] = loc[g]["iou3d_at_0_5"]
    if "map50_iros23" in m and "map50_hri23" in m:
        m["map50_iros23_minus_hri23"] = m["map50_iros23"] - m["map50_hri23"]
    return m


TARGETS = {
    "map50_iros23": (">=", 0.74),
    "map50_iros23_minus_hri23": (">=", 0.0),
    # "Beyond the seed on OMD's objects", full runs: the detector as redetection uses it (re-scored by the bank)
    "map50_multiview_rescored": (">=", 0.85),
    "map75_multiview_rescored": (">=", 0.55),
    "min_class_ap50_multiview_rescored": (">=", 0.5),
    "label_iou_multiview": (">=", 0.88),
    "label_iou_flat_multiview": (">=", 0.80),
    "taught_multiview": (">=", 20),
    "multiview_s_max_multiview": ("<=", 5.0),
}


CLASS_SET_NAMES = {"omd": "OMD", "simomd": "SimOMD"}  # as the tables name them


def tables(out: dict) -> str:
    names = list(out["pipelines"])
    lines = []
    for k, key in enumerate(("AP50", "AP75", "AP")):
        head = " ".join(f"{n:>10s}" for n in names)
        seed_head = " ".join(f"{SEED_COLUMN[n]:>6s}" for n in names)
        lines += [
            f"{key} %, {CLASS_SET_NAMES.get(out.get('class_set'), out.get('class_set'))} "
            f"({len(out['classes'])} classes), per class",
            f"{'class':18s} {head}   seed: {seed_head}",
        ]
        for c in out["classes"] + ["mean"]:
            ours = []
            for n in names:
                met = out["pipelines"][n]["metrics"]
                if met is None:
                    ours.append(f"{0.0:10.1f}")
                elif c == "mean":
                    ours.append(f"{100 * met[key]:10.1f}")
                else:
                    ours.append(f"{100 * met['per_class'][c][key]:10.1f}")
            col = ("hri23", "iros23", "iros23-dga")
            mean_or = {n: SEED_MEAN[key][col.index(n)] if n in col else float("nan") for n in names}
            if c == "mean":
                seed = [mean_or[n] for n in names]
            else:
                seed = [SEED_OMD[c][k][col.index(n)] if c in SEED_OMD and n in col else float("nan") for n in names]
            lines.append(f"{c:18s} {' '.join(ours)}   seed: {' '.join(f'{v:6.1f}' for v in seed)}")
        lines.append("")
    for n in names:
        g = out["pipelines"][n].get("metrics_gt")
        if g:
            lines.append(
                f"{n} trained on the rendered boxes of its own frames (--gt): AP50 {100 * g['AP50']:.1f}, "
                f"AP75 {100 * g['AP75']:.1f}, AP {100 * g['AP']:.1f}"
            )
    for n in names:
        r, met = out["pipelines"][n].get("metrics_rescored"), out["pipelines"][n]["metrics"]
        if r:
            low = min(r["per_class"], key=lambda c: r["per_class"][c]["AP50"])
            low_d = min(met["per_class"], key=lambda c: met["per_class"][c]["AP50"])
            lines.append(
                f"{n} as redetection finds (the boxes re-scored by the prototype bank, learn.rescore): AP50 "
                f"{100 * r['AP50']:.1f}, AP75 {100 * r['AP75']:.1f}, AP {100 * r['AP']:.1f}, lowest class {low} "
                f"{100 * r['per_class'][low]['AP50']:.1f} (the detector alone: {low_d} "
                f"{100 * met['per_class'][low_d]['AP50']:.1f}); AP50 per class: "
                + ", ".join(f"{c} {100 * v['AP50']:.1f}" for c, v in r["per_class"].items())
            )
    lines.append("localisation: the first box shown per object (3D IoU >= 0.5 / holds the centre / taught)")
    for n in names:
        loc = out["pipelines"][n]["localisation"]
        cells = [
            f"{g} ({v['objects']}): {v['iou3d_at_0_5']:.2f} / {v['centre_inside']:.2f} / {v['taught']:.2f}"
            for g, v in loc.items()
        ]
        lines.append(f"  {n:10s} " + "; ".join(cells))
    lines.append("label IoU (the mean over each taught object's frames), per class / flat instances / all:")
    for n in names:
        ious = label_ious(out["pipelines"][n]["objects"])
        cells = [f"{c} {ious['per_class'].get(c, float('nan')):.2f}" for c in out["classes"]]
        lines.append(f"  {n:10s} " + ", ".join(cells) + f"; flat {ious['flat']:.3f}; all {ious['all']:.3f}")
    for n in names:
        mv = out["pipelines"][n].get("multiview")
        if mv:
            why = f" ({'; '.join(mv['why'])})" if mv["why"] else ""
            lines.append(
                f"  {n}: the one shape made for {mv['refined']} objects, fell back for {mv['fell_back']}{why}; "
                f"{mv['seconds_median']:.2f} s median, {mv['seconds_max']:.2f} s max per object; of those fallen "
                f"back, {mv['box_fits']} made consistent by a fitted box ({mv['box_fit_replaced']} of "
                f"{mv['box_fit_frames']} frames replaced)"
            )
    for n in names:
        objs = [o for o in out["pipelines"][n]["objects"] if "depth_returns" in o]
        if objs:  # segment.method auto: what boxed each object, and the depth share that chose it
            cells = [
                f"{o['class']}{o['instance']} {o['source'] or '-'} "
                + ("-" if o["depth_returns"] is None else f"{o['depth_returns']:.2f}")
                for o in objs
            ]
            seg = sum(o["source"] == "cloud" for o in objs)
            lines.append(f"  {n}: segmented {seg} of {len(objs)} (source, depth share): " + ", ".join(cells))
    lines.append("time per taught object (sim s / wall s):")
    for n in names:
        r = out["pipelines"][n]
        lines.append(
            f"  {n:10s} {r['sim_s_per_taught_object']:.1f} / {r['wall_s_per_taught_object']:.1f} "
            f"({r['taught']} of {len(r['objects'])} taught)"
        )
    return "\n".join(lines)


def main(args) -> int:
    from gazeteach.storage import atomic_write_json

    from .table import metric_lines

    depth = getattr(args, "depth", None) or "d435"  # the comparison is about a depth camera's failures
    out = run_pipelines(
        [p.strip() for p in args.pipelines.split(",") if p.strip()],
        getattr(args, "classes", None) or "omd",
        args.quick,
        args.seed,
        getattr(args, "cfg", None),
        keep=getattr(args, "keep", None),
        n_classes=args.scenes,
        person=args.person,
        robot=args.robot,
        depth=depth,
        gt=[p.strip() for p in (getattr(args, "gt", None) or "").split(",") if p.strip()],
    )
    print(f"person: {args.person}, robot: {args.robot}, depth: {depth}, classes: {', '.join(out['classes'])}")
    print(tables(out))
    print("\n".join(metric_lines(out["metrics"], TARGETS, width=30, fmt="10.4f")))
    print(f"wall {out['wall_s']:.0f} s")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
