"""bench teaching's bookkeeping: when an object's Label ends and the next dialogue begins, what
landed, and how the runs are summed up (no session: a scripted tree and blackboard)."""

import types

import py_trees
from py_trees.common import Status

from bench.teaching import Watch, summarise, targets


def test_the_watch_sees_each_label_end_each_new_dialogue_and_each_landing():
    py_trees.blackboard.Blackboard.clear()
    store = py_trees.blackboard.Blackboard.storage
    label = types.SimpleNamespace(name="Label", id=1, status=Status.INVALID)
    begin = types.SimpleNamespace(name="Begin Object", id=2, status=Status.SUCCESS)  # SUCCESS throughout
    clock = types.SimpleNamespace(t=0.0)
    loop = types.SimpleNamespace(
        tree=types.SimpleNamespace(root=types.SimpleNamespace(iterate=lambda: [label, begin])),
        backend=types.SimpleNamespace(clock=types.SimpleNamespace(now=lambda: clock.t)),
    )
    w = Watch()
    script = [  # (label status, record index, model path, prototypes)
        (Status.INVALID, 0, None, None),
        (Status.RUNNING, 0, None, None),
        (Status.SUCCESS, 0, None, None),
        (Status.SUCCESS, 0, None, "p1.npz"),
        (Status.INVALID, 1, None, "p1.npz"),  # object 2's dialogue: a new record
        (Status.SUCCESS, 1, "m1.pt", "p1.npz"),
        (Status.SUCCESS, 1, "m1.pt", "p1.npz"),
    ]
    for st, index, model, protos in script:
        label.status = st
        store["/teach/record"] = {"index": index}
        store["/detector/model_path"], store["/detector/prototypes"] = model, protos
        w(loop)
        clock.t += 0.1
    assert [round(s, 1) for _, s in w.label_end] == [0.2, 0.5]
    assert [round(s, 1) for _, s in w.begin] == [0.0, 0.4]
    assert [(round(s, 1), p) for _, s, p in w.landed] == [(0.3, "p1.npz"), (0.5, "m1.pt")]


def test_the_summary_holds_the_targets_to_the_background_runs():
    def row(mode, waits, first, m50, protos):
        return {
            "mode": mode,
            "person_wait_s": waits,
            "first_recognition_s": first,
            "session_wall_s": 100.0,
            "map50": m50,
            "map": m50 / 2,
            "proto_map50": protos,
        }

    rows = [
        row("sequential", [50.0, 60.0, 70.0], [55.0, None, 65.0, 70.0], 0.60, []),
        row("background", [1.0, 2.0, 9.0], [4.0, 5.0, None, 30.0], 0.59, [0.9, 0.7]),
    ]
    s = summarise(rows)
    assert s["sequential"]["person_wait_s_median"] == 60.0 and s["background"]["person_wait_s_median"] == 2.0
    assert s["background"]["first_recognition_s_median"] == 5.0 and s["background"]["first_recognition_s_never"] == 1
    assert round(s["map50_minus_sequential"], 6) == -0.01
    t = targets(s)
    assert t["person_wait_s_median"]["met"] and t["first_recognition_s_median"]["met"]
    assert t["map50_minus_sequential"]["met"] and t["proto_map50_last"] == {
        "value": 0.7,
        "target": ">= 0.5",
        "met": True,
    }
    assert t["as_used_minus_sequential"]["value"] is None  # no bank re-scored the detector here
    rows[1]["map50"] = 0.5
    assert not targets(summarise(rows))["map50_minus_sequential"]["met"]
    rows[1]["map50_as_used"] = 0.62  # the detector re-scored by the bank: what redetection uses
    t = targets(summarise(rows))
    assert not t["map50_minus_sequential"]["met"] and t["as_used_minus_sequential"]["met"]
    assert round(t["as_used_minus_sequential"]["value"], 6) == 0.02
    alone = targets(summarise([r for r in rows if r["mode"] == "background"]))  # no sequential run asked for
    assert alone["map50_minus_sequential"]["met"] is None and alone["person_wait_s_median"]["met"]


def test_seeds_reach_bench_teaching_whole(monkeypatch):
    """bench teaching holds its targets over the seeds together, so ``--seeds 1,2`` is one call of
    its main with both seeds, not the generic runner's one call per seed (each of which would
    run every seed again)."""
    import argparse

    import bench
    import bench.teaching

    calls = []
    monkeypatch.setattr(bench.teaching, "run_one", lambda name, seed, mode, root: calls.append((seed, mode)) or None)
    monkeypatch.setattr(bench.teaching, "summarise", lambda rows: {})
    monkeypatch.setattr(bench.teaching, "targets", lambda s: {})
    parser = argparse.ArgumentParser()
    bench.add_command(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["bench", "teaching", "--seeds", "1,2", "--variants", "background"])
    assert bench.run(args) == 0
    assert calls == [(1, "background"), (2, "background")]
    bad = parser.parse_args(["bench", "teaching", "--seeds", "1,x"])
    assert bench.run(bad) == 2
