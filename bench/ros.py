"""``gazeteach bench ros``: what the ROS path costs, and whether the tree does the same over it.

1. Conversions, per message, median of repeated runs: build the message from numpy (what a
   publisher does), serialise it to CDR and back (rosbags' Jazzy types: the bytes DDS carries), and
   convert it to numpy again (what the ROS ports do), for a 640x480 colour image, its 16-bit depth,
   an organised 640x480 PointCloud2 with colour, and a 30 s arm trajectory sampled every 50 ms.
2. Sessions (not with ``--quick``): one object of the quick scenario taught with the sim backend
   and with the loopback backend (the ROS ports over the sim, every message through CDR), and the
   sim session again with ``--bag``: wall time, frames, label IoU, messages, bag size.

The issue sets no targets here. Ours: a camera frame's conversion fits in one frame period of a
30 Hz camera (33 ms), and the loopback session labels as well as the sim one (IoU within 0.05).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.ros import convert as C
from gazeteach.ros.msgs import RosbagsFlavour
from gazeteach.storage import atomic_write_json

from .table import metric_lines

TARGETS = {
    "image_rgb_ms": ("<=", 33.0),
    "image_depth_ms": ("<=", 33.0),
    "cloud_rgb_ms": ("<=", 33.0),
    "label_iou_gap": ("<=", 0.05),
}


def _median_ms(fn, reps):
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1000 * statistics.median(ts)


def conversions(reps: int) -> dict:
    f = RosbagsFlavour()
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (480, 640)).astype(np.float32)
    v, u = np.mgrid[0:480, 0:640]
    pts = np.stack([(u - 320) * depth / 525, (v - 240) * depth / 525, depth], -1).reshape(-1, 3)

    def wire(msg):
        return f.deserialize(f.serialize(msg), msg.__msgtype__)

    def image():
        assert C.image_to_rgb(wire(C.rgb_to_image(f, rgb, 1.0, "cam"))).shape == rgb.shape

    def dimage():
        assert C.image_to_depth(wire(C.depth_to_image(f, depth, 1.0, "cam"))).shape == depth.shape

    def cloud():
        _, d = C.organised_cloud_to_rgbd(
            wire(C.points_to_cloud(f, pts, 1.0, "cam", rgb=rgb.reshape(-1, 3), height=480))
        )
        assert d.shape == (480, 640)

    from gazeteach.trajectory import Limits, plan_through

    wps = np.cumsum(rng.normal(0, 0.15, (19, 7)), axis=0)
    traj = plan_through(wps, Limits(np.full(7, 0.5), np.full(7, 2.0), np.full(7, 20.0)))

    def trajectory():
        C.SampledTrajectory(wire(C.trajectory_to_msg(f, traj, [f"j{i}" for i in range(7)], 0.05)))

    return {
        "image_rgb_ms": _median_ms(image, reps),
        "image_depth_ms": _median_ms(dimage, reps),
        "cloud_rgb_ms": _median_ms(cloud, max(3, reps // 3)),
        "trajectory_ms": _median_ms(trajectory, reps),
        "trajectory_s": round(traj.duration, 1),
    }


def _session(backend: str, root: str, bag: bool = False) -> dict:
    from app.session import run_session
    from sim.scenario import load_scenario

    sc = load_scenario("quick")
    sc.teach = sc.teach[:1]
    cfg = SessionConfig()
    cfg.tree.train = False
    out = os.path.join(root, backend + ("_bag" if bag else ""))
    t0 = time.perf_counter()
    rep = run_session(backend, sc, out, cfg, quiet=True, overwrite=True, bag=bag or None)
    wall = time.perf_counter() - t0
    o = rep["objects"][0]
    r = {
        "wall_s": wall,
        "frames": o["frames"],
        "label_iou": o["label_iou_mean"] or 0.0,
        "ok": rep["final_status"] == "SUCCESS",
    }
    if bag:
        size = sum(os.path.getsize(os.path.join(out, "bag", n)) for n in os.listdir(os.path.join(out, "bag")))
        r.update(bag_mb=size / 2**20, bag_messages=sum(rep["bag"]["messages"].values()))
    return r


def main(args) -> int:
    reps = 10 if args.quick else 30
    m = conversions(reps)
    if not args.quick:
        with tempfile.TemporaryDirectory() as root:
            sim = _session("sim", root)
            loop = _session("loopback", root)
            bag = _session("sim", root, bag=True)
        m.update(
            sim_wall_s=sim["wall_s"],
            loopback_wall_s=loop["wall_s"],
            sim_frames=sim["frames"],
            loopback_frames=loop["frames"],
            sim_label_iou=sim["label_iou"],
            loopback_label_iou=loop["label_iou"],
            label_iou_gap=abs(sim["label_iou"] - loop["label_iou"]),
            sessions_ok=float(sim["ok"] and loop["ok"] and bag["ok"]),
            bag_wall_ratio=bag["wall_s"] / sim["wall_s"],
            bag_mb=bag["bag_mb"],
            bag_messages=bag["bag_messages"],
        )
    print("\n".join(metric_lines(m, TARGETS)))
    if args.json:
        atomic_write_json(args.json, {"bench": "ros", "metrics": {k: round(float(v), 4) for k, v in m.items()}})
        print(f"wrote {args.json}")
    missed = [k for k, t in TARGETS.items() if k in m and not (m[k] <= t[1])]
    return 1 if missed else 0


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json")
    raise SystemExit(main(ap.parse_args()))
