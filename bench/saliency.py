"""``gazeteach bench saliency``: how fast the GBVS graphs are, and how good the labels of each
method are when the calibration is off.

Speed: GA-GBVS (the label method) on a recorded wrist frame with its own gaze points, per
internal map width and graph: the seed's sparse disc graph on scipy.sparse, the dense all-pairs
graph (the reference; power iteration), and the separable full-lattice graph (the online
default). Correlations compare final maps with the dense one, in the same run.

Quality: single objects recorded by the real tree in the sim (as bench recording, without
Train); then every frame is labelled again by projection, GA-GBVS and DGA-GBVS with the camera
pose off by a calibration error: a fixed rigid offset per object, a translation of e in a
random direction and the matching rotation (the angle that moves the object by e at the
camera's distance, about a random axis). The same wrong pose moves both the projected cloud
and the projected gaze points, as a wrong hand-eye or body-to-arm calibration would. IoU is
with the box of the rendered instance mask (a missing label counts 0).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import replace

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.dataset import label_frame, load_object
from gazeteach.geometry import Intrinsics, box_iou
from gazeteach.labels import gaze_in_view, gbvs_config
from gazeteach.saliency.gbvs import saliency_maps, sigma_px
from gazeteach.storage import atomic_write_json, complete_frames, load_depth_m, load_rgb, read_json

ERRORS_CM = (0, 1, 2, 4)
METHODS = ("projection", "ga-gbvs", "dga-gbvs")
TARGETS = {
    "ms_separable_64": ("<=", 15.0),
    "speedup_separable_64": (">=", 20.0),
    "cc_separable_dense_64": (">=", 0.99),
    "cc_sparse_dense_64": (">=", 0.99),
}


def _timed(fn, repeats: int) -> tuple[float, object]:
    """Median ms of ``repeats`` calls after a warm one (caches, BLAS threads); the median keeps
    a neighbour's burst on the shared cores out of the figure."""
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return 1000 * float(np.median(ts)), out


SPARSE_MAX_EDGES = 20_000_000


def sparse_edges(width: int, cfg) -> int:
    """Edges of the seed's disc graph at this map width (4:3 images): nodes x disc area."""
    h = max(2, int(round(width * 3 / 4)))
    s = sigma_px((h, width), cfg)
    r = s * np.sqrt(-2.0 * np.log(cfg.threshold))
    return int(h * width * np.pi * r * r)


def speed(rgb: np.ndarray, gaze: np.ndarray, quick: bool, label_cfg) -> dict:
    """ms per view of GA-GBVS with the label settings (sigma, k, bins) at each map width."""
    m = {}
    maps = {}
    base = gbvs_config(label_cfg)
    for width in (32, 64, 128):
        cfg = replace(base, map_width=width)
        for graph in ("separable", "sparse", "dense"):
            if graph == "dense" and width > 64:
                continue  # 8192 x 8192 float64 pairs per map: minutes
            if graph == "sparse":
                edges = sparse_edges(width, cfg)
                m[f"edges_sparse_{width}"] = edges
                if edges > SPARSE_MAX_EDGES:  # the gathers alone take minutes and gigabytes
                    m[f"ms_sparse_{width}"] = None
                    continue
            reps = 1 if graph == "dense" or graph == "sparse" and width > 32 else (5 if quick else 15)
            ms, s = _timed(lambda cfg=cfg, graph=graph: saliency_maps(rgb, cfg, gaze, "ga-gbvs", graph), reps)
            m[f"ms_{graph}_{width}"] = ms
            maps[(graph, width)] = s
    for width in (32, 64):
        d = maps[("dense", width)].ravel()
        for graph in ("sparse", "separable"):
            m[f"cc_{graph}_dense_{width}"] = float(np.corrcoef(maps[(graph, width)].ravel(), d)[0, 1])
    m["speedup_64"] = m["ms_dense_64"] / m["ms_sparse_64"]
    m["speedup_separable_64"] = m["ms_dense_64"] / m["ms_separable_64"]
    return m


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    import cv2

    R, _ = cv2.Rodrigues((axis / np.linalg.norm(axis) * angle).reshape(3, 1))
    return R


def calibration_offset(rng, error_m: float, distance_m: float) -> np.ndarray:
    """The rigid offset (camera frame) of a calibration error: |t| = error, angle = error / distance."""
    T = np.eye(4)
    if error_m <= 0:
        return T
    t = rng.normal(size=3)
    T[:3, 3] = t / np.linalg.norm(t) * error_m
    T[:3, :3] = _rotation(rng.normal(size=3), error_m / max(distance_m, 1e-3))
    return T


def label_quality(obj_dirs: list[str], cfg: SessionConfig, seed: int, progress=print) -> tuple[dict, list]:
    ious = {(m, e): [] for m in METHODS for e in ERRORS_CM}
    fallback = {(m, e): 0 for m in METHODS[1:] for e in ERRORS_CM}
    ms_label = []
    for k, d in enumerate(obj_dirs):
        obj = load_object(d)
        K = Intrinsics.from_dict(read_json(os.path.join(d, "camera_info.json")))
        centre = (np.asarray(obj["aabb_min"], float) + np.asarray(obj["aabb_max"], float)) / 2
        frames = complete_frames(d)
        poses = [np.asarray(read_json(os.path.join(d, "pose", f"{i:04d}.json"))["T_base_cam"], float) for i in frames]
        dist = float(np.mean([np.linalg.norm(T[:3, 3] - centre) for T in poses])) if poses else 0.4
        for e in ERRORS_CM:
            dT = calibration_offset(np.random.default_rng([seed, k, e]), e / 100.0, dist)
            for i, T in zip(frames, poses):
                gt = read_json(os.path.join(d, "gt", f"{i:04d}.json"))
                gbox = gt["boxes"].get("target") if gt["pixels"].get("target", 0) >= 50 else None
                if gbox is None:
                    continue
                rgb = load_rgb(os.path.join(d, "rgb", f"{i:04d}.png"))
                depth = load_depth_m(os.path.join(d, "depth", f"{i:04d}.png"))
                for m in METHODS:
                    lc = replace(cfg.label, method=m)
                    t0 = time.perf_counter()
                    labels = label_frame(rgb, depth, T @ dT, K, [obj], d, lc)
                    if m != "projection":
                        ms_label.append(1000 * (time.perf_counter() - t0))
                    own = next((l for l in labels if l["own"]), None)
                    ious[(m, e)].append(box_iou(own["box"] if own else None, gbox))
                    if own is not None and "fallback" in own:
                        fallback[(m, e)] += 1
        if progress:
            progress(
                f"[{k + 1}/{len(obj_dirs)}] {obj['class']}: "
                + ", ".join(f"{m} {np.mean(ious[(m, 2)]):.3f}" for m in METHODS)
                + " at 2 cm (running means)"
            )
    metrics = {}
    for (m, e), v in ious.items():
        metrics[f"iou_{m.replace('-', '_')}_{e}cm"] = float(np.mean(v)) if v else float("nan")
    for (m, e), n in fallback.items():
        metrics[f"fallback_{m.replace('-', '_')}_{e}cm"] = n
    metrics["label_frames"] = len(ious[("projection", 0)])
    metrics["ms_label_per_frame"] = float(np.mean(ms_label)) if ms_label else float("nan")
    return metrics, ious


def plot(metrics: dict, path: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.4), dpi=120)
    for m, style in zip(METHODS, ("o-", "s-", "^--")):
        ax.plot(ERRORS_CM, [metrics[f"iou_{m.replace('-', '_')}_{e}cm"] for e in ERRORS_CM], style, label=m)
    ax.set_xlabel("calibration error (cm, with the matching rotation)")
    ax.set_ylabel("mean label IoU with the rendered box")
    ax.set_xticks(ERRORS_CM)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def record_objects(
    n: int, seed: int, cfg: SessionConfig, root: str, progress=print, person: str = "ideal"
) -> list[str]:
    from .recording import run_object

    dirs = []
    for i in range(n):
        r = run_object(i, seed, cfg, root, person=person)
        sess = os.path.join(root, f"object{i:02d}", "dataset")
        found = [os.path.join(dp) for dp, _, fs in os.walk(sess) if "object.json" in fs]
        ok = [d for d in found if read_json(os.path.join(d, "object.json")).get("status") == "complete"]
        dirs += ok
        if progress:
            progress(f"recorded {i + 1}/{n}: {r['class']} {r['outcome']}, {r['frames']} frames")
    return dirs


def table(metrics: dict) -> str:
    from .table import metric_lines

    lines = metric_lines(metrics, TARGETS, fmt="10.4f", none_text=f"not run (over {SPARSE_MAX_EDGES:.0e} edges)")
    ga = [e for e in ERRORS_CM if e >= 2]
    beats = all(metrics[f"iou_ga_gbvs_{e}cm"] >= metrics[f"iou_projection_{e}cm"] for e in ga)
    lines.append(f"GA-GBVS IoU >= projection IoU from 2 cm on: {'yes' if beats else 'NO'}")
    return "\n".join(lines)


def run_bench(
    quick: bool = False,
    seed: int = 0,
    n: int | None = None,
    cfg: SessionConfig | None = None,
    keep: str | None = None,
    progress=print,
    person: str = "ideal",
) -> dict:
    cfg = cfg or SessionConfig()
    n = n or (3 if quick else 8)
    root = keep or tempfile.mkdtemp(prefix="gazeteach-bench-saliency-")
    t0 = time.perf_counter()
    try:
        rec_cfg = cfg.copy()
        rec_cfg.label.method = "projection"  # recorded once; every method relabels below
        dirs = record_objects(n, seed, rec_cfg, root, progress, person)
        if not dirs:
            raise RuntimeError("no object was recorded; nothing to measure")
        d0 = dirs[0]
        fr = complete_frames(d0)
        i = fr[len(fr) // 2]
        pose = read_json(os.path.join(d0, "pose", f"{i:04d}.json"))
        obj = load_object(d0)
        K = Intrinsics.from_dict(read_json(os.path.join(d0, "camera_info.json")))
        gaze = gaze_in_view(obj["gaze_points"], np.asarray(pose["T_base_cam"]), K)
        metrics = speed(load_rgb(os.path.join(d0, "rgb", f"{i:04d}.png")), gaze, quick, cfg.label)
        q, _ = label_quality(dirs, cfg, seed, progress)
        metrics.update(q)
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    lc = cfg.label
    return {
        "bench": "saliency",
        "metrics": metrics,
        "seed": seed,
        "person": person,
        "quick": quick,
        "objects": n,
        "saliency": {
            "sigma_frac": lc.saliency.sigma_frac,
            "k": lc.saliency.k,
            "bins": lc.saliency.bins,
            "map_width_labels": lc.saliency.map_width,
            "graph_labels": lc.saliency.graph,
        },
        "wall_s": time.perf_counter() - t0,
    }


def main(args) -> int:
    out = run_bench(
        args.quick,
        args.seed,
        args.scenes,
        getattr(args, "cfg", None),
        keep=getattr(args, "keep", None),
        person=args.person,
    )
    print(f"person: {args.person}")
    print(table(out["metrics"]))
    print(f"wall {out['wall_s']:.1f} s")
    png = (os.path.splitext(args.json)[0] + ".png") if args.json else "bench-saliency.png"
    plot(out["metrics"], png)
    print(f"plot: {png}")
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
