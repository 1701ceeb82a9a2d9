"""``gazeteach bench recording``: teach single objects at varied places and measure the recording.

Each object is a whole teaching session (the real tree, without Train: Await Calibration ...
Label) in the sim: one procedural object at a random place on the table, the simulated person
teaching it. Per object: the reachable fraction of the planned ring, the frames written, each
frame's projection label against the box of the rendered instance mask, and every trajectory the
arm executed checked sample by sample (1 ms finite differences) against the Panda's velocity,
acceleration and jerk limits (and against the stricter planning limits). Wall time is the whole
session per object (world set-up, gaze, segmentation, planning, recording, labelling).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.geometry import aabb_iou
from gazeteach.storage import atomic_write_json
from gazeteach.trajectory import Limits, limit_violations
from sim.objects import FAMILIES, INSTANCES_PER_CLASS
from sim.scenario import parse_scenario

# where objects are put (polar, about the arm's base): the part of the table a Panda standing
# beside it can circle (past ~0.75 m it reaches under 60 % of the ring, measured)
RANGE_M, BEARING_DEG = (0.38, 0.72), (-45.0, 45.0)
VIEWS = 36  # the original's 36 waypoints, one view each


def _polar(r: float, bearing_deg: float) -> list:
    b = np.radians(bearing_deg)
    return [r * float(np.cos(b)), r * float(np.sin(b))]


def bench_scenario(rng, index: int, seed: int, person: str = "ideal", robot: str = "ideal", depth: str = "exact"):
    cls = sorted(FAMILIES)[int(rng.integers(len(FAMILIES)))]
    data = {
        "name": f"bench-recording-{index}",
        "seed": int(seed * 1000 + index),
        "objects": [
            {
                "name": "target",
                "class": cls,
                "instance": int(rng.integers(INSTANCES_PER_CLASS)),
                "xy": _polar(float(rng.uniform(*RANGE_M)), float(rng.uniform(*BEARING_DEG))),
                "yaw": float(rng.uniform(-np.pi, np.pi)),
            }
        ],
        "distractors": [],
        "teach": [{"object": "target", "name": cls}],
        "heldout": {"views_per_object": 0},
        "person": {"preset": person},
        "world": {"preset": robot, "depth_model": depth},
    }
    return parse_scenario(data, source=f"bench recording scene {index}")


class _PhaseClock:
    """Wall time spent with each leaf running (on_tick of the tick loop)."""

    def __init__(self):
        self.wall: dict[str, float] = {}
        self._last = time.perf_counter()

    def __call__(self, loop):
        now = time.perf_counter()
        tip = loop.tree.tip()
        name = tip.name if tip else "-"
        self.wall[name] = self.wall.get(name, 0.0) + now - self._last
        self._last = now


def run_object(
    index: int,
    seed: int,
    cfg_base: SessionConfig,
    root: str,
    scenario=None,
    person: str = "ideal",
    robot: str = "ideal",
    depth: str = "exact",
) -> dict:
    """One single-object teaching session (``scenario``, or a random one from the seed)."""
    from app.session import build_session, finish_session

    rng = np.random.default_rng([seed, index])
    sc = scenario if scenario is not None else bench_scenario(rng, index, seed, person, robot, depth)
    cfg = cfg_base.copy()
    cfg.tree.train = False
    cfg.record.views = cfg.record.views or VIEWS
    clock = _PhaseClock()
    t0 = time.perf_counter()
    h = build_session("sim", sc, os.path.join(root, f"object{index:02d}"), cfg, overwrite=True, on_tick=clock)
    final = h.loop.run(max_sim_s=600.0)
    # every box shown to the person, against the object's true box (localisation success: IoU >= 0.5)
    truth = h.backend.capability("ground_truth").world.object_aabb(sc.objects[0].name)
    # (the truth when it was shown: a person may move the object closer afterwards)
    located = [
        {
            "iou3d": round(float(aabb_iou(*(np.asarray(v) for v in s["aabb"]), *s.get("truth_aabb", truth))), 4),
            "centre_inside": bool(_centre_inside(s["aabb"], s.get("truth_aabb", truth))),
        }
        for s in h.backend.capability("ground_truth").person.shown
        if "aabb" in s
    ]
    sim_s = float(h.backend.clock.now())
    report = finish_session(h, final, time.time())
    wall = time.perf_counter() - t0
    # every executed trajectory, checked after the timed part (the check samples at 1 ms)
    arm = h.backend.arm
    hard = Limits(arm.limits.max_velocity, arm.limits.max_acceleration, arm.limits.max_jerk)
    t = cfg.trajectory
    planned = Limits.scaled(arm.limits, t.velocity_scale, t.acceleration_scale, t.jerk_scale)
    viol = {"hard": 0, "planned": 0, "samples": 0}
    for ex in arm.executed:
        t_end = None if ex["t_cancel"] is None else ex["t_cancel"] - ex["t0"]
        for key, lim in (("hard", hard), ("planned", planned)):
            c = limit_violations(ex["trajectory"], lim, t_end=t_end)
            viol[key] += c["velocity"] + c["acceleration"] + c["jerk"]
        viol["samples"] += c["samples"]
    o = report["objects"][0] if report["objects"] else {}
    ious = []
    if o.get("object_dir"):
        from app.report import label_iou_for

        ious = label_iou_for(os.path.join(h.store.root, o["object_dir"]), "target")
    spec = sc.objects[0]
    return {
        "index": index,
        "class": spec.class_name,
        "xy": list(spec.xy),
        "outcome": o.get("outcome"),
        "phases": o.get("phases"),
        "failure": (o.get("failure") or {}).get("reason"),
        "reachable_fraction": o.get("reachable_fraction"),
        "frames": int(o.get("frames") or 0),
        "label_ious": [round(float(x), 4) for x in ious],
        "violations_hard": viol["hard"],
        "violations_planned": viol["planned"],
        "trajectory_samples": viol["samples"],
        "wall_s": wall,
        "wall_s_by_phase": {k: round(v, 2) for k, v in clock.wall.items()},
        "sim_s": round(sim_s, 2),
        "located": located,
        "source": o.get("source"),
        **({"depth_returns": o["depth_returns"]} if "depth_returns" in o else {}),  # segment.method auto
    }


def _centre_inside(box, truth) -> bool:
    lo, hi = (np.asarray(v, float) for v in box)
    c = (np.asarray(truth[0]) + np.asarray(truth[1])) / 2
    return bool(np.all(c >= lo) and np.all(c <= hi))


def summarise(rows: list[dict]) -> dict:
    rec = [r for r in rows if r["outcome"] == "SUCCESS"]
    ious = np.array([x for r in rec for x in r["label_ious"]])
    fr = [r["reachable_fraction"] for r in rows if r["reachable_fraction"] is not None]
    return {
        "objects": len(rows),
        "recorded": len(rec),
        "frames_per_object": float(np.mean([r["frames"] for r in rec])) if rec else 0.0,
        "label_iou_mean": float(ious.mean()) if len(ious) else float("nan"),
        "label_iou_p10": float(np.percentile(ious, 10)) if len(ious) else float("nan"),
        "limit_violations": int(sum(r["violations_hard"] for r in rows)),
        "limit_violations_planned": int(sum(r["violations_planned"] for r in rows)),
        "reachable_fraction_mean": float(np.mean(fr)) if fr else float("nan"),
        "wall_s_per_object": float(np.mean([r["wall_s"] for r in rec])) if rec else float("nan"),
        "record_wall_s_per_object": float(np.mean([r["wall_s_by_phase"].get("Record", 0.0) for r in rec]))
        if rec
        else float("nan"),
    }


TARGETS = {"label_iou_mean": (">=", 0.90), "limit_violations": ("<=", 0), "wall_s_per_object": ("<=", 10.0)}


def table(metrics: dict, rows: list[dict]) -> str:
    from .table import metric_lines

    lines = metric_lines(metrics, TARGETS)
    for r in rows:
        if r["outcome"] != "SUCCESS":
            lines.append(
                f"object {r['index']} {r['class']} at ({r['xy'][0]:.2f}, {r['xy'][1]:.2f}): "
                f"not recorded ({r['failure']}, reachable {r['reachable_fraction']})"
            )
    return "\n".join(lines)


def run_bench(
    quick: bool = False,
    seed: int = 0,
    n: int | None = None,
    cfg: SessionConfig | None = None,
    keep: str | None = None,
    progress=print,
    person: str = "ideal",
    robot: str = "ideal",
    depth: str = "exact",
) -> dict:
    cfg = cfg or SessionConfig()
    n = n or (3 if quick else 10)
    root = keep or tempfile.mkdtemp(prefix="gazeteach-bench-recording-")
    rows = []
    t0 = time.perf_counter()
    try:
        for i in range(n):
            r = run_object(i, seed, cfg, root, person=person, robot=robot, depth=depth)
            rows.append(r)
            if progress:
                iou = np.mean(r["label_ious"]) if r["label_ious"] else float("nan")
                progress(
                    f"[{i + 1}/{n}] {r['class']:7s} at ({r['xy'][0]:.2f}, {r['xy'][1]:+.2f}) {r['outcome']}"
                    f"{' (' + str(r['failure']) + ')' if r['failure'] else ''}: reachable "
                    f"{None if r['reachable_fraction'] is None else round(r['reachable_fraction'], 2)}, "
                    f"{r['frames']} frames, label IoU {iou:.3f}, violations {r['violations_hard']}, "
                    f"wall {r['wall_s']:.1f} s (record {r['wall_s_by_phase'].get('Record', 0):.1f} s)"
                )
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    return {
        "bench": "recording",
        "metrics": summarise(rows),
        "seed": seed,
        "person": person,
        "robot": robot,
        "depth": depth,
        "quick": quick,
        "views": cfg.record.views or VIEWS,
        "wall_s": time.perf_counter() - t0,
        "objects": rows,
    }


def main(args) -> int:
    out = run_bench(
        args.quick,
        args.seed,
        args.scenes,
        getattr(args, "cfg", None),
        keep=getattr(args, "keep", None),
        person=args.person,
        robot=args.robot,
        depth=(getattr(args, "depth", None) or "exact"),
    )
    print(f"person: {args.person}, robot: {args.robot}, depth: {getattr(args, 'depth', 'exact')}")
    print(table(out["metrics"], out["objects"]))
    print(f"wall {out['wall_s']:.1f} s")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
