"""Run a whole teaching session: backend, session directory, blackboard, tree, tick loop, then
the report (app/report.py)."""

from __future__ import annotations

import os
import sys
import time

import py_trees
from py_trees.common import Status

from gazeteach.config import SessionConfig
from gazeteach.failures import Reason
from gazeteach.keys import (
    BACKEND,
    CONFIG_BACKEND,
    CONFIG_PRETRAINING,
    CONFIG_SESSION,
    DETECTOR_MODEL_PATH,
    DETECTOR_RESULT,
    LEARNER_AWAITED,
    LEARNER_STATE,
    SESSION_RESULTS,
    SESSION_RESUME,
    SESSION_STORE,
    TEACH_FAILURE,
    TEACH_RECORD,
)
from gazeteach.ports import BackendView
from gazeteach.storage import Session, StorageError, atomic_write_json, complete_frames, read_json
from trees.runner import TickLoop
from trees.teach import create_teach_tree

from .backends import backend_from_blackboard
from .report import build_report, phase_timing, write_summary


def setup_blackboard(backend_flag: str, cfg: SessionConfig):
    """The flag, the settings, and /config/pretraining: what makes train.weights=pretrain (the
    detector pretraining on sim scenes of irrelevant objects, cached; the library's Train only
    receives it)."""
    from sim.pretrain import pretrained_weights

    bb = py_trees.blackboard.Client(name="session")
    for k in (CONFIG_BACKEND, CONFIG_SESSION, SESSION_STORE, CONFIG_PRETRAINING, SESSION_RESULTS):
        bb.register_key(k, access=py_trees.common.Access.WRITE)
    bb.set(CONFIG_BACKEND, backend_flag)
    bb.set(CONFIG_SESSION, cfg)
    bb.set(CONFIG_PRETRAINING, pretrained_weights)
    bb.set(SESSION_RESULTS, [])  # the tree's Finish Object appends to it (its one writer)
    return bb


class ProgressLine:
    """One status line: sim time, object, the running leaf and its feedback."""

    def __init__(self, stream=sys.stderr, every_s: float = 0.5, log_every_s: float = 5.0):
        self.stream, self._last, self._leaf = stream, 0.0, None
        self.tty = stream.isatty()
        # a terminal line is redrawn in place; a log (not a terminal) gets a line when the
        # phase changes and otherwise every log_every_s
        self.every = every_s if self.tty else log_every_s

    def __call__(self, loop: TickLoop):
        now = time.monotonic()
        root, beside = loop.tree.root, None
        if isinstance(root, py_trees.composites.Parallel):  # the dialogue, and the learner beside it
            root, beside = root.children[0], root.children[1]
        tip = root.tip()
        leaf = tip.name if tip else None
        if now - self._last < self.every and (self.tty or leaf == self._leaf):
            return
        self._last, self._leaf = now, leaf
        line = (
            f"[sim {loop.backend.clock.now():7.1f} s] {tip.name if tip else '-'}: {tip.feedback_message if tip else ''}"
        )
        if beside is not None and beside.status == Status.RUNNING and not beside.feedback_message.startswith("idle"):
            line = f"{line[:70]} | {beside.name}: {beside.feedback_message}"
        line = line[:140]
        self.stream.write(("\r" + line.ljust(140)) if self.tty else line + "\n")
        self.stream.flush()


class SessionHandle:
    """Everything a running session consists of; tests drive ``loop`` tick by tick."""

    def __init__(self, backend_flag, scenario, backend, cfg, store, tree, loop, bag=None):
        self.backend_flag, self.scenario, self.backend, self.cfg = backend_flag, scenario, backend, cfg
        self.store, self.tree, self.loop, self.bag = store, tree, loop, bag
        self.closed = False  # finish_session closed it
        self.scene3d = None  # the 3D recording (start_scene3d), closed by finish_session
        self.bb = py_trees.blackboard.Client(name="session-handle")
        for k in (
            SESSION_RESULTS,
            DETECTOR_RESULT,
            TEACH_FAILURE,
            TEACH_RECORD,
            LEARNER_STATE,
            LEARNER_AWAITED,
        ):
            self.bb.register_key(k, access=py_trees.common.Access.READ)

    def get(self, key, default=None):
        return self.bb.get(key) if self.bb.exists(key) else default

    @property
    def truth(self):
        """The backend's ground truth (the simulated world and person), or None (ROS)."""
        return self.backend.capability("ground_truth")

    def wrap(self, capabilities: dict | None = None, **ports):
        """See the session's backend through a ``BackendView`` with ``ports`` (and ``capabilities``)
        replaced (the dashboard's tee, the console): the loop, the blackboard's /backend and this
        handle all get the view."""
        self.backend = BackendView(self.backend, capabilities=capabilities, **ports)
        self.loop.backend = self.backend
        bb = py_trees.blackboard.Client(name="session-wrap")
        bb.register_key(BACKEND, access=py_trees.common.Access.WRITE)
        bb.set(BACKEND, self.backend)
        return self.backend

    def leaf(self, name):
        return next(n for n in self.tree.root.iterate() if n.name == name)

    def results(self) -> list:
        """The finished dialogues and the running one (its record so far; once Finish Object has
        put it in the results, /teach/record is the same object's, by index, until the next begins)."""
        done = list(self.get(SESSION_RESULTS, []))
        rec = self.get(TEACH_RECORD)
        running = rec is not None and (not done or done[-1].get("index") != rec.get("index"))
        return done + ([rec] if running else [])


def _chain(*hooks):
    hooks = [h for h in hooks if h is not None]
    if len(hooks) <= 1:
        return hooks[0] if hooks else None

    def on_tick(loop):
        for h in hooks:
            h(loop)

    return on_tick


def resume_state(root: str) -> dict:
    """What a resumed session starts from: the finished dialogues of progress.json. Objects whose
    dialogue was cut before their labels were done (the process killed mid-Record, or mid-Label
    with part of the frames labelled) keep every complete frame on disk, are marked ``interrupted``
    and are taught again; they are never trained on."""
    from gazeteach.dataset import object_dirs

    path = os.path.join(root, "progress.json")
    prog = read_json(path) if os.path.exists(path) else {"results": []}
    done, train_pending = [], None
    for r in prog["results"]:
        if r.get("object_dir"):  # a session directory moved or copied since: its objects are in it
            r["object_dir"] = _in_session(r["object_dir"], root)
        if "outcome" not in r:  # the dialogue that was running when the session stopped:
            d = r.get("object_dir")  # recorded and labelled, only its training was cut?
            if (
                r["phases"].get("Label") == "SUCCESS"
                and d
                and os.path.exists(os.path.join(d, "object.json"))
                and read_json(os.path.join(d, "object.json")).get("status") == "complete"
            ):
                train_pending = r
            break
        done.append(r)
    kept = {r.get("object_dir") for r in done} | ({train_pending.get("object_dir")} if train_pending else set())
    interrupted = []
    for d in object_dirs(os.path.join(root, "dataset")):
        meta_path = os.path.join(d, "object.json")
        if d in kept or not os.path.exists(meta_path):
            continue
        meta = read_json(meta_path)
        if meta.get("status") in ("recording", "halted", "paused", "complete"):  # complete: cut in Label
            meta.update(status="interrupted", frames=len(complete_frames(d)))
            atomic_write_json(meta_path, meta)
            interrupted.append(d)
    return {"results": done, "interrupted": interrupted, "train_pending": train_pending}


def _in_session(obj_dir: str, root: str) -> str:
    """``obj_dir`` (an absolute path written by the session) under the session's root now: the
    part from ``dataset/`` on, joined to ``root``."""
    parts = os.path.normpath(obj_dir).split(os.sep)
    if "dataset" not in parts:
        return obj_dir
    k = len(parts) - 1 - parts[::-1].index("dataset")
    return os.path.join(os.path.abspath(root), *parts[k:])


def finish_interrupted_training(store, cfg: SessionConfig, state: dict, bb):
    """A session killed while training: the object is recorded and labelled, so the resumed session
    first finishes that training (from its last epoch's checkpoint) instead of teaching it again."""
    from behaviours.train import train_after_object
    from gazeteach.worker import Job

    r = state.pop("train_pending", None)
    if r is None:
        return
    r["phases"]["Train"] = "RUNNING"
    if cfg.tree.train:
        from sim.pretrain import pretrained_weights

        # the same start as the cut training: warm from the previous object's model (its epoch budget too)
        prev = store.path("model", f"after_object_{r['index']:02d}", "best.pt")
        prev = prev if cfg.train.warm_start and r["index"] > 0 and os.path.exists(prev) else None
        job = Job("resume-train", train_after_object, store, cfg.train, r["index"], prev, pretrained_weights).start()
        job.done_event.wait()
        if job.error is not None:
            # as in the tree's Train or Defer: the object is recorded and labelled, so it is taught;
            # the next object's training includes it
            r.update(
                outcome="SUCCESS",
                train_failure={
                    "phase": "Train",
                    "reason": Reason.TRAIN_ERROR,
                    "message": f"training failed: {job.error_text}",
                    "retryable": False,
                },
            )
            r["phases"]["Train"] = "FAILURE"
        else:
            r["phases"]["Train"], r["outcome"] = "SUCCESS", "SUCCESS"
            for k in (DETECTOR_RESULT, DETECTOR_MODEL_PATH):
                bb.register_key(k, access=py_trees.common.Access.WRITE)
            bb.set(DETECTOR_RESULT, job.result)
            bb.set(DETECTOR_MODEL_PATH, job.result["model_path"])
    else:
        r["phases"]["Train"], r["outcome"] = "NOT_RUN", "SUCCESS"
    state["results"].append(r)


def restore_detector(store, results: list, bb) -> str | None:
    """A resumed session's detector: the model of the last finished object that trained, on
    /detector/model_path (the next Train warm-starts from it, as it would have without the kill)
    and /detector/result (the report has it even when nothing is left to teach). Returns its path."""
    from gazeteach.detector import checkpoint_meta

    for r in reversed(results):
        d = store.path("model", f"after_object_{r['index'] + 1:02d}")
        best, metrics = os.path.join(d, "best.pt"), os.path.join(d, "metrics.json")
        # trained in the dialogue (learn.mode sequential), or landed from the learner (result.json comes last)
        trained = r.get("phases", {}).get("Train") == "SUCCESS" or os.path.exists(os.path.join(d, "result.json"))
        if not (trained and os.path.exists(best) and os.path.exists(metrics)):
            continue
        res = read_json(metrics)
        res["categories"], res["model_path"] = checkpoint_meta(best)["categories"], best
        for k in (DETECTOR_RESULT, DETECTOR_MODEL_PATH):
            bb.register_key(k, access=py_trees.common.Access.WRITE)
        bb.set(DETECTOR_RESULT, res)
        bb.set(DETECTOR_MODEL_PATH, best)
        return best
    return None


MB_PER_OBJECT = 200  # disk one taught object takes: make demo wrote 645 MB for 4 (frames 8 MB, the detector's
# checkpoints 153 MB per object; measured), rounded up


def check_free_space(out: str, free_bytes=None):
    """Refuse to start, before the first frame, a session whose disk cannot hold one taught object.
    How many objects the person will teach is theirs to say as the session goes ("one more?"), so
    the check is for the first one; a disk that fills up later ends that object's Record with a
    storage failure, its complete frames kept (tests/test_faults.py)."""
    import shutil

    where = os.path.abspath(out)
    while not os.path.exists(where):
        where = os.path.dirname(where)
    free = shutil.disk_usage(where).free if free_bytes is None else free_bytes
    need = MB_PER_OBJECT * 1e6
    if free < need:
        raise StorageError(
            f"{out}: the disk has {free / 1e6:.0f} MB free and teaching one object writes about "
            f"{need / 1e6:.0f} MB (its frames and the detector's checkpoints); free some space or give "
            "--out on another disk"
        )


def build_session(
    backend_flag: str,
    scenario,
    out: str,
    cfg: SessionConfig,
    overwrite: bool = False,
    on_tick=None,
    realtime: bool = False,
    params: str | None = None,
    bag: str | bool | None = None,
    resume: bool = False,
    on_wait=None,
) -> SessionHandle:
    """``params``: the ROS parameters file (ros, loopback); ``bag``: write a session bag (True: the
    session directory's ``bag/``, or a path); ``resume``: continue the session in ``out`` after its
    last finished object (``resume_state``); ``on_wait``: an observer called while a lockstep tick
    waits for its workers (TickLoop)."""
    py_trees.blackboard.Blackboard.clear()
    bb = setup_blackboard(backend_flag, cfg)
    backend = backend_from_blackboard(scenario, params)  # the flag on the blackboard picks the world
    truth = backend.capability("ground_truth")
    try:
        if truth is not None:
            cfg.defaults(truth.scenario.session, where=f"scenario {truth.scenario.name}: session")
        cfg.check("the session's settings")  # every layer is in: the checks across settings
        check_free_space(out)
        store = Session(out, overwrite=overwrite, resume=resume)
    except Exception:
        backend.close()
        raise
    name = scenario if isinstance(scenario, str) else getattr(scenario, "name", str(scenario))
    manifest = {
        "backend": backend_flag,
        "scenario": name,
        "config": cfg.to_dict(),
        "state": "running",
        "started": time.time(),
    }
    if resume:
        state = resume_state(store.root)
        finish_interrupted_training(store, cfg, state, bb)
        restore_detector(store, state["results"], bb)
        if state["results"] and truth is not None:
            # the simulated person takes up where it was in its teaching list (the simulation's own
            # state). Whether anything is left to teach is the tree's question to the teacher port
            # at its first tick (Session Finished?), so the console's operator answers it when a
            # console is attached after this: ground truth decides nothing
            truth.person.begin_object(len(state["results"]) - 1)
        bb.register_key(SESSION_RESUME, access=py_trees.common.Access.WRITE)
        bb.set(SESSION_RESUME, state)
        bb.set(SESSION_RESULTS, list(state["results"]))
        old = read_json(store.path("manifest.json"))
        manifest = {
            **old,
            "state": "running",
            "resumed": old.get("resumed", [])
            + [{"at": time.time(), "objects_done": len(state["results"]), "interrupted": state["interrupted"]}],
        }
    atomic_write_json(store.path("manifest.json"), manifest)
    bb.set(SESSION_STORE, store)
    session_bag = bag_hook = None
    if bag:
        from gazeteach.bag import attach_bag

        try:
            path = store.path("bag") if bag is True else str(bag)
            k = 1
            while resume and bag is True and os.path.exists(path):
                path, k = store.path(f"bag.{k}"), k + 1  # a resumed session's own bag next to the first
            backend, session_bag, bag_hook = attach_bag(backend, path)
        except Exception:
            backend.close()
            raise
        bb.register_key(BACKEND, access=py_trees.common.Access.WRITE)
        bb.set(BACKEND, backend)  # the leaves' ports are the tees
    realtime = realtime or backend.realtime  # a real robot does not wait for the tree
    cfg.tree.lockstep = cfg.tree.lockstep and not realtime  # the leaves (the learner's landing) see the loop's pace
    tree = py_trees.trees.BehaviourTree(create_teach_tree(cfg))
    setup_tree(tree)
    loop = TickLoop(
        tree,
        backend,
        cfg.tree.tick_hz,
        store.path("status.jsonl"),
        on_tick=_chain(backend.capability("tick_hook"), bag_hook, on_tick),
        realtime=realtime,
        lockstep=cfg.tree.lockstep and not realtime,
        on_wait=on_wait,
    )
    return SessionHandle(backend_flag, name, backend, cfg, store, tree, loop, session_bag)


def finish_session(h: SessionHandle, final: Status, t_wall: float, timing: dict | None = None) -> dict:
    """Halt what runs, write report.json and the manifest's final state, close the backend. A
    report that cannot be written (a full disk) is still returned, with ``report_error`` saying so;
    the recorded data are untouched. ``timing``: wall seconds measured by the caller (setup_s,
    tree_s), completed here with the phases' and the report's own."""
    try:
        if final == Status.RUNNING:
            h.loop.halt()
        h.loop.close()
        results = h.results()
        t_report = time.time()
        report = build_report(h.backend, results, h.get(DETECTOR_RESULT), h.cfg, h.store)
        sheet = (report.get("detector") or {}).pop("_sheet", [])
        try:
            report["summary_png"] = os.path.relpath(write_summary(h.store, results, sheet, report), h.store.root)
        except Exception as e:  # the picture is a view of the data; its failure loses nothing
            report["summary_error"] = f"{type(e).__name__}: {e}"
        timing = {**(timing or {}), **phase_timing(results, (timing or {}).get("tree_s"), h.get(LEARNER_AWAITED))}
        timing["report_s"] = round(time.time() - t_report, 2)  # the held-out evaluation, mostly
        report.update(
            final_status=final.name,
            ticks=h.loop.ticks,
            # lockstep: the simulated seconds the world went through in one step, the tree quiet until a landing
            fast_forward_s=round(sum(b - a for _, a, b in h.loop.skipped), 2),
            sim_s=round(h.backend.clock.now(), 2),
            wall_s=round(time.time() - t_wall, 1),
            scenario=h.scenario,
            backend=h.backend_flag,
            timing=timing,
        )
        learner = h.get(LEARNER_STATE)
        if learner is not None:  # learn.mode background: every training, how it ended, and why
            report["learner"] = {"trainings": learner["trainings"], "last_model": learner["last_model"]}
            protos = [n for n in h.tree.root.iterate() if n.name == "Learn Prototypes"]
            if protos:  # the prototype banks as they landed (relative paths)
                report["learner"]["prototypes"] = [
                    {**b, "path": os.path.relpath(b["path"], h.store.root)} if "path" in b else b
                    for b in protos[0].built
                ]
        if h.bag is not None:
            report["bag"] = h.bag.close()
        if h.scene3d is not None:
            report["scene3d"] = h.scene3d.close()
            report["scene3d"]["path"] = os.path.relpath(report["scene3d"]["path"], h.store.root)
        problems = h.backend.capability("input_problems")
        if problems is not None:  # ROS inputs dropped, by reason (ros, loopback)
            report["input_problems"] = dict(problems.counts)
        try:
            atomic_write_json(h.store.path("report.json"), report)
            m = read_json(h.store.path("manifest.json"))
            m.update(state="finished" if final == Status.SUCCESS else f"stopped ({final.name})", finished=time.time())
            atomic_write_json(h.store.path("manifest.json"), m)
        except StorageError as e:
            report["report_error"] = f"{e}; the report is only printed, the session can be resumed (--resume)"
        return report
    finally:
        h.closed = True
        h.backend.close()


CONSOLE_WAIT_S = (
    600.0  # s a person at the console page has to click, confirm or type (the headset defaults are 20-60 s)
)


def setup_tree(tree, timeout: float = 15.0):
    """py_trees' setup, after every leaf's ``preload()``: what a leaf loads that is slow but cannot hang
    (Learn Prototypes' ImageNet network: importing torch and timm takes 3-10 s, over 15 s on a loaded
    machine) is loaded before setup's timer starts. That timer is a signal that raises wherever the main
    thread is: inside torch's import it left torch half-imported ("aten._foreach_lerp has no overload",
    make demo beside four other runs, 2026-12-22). The timeout then covers the ports' checks: a robot's
    missing interface fails here, not a slow import."""
    for node in tree.root.iterate():
        if callable(getattr(node, "preload", None)):
            node.preload()
    tree.setup(timeout=timeout)


def start_dashboard(
    h: SessionHandle, host: str = "127.0.0.1", port: int = 8765, console: bool = False, any_port_if_taken: bool = False
):
    """Serve the live page for a built session; with ``console`` the page is the person (its
    clicks the gaze, its buttons the answers) and the session runs at wall-clock rate."""
    from app.dashboard import Dashboard, TeacherTee, console_ports

    ports = None
    if console:
        view = h.wrap(**console_ports(h.backend))
        ports = (view.teacher.inner, view.gaze)
        h.loop.realtime = True
        h.cfg.tree.lockstep = False  # the console's person sets the pace: models land when trained
        h.cfg.tree.confirm_timeout_s = max(h.cfg.tree.confirm_timeout_s, CONSOLE_WAIT_S)
        h.cfg.tree.class_name_timeout_s = max(h.cfg.tree.class_name_timeout_s, CONSOLE_WAIT_S)
        h.cfg.gaze.timeout_s = max(h.cfg.gaze.timeout_s, CONSOLE_WAIT_S)
    else:
        h.wrap(teacher=TeacherTee(h.backend.teacher))
    dash = Dashboard(h.loop, h.backend, host, port, console=ports).start(any_port_if_taken=any_port_if_taken)
    h.loop.on_tick = _chain(h.loop.on_tick, dash.on_tick)
    h.loop.on_wait = _chain(h.loop.on_wait, dash.on_tick)  # live while a lockstep tick waits
    return dash


def start_scene3d(h: SessionHandle, live: bool = False, host: str = "127.0.0.1", grpc_port=9876, web_port=9090):
    """Record the session in 3D (app/scene3d.py) to ``scene.rrd`` (a resumed session's to
    ``scene.1.rrd`` ...), served live when ``live``. None, with the reason printed, when the viewer
    cannot run: the session goes on without it."""
    from app.scene3d import RECORDING, SPOOL, Scene3D, Scene3DUnavailable

    path, k = h.store.path(RECORDING), 1
    while os.path.exists(path) or os.path.exists(path + SPOOL):  # a spool: a recording not made yet
        path, k = h.store.path(RECORDING.replace(".rrd", f".{k}.rrd")), k + 1
    try:
        scene = Scene3D(h.loop, h.backend, path, live=live, host=host, grpc_port=grpc_port, web_port=web_port).start()
    except (Scene3DUnavailable, OSError, RuntimeError) as e:
        print(f"3D view: off ({e})", file=sys.stderr, flush=True)
        return None
    h.scene3d = scene
    h.loop.on_tick = _chain(h.loop.on_tick, scene.on_tick)
    return scene


def run_session(
    backend_flag: str,
    scenario,
    out: str,
    cfg: SessionConfig,
    overwrite: bool = False,
    show_tree: bool = False,
    quiet: bool = False,
    max_sim_s: float = 7200.0,
    realtime: bool = False,
    dashboard: dict | None = None,
    params: str | None = None,
    bag: str | bool | None = None,
    resume: bool = False,
    scene3d: dict | None = None,
) -> dict:
    """``scene3d``: record the session in 3D (start_scene3d's arguments; None: no recording)."""
    t_wall = time.time()
    if show_tree:
        last = [None]  # the status string printed last

        def on_tick(loop):
            key = "".join(n.status.name[0] for n in loop.tree.root.iterate())  # print when a status changes
            if key != last[0]:
                # the active part only (the whole tree is ~75 nodes): what is running or has ended
                visited = {n.id: n.status for n in loop.tree.root.iterate() if n.status != Status.INVALID}
                txt = py_trees.display.unicode_tree(
                    loop.tree.root, show_status=True, show_only_visited=True, visited=visited
                )
                print(f"--- tick {loop.ticks}, sim {loop.backend.clock.now():.1f} s\n{txt}", flush=True)
                last[0] = key
    else:
        on_tick = ProgressLine() if not quiet else None
    h = build_session(
        backend_flag,
        scenario,
        out,
        cfg,
        overwrite,
        on_tick,
        realtime,
        params=params,
        bag=bag,
        resume=resume,
        on_wait=on_tick,  # the progress line or tree printer: observers only
    )
    timing = {"setup_s": round(time.time() - t_wall, 2)}
    scene = start_scene3d(h, **scene3d) if scene3d is not None else None
    dash = None
    if dashboard is not None:
        try:
            dash = start_dashboard(h, **dashboard)
        except Exception:
            finish_session(h, Status.INVALID, t_wall)
            raise
        print(
            f"dashboard: {dash.url()}  (open it to watch the tree and the cameras live)"
            + (f"  (port {dash.taken_port} was taken; this one was free)" if dash.taken_port else "")
            + (
                "  (the token is needed once: the page keeps it in a cookie; it is printed only here. Plain HTTP "
                f"off the loopback: safer to serve on 127.0.0.1 and tunnel, "
                f"ssh -L {dash.port}:127.0.0.1:{dash.port} ROBOT)"
                if dash.token
                else ""
            ),
            flush=True,
        )
    if scene is not None and scene.url:
        if dash is not None:
            dash.view3d = scene.url
        print(
            f"3D view: {scene.url}  (Rerun's viewer, live; the recording: {scene.path})"
            + (f"  (ports {', '.join(map(str, scene.taken))} were taken; free ones were used)" if scene.taken else ""),
            flush=True,
        )
    final = Status.INVALID
    t_tree = time.time()
    try:
        final = h.loop.run(max_sim_s=max_sim_s)
    except KeyboardInterrupt:
        h.loop.halt()
        final = Status.INVALID
    finally:
        if isinstance(on_tick, ProgressLine) and on_tick.tty:
            sys.stderr.write("\n")
        if dash is not None:
            dash.final = final.name
            dash.seq += 1
            time.sleep(0.5)  # the last state reaches the open pages
            dash.stop()
        timing["tree_s"] = round(time.time() - t_tree, 2)
    return finish_session(h, final, t_wall, timing)
