"""``gazeteach detect``: run the redetection tree (trees/redetect.py) once against a backend."""

from __future__ import annotations

import time

import py_trees
from py_trees.common import Access

from gazeteach.config import SessionConfig
from trees.redetect import create_redetect_tree
from trees.runner import TickLoop

from .backends import backend_from_blackboard
from .session import setup_blackboard


def run_redetect(
    backend_flag: str,
    scenario,
    model_path: str,
    cfg: SessionConfig,
    index: int = 0,
    max_sim_s: float = 120.0,
    bank: str | None = None,
) -> dict:
    """Run the tree once: the (simulated) person looks at teach item ``index`` of the scenario.
    ``bank``: a prototype bank that re-scores a trained detector's boxes (learn.rescore)."""
    py_trees.blackboard.Blackboard.clear()
    setup_blackboard(backend_flag, cfg)
    bb = py_trees.blackboard.Client(name="redetect")
    keys = ("/session/results", "/teach/record", "/detector/model_path", "/detector/prototypes", "/detect/named")
    for k in keys + ("/teach/failure",):
        bb.register_key(k, access=Access.WRITE)
    backend = backend_from_blackboard(scenario)
    truth = backend.capability("ground_truth")
    if truth is not None:
        cfg.defaults(truth.scenario.session, where=f"scenario {truth.scenario.name}: session")
    bb.set("/session/results", [])
    bb.set("/teach/record", {"index": index, "phases": {}, "attempts": {}})
    bb.set("/detector/model_path", model_path)
    bb.set("/detector/prototypes", bank)
    bb.set("/teach/failure", None)
    tree = py_trees.trees.BehaviourTree(create_redetect_tree(cfg))
    tree.setup(timeout=15)
    backend.teacher.begin_object(index)
    loop = TickLoop(tree, backend, cfg.tree.tick_hz)
    t0 = time.time()
    try:
        final = loop.run(max_sim_s=max_sim_s)
        named = bb.get("/detect/named") if bb.exists("/detect/named") else None
        failure = bb.get("/teach/failure")
        looked_at = truth.intended_object(index) if truth is not None else None
        true_class = truth.true_class(looked_at) if looked_at else None
        return {
            "final_status": final.name,
            "named": named,
            "looked_at": looked_at,
            "true_class": true_class,
            "correct": (named or {}).get("class") == true_class if true_class else None,
            "failure": failure,
            "sim_s": round(backend.clock.now(), 2),
            "wall_s": round(time.time() - t0, 2),
        }
    finally:
        loop.close()
        backend.close()
