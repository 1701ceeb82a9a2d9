"""``gazeteach bench faults``: seeded teaching sessions with random fault mixes, and what survived.

Each session teaches one object of the quick scenario (no training, so a session takes seconds)
with 1-3 faults drawn from sim/faults.py's catalogue and the person's own (rejecting, silence,
invalid names; glances: a share of the fixations on a neighbour), at random strengths. One session
in five is also killed (SIGKILL, a separate process) at a random tick and then resumed with
``gazeteach teach --resume``.

Figures: ``sessions``; ``sessions_clean``: the tree ended (no hang within the time cap, no
exception out of the supervisor) and every object either completed or failed with a reason and a
message; ``frames_written``: complete frames on disk; ``frames_corrupt``: frames whose files differ
from their checksums; ``frames_lost``: frames complete on disk at the kill that are missing or
changed after the resume; ``supervisor_crashes``; ``resumed_ok``: killed sessions whose resume
finished; ``recovered``: sessions whose object was taught through one of the tree's recovery
branches (``RECOVERIES``: look again, recalibrate, explain the name, move it closer, resume the
sweep, defer training, ask again), read from the path in status.jsonl. Targets (the issue's):
clean = sessions, corrupt = lost = crashes = 0.

Then what a kill costs the detector: the whole quick scenario (both objects, with training) in
lockstep, once uninterrupted and ``--resumes`` times (full run 3, ``--quick`` 1) SIGKILLed at a
random tick and resumed. Lockstep makes the uninterrupted run a function of its seeds, so a
resumed session that lost nothing ends with the same detector: ``map50_uninterrupted`` beside
``map50_resumed_mean`` / ``_min`` (unseen instances, the session report's figure).
"""

from __future__ import annotations

import copy
import glob
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback

import numpy as np
import yaml

from gazeteach.config import SessionConfig
from gazeteach.storage import atomic_write_json, frame_digests, read_json, verify_frames
from sim.scenario import SCENARIO_DIR, parse_scenario

from .table import meets, metric_lines

# nothing is lost or corrupted, nothing crashes, every session ends cleanly, every killed one resumes
TARGETS = {
    "frames_corrupt": ("<=", 0),
    "frames_lost": ("<=", 0),
    "supervisor_crashes": ("<=", 0),
    "sessions_not_clean": ("<=", 0),
    "killed_not_resumed": ("<=", 0),
    "map50_resume_loss": ("<=", 0.05),  # uninterrupted minus the worst resumed (lockstep: 0 when nothing is lost)
}

RECOVERIES = (
    "Look Again",
    "Recalibrate",
    "Explain Name",
    "Move It Closer",
    "Resume Sweep",
    "Defer Training",
    "Ask Again (Await Confirm)",
    "Ask Again (Get Class)",
)
MAX_SIM_S = 400.0  # s of simulated time a session may take before it counts as hung
KILL_SHARE = 0.2  # sessions that are also killed and resumed


def _fault_mix(rng) -> tuple[dict, dict, list]:
    """(faults block, teach item, the fault kinds drawn) for one session."""
    catalogue = {
        "gaze_nan": lambda: {"gaze_nan_rate": float(rng.uniform(0.05, 0.6))},
        "gaze_dropout": lambda: {
            "gaze_dropouts": [[float(a), float(a + rng.uniform(1, 8))] for a in [rng.uniform(0, 10)]]
        },
        "calibration_stuck": lambda: {"calibration_stuck_after_s": float(rng.uniform(1, 30))},
        "calibration_lag": lambda: {"calibration_lag_s": float(rng.uniform(0.1, 3.0))},
        "camera": lambda: {
            "camera_drop_rate": float(rng.uniform(0, 0.5)),
            "camera_delay_rate": float(rng.uniform(0, 0.3)),
        },
        "push": lambda: {"push_during_record_m": float(rng.uniform(0.01, 0.08))},
        "ik": lambda: {"ik_fail_rate": float(rng.uniform(0.1, 1.0))},
        "arm_stop": lambda: {
            "arm_stop_motions": sorted({int(k) for k in rng.integers(1, 6, size=rng.integers(1, 3))}),
            "arm_stop_at": float(rng.uniform(0.1, 0.9)),
        },
        "disk": lambda: {"disk_quota_mb": float(rng.uniform(0.3, 6.0))},
        "person": lambda: {},
        "glances": lambda: {},
    }
    keys = list(catalogue)
    chosen = rng.choice(keys, size=int(rng.integers(1, 4)), replace=False)
    faults = {"seed": int(rng.integers(1 << 30))}
    item = {"object": str(rng.choice(["mug", "ball"]))}  # the quick scenario's reachable objects
    for k in chosen:
        faults.update(catalogue[k]())
        if k == "person":
            item["rejects"] = int(rng.integers(0, 4))
            item["silent"] = bool(rng.random() < 0.15)
            names = [str(x) for x in rng.choice(["", "../x", "a" * 60, "mug?!", "  "], size=int(rng.integers(0, 3)))]
            item["name"] = names + [item["object"]]
        if k == "glances":  # eyes that wander to a neighbour: its box comes first, is rejected, excluded
            other = str(rng.choice([o for o in ("mug", "ball", "box", "duck") if o != item["object"]]))
            item["glances"] = {other: float(rng.uniform(0.3, 0.7))}
    return faults, item, [str(k) for k in chosen]


def _world(data: dict, person: str, robot: str) -> dict:
    """The quick scenario's person and robot presets set to the benchmark's (issue 23's imperfect world)."""
    data["person"] = {**data.get("person", {}), "preset": person}
    data["world"] = {**data.get("world", {}), "preset": robot}
    return data


def _scenario_data(faults, item, seed, person: str = "ideal", robot: str = "ideal"):
    with open(os.path.join(SCENARIO_DIR, "quick.yaml")) as fh:
        data = yaml.safe_load(fh)
    data = _world(copy.deepcopy(data), person, robot)
    data.update(name=f"faults-{seed}", seed=int(seed), teach=[item], faults=faults)
    data["session"] = {**data.get("session", {}), "tree": {"train": False}}
    return data


def _check(root) -> dict:
    written = corrupt = 0
    for d in glob.glob(os.path.join(root, "dataset", "*", "*")):
        v = verify_frames(d)
        written += len(v["complete"])
        corrupt += len(v["corrupt"])
    return {"written": written, "corrupt": corrupt}


def _clean(rep: dict) -> bool:
    if rep.get("final_status") != "SUCCESS":
        return False
    for o in rep["objects"]:
        if o.get("outcome") == "SUCCESS":
            continue
        f = o.get("failure") or {}
        if not (f.get("reason") and f.get("message")):
            return False
    return True


def _recoveries(out) -> list:
    """The recovery branches the session went through (each time one succeeded), in order."""
    from trees.runner import visits

    path = os.path.join(out, "status.jsonl")
    if not os.path.exists(path):
        return []
    return [n for _, n, c in visits(path) if n in RECOVERIES and c == "S"]


def _in_process(data, out) -> dict:
    from app.session import build_session, finish_session

    sc = parse_scenario(data, source=data["name"])
    try:
        h = build_session("sim", sc, out, SessionConfig())
        status = h.loop.run(max_sim_s=MAX_SIM_S)
        rep = finish_session(h, status, time.time())
        return {"report": rep, "crash": None}
    except Exception:
        return {"report": None, "crash": traceback.format_exc(limit=3)}


def _printed_report(stdout: str):
    """The report a session printed on one line because it could not write it (a full disk)."""
    from app.cli import REPORT_LINE

    line = next((x for x in stdout.splitlines() if x.startswith(REPORT_LINE)), None)
    return json.loads(line[len(REPORT_LINE) :]) if line else None


def _killed(data, out, rng, kill_range=(30, 900), timeout_s=300) -> dict:
    """Run in a process, SIGKILL it after a random number of ticks (``kill_range``), then resume it."""
    path = out + ".yaml"
    with open(path, "w") as fh:
        yaml.safe_dump(data, fh)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "app", "teach", "--scenario", path, "--out", out, "--quiet"]
    kill_tick = int(rng.integers(*kill_range))
    log_path = out + ".log"  # what the first run said: its report line (a full disk) or why it stopped
    with open(log_path, "w") as log:
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    status = os.path.join(out, "status.jsonl")
    t_end = time.time() + timeout_s
    while p.poll() is None and time.time() < t_end:
        try:
            with open(status) as fh:
                if sum(1 for _ in fh) > kill_tick:
                    break
        except OSError:
            pass
        time.sleep(0.05)
    killed = p.poll() is None
    p.kill()
    p.wait()
    if not killed:  # it ended before the kill tick: nothing to resume
        rep_path = os.path.join(out, "report.json")
        with open(log_path, errors="replace") as fh:
            said = fh.read()
        rep = read_json(rep_path) if os.path.exists(rep_path) else _printed_report(said)
        crash = None
        if p.returncode not in (0, 1) or rep is None:
            crash = f"the session exited {p.returncode}: {said[-400:]}"
        return {"report": rep, "crash": crash, "killed": False, "lost": 0, "resumed": False, "kill_tick": None}
    before = frame_digests(out)
    r = subprocess.run(
        [sys.executable, "-m", "app", "teach", "--resume", out, "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        timeout=max(600, 2 * timeout_s),
    )
    after = frame_digests(out)
    lost = sum(1 for k, v in before.items() if after.get(k) != v)
    rep = read_json(os.path.join(out, "report.json")) if os.path.exists(os.path.join(out, "report.json")) else None
    if rep is None:  # a full disk: the resumed session printed its report instead of writing it
        rep = _printed_report(r.stdout)
    crash = None if r.returncode in (0, 1) else f"resume exited {r.returncode}: {r.stderr[-400:]}"
    return {
        "report": rep,
        "crash": crash,
        "killed": killed,
        "lost": lost,
        "kill_tick": kill_tick,
        "resumed": r.returncode in (0, 1)
        and rep is not None
        and (read_json(os.path.join(out, "manifest.json")).get("state") == "finished" or bool(rep.get("report_error"))),
    }


def _trained_scenario(seed: int, person: str = "ideal", robot: str = "ideal") -> dict:
    with open(os.path.join(SCENARIO_DIR, "quick.yaml")) as fh:
        data = _world(yaml.safe_load(fh), person, robot)
    data["name"] = f"faults-trained-{seed}"
    data["session"] = {**data.get("session", {}), "tree": {"lockstep": True}}
    return data


def resumed_map(root: str, rng, resumes: int, progress=print, person: str = "ideal", robot: str = "ideal") -> dict:
    """The quick scenario with training, uninterrupted and killed-then-resumed: unseen mAP50 of each."""
    data = _trained_scenario(0, person, robot)
    ref = _in_process(data, os.path.join(root, "trained_ref"))
    if ref["report"] is None:
        raise RuntimeError(f"the uninterrupted trained session crashed: {ref['crash']}")
    ref_map = ref["report"]["detector"]["mAP50"]
    ticks = int(ref["report"]["ticks"])
    if progress:
        progress(f"trained session, uninterrupted: unseen mAP50 {ref_map:.4f} ({ticks} ticks)")
    maps, kills = [], []
    for j in range(resumes):
        out = os.path.join(root, f"trained_kill{j}")
        r = _killed(data, out, rng, kill_range=(30, ticks - 5), timeout_s=900)
        m = (r["report"] or {}).get("detector") or {}
        ok = r["killed"] and r["resumed"] and "mAP50" in m
        maps.append(m.get("mAP50") if ok else float("nan"))
        kills.append(r.get("kill_tick"))
        if progress:
            progress(
                f"trained session killed at tick {r.get('kill_tick')}: "
                + (f"resumed, unseen mAP50 {maps[-1]:.4f}" if ok else f"NOT resumed ({r['crash']})")
            )
    return {
        "map50_resume_loss": float(ref_map - np.min(maps)) if maps else float("nan"),
        "map50_uninterrupted": ref_map,
        "map50_resumed_mean": float(np.mean(maps)) if maps else float("nan"),
        "map50_resumed_min": float(np.min(maps)) if maps else float("nan"),
        "trained_resumes": len(maps),
        "trained_kill_ticks": kills,
    }


def main(args) -> int:
    n = args.scenes or (20 if args.quick else 100)
    rng = np.random.default_rng(args.seed)
    person, robot = getattr(args, "person", "ideal"), getattr(args, "robot", "ideal")
    print(f"person: {person}, robot: {robot}")
    m = {
        "sessions": 0,
        "sessions_clean": 0,
        "frames_written": 0,
        "frames_corrupt": 0,
        "frames_lost": 0,
        "supervisor_crashes": 0,
        "killed": 0,
        "resumed_ok": 0,
        "recovered": 0,
        "reports_printed": 0,  # sessions that ended on a full disk: the report printed, not written
    }
    by_branch: dict = {}
    rows, t0 = [], time.time()
    with tempfile.TemporaryDirectory() as root:
        for k in range(n):
            faults, item, kinds = _fault_mix(rng)
            data = _scenario_data(faults, item, args.seed * 1000 + k, person, robot)
            out = os.path.join(root, f"s{k:03d}")
            kill = rng.random() < KILL_SHARE
            r = _killed(data, out, rng) if kill else _in_process(data, out)
            c = _check(out) if os.path.isdir(out) else {"written": 0, "corrupt": 0}
            clean = r["crash"] is None and r["report"] is not None and _clean(r["report"])
            m["sessions"] += 1
            m["sessions_clean"] += clean
            m["reports_printed"] += bool((r["report"] or {}).get("report_error"))
            m["frames_written"] += c["written"]
            m["frames_corrupt"] += c["corrupt"]
            m["supervisor_crashes"] += r["crash"] is not None
            if kill and r.get("killed"):
                m["killed"] += 1
                m["resumed_ok"] += bool(r.get("resumed"))
                m["frames_lost"] += r.get("lost", 0)
            recs = _recoveries(out)
            taught = any(o.get("outcome") == "SUCCESS" for o in (r["report"] or {}).get("objects", []))
            m["recovered"] += bool(recs) and taught
            for n in set(recs):
                by_branch[n] = by_branch.get(n, 0) + 1
            outcome = ",".join(
                f"{o['outcome']}:{(o.get('failure') or {}).get('reason', '')}"
                for o in (r["report"] or {}).get("objects", [])
            )
            rows.append(
                {
                    "session": k,
                    "faults": kinds + (["kill"] if kill else []),
                    "clean": clean,
                    "outcome": outcome,
                    "frames": c["written"],
                    "crash": r["crash"],
                    "recoveries": recs,
                }
            )
            print(
                f"{k:3d} {'+'.join(rows[-1]['faults']):45s} {'clean' if clean else 'NOT CLEAN':9s} {outcome:40s} "
                f"frames {c['written']:3d}"
                + (f"  via {'+'.join(sorted(set(recs)))}" if recs else "")
                + (f"  CRASH {r['crash'].splitlines()[-1]}" if r["crash"] else ""),
                flush=True,
            )
        resumes = args.resumes if args.resumes is not None else (1 if args.quick else 3)
        if resumes > 0:
            m.update(resumed_map(root, rng, resumes, person=person, robot=robot))
    m["wall_s"] = round(time.time() - t0, 1)
    m["sessions_not_clean"] = m["sessions"] - m["sessions_clean"]
    m["killed_not_resumed"] = m["killed"] - m["resumed_ok"]
    counts = {k: v for k, v in m.items() if not k.startswith(("map50", "trained_"))}
    print("\n".join(metric_lines(counts, TARGETS, fmt="9.0f")))
    maps = {k: v for k, v in m.items() if k.startswith("map50")}
    if maps:
        print("\n".join(metric_lines(maps, TARGETS, fmt="9.4f")[1:]))
        print(f"trained sessions killed at ticks {m['trained_kill_ticks']} and resumed")
    print(
        "recovery branches (sessions that went through each): "
        + (", ".join(f"{k} {v}" for k, v in sorted(by_branch.items())) or "none")
    )
    m["recovered_by_branch"] = by_branch
    if args.json:
        atomic_write_json(args.json, {"bench": "faults", "metrics": m, "sessions": rows})
        print(f"wrote {args.json}")
    ok = all(meets(m[k], t) for k, t in TARGETS.items() if k in m)
    return 0 if ok else 1
