"""The benchmarks: one module each, above everything they measure (ARCHITECTURE.md). Each has
``main(args) -> int``, prints its figures and, with ``--json FILE``, writes them. The command line
finds them in ``BENCHMARKS`` through the ``gazeteach.commands`` entry point (pyproject.toml), so the
application layer never imports this package. What each measures: bench/README.md."""

from __future__ import annotations

import importlib
import sys

# name -> (module, one line for --help)
BENCHMARKS = {
    "segmentation": ("bench.segmentation", "gaze -> 3D segmentation on random sim scenes, against the truth"),
    "localisation": ("bench.localisation", "the seed's earlier gaze-only and proposal systems against segmentation"),
    "recording": ("bench.recording", "whole sessions without Train: arc coverage, jerk limits, label IoU"),
    "saliency": ("bench.saliency", "GBVS speed and the label methods' IoU under calibration error"),
    "learning": ("bench.learning", "SimOMD: the detector on unseen instances, by transfer variant"),
    "dashboard": ("bench.dashboard", "what the live page costs the tick loop"),
    "ros": ("bench.ros", "what the ROS path costs, and whether the tree does the same over it"),
    "faults": ("bench.faults", "seeded sessions with random fault mixes and kills: what survived"),
    "teaching": (
        "bench.teaching",
        "real-time sessions, training in sequence or beside the dialogue: the person's wait",
    ),
}


def add_command(sub) -> None:
    """Add ``bench NAME`` to the ``gazeteach`` command line (its subparsers ``sub``)."""
    b = sub.add_parser("bench", help="benchmarks that print figures and write JSON (bench/README.md)")
    b.add_argument(
        "what", choices=list(BENCHMARKS), metavar="NAME", help="; ".join(f"{k}: {v[1]}" for k, v in BENCHMARKS.items())
    )
    b.add_argument("--quick", action="store_true", help="a smaller set (under a minute)")
    b.add_argument("--json", help="write the figures to this JSON file")
    b.add_argument("--seed", type=int, default=0, help="scene seed (tune on 0; report 1 and 2 untouched)")
    b.add_argument(
        "--seeds", help="several seeds, comma-separated (e.g. 0,1,2): each run's figures, then all side by side"
    )
    b.add_argument(
        "--person",
        choices=["ideal", "imperfect"],
        default="ideal",
        help="segmentation, localisation, recording, saliency, learning, faults: the simulated person "
        "(sim/person/config.py): ideal (head still, the benchmarks' error ranges) or imperfect (head motion, "
        "30 Hz with latency, per-person draws, centre / outline fixations)",
    )
    b.add_argument(
        "--robot",
        choices=["ideal", "imperfect"],
        default="ideal",
        help="recording, learning, faults: the robot knows its cameras exactly (ideal) or with the body camera's "
        "extrinsic and the wrist camera's hand-eye errors drawn per session (imperfect; sim/world.py)",
    )
    b.add_argument(
        "--depth",
        choices=["exact", "d435"],
        default=None,
        help="segmentation, recording, learning: the depth images as rendered (exact: the default) or as a "
        "RealSense D435 measures them (noise, no return on dark and glossy surfaces and at occlusion edges, flying "
        "pixels; sim/depth.py); learning --pipelines defaults to d435",
    )
    b.add_argument(
        "--classes",
        choices=["simomd", "omd"],
        default=None,
        help="learning: the class set, simomd (the default: ten chunky shapes) or omd (OMD's ten classes with "
        "flat, dark and glossy instances; sim/omd.py; the default with --pipelines)",
    )
    b.add_argument(
        "--pipelines",
        help="learning: compare teaching pipelines on the same objects, comma-separated from "
        "hri23,iros23,iros23-dga,multiview,multiview-auto (bench/pipelines.py)",
    )
    b.add_argument("--scenes", type=int, help="number of scenes, objects, classes or sessions (bench/README.md)")
    b.add_argument(
        "--gt",
        metavar="PIPELINES",
        help="learning --pipelines: these pipelines' detectors also trained on the rendered boxes of their own "
        "frames (comma-separated)",
    )
    b.add_argument("--keep", help="recording, saliency, learning: keep the recorded sessions in this directory")
    b.add_argument(
        "--variants",
        help="learning: training variants to compare besides train.transfer, comma-separated "
        "from tlf,tlu,s,tlf-nocache (default: all in the full run, none with --quick); teaching: the runs per seed, "
        "from sequential,background,restart (default: sequential,background)",
    )
    b.add_argument(
        "--resumes",
        type=int,
        help="faults: trained quick sessions killed and resumed, for the mAP a kill costs (default 3, --quick 1)",
    )
    b.add_argument(
        "--load",
        action="store_true",
        help="dashboard: the load mode, a console session watched by 0, 1 and 20 event-stream clients and a "
        "stalled one (5 minutes; --quick: 50 s): tick overhead, click to leaf, memory",
    )
    b.add_argument(
        "--3d",
        dest="view3d",
        action="store_true",
        help="dashboard: the 3D recording's cost, whole sessions off, on, on, off in rounds (--rounds, default 8; "
        "--quick: one; an untimed warm-up first): its hook's time per tick, the sessions' wall times and their ratio, "
        "the logging thread's CPU, the file's size",
    )
    b.add_argument("--rounds", type=int, help="dashboard --3d: rounds of off, on, on, off sessions (default 8)")
    b.add_argument(
        "--whole",
        action="store_true",
        help="dashboard --3d: whole quick sessions (both objects, trained beside the dialogue: about 3 minutes "
        "each) instead of its first object without training",
    )
    b.add_argument("--config", help="YAML or TOML file overriding the defaults")
    b.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override one setting")
    b.set_defaults(fn=run)


def run(args) -> int:
    from gazeteach.config import ConfigError, load_config

    try:
        args.cfg = load_config(args.config).set_from_strings(args.set)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    # ``learning --pipelines`` is its own module (bench/pipelines.py), built on bench/learning.py's
    # teaching and test set: the choice is made here so that learning.py never imports pipelines.py
    name = (
        "bench.pipelines" if args.what == "learning" and getattr(args, "pipelines", None) else BENCHMARKS[args.what][0]
    )
    module = importlib.import_module(name)
    if args.seeds and not getattr(module, "OWN_SEEDS", False):
        from .seeds import parse_seeds, run_seeds

        try:
            seeds = parse_seeds(args.seeds)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return run_seeds(module, args, seeds)
    return module.main(args)
