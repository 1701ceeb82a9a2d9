"""``gazeteach bench teaching``: how long the person waits, and how soon the robot recognises what
it was shown, with training in sequence (learn.mode sequential: Train in the dialogue, HRI'23's
order) and beside the dialogue (learn.mode background: the learner process).

Each run is a whole session of the default scenario (``--quick``: the quick scenario's two
objects) at the **real-time pace**: the simulated clock is the wall clock, the robot's motions
take their real time and so does training, as at a real robot. A real-time run is not lockstep, so
two runs of one seed differ by the machine's load: the figures come with their spread over seeds.
``--seed`` / ``--seeds`` set the scenario's seed (its objects stay; the person's draws, the
renders' noise and the held-out views follow it).

Per object and in total:
- ``person_wait_s``: wall seconds from the end of object k's Label to Begin Object of object k+1
  (the robot asking the person to look at the next object);
- ``first_recognition_s``: wall seconds from the end of object k's Label to the landing of the first
  model that detects object k's class on its unseen instances at AP50 >= 0.5 (each model that
  landed in the session is scored afterwards on those views; None: no model did);
- ``session_wall_s`` (the tree's), the final unseen-instance ``map50`` / ``map`` (the report's);
- ``proto_map50`` after each object: the prototype recogniser (gazeteach/prototypes.py) of the
  objects so far on the unseen instances of their classes (background only: sequential has none).

A prototype bank counts for ``first_recognition_s`` as a trained model does.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time

import numpy as np
import yaml

from gazeteach.config import SessionConfig
from gazeteach.keys import DETECTOR_MODEL_PATH, DETECTOR_PROTOTYPES, TEACH_RECORD
from gazeteach.storage import atomic_write_json
from sim.scenario import SCENARIO_DIR, parse_scenario

# main takes --seeds itself: its targets are over the seeds together (the mean final mAP50 against
# the sequential runs'), so the generic per-seed runner (bench/seeds.py) is not used.
OWN_SEEDS = True
MODES = ("sequential", "background")  # the default runs; "restart": learn.coalesce restart; "threads1": learn.threads 1
SETTINGS = {
    "sequential": {"mode": "sequential"},
    "background": {"mode": "background", "coalesce": "finish"},  # learn.threads as configured (2)
    "restart": {"mode": "background", "coalesce": "restart"},
    "threads1": {"mode": "background", "coalesce": "finish", "threads": 1},  # the split: the supervisor keeps a core
}
RECOGNISED_AP50 = 0.5  # per-class AP50 on the class's unseen instances that counts as "recognised" (the issue's)
TARGETS = {
    "person_wait_s_median": ("<=", 5.0),  # after objects 2-4 (the issue's; today about the training time)
    "first_recognition_s_median": ("<=", 10.0),
    "map50_minus_sequential": (">=", -0.02),  # mean of the seeds: the last detector alone
    "as_used_minus_sequential": (">=", -0.02),  # the same, the model redetection uses (re-scored by the bank)
    "proto_map50_last": (">=", 0.5),  # the prototype recogniser after the last object, mean of the seeds
}


def teaching_scenario(name: str, seed: int):
    with open(os.path.join(SCENARIO_DIR, f"{name}.yaml")) as fh:
        data = yaml.safe_load(fh)
    data["seed"] = int(seed)
    return parse_scenario(data, source=f"bench teaching: {name} with seed {seed}")


class Watch:
    """on_tick: the wall and simulated times at which each Label ends, each object's dialogue
    begins (a new record on /teach/record: Begin Object ran), and each model or prototype bank
    lands. Begin Object is read from the record, not its status: it ends in the tick it starts, and
    a memory sequence keeps it SUCCESS from one object to the next."""

    def __init__(self):
        self.label_end, self.begin, self.landed = [], [], []
        self._prev, self._seen, self._index = {}, set(), None

    def __call__(self, loop):
        import py_trees
        from py_trees.common import Status

        now, sim = time.monotonic(), loop.backend.clock.now()
        for n in loop.tree.root.iterate():
            if n.name != "Label":
                continue
            if n.status == Status.SUCCESS and self._prev.get(n.id) != Status.SUCCESS:
                self.label_end.append((now, sim))
            self._prev[n.id] = n.status
        rec = py_trees.blackboard.Blackboard.storage.get(TEACH_RECORD)
        if rec is not None and rec.get("index") != self._index:
            self._index = rec.get("index")
            self.begin.append((now, sim))
        for key in (DETECTOR_MODEL_PATH, DETECTOR_PROTOTYPES):
            path = py_trees.blackboard.Blackboard.storage.get(key)
            if path and path not in self._seen:
                self._seen.add(path)
                self.landed.append((now, sim, path))


def unseen_views(sc, classes: list[str], views: int):
    """The report's unseen-instance test set for ``classes`` (the families the person named)."""
    from sim.heldout import instance_views, unseen_instances

    scene = [(o.class_name, o.instance) for o in sc.objects]
    unseen = unseen_instances(scene, sorted(classes), sc.heldout.unseen_per_class)
    return unseen, instance_views(unseen, {c: k for k, c in enumerate(sorted(classes))}, views, seed=sc.seed)


def _test_set(cats, sc, classes_by_family: dict, views: int):
    from gazeteach.detector import DetectionSet

    cid = {c["name"]: c["id"] for c in cats}
    fams = {f: n for f, n in classes_by_family.items() if n in cid}
    unseen, (imgs, boxes, labels) = unseen_views(sc, list(fams), views)
    fam_sorted = sorted(fams)
    labels = [np.array([cid[fams[fam_sorted[int(x)]]] for x in lab], np.int64) for lab in labels]
    return DetectionSet(imgs, boxes, labels)


def scored(model_path: str, sc, classes_by_family: dict, views: int, rescore_with: str | None = None) -> dict:
    """A trained detector or a prototype bank on the unseen instances of the classes it knows:
    mAP50, mAP, and AP50 per class name. ``rescore_with`` (a bank, for a detector): also the
    detector's detections re-scored by it (``rescored_map50``, ``rescored_map``)."""
    from gazeteach.detector import coco_evaluate
    from gazeteach.prototypes import PrototypeRecogniser, load_recogniser, rescore

    predict, cats = load_recogniser(model_path)
    test = _test_set(cats, sc, classes_by_family, views)
    det = predict(test.images)
    m = coco_evaluate(test, det, cats)
    out = {"map50": m["AP50"], "map": m["AP"], "ap50": {n: v["AP50"] for n, v in m["per_class"].items()}}
    if rescore_with is not None:
        r = coco_evaluate(test, rescore(PrototypeRecogniser(rescore_with), test.images, det), cats)
        out.update(rescored_map50=r["AP50"], rescored_map=r["AP"])
    return out


def run_one(name: str, seed: int, mode: str, root: str, log=print) -> dict:

    from app.session import build_session, finish_session

    sc = teaching_scenario(name, seed)
    cfg = SessionConfig()
    cfg.update({"learn": SETTINGS[mode]}, where="bench teaching")
    out = os.path.join(root, f"{name}-{seed}-{mode}")
    watch = Watch()
    t0 = time.monotonic()
    h = build_session("sim", sc, out, cfg, overwrite=True, on_tick=watch, realtime=True)
    t_tree = time.monotonic()
    final = h.loop.run(max_sim_s=3600)
    tree_s = time.monotonic() - t_tree
    rep = finish_session(h, final, time.time() - (time.monotonic() - t0), {"tree_s": tree_s})
    objs = [o for o in rep["objects"] if o["outcome"] == "SUCCESS"]
    n = len(watch.label_end)
    waits = [round(watch.begin[k + 1][0] - watch.label_end[k][0], 2) for k in range(n) if k + 1 < len(watch.begin)]
    # which family each taught object is (the scenario's truth, read after the session): its unseen instances
    family = {t.names[-1]: next(o.class_name for o in sc.objects if o.name == t.object) for t in sc.teach}
    by_family = {family[o["class"]]: o["class"] for o in objs if o["class"] in family}
    views = sc.heldout.views_per_object
    models = []
    for wall, sim, path in watch.landed:
        m = scored(path, sc, by_family, views)
        kind = "prototypes" if path.endswith(".npz") else "detector"
        models.append({"wall": wall, "sim_s": round(sim, 2), "model": os.path.relpath(path, out), "kind": kind, **m})
    first = []
    for k in range(min(n, len(objs))):
        t_label, cls = watch.label_end[k][0], objs[k]["class"]
        hits = [
            x["wall"] - t_label for x in models if x["wall"] >= t_label and (x["ap50"].get(cls) or 0) >= RECOGNISED_AP50
        ]
        first.append(round(min(hits), 2) if hits else None)
    protos = [x for x in models if x["kind"] == "prototypes"]
    det = rep.get("detector") or {}
    # the prototype scores as a second stage of the last detector (the last bank's): does it help?
    last_det = next((p for _, _, p in reversed(watch.landed) if p.endswith(".pt")), None)
    last_bank = next((p for _, _, p in reversed(watch.landed) if p.endswith(".npz")), None)
    resc = scored(last_det, sc, by_family, views, rescore_with=last_bank) if last_det and last_bank else {}
    row = {
        "scenario": name,
        "seed": seed,
        "mode": mode,
        "final_status": rep["final_status"],
        "objects": [o["class"] for o in objs],
        "person_wait_s": waits,
        "first_recognition_s": first,
        "session_wall_s": round(tree_s, 1),
        "sim_s": rep["sim_s"],
        "map50": det.get("mAP50"),
        "map": det.get("mAP"),
        "proto_map50": [round(x["map50"], 4) for x in protos],  # after each object (the bank of objects 1..k)
        "last_detector_map50": resc.get("map50"),
        "rescored_map50": resc.get("rescored_map50"),
        "rescored_map": resc.get("rescored_map"),
        # what redetection uses (learn.rescore): the last detector re-scored by the last bank where both exist
        "map50_as_used": resc.get("rescored_map50") if resc else det.get("mAP50"),
        "models": [{k: v for k, v in x.items() if k != "wall"} for x in models],
        "learner": rep.get("learner"),
    }
    m50 = row["map50"] if row["map50"] is None else round(row["map50"], 3)
    log(
        f"  {name} seed {seed} {mode:10s}: person_wait_s {waits}, first_recognition_s {first}, "
        f"session {row['session_wall_s']:.0f} s, map50 {m50}, proto_map50 {row['proto_map50']}"
    )
    return row


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def summarise(rows: list[dict]) -> dict:
    out = {}
    for mode in SETTINGS:
        rs = [r for r in rows if r["mode"] == mode]
        if not rs:
            continue
        waits = [w for r in rs for w in r["person_wait_s"]]  # after objects 1..n-1: the waits before objects 2..n
        firsts = [f for r in rs for f in r["first_recognition_s"]]
        maps = [r["map50"] for r in rs if r["map50"] is not None]
        used = [r.get("map50_as_used") for r in rs if r.get("map50_as_used") is not None]
        out[mode] = {
            "person_wait_s_median": _median(waits),
            "session_wall_s_mean": float(np.mean([r["session_wall_s"] for r in rs])),
            "person_wait_s_range": [min(waits), max(waits)] if waits else None,
            "first_recognition_s_median": _median(firsts),
            "first_recognition_s_never": sum(f is None for f in firsts),
            "session_wall_s": [r["session_wall_s"] for r in rs],
            "map50_mean": float(np.mean(maps)) if maps else None,
            "map50": maps,
            "map_mean": float(np.mean([r["map"] for r in rs if r["map"] is not None])) if maps else None,
            "proto_map50_last": [r["proto_map50"][-1] for r in rs if r["proto_map50"]],
            # the last detector alone and re-scored by the last bank (prototypes.rescore): kept only if it helps
            "last_detector_map50": [r.get("last_detector_map50") for r in rs],
            "rescored_map50": [r.get("rescored_map50") for r in rs],
            "map50_as_used_mean": float(np.mean(used)) if used else None,
        }
    for m in ("background", "restart", "threads1"):
        if "sequential" in out and m in out and out["sequential"]["map50_mean"] is not None:
            out[f"{m}_map50_minus_sequential"] = out[m]["map50_mean"] - out["sequential"]["map50_mean"]
            if out[m]["map50_as_used_mean"] is not None:  # the model redetection uses against sequential's detector
                out[f"{m}_as_used_minus_sequential"] = out[m]["map50_as_used_mean"] - out["sequential"]["map50_mean"]
    out["map50_minus_sequential"] = out.get("background_map50_minus_sequential")
    out["as_used_minus_sequential"] = out.get("background_as_used_minus_sequential")
    return out


def targets(summary: dict) -> dict:
    bg = summary.get("background", {})
    got = {
        "person_wait_s_median": bg.get("person_wait_s_median"),
        "first_recognition_s_median": bg.get("first_recognition_s_median"),
        "map50_minus_sequential": summary.get("map50_minus_sequential"),
        "as_used_minus_sequential": summary.get("as_used_minus_sequential"),
        "proto_map50_last": float(np.mean(bg["proto_map50_last"])) if bg.get("proto_map50_last") else None,
    }
    res = {}
    for k, (op, v) in TARGETS.items():
        x = got[k]
        # None: not measured (the runs it needs, background and for the differences sequential, were not asked for)
        res[k] = {"value": x, "target": f"{op} {v}", "met": None if x is None else (x <= v if op == "<=" else x >= v)}
    return res


def main(args) -> int:
    from .seeds import parse_seeds

    try:
        seeds = parse_seeds(args.seeds) if getattr(args, "seeds", None) else [args.seed]
    except ValueError as e:
        print(f"error: bench teaching {e}")
        return 2
    name = "quick" if args.quick else "default"
    modes = args.variants.split(",") if getattr(args, "variants", None) else list(MODES)
    bad = [m for m in modes if m not in SETTINGS]
    if bad:
        print(f"error: bench teaching --variants {','.join(bad)}: choose from {','.join(SETTINGS)}")
        return 2
    root = args.keep or tempfile.mkdtemp(prefix="gazeteach-bench-teaching-")
    print(f"bench teaching: the {name} scenario at the real-time pace, seeds {seeds}, {' and '.join(modes)}")
    rows = []
    try:
        for seed in seeds:
            for mode in modes:
                rows.append(run_one(name, seed, mode, root))
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    summary = summarise(rows)
    tg = targets(summary)
    for mode, s in summary.items():
        if isinstance(s, dict):
            print(
                f"{mode:10s}: person_wait_s median {s['person_wait_s_median']} (range {s['person_wait_s_range']}), "
                f"first_recognition_s median {s['first_recognition_s_median']} "
                f"(never {s['first_recognition_s_never']}), "
                f"session wall {s['session_wall_s']} s, map50 {s['map50']} (mean {s['map50_mean']})"
            )
    for k, t in tg.items():
        verdict = (
            "not measured (needs the background and sequential runs)"
            if t["met"] is None
            else ("met" if t["met"] else "MISSED")
        )
        print(f"  {k}: {t['value']} (target {t['target']}): {verdict}")
    if args.json:
        atomic_write_json(args.json, {"runs": rows, "summary": summary, "targets": tg, "pace": "real-time"})
    return 0
