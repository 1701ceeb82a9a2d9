"""COCO bbox AP of a detector's predictions (faster-coco-eval), per class, and its table."""

from __future__ import annotations

import numpy as np

from .data import DetectionSet


def coco_evaluate(ds: DetectionSet, preds, categories: list[dict]) -> dict:
    """COCO bbox metrics (faster-coco-eval): AP, AP50, AP75, AR1/10/100 and per-class AP/AP50."""
    import contextlib
    import io

    from faster_coco_eval import COCO, COCOeval_faster

    images = [{"id": int(i), "width": int(im.shape[1]), "height": int(im.shape[0])} for i, im in zip(ds.ids, ds.images)]
    anns, k = [], 1
    for i, b, l in zip(ds.ids, ds.boxes, ds.labels):
        for bb, ll in zip(b, l):
            anns.append(
                {
                    "id": k,
                    "image_id": int(i),
                    "category_id": int(ll),
                    "iscrowd": 0,
                    "bbox": [float(bb[0]), float(bb[1]), float(bb[2] - bb[0]), float(bb[3] - bb[1])],
                    "area": float((bb[2] - bb[0]) * (bb[3] - bb[1])),
                }
            )
            k += 1
    dets = []
    for i, p in zip(ds.ids, preds):
        for bb, ll, s in zip(p["boxes"], p["labels"], p["scores"]):
            dets.append(
                {
                    "image_id": int(i),
                    "category_id": int(ll),
                    "score": float(s),
                    "bbox": [float(bb[0]), float(bb[1]), float(bb[2] - bb[0]), float(bb[3] - bb[1])],
                }
            )
    names = ["AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "AR1", "AR10", "AR100"]
    if not anns:
        return {n: float("nan") for n in names} | {"per_class": {}}
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO({"images": images, "annotations": anns, "categories": categories})
        if not dets:
            return {n: 0.0 for n in names} | {"per_class": {c["name"]: {"AP": 0.0, "AP50": 0.0} for c in categories}}
        dt = gt.loadRes(dets)
        E = COCOeval_faster(gt, dt, "bbox")
        E.evaluate()
        E.accumulate()
        E.summarize()
    s = E.stats
    out = {
        "AP": s[0],
        "AP50": s[1],
        "AP75": s[2],
        "AP_small": s[3],
        "AP_medium": s[4],
        "AP_large": s[5],
        "AR1": s[6],
        "AR10": s[7],
        "AR100": s[8],
    }
    prec = E.eval["precision"]  # [T, R, K, A, M]: IoU thresholds, 101 recall points, classes, areas, max dets
    rec = E.eval["recall"]  # [T, K, A, M]

    def _mean(a):
        a = np.asarray(a)
        return float(np.mean(a[a > -1])) if (a > -1).any() else float("nan")

    per = {}
    for ki, c in enumerate(E.params.catIds):
        name = next(x["name"] for x in categories if x["id"] == c)
        per[name] = {
            "AP": _mean(prec[:, :, ki, 0, -1]),
            "AP50": _mean(prec[0, :, ki, 0, -1]),
            "AP75": _mean(prec[5, :, ki, 0, -1]),
            "AR1": _mean(rec[:, ki, 0, 0]),
            "AR10": _mean(rec[:, ki, 0, 1]),
            "AR100": _mean(rec[:, ki, 0, 2]),
        }
    out = {k2: float(v) for k2, v in out.items()}
    out["per_class"] = per
    ious = [round(float(t), 2) for t in E.params.iouThrs]
    names_k = [next(x["name"] for x in categories if x["id"] == c) for c in E.params.catIds]
    out["curves"] = {
        "iou": ious,
        "recall_points": [round(float(r), 2) for r in E.params.recThrs],
        "pr50": {n: [float(v) for v in prec[0, :, k, 0, -1]] for k, n in enumerate(names_k)},
        "ap_vs_iou": [
            float(np.nanmean([_mean(prec[t, :, k, 0, -1]) for k in range(len(names_k))])) for t in range(len(ious))
        ],
        "recall_vs_iou": [
            float(np.nanmean([_mean(rec[t, k, 0, 2]) for k in range(len(names_k))])) for t in range(len(ious))
        ],
    }
    return out


def evaluation_table(m: dict, title: str = "") -> str:
    """Per-class AP50 / AP75 / AP and AR1 / AR10 / AR100 in percent, with the class means (mAP,
    mAR), laid out like the seed's tables."""
    cols = ("AP50", "AP75", "AP", "AR1", "AR10", "AR100")
    per = m.get("per_class", {})
    w = max([len("class")] + [len(n) for n in per])
    lines = ([title] if title else []) + [f"{'class':{w}s} " + " ".join(f"{c:>6s}" for c in cols)]
    for n, v in per.items():
        lines.append(f"{n:{w}s} " + " ".join(f"{100 * v.get(c, float('nan')):6.1f}" for c in cols))
    if per:
        lines.append(
            f"{'mean':{w}s} "
            + " ".join(f"{100 * float(np.nanmean([v.get(c, np.nan) for v in per.values()])):6.1f}" for c in cols)
        )
    return "\n".join(lines)
