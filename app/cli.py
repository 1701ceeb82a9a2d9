"""The ``gazeteach`` command line: teach, train, pretrain, detect, replay, label, heatmap; and
``bench``, which the benchmarks package adds through the ``gazeteach.commands`` entry point.
Each command imports what it needs inside it, so ``gazeteach --help`` starts in a moment."""

from __future__ import annotations

import argparse
import json
import os
import sys
from importlib.metadata import entry_points

REPORT_LINE = "report-json: "  # a report that could not be written is printed after this, on one line


def _teach(args) -> int:
    from gazeteach.config import ConfigError, load_config
    from gazeteach.storage import StorageError, read_json

    if args.resume:
        manifest_path = os.path.join(args.resume, "manifest.json")
        if not os.path.exists(manifest_path):
            print(
                f"error: {args.resume} is not a gazeteach session (no manifest.json); nothing to resume",
                file=sys.stderr,
            )
            return 2
        m = read_json(manifest_path)
        if m.get("state") == "finished":
            print(f"error: the session in {args.resume} finished; nothing to resume", file=sys.stderr)
            return 2
        args.out, args.overwrite = args.resume, False
        args.backend = m.get("backend", args.backend)
        args.scenario = m.get("scenario", args.scenario)
    elif not args.out:
        print("error: --out DIR is required (or --resume DIR)", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config).set_from_strings(args.set)
        if args.resume:
            cfg = load_config(None)
            cfg.update(read_json(os.path.join(args.resume, "manifest.json"))["config"], where="the session's manifest")
            cfg.set_from_strings(args.set)
        if args.label_method:
            cfg.update({"label": {"method": args.label_method}}, where="--label-method")
        if args.segment_method:
            cfg.update({"segment": {"method": args.segment_method}}, where="--segment-method")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from app.backends import BackendUnavailable
    from app.report import summary_table
    from app.session import run_session
    from gazeteach.bag import BagError
    from gazeteach.ros.params import ParamsError

    try:
        from sim.scenario import ScenarioError
    except ImportError:  # pragma: no cover
        ScenarioError = ValueError
    try:
        dash = None
        if args.dashboard or args.console:
            dash = {"host": args.host, "port": args.port, "console": args.console, "any_port_if_taken": True}
        report = run_session(
            args.backend,
            args.scenario,
            args.out,
            cfg,
            overwrite=args.overwrite,
            show_tree=args.tree,
            quiet=args.quiet,
            max_sim_s=args.max_sim_s,
            realtime=args.realtime,
            dashboard=dash,
            params=args.params,
            bag=args.bag if args.bag else None,
            resume=bool(args.resume),
            scene3d=None
            if not args.view3d
            else {"live": dash is not None, "host": LOOPBACK_3D, "grpc_port": args.port3d, "web_port": args.web_port3d},
        )
    except (BackendUnavailable, ScenarioError, StorageError, ConfigError, ParamsError, BagError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(summary_table(report))
    if report.get("report_error"):
        print(f"warning: {report['report_error']}", file=sys.stderr)
        # the whole report, since it could not be saved: one line a script (or a person) can keep
        print(REPORT_LINE + json.dumps(report, default=str))
    else:
        print(f"report: {os.path.join(os.path.abspath(args.out), 'report.json')}")
    return 0 if report["final_status"] == "SUCCESS" else 1


def _label(args) -> int:
    from gazeteach.config import ConfigError, load_config
    from gazeteach.dataset import label_dataset, object_dirs
    from gazeteach.storage import read_json

    root = os.path.join(args.dir, "dataset")
    if not os.path.isdir(root):
        print(
            f"error: {args.dir} has no dataset/ directory; give a session directory written by 'gazeteach teach'",
            file=sys.stderr,
        )
        return 2
    try:
        cfg = load_config(args.config).set_from_strings(args.set)
        cfg.update({"label": {"method": args.method}}, where="--method")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not any(read_json(os.path.join(d, "object.json")).get("status") == "complete" for d in object_dirs(root)):
        print(f"error: {root} holds no completely recorded object; nothing to label", file=sys.stderr)
        return 2
    out = label_dataset(root, cfg.label, fresh=True)  # made again: the label settings may have changed
    for name, o in out["objects"].items():
        reg, hull, boxes, r = o["registration"], o["hull"], o["boxes"], o["labels"]
        if reg is not None:
            print(f"{name}: wrist registration {reg.get('shift_m', 0.0) * 100:.1f} cm, {reg['why']}")
        if hull is not None:
            told = (
                "extent " + " x ".join(f"{x * 100:.1f}" for x in hull["extent_m"]) + " cm"
                if hull["ok"]
                else hull["why"]
            )
            print(f"{name}: multi-view shape from {hull.get('views_used', 0)} views: {told}")
        if boxes is not None:
            told = f"{boxes['replaced']} of {boxes['frames']} frames replaced" if boxes["ok"] else boxes["why"]
            print(f"{name}: one box fitted to the saliency boxes: {told}")
        fb = f", {r['fallback']} by projection (no gaze or no salient blob in view)" if r["fallback"] else ""
        print(f"{name}: {r['labelled']}/{r['frames']} frames labelled ({args.method}{fb})")
    print(f"coco.json: {out['images']} images, {out['annotations']} boxes")
    return 0


def _train(args) -> int:
    from gazeteach.backbone import BackboneWeightsError
    from gazeteach.config import ConfigError, load_config
    from gazeteach.dataset import split_by_object
    from gazeteach.detector import (
        DatasetError,
        DetectionSet,
        TrainingError,
        WeightsError,
        detector_weights,
        evaluation_table,
        train_detector,
    )
    from gazeteach.progress import Progress
    from sim.pretrain import pretrained_weights

    try:
        cfg = load_config(args.config).set_from_strings(args.set)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    coco_path = os.path.join(args.dir, "dataset", "coco.json")
    if not os.path.exists(coco_path):
        print(
            f"error: {coco_path} does not exist; label the session first ('gazeteach label {args.dir}')",
            file=sys.stderr,
        )
        return 2
    tc = cfg.train
    out = args.out or os.path.join(args.dir, "model", "train")
    try:
        coco = DetectionSet.read_coco(coco_path)
        tr, va = split_by_object(coco, tc.val_fraction)
        side = int(tc.image_size * 4 / 3)
        root = os.path.dirname(coco_path)
        train = DetectionSet.from_coco(coco, root, tr, max_side=side)
        val = DetectionSet.from_coco(coco, root, va, max_side=side)
        weights = detector_weights(tc, pretrained_weights, log=print)
        res = train_detector(
            train,
            val,
            coco["categories"],
            tc,
            out,
            resume=args.resume,
            log=print,
            progress=Progress(f"{tc.model} ({tc.transfer}) on {len(train)} images"),
            weights_path=weights,
        )
    except (DatasetError, WeightsError, TrainingError, BackboneWeightsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(evaluation_table(res["val"], f"best epoch {res['best_epoch']} on the validation frames, %"))
    print(f"model: {res['model_path']}")
    return 0


def _pretrain(args) -> int:
    from gazeteach.progress import Progress
    from sim.pretrain import EPOCHS, SCENES, pretrained_weights

    path = pretrained_weights(
        args.model,
        args.image_size,
        args.scenes or SCENES,
        args.epochs or EPOCHS,
        log=print,
        progress=Progress(f"pretraining {args.model}"),
    )
    print(f"weights: {path}  (use: --set train.transfer=tlf --set train.weights=pretrain, or train.weights={path})")
    return 0


def _detect(args) -> int:
    from app.redetect import run_redetect
    from gazeteach.config import ConfigError, load_config
    from gazeteach.prototypes import best_model, newest_bank

    if not os.path.exists(args.model):
        print(f"error: model {args.model} does not exist (a best.pt written by Train)", file=sys.stderr)
        return 2
    model, bank = args.model, None
    try:
        cfg = load_config(args.config).set_from_strings(args.set)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if os.path.isdir(model):
        model = best_model(model)
        if model is None:
            print(f"error: {args.model} has no model yet (nothing trained, no prototype bank)", file=sys.stderr)
            return 2
        bank = newest_bank(args.model) if cfg.learn.rescore and model.endswith(".pt") else None
        print(f"model: {model}" + (f", re-scored by {bank}" if bank else ""))
    try:
        r = run_redetect(args.backend, args.scenario, model, cfg, index=args.index, bank=bank, scene3d=args.record_3d)
    except Exception as e:  # the backend or scenario could not be made
        print(f"error: {e}", file=sys.stderr)
        return 2
    if r["named"]:
        n = r["named"]
        print(f"the robot says: that is a {n['class']} (score {n['score']:.2f}, box {[round(v) for v in n['box']]})")
    else:
        print(f"the robot could not name it: {(r['failure'] or {}).get('message')}")
    if r["true_class"]:
        print(f"the person looked at {r['looked_at']} (a {r['true_class']}): {'correct' if r['correct'] else 'wrong'}")
    return 0 if r["named"] else 1


# the 3D view's data (camera images of the person's room) has no token like the dashboard's: it is
# served on the loopback only, whatever --host says; from another machine, tunnel to it (docs/usage.md)
LOOPBACK_3D = "127.0.0.1"


def _replay_3d(args, dash):
    """The session's 3D recording in Rerun's viewer, linked from the replay's page; None without one."""
    from app.scene3d import SPOOL, Scene3DUnavailable, replay

    path = os.path.join(args.dir, "scene.rrd")
    if not os.path.exists(path) and not os.path.exists(path + SPOOL):  # a spool: made into it by replay()
        print(f"3D view: none ({path} is missing: the session ran with --no-3d, or before 3D recordings)", flush=True)
        return None
    try:
        served = replay(path, host=LOOPBACK_3D, grpc_port=args.port3d, web_port=args.web_port3d)
    except (Scene3DUnavailable, OSError, RuntimeError) as e:
        print(f"3D view: off ({e})", file=sys.stderr, flush=True)
        return None
    dash.view3d = served["url"]
    print(f"3D view: {served['url']}  (the session's recording {path}, in Rerun's viewer)", flush=True)
    return served


def _replay(args) -> int:
    import time as _time

    from app.dashboard import Dashboard, load_history

    try:
        hist = load_history(args.dir)
        dash = Dashboard(host=args.host, port=args.port, history=hist).start()
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"replay of {len(hist['ticks'])} ticks: {dash.url()}  (Ctrl-C to stop)", flush=True)
    served = _replay_3d(args, dash) if args.view3d else None  # kept: its recording stream holds the server
    try:
        while True:
            _time.sleep(3600)
    except KeyboardInterrupt:
        dash.stop()
        if served is not None:
            served["recording"].disconnect()
    return 0


def _heatmap(args) -> int:
    import cv2

    from gazeteach.saliency.gbvs import GBVSConfig
    from gazeteach.saliency.heatmap import HeatmapInputError, read_gaze_csv, render

    img = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if img is None:
        print(f"error: cannot read image {args.image} (PNG or JPEG expected)", file=sys.stderr)
        return 2
    try:
        gaze = read_gaze_csv(args.gaze)
    except HeatmapInputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.map_width < 8 or not 0 < args.sigma_frac <= 1 or args.k < 0:
        print("error: --map-width must be at least 8, --sigma-frac in (0, 1] and --k at least 0", file=sys.stderr)
        return 2
    panel, info = render(
        img[:, :, ::-1].copy(),
        gaze,
        args.method,
        GBVSConfig(map_width=args.map_width, sigma_frac=args.sigma_frac, k=args.k),
    )
    if info["fallback"]:
        print(f"warning: {info['fallback']}", file=sys.stderr)
    if not cv2.imwrite(args.out, panel[:, :, ::-1]):
        print(f"error: cannot write {args.out}", file=sys.stderr)
        return 2
    box = info["box"]
    print(
        f"{args.out}: {info['gaze_in_image']}/{info['gaze_points']} gaze points in the image; box "
        + ("none" if box is None else "(" + ", ".join(f"{v:.0f}" for v in box) + ")")
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    from gazeteach.config import TrainConfig

    p = argparse.ArgumentParser(prog="gazeteach", description="Teach a robot unknown objects by gaze.")
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("teach", help="run a teaching session")
    t.add_argument(
        "--backend",
        default="sim",
        choices=["sim", "ros", "loopback"],
        help="sim (PyBullet, default), ros (ROS 2 Jazzy), or loopback (the ROS backend's ports over the "
        "simulation, through CDR, without ROS)",
    )
    t.add_argument(
        "--params",
        help="ROS parameters YAML (topics, frames, QoS) for --backend ros / loopback "
        "(default: gazeteach/ros/params/gazeteach.yaml's values)",
    )
    t.add_argument(
        "--bag",
        nargs="?",
        const=True,
        default=None,
        metavar="PATH",
        help="write the session as a rosbag2 (MCAP): gaze, fixations, boxes, images, trajectory, tree "
        "status (default PATH: OUT/bag)",
    )
    t.add_argument("--scenario", default="default", help="sim scenario name (sim/scenarios/*.yaml) or a YAML path")
    t.add_argument("--out", help="session directory to write")
    t.add_argument(
        "--resume",
        metavar="DIR",
        help="continue a stopped or killed session after its last finished "
        "object (backend, scenario and settings from its manifest; every complete frame is kept)",
    )
    t.add_argument("--overwrite", action="store_true", help="replace an existing session directory")
    t.add_argument("--config", help="YAML or TOML file overriding the defaults (sections: tree, gaze, segment, ...)")
    t.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override one setting")
    t.add_argument("--tree", action="store_true", help="print the tree with statuses whenever it changes")
    t.add_argument("--quiet", action="store_true", help="no progress line")
    t.add_argument("--realtime", action="store_true", help="tick at wall-clock rate instead of as fast as possible")
    t.add_argument(
        "--label-method",
        choices=["projection", "ga-gbvs", "dga-gbvs"],
        help="how Label boxes each frame (default label.method: projection)",
    )
    t.add_argument(
        "--segment-method",
        choices=["cloud", "proposals", "gaze", "auto"],
        help="how Segment finds the object: cloud (3D segmentation of the depth, default), proposals "
        "(IROS'20, RGB only: gaze mapped by table markers, selective search distilled by it, the best box "
        "not rejected yet shown), gaze (IROS'23: the box of 10 s of the headset's gaze hits; with "
        "--set tree.dialogue=iros23) or auto (per object: cloud where the depth returns on the gaze hits, "
        "else gaze)",
    )
    t.add_argument("--max-sim-s", type=float, default=7200.0, help="stop after this much simulated time")
    t.add_argument(
        "--dashboard",
        action="store_true",
        help="serve the live tree / camera / console page (make demo does; a taken --port is replaced by a free one)",
    )
    t.add_argument("--no-dashboard", dest="dashboard", action="store_false", help="no page (the last of the two wins)")
    t.add_argument(
        "--console",
        action="store_true",
        help="teach from the page instead of the (simulated) headset: "
        "clicks on the body image are fixations, buttons confirm, a field names (implies --dashboard, "
        "--realtime)",
    )
    t.add_argument("--host", default="127.0.0.1", help="dashboard address (off the loopback a token is required)")
    t.add_argument("--port", type=int, default=8765, help="dashboard port (0: any free port)")
    t.add_argument(
        "--no-3d",
        dest="view3d",
        action="store_false",
        help="no 3D recording (scene.rrd) and no live 3D view (by default: both, live with the dashboard)",
    )
    t.add_argument("--3d-port", dest="port3d", type=int, default=9876, help="the 3D view's data port (Rerun gRPC)")
    t.add_argument(
        "--3d-web-port", dest="web_port3d", type=int, default=9090, help="the 3D view's page (Rerun's web viewer)"
    )
    t.set_defaults(fn=_teach)
    tr = sub.add_parser("train", help="train the detector on a labelled session (progress bar, resume)")
    tr.add_argument("dir", help="session directory")
    tr.add_argument("--out", help="model directory (default DIR/model/train)")
    tr.add_argument("--resume", action="store_true", help="continue from the last epoch in the model directory")
    tr.add_argument("--config")
    tr.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    tr.set_defaults(fn=_train)
    pt = sub.add_parser(
        "pretrain",
        help="detector pretraining on sim scenes of irrelevant objects (cached; what "
        "train.transfer tlf / tlu start from)",
    )
    pt.add_argument("--model", default="fasterrcnn_lite0")
    pt.add_argument("--image-size", type=int, default=TrainConfig().image_size)
    pt.add_argument(
        "--scenes", type=int, default=None, help="sim scenes of irrelevant objects (default: sim.pretrain.SCENES)"
    )
    pt.add_argument("--epochs", type=int, default=None, help="default: sim.pretrain.EPOCHS")
    pt.set_defaults(fn=_pretrain)
    de = sub.add_parser("detect", help="redetection: the person looks at an object, the robot names it")
    de.add_argument(
        "--model",
        required=True,
        help="a trained detector (best.pt), a prototype bank (model/prototypes/*.npz), or a session directory "
        "(its best model now: the newest trained detector, else the newest prototype bank)",
    )
    de.add_argument("--backend", default="sim")
    de.add_argument("--scenario", default="default", help="sim scenario; the person looks at its teach item --index")
    de.add_argument("--index", type=int, default=0)
    de.add_argument("--record-3d", metavar="FILE.rrd", help="write the run's 3D recording (Rerun) there")
    de.add_argument("--config")
    de.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    de.set_defaults(fn=_detect)
    r = sub.add_parser("replay", help="serve the dashboard page over a finished session's status log")
    r.add_argument("dir", help="session directory")
    r.add_argument("--host", default="127.0.0.1")
    r.add_argument("--port", type=int, default=8765)
    r.add_argument("--no-3d", dest="view3d", action="store_false", help="do not serve the session's 3D recording")
    r.add_argument("--3d-port", dest="port3d", type=int, default=9876, help="the 3D view's data port (Rerun gRPC)")
    r.add_argument("--3d-web-port", dest="web_port3d", type=int, default=9090, help="the 3D view's page")
    r.set_defaults(fn=_replay)
    lab = sub.add_parser("label", help="(re)label a recorded session")
    lab.add_argument("dir", help="session directory")
    lab.add_argument(
        "--method",
        default="projection",
        choices=["projection", "ga-gbvs", "dga-gbvs"],
        help="projection of the segmented cloud, or gaze-assisted saliency (GA-/DGA-GBVS)",
    )
    lab.add_argument("--config", help="YAML or TOML file overriding the defaults (section label)")
    lab.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override one setting")
    lab.set_defaults(fn=_label)
    hm = sub.add_parser("heatmap", help="saliency-aware gaze heatmap of an image (ETRA'20) next to a plain one")
    hm.add_argument("image", help="image file (PNG, JPEG)")
    hm.add_argument("gaze", help="CSV of gaze points in image pixels: x,y per line (a header line is allowed)")
    hm.add_argument("-o", "--out", required=True, help="PNG to write")
    hm.add_argument("--method", default="ga-gbvs", choices=["gbvs", "ga-gbvs", "dga-gbvs"])
    hm.add_argument("--map-width", type=int, default=64, help="internal map width, px")
    hm.add_argument("--sigma-frac", type=float, default=0.2, help="sigma as a fraction of the mean map size")
    hm.add_argument("--k", type=int, default=3, help="Markov steps from the gaze (IROS'23 used 1)")
    hm.set_defaults(fn=_heatmap)
    for ep in entry_points(group="gazeteach.commands"):  # bench (the benchmarks sit above this layer)
        ep.load()(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.fn(args)
