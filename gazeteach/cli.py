"""Command line: ``gazeteach teach``, ``gazeteach label``, ``gazeteach bench``.

The session machinery (trees/, sim/) is imported inside the commands, so ``import gazeteach``
stays free of py_trees leaves, pybullet and rclpy (DESIGN.md dependency direction).
"""
from __future__ import annotations

import argparse
import os
import sys


def _teach(args) -> int:
    from gazeteach.config import ConfigError, load_config
    from gazeteach.storage import StorageError
    try:
        cfg = load_config(args.config).set_from_strings(args.set)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from trees.backends import BackendUnavailable
    from trees.session import run_session, summary_table
    try:
        from sim.scenario import ScenarioError
    except ImportError:  # pragma: no cover
        ScenarioError = ValueError
    try:
        report = run_session(args.backend, args.scenario, args.out, cfg, overwrite=args.overwrite,
                             show_tree=args.tree, quiet=args.quiet, max_sim_s=args.max_sim_s, realtime=args.realtime)
    except (BackendUnavailable, ScenarioError, StorageError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(summary_table(report))
    print(f"report: {os.path.join(os.path.abspath(args.out), 'report.json')}")
    return 0 if report["final_status"] == "SUCCESS" else 1


def _label(args) -> int:
    from gazeteach.config import LabelConfig
    from gazeteach.dataset import label_object_dir, load_object, object_dirs, write_coco
    root = os.path.join(args.dir, "dataset")
    if not os.path.isdir(root):
        print(f"error: {args.dir} has no dataset/ directory; give a session directory written by 'gazeteach teach'",
              file=sys.stderr)
        return 2
    cfg = LabelConfig(method=args.method)
    taught = [t for t in (load_object(d) for d in object_dirs(root)) if t.get("status") == "complete"]
    try:
        for t in taught:
            r = label_object_dir(t["dir"], taught, cfg)
            print(f"{os.path.relpath(t['dir'], root)}: {r['labelled']}/{r['frames']} frames labelled")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    coco = write_coco(root)
    print(f"coco.json: {len(coco['images'])} images, {len(coco['annotations'])} boxes")
    return 0


def _bench(args) -> int:
    from gazeteach.config import ConfigError, load_config
    try:
        args.cfg = load_config(args.config).set_from_strings(args.set)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.what == "segmentation":
        from sim.bench_segmentation import main as bench_main
    elif args.what == "recording":
        from sim.bench_recording import main as bench_main
    else:  # argparse's choices keep us from here
        raise SystemExit(f"unknown benchmark {args.what!r}")
    return bench_main(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazeteach", description="Teach a robot unknown objects by gaze.")
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("teach", help="run a teaching session")
    t.add_argument("--backend", default="sim", help="sim (PyBullet, default) or ros (ROS 2 Jazzy)")
    t.add_argument("--scenario", default="default", help="sim scenario name (sim/scenarios/*.yaml) or a YAML path")
    t.add_argument("--out", required=True, help="session directory to write")
    t.add_argument("--overwrite", action="store_true", help="replace an existing session directory")
    t.add_argument("--config", help="YAML or TOML file overriding the defaults (sections: tree, gaze, segment, ...)")
    t.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override one setting")
    t.add_argument("--tree", action="store_true", help="print the tree with statuses whenever it changes")
    t.add_argument("--quiet", action="store_true", help="no progress line")
    t.add_argument("--realtime", action="store_true", help="tick at wall-clock rate instead of as fast as possible")
    t.add_argument("--max-sim-s", type=float, default=7200.0, help="stop after this much simulated time")
    t.set_defaults(fn=_teach)
    lab = sub.add_parser("label", help="(re)label a recorded session")
    lab.add_argument("dir", help="session directory")
    lab.add_argument("--method", default="projection", help="label method: projection")
    lab.set_defaults(fn=_label)
    b = sub.add_parser("bench", help="benchmarks that print figures and write JSON")
    b.add_argument("what", choices=["segmentation", "recording"], help="which benchmark")
    b.add_argument("--quick", action="store_true", help="a smaller set (under a minute)")
    b.add_argument("--json", help="write the figures to this JSON file")
    b.add_argument("--seed", type=int, default=0, help="scene seed")
    b.add_argument("--scenes", type=int, help="number of scenes / objects (segmentation: 60, --quick 12; "
                   "recording: 10, --quick 3)")
    b.add_argument("--keep", help="recording: keep the recorded sessions in this directory")
    b.add_argument("--config", help="YAML or TOML file overriding the defaults")
    b.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override one setting")
    b.set_defaults(fn=_bench)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.fn(args)
