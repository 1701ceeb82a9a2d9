"""``gazeteach detect``: run the redetection tree (trees/redetect.py) once against a backend."""

from __future__ import annotations

import time

import py_trees
from py_trees.common import Access

from gazeteach.config import SessionConfig
from gazeteach.keys import (
    DETECT_NAMED,
    DETECTOR_MODEL_PATH,
    DETECTOR_PROTOTYPES,
    SESSION_RESULTS,
    TEACH_FAILURE,
    TEACH_RECORD,
)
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
    scene3d: str | None = None,
) -> dict:
    """Run the tree once: the (simulated) person looks at teach item ``index`` of the scenario.
    ``bank``: a prototype bank that re-scores a trained detector's boxes (learn.rescore);
    ``scene3d``: write the run's 3D recording there (app/scene3d.py: the body view's detections)."""
    py_trees.blackboard.Blackboard.clear()
    setup_blackboard(backend_flag, cfg)
    bb = py_trees.blackboard.Client(name="redetect")
    keys = (SESSION_RESULTS, TEACH_RECORD, DETECTOR_MODEL_PATH, DETECTOR_PROTOTYPES, DETECT_NAMED)
    for k in keys + (TEACH_FAILURE,):
        bb.register_key(k, access=Access.WRITE)
    backend = backend_from_blackboard(scenario)
    truth = backend.capability("ground_truth")
    if truth is not None:
        cfg.defaults(truth.scenario.session, where=f"scenario {truth.scenario.name}: session")
    bb.set(SESSION_RESULTS, [])
    bb.set(TEACH_RECORD, {"index": index, "phases": {}, "attempts": {}})
    bb.set(DETECTOR_MODEL_PATH, model_path)
    bb.set(DETECTOR_PROTOTYPES, bank)
    bb.set(TEACH_FAILURE, None)
    tree = py_trees.trees.BehaviourTree(create_redetect_tree(cfg))
    tree.setup(timeout=15)
    backend.teacher.begin_object(index)
    loop = TickLoop(tree, backend, cfg.tree.tick_hz)
    scene = None
    if scene3d:
        from .scene3d import Scene3D, Scene3DUnavailable

        try:
            scene = Scene3D(loop, backend, scene3d).start()
            loop.on_tick = scene.on_tick
        except (Scene3DUnavailable, OSError, RuntimeError) as e:
            print(f"3D view: off ({e})", flush=True)
    t0 = time.time()
    try:
        final = loop.run(max_sim_s=max_sim_s)
        named = bb.get(DETECT_NAMED) if bb.exists(DETECT_NAMED) else None
        failure = bb.get(TEACH_FAILURE)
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
        if scene is not None:
            scene.close()
        backend.close()
