"""Run a whole teaching session: backend, session directory, blackboard, tree, tick loop,
then the report (per object: phases, frames, label IoU against ground truth; the detector's
mAP on unseen instances of the taught classes, in simulation)."""
from __future__ import annotations

import os
import sys
import time

import numpy as np
import py_trees
from py_trees.common import Status

from gazeteach.config import SessionConfig
from gazeteach.geometry import box_iou
from gazeteach.storage import Session, StorageError, atomic_write_json, complete_frames, read_json

from .backends import backend_from_blackboard
from .runner import TickLoop
from .teach import create_teach_tree


def setup_blackboard(backend_flag: str, cfg: SessionConfig):
    """The flag, the settings, and /config/pretraining: what makes train.weights=pretrain (the
    detector pretraining on sim scenes of irrelevant objects, cached; the library's Train only
    receives it)."""
    from sim.pretrain import pretrained_weights
    bb = py_trees.blackboard.Client(name="session")
    for k in ("/config/backend", "/config/session", "/session/store", "/config/pretraining", "/session/results"):
        bb.register_key(k, access=py_trees.common.Access.WRITE)
    bb.set("/config/backend", backend_flag)
    bb.set("/config/session", cfg)
    bb.set("/config/pretraining", pretrained_weights)
    bb.set("/session/results", [])         # the tree's Finish Object appends to it (its one writer)
    return bb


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
        tip = loop.tree.tip()
        leaf = tip.name if tip else None
        if now - self._last < self.every and (self.tty or leaf == self._leaf):
            return
        self._last, self._leaf = now, leaf
        line = f"[sim {loop.backend.clock.now():7.1f} s] {tip.name if tip else '-'}: {tip.feedback_message if tip else ''}"
        line = line[:110]
        self.stream.write(("\r" + line.ljust(110)) if self.tty else line + "\n")
        self.stream.flush()


class SessionHandle:
    """Everything a running session consists of; tests drive ``loop`` tick by tick."""

    def __init__(self, backend_flag, scenario, backend, cfg, store, tree, loop, bag=None):
        self.backend_flag, self.scenario, self.backend, self.cfg = backend_flag, scenario, backend, cfg
        self.store, self.tree, self.loop, self.bag = store, tree, loop, bag
        self.bb = py_trees.blackboard.Client(name="session-handle")
        for k in ("/session/results", "/detector/result", "/teach/failure", "/teach/record"):
            self.bb.register_key(k, access=py_trees.common.Access.READ)

    def get(self, key, default=None):
        return self.bb.get(key) if self.bb.exists(key) else default

    def leaf(self, name):
        return next(n for n in self.tree.root.iterate() if n.name == name)

    def results(self) -> list:
        """The finished dialogues and the running one (its record so far)."""
        done = list(self.get("/session/results", []))
        rec = self.get("/teach/record")
        return done + ([rec] if rec is not None and (not done or done[-1] is not rec) else [])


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
    recording was cut (the process killed mid-Record) keep every complete frame on disk, are
    marked ``interrupted`` and are taught again; they are never trained on."""
    from gazeteach.dataset import object_dirs
    path = os.path.join(root, "progress.json")
    prog = read_json(path) if os.path.exists(path) else {"results": []}
    done, train_pending = [], None
    for r in prog["results"]:
        if "outcome" not in r:                     # the dialogue that was running when the session stopped:
            d = r.get("object_dir")                # recorded and labelled, only its training was cut?
            if (r["phases"].get("Label") == "SUCCESS" and d and os.path.exists(os.path.join(d, "object.json"))
                    and read_json(os.path.join(d, "object.json")).get("status") == "complete"):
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
        if meta.get("status") in ("recording", "halted", "paused"):
            meta.update(status="interrupted", frames=len(complete_frames(d)))
            atomic_write_json(meta_path, meta)
            interrupted.append(d)
    return {"results": done, "interrupted": interrupted, "train_pending": train_pending}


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
            r.update(outcome="SUCCESS", train_failure={"phase": "Train", "reason": "train_error",
                                                       "message": f"training failed: {job.error_text}",
                                                       "retryable": False})
            r["phases"]["Train"] = "FAILURE"
        else:
            r["phases"]["Train"], r["outcome"] = "SUCCESS", "SUCCESS"
            for k in ("/detector/result", "/detector/model_path"):
                bb.register_key(k, access=py_trees.common.Access.WRITE)
            bb.set("/detector/result", job.result)
            bb.set("/detector/model_path", job.result["model_path"])
    else:
        r["phases"]["Train"], r["outcome"] = "NOT_RUN", "SUCCESS"
    state["results"].append(r)


MB_PER_OBJECT = 200      # disk one taught object takes: make demo wrote 645 MB for 4 (frames 8 MB, the detector's
                         # checkpoints 153 MB per object; measured), rounded up


def check_free_space(out: str, objects: int, free_bytes=None):
    """Refuse to start, before the first frame, a session whose disk cannot hold it."""
    import shutil
    where = os.path.abspath(out)
    while not os.path.exists(where):
        where = os.path.dirname(where)
    free = shutil.disk_usage(where).free if free_bytes is None else free_bytes
    need = objects * MB_PER_OBJECT * 1e6
    if free < need:
        raise StorageError(f"{out}: the disk has {free / 1e6:.0f} MB free and teaching {objects} object(s) writes about "
                           f"{need / 1e6:.0f} MB (frames and the detector's checkpoints, ~{MB_PER_OBJECT} MB each); free "
                           "some space or give --out on another disk")


def build_session(backend_flag: str, scenario, out: str, cfg: SessionConfig, overwrite: bool = False,
                  on_tick=None, realtime: bool = False, params: str | None = None,
                  bag: str | bool | None = None, resume: bool = False) -> SessionHandle:
    """``params``: the ROS parameters file (ros, loopback); ``bag``: write a session bag (True: the
    session directory's ``bag/``, or a path); ``resume``: continue the session in ``out`` after its
    last finished object (``resume_state``)."""
    py_trees.blackboard.Blackboard.clear()
    bb = setup_blackboard(backend_flag, cfg)
    backend = backend_from_blackboard(scenario, params)  # the flag on the blackboard picks the world
    if getattr(backend, "scenario", None) is not None:
        cfg.update(backend.scenario.session, where=f"scenario {backend.scenario.name}: session")
    try:
        check_free_space(out, len(getattr(getattr(backend, "scenario", None), "teach", None) or [None]))
        store = Session(out, overwrite=overwrite, resume=resume)
    except Exception:
        backend.close()
        raise
    name = scenario if isinstance(scenario, str) else getattr(scenario, "name", str(scenario))
    manifest = {"backend": backend_flag, "scenario": name, "config": cfg.to_dict(), "state": "running",
                "started": time.time()}
    if resume:
        state = resume_state(store.root)
        finish_interrupted_training(store, cfg, state, bb)
        if state["results"]:
            # is there more to teach after the last finished object? Ask the person (the simulated one
            # first takes up where it was: its teaching list is ground truth, not the tree's)
            person = getattr(backend, "person", None)
            if person is not None:
                person.begin_object(len(state["results"]) - 1)
            more = person.more_objects() if person is not None else backend.teacher.more_objects()
            state["finished"] = not more
        bb.register_key("/session/resume", access=py_trees.common.Access.WRITE)
        bb.set("/session/resume", state)
        bb.set("/session/results", list(state["results"]))
        old = read_json(store.path("manifest.json"))
        manifest = {**old, "state": "running", "resumed": old.get("resumed", []) + [
            {"at": time.time(), "objects_done": len(state["results"]), "interrupted": state["interrupted"]}]}
    atomic_write_json(store.path("manifest.json"), manifest)
    bb.set("/session/store", store)
    session_bag = bag_hook = None
    if bag:
        from gazeteach.bag import attach_bag
        try:
            path = store.path("bag") if bag is True else str(bag)
            k = 1
            while resume and bag is True and os.path.exists(path):
                path, k = store.path(f"bag.{k}"), k + 1          # a resumed session's own bag next to the first
            session_bag, bag_hook = attach_bag(backend, path)
        except Exception:
            backend.close()
            raise
    tree = py_trees.trees.BehaviourTree(create_teach_tree(cfg))
    tree.setup(timeout=15)
    realtime = realtime or getattr(backend, "realtime", False)     # a real robot does not wait for the tree
    loop = TickLoop(tree, backend, cfg.tree.tick_hz, store.path("status.jsonl"),
                    on_tick=_chain(getattr(backend, "on_tick", None), bag_hook, on_tick), realtime=realtime)
    return SessionHandle(backend_flag, name, backend, cfg, store, tree, loop, session_bag)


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
        for i in np.unique(np.linspace(0, len(frames) - 1, min(views_per_object, len(frames))).round().astype(int)) \
                if frames else []:
            k = frames[i]
            roi = os.path.join(d, "roi", f"{k:04d}.json")
            lab = next((l["box"] for l in read_json(roi)["labels"] if l["own"]), None) if os.path.exists(roi) else None
            views.append((load_rgb(os.path.join(d, "rgb", f"{k:04d}.png")), lab))
        objects.append({"class": meta["class"], "body": load_rgb(body) if os.path.exists(body) else None,
                        "box": meta.get("box2d"), "views": views})
    names = {c["id"]: c["name"] for c in ((report.get("detector") or {}).get("categories") or [])}
    if not names:
        coco = store.path("dataset", "coco.json")
        names = {c["id"]: c["name"] for c in read_json(coco)["categories"]} if os.path.exists(coco) else {}
    return write_sheet(store.path("summary.png"), contact_sheet(objects, unseen, names))


def phase_timing(results, tree_s: float | None) -> dict:
    """Wall-clock seconds per phase over all objects (from each record's ``wall_s``) and, with the
    tree's own wall time, each phase's share of it."""
    phases: dict = {}
    for r in results:
        for k, v in (r.get("wall_s") or {}).items():
            phases[k] = round(phases.get(k, 0.0) + v, 2)
    out = {"phases_s": phases}
    if tree_s:
        out["tree_s"] = round(tree_s, 2)
        out["share_of_tree"] = {k: round(v / tree_s, 3) for k, v in phases.items()}
    return out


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
        report = build_report(h.backend, results, h.get("/detector/result"), h.cfg, h.store)
        sheet = (report.get("detector") or {}).pop("_sheet", [])
        try:
            report["summary_png"] = os.path.relpath(write_summary(h.store, results, sheet, report), h.store.root)
        except Exception as e:          # the picture is a view of the data; its failure loses nothing
            report["summary_error"] = f"{type(e).__name__}: {e}"
        timing = {**(timing or {}), **phase_timing(results, (timing or {}).get("tree_s"))}
        timing["report_s"] = round(time.time() - t_report, 2)      # the held-out evaluation, mostly
        report.update(final_status=final.name, ticks=h.loop.ticks, sim_s=round(h.backend.clock.now(), 2),
                      wall_s=round(time.time() - t_wall, 1), scenario=h.scenario, backend=h.backend_flag,
                      timing=timing)
        if h.bag is not None:
            report["bag"] = h.bag.close()
        problems = getattr(h.backend, "problems", None)
        if problems is not None:                      # ROS inputs dropped, by reason (ros, loopback)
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
        h.backend.close()


CONSOLE_WAIT_S = 600.0   # s a person at the console page has to click, confirm or type (the headset defaults are 20-60 s)


def start_dashboard(h: SessionHandle, host: str = "127.0.0.1", port: int = 8765, console: bool = False,
                    any_port_if_taken: bool = False):
    """Serve the live page for a built session; with ``console`` the page is the person (its
    clicks the gaze, its buttons the answers) and the session runs at wall-clock rate."""
    from trees.dashboard import Dashboard, TeacherTee, attach_console
    ports = None
    if console:
        ports = attach_console(h.backend)
        h.loop.realtime = True
        h.cfg.tree.confirm_timeout_s = max(h.cfg.tree.confirm_timeout_s, CONSOLE_WAIT_S)
        h.cfg.tree.class_name_timeout_s = max(h.cfg.tree.class_name_timeout_s, CONSOLE_WAIT_S)
        h.cfg.gaze.timeout_s = max(h.cfg.gaze.timeout_s, CONSOLE_WAIT_S)
    else:
        h.backend.teacher = TeacherTee(h.backend.teacher)
    dash = Dashboard(h.loop, h.backend, host, port, console=ports).start(any_port_if_taken=any_port_if_taken)
    prev = h.loop.on_tick

    def on_tick(loop):
        if prev is not None:
            prev(loop)
        dash.on_tick(loop)
    h.loop.on_tick = on_tick
    return dash


def run_session(backend_flag: str, scenario, out: str, cfg: SessionConfig, overwrite: bool = False,
                show_tree: bool = False, quiet: bool = False, max_sim_s: float = 7200.0, realtime: bool = False,
                dashboard: dict | None = None, params: str | None = None, bag: str | bool | None = None,
                resume: bool = False) -> dict:
    t_wall = time.time()
    if show_tree:
        def on_tick(loop, _last=[None]):
            key = "".join(n.status.name[0] for n in loop.tree.root.iterate())   # print when a status changes
            if key != _last[0]:
                # the active part only (the whole tree is ~75 nodes): what is running or has ended
                visited = {n.id: n.status for n in loop.tree.root.iterate() if n.status != Status.INVALID}
                txt = py_trees.display.unicode_tree(loop.tree.root, show_status=True, show_only_visited=True,
                                                    visited=visited)
                print(f"--- tick {loop.ticks}, sim {loop.backend.clock.now():.1f} s\n{txt}", flush=True)
                _last[0] = key
    else:
        on_tick = ProgressLine() if not quiet else None
    h = build_session(backend_flag, scenario, out, cfg, overwrite, on_tick, realtime, params=params, bag=bag,
                      resume=resume)
    timing = {"setup_s": round(time.time() - t_wall, 2)}
    dash = None
    if dashboard is not None:
        try:
            dash = start_dashboard(h, **dashboard)
        except Exception:
            finish_session(h, Status.INVALID, t_wall)
            raise
        print(f"dashboard: {dash.url()}  (open it to watch the tree and the cameras live)"
              + (f"  (port {dash.taken_port} was taken; this one was free)" if dash.taken_port else "")
              + ("  (the token is needed on every request; it is printed only here)" if dash.token else ""), flush=True)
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
            time.sleep(0.5)              # the last state reaches the open pages
            dash.stop()
        timing["tree_s"] = round(time.time() - t_tree, 2)
    return finish_session(h, final, t_wall, timing)


def build_report(backend, results, det, cfg, store) -> dict:
    objects = []
    for r in results:
        o = {"class": None, "phases": r["phases"], "frames": r.get("frames", 0), "label_iou_mean": None,
             "attempts": r.get("attempts", {}), "outcome": r.get("outcome"),
             "reachable_fraction": r.get("reachable_fraction"),
             "failure": r.get("failure"), "train_failure": r.get("train_failure"), "wall_s": r.get("wall_s", {})}
        d = r.get("object_dir")
        if d and os.path.exists(os.path.join(d, "object.json")):
            o["class"] = read_json(os.path.join(d, "object.json"))["class"]
            o["object_dir"] = os.path.relpath(d, store.root)
            gt_name = backend.intended_object(r["index"]) if hasattr(backend, "intended_object") else None
            if gt_name:
                ious = label_iou_for(d, gt_name)
                if ious:
                    o["label_iou_mean"] = round(float(np.mean(ious)), 4)
                    o["label_iou_median"] = round(float(np.median(ious)), 4)
                    o["label_frames_compared"] = len(ious)
        objects.append(o)
    detector = None
    if det is not None:
        detector = {"model": cfg.train.model, "model_path": os.path.relpath(det["model_path"], store.root),
                    "best_epoch": det["best_epoch"], "train_images": det["train_images"], "val_images": det["val_images"],
                    "val_AP50": det["val"].get("AP50"), "val_AP": det["val"].get("AP"), "device": det["device"]}
        if hasattr(backend, "world"):
            detector.update(heldout_evaluation(backend, results, det, store))
    return {"objects": objects, "detector": detector}


def heldout_evaluation(backend, results, det, store) -> dict:
    """The trained detector on **unseen instances** of the taught classes (other instances of
    their SimOMD families, none of which was on the table: the seed's test set), and apart, on
    other views of the taught objects themselves."""
    from gazeteach.detector import DetectionSet, coco_evaluate, load_model, predict
    from sim.heldout import heldout_views, instance_views, unseen_instances
    cats = det["categories"]
    cid = {c["name"]: c["id"] for c in cats}
    taught = []
    for r in results:
        d = r.get("object_dir")
        if r.get("outcome") == "SUCCESS" and d:
            taught.append((backend.intended_object(r["index"]), read_json(os.path.join(d, "object.json"))["class"]))
    taught = [t for t in taught if t[1] in cid]
    n = int(backend.scenario.heldout.get("views_per_object", 12))
    model, meta = load_model(det["model_path"])
    objs = backend.world.objects
    scene = [(o.class_name, o.model.instance) for o in objs.values() if o.model is not None and not o.distractor]
    family_cat = {objs[name].class_name: cid[cls] for name, cls in taught}     # the family seen -> the name given
    unseen = unseen_instances(scene, sorted(family_cat), int(backend.scenario.heldout.get("unseen_per_class", 2)))
    imgs, boxes, labels = instance_views(unseen, family_cat, n, seed=backend.scenario.seed)
    ds = DetectionSet(imgs, boxes, labels)
    preds = predict(model, imgs)
    m = coco_evaluate(ds, preds, cats)
    out = {"mAP50": m["AP50"], "mAP": m["AP"], "mAP75": m["AP75"], "mAR1": m["AR1"], "mAR10": m["AR10"],
           "mAR100": m["AR100"], "per_class": m["per_class"], "heldout_images": len(imgs),
           "heldout_boxes": int(sum(len(b) for b in boxes)),
           "unseen_instances": [{"class": c, "instance": i} for c, i in unseen]}
    # for the summary picture: a dozen of those views, spread over the instances
    per = len(imgs) // max(len(unseen), 1)
    pick = np.unique(np.linspace(0, len(imgs) - 1, min(12, len(imgs))).round().astype(int)) if imgs else []
    out["_sheet"] = [{"image": imgs[i], "true_boxes": boxes[i], "true_labels": labels[i], "boxes": preds[i]["boxes"],
                      "labels": preds[i]["labels"], "scores": preds[i]["scores"],
                      "what": "unseen {} #{}".format(*unseen[min(i // max(per, 1), len(unseen) - 1)])} for i in pick]
    imgs, boxes, labels = heldout_views(backend.world, taught, cid, n, seed=backend.scenario.seed)
    t = coco_evaluate(DetectionSet(imgs, boxes, labels), predict(model, imgs), cats)
    out["taught_objects_other_views"] = {"mAP50": t["AP50"], "mAP": t["AP"], "images": len(imgs)}
    return out


def summary_table(report: dict) -> str:
    rows = [f"{'#':>2} {'class':<12} {'outcome':<8} {'frames':>6} {'label IoU':>9}  failed phase / reason"]
    for k, o in enumerate(report["objects"]):
        fail = o.get("failure") or {}
        rows.append(f"{k + 1:>2} {str(o['class'] or '-'):<12} {str(o['outcome'] or '-'):<8} {o['frames']:>6} "
                    f"{(o['label_iou_mean'] if o['label_iou_mean'] is not None else float('nan')):>9.3f}  "
                    f"{(fail.get('phase', '') + ': ' + fail.get('reason', '')) if fail else ''}")
    d = report.get("detector")
    if d:
        rows.append(f"detector {d['model']}: unseen-instance mAP50 {d.get('mAP50', float('nan')):.3f}, "
                    f"mAP {d.get('mAP', float('nan')):.3f} on {d.get('heldout_images', 0)} views of "
                    f"{len(d.get('unseen_instances', []))} instances never taught; val AP50 {d['val_AP50']:.3f} "
                    f"(best epoch {d['best_epoch']})")
        tv = d.get("taught_objects_other_views")
        if tv:
            rows.append(f"         other views of the taught objects themselves: mAP50 {tv['mAP50']:.3f}, "
                        f"mAP {tv['mAP']:.3f} on {tv['images']} views")
    t = report.get("timing") or {}
    if t.get("share_of_tree"):
        top = sorted(t["phases_s"].items(), key=lambda kv: -kv[1])
        rows.append("wall time by phase: " + ", ".join(f"{k} {v:.0f} s" for k, v in top if v >= 0.5)
                    + f"; setup {t.get('setup_s', 0):.0f} s, report {t.get('report_s', 0):.0f} s")
    rows.append(f"wall {report['wall_s']:.0f} s, simulated {report['sim_s']:.0f} s, {report['ticks']} ticks, final {report['final_status']}")
    return "\n".join(rows)
