"""The session's picture (``summary.png``): what the robot was shown, what it recorded and how it
labelled it, and what it now detects on instances it never saw.

A contact sheet drawn with OpenCV on plain arrays:
- one row per taught object: the body image with the box the person confirmed, then a few of the
  recorded wrist views with their labels;
- then the trained detector on views of unseen instances: each detection (score >= ``min_score``)
  green when it matches a true box of its class (IoU >= 0.5), red when not; true boxes no
  detection found are drawn yellow ("missed").
"""

from __future__ import annotations

import numpy as np

from .geometry import box_iou
from .storage import atomic_write_bytes, encode_png

TILE = (240, 180)  # px per image (w, h): 4 to 5 across fit a laptop screen
GREEN, RED, YELLOW, WHITE, BLUE = (40, 200, 60), (230, 40, 40), (240, 200, 0), (255, 255, 255), (60, 140, 255)
MATCH_IOU = 0.5  # the PASCAL/COCO AP50 match, as the report's mAP50


def _fit(img, boxes):
    """The image scaled into a tile (aspect kept, padded) and the boxes with it."""
    import cv2

    h, w = img.shape[:2]
    s = min(TILE[0] / w, TILE[1] / h)
    small = cv2.resize(
        np.ascontiguousarray(img[..., :3]), (max(1, int(w * s)), max(1, int(h * s))), interpolation=cv2.INTER_AREA
    )
    tile = np.full((TILE[1], TILE[0], 3), 30, np.uint8)
    tile[: small.shape[0], : small.shape[1]] = small
    return tile, [None if b is None else [v * s for v in b] for b in boxes]


def _box(tile, b, colour, text=None, thick=2):
    import cv2

    if b is None:
        return
    x0, y0, x1, y1 = (int(round(v)) for v in b)
    cv2.rectangle(tile, (x0, y0), (x1, y1), colour, thick)
    if text:
        cv2.putText(tile, text, (x0 + 2, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.38, colour, 1, cv2.LINE_AA)


def _caption(tile, text, colour=WHITE):
    import cv2

    cv2.rectangle(tile, (0, TILE[1] - 14), (TILE[0], TILE[1]), (0, 0, 0), -1)
    cv2.putText(tile, text[:40], (3, TILE[1] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.38, colour, 1, cv2.LINE_AA)


def _heading(text, width):
    import cv2

    band = np.full((26, width, 3), 245, np.uint8)
    cv2.putText(band, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    return band


def judge(pred_boxes, pred_labels, pred_scores, true_boxes, true_labels, min_score: float):
    """(per kept detection: right?, per true box: found?) — greedy by score, one match per true box."""
    order = np.argsort(-np.asarray(pred_scores, float))
    found = [False] * len(true_boxes)
    right = {}
    for i in order:
        if pred_scores[i] < min_score:
            continue
        best, best_iou = None, MATCH_IOU
        for j, (tb, tl) in enumerate(zip(true_boxes, true_labels)):
            iou = box_iou(tuple(pred_boxes[i]), tuple(tb))
            if not found[j] and tl == pred_labels[i] and iou >= best_iou:
                best, best_iou = j, iou
        right[int(i)] = best is not None
        if best is not None:
            found[best] = True
    return right, found


def contact_sheet(
    objects: list[dict], unseen: list[dict], names: dict, min_score: float = 0.5, per_row: int = 4
) -> np.ndarray:
    """``objects``: {"class", "body": RGB, "box": the confirmed box2d, "views": [(RGB, label box), ...]};
    ``unseen``: {"image", "true_boxes", "true_labels", "boxes", "labels", "scores", "what"};
    ``names``: category id -> class name. Returns the sheet (RGB uint8)."""
    width = TILE[0] * per_row
    rows = [_heading("what I was taught: the box you confirmed, then recorded views with their labels", width)]
    for o in objects:
        tiles = []
        if o.get("body") is not None:
            t, (b,) = _fit(o["body"], [o.get("box")])
            _box(t, b, BLUE, o["class"])
            _caption(t, f"{o['class']}: the box you confirmed")
            tiles.append(t)
        for rgb, lab in o.get("views", [])[: per_row - len(tiles)]:
            t, (b,) = _fit(rgb, [lab])
            _box(t, b, GREEN if b is not None else RED, o["class"] if b is not None else None)
            _caption(t, "label" if b is not None else "no label (not in view)")
            tiles.append(t)
        while len(tiles) < per_row:
            tiles.append(np.full((TILE[1], TILE[0], 3), 30, np.uint8))
        rows.append(np.concatenate(tiles, axis=1))
    n_right = n_dets = n_true = n_found = 0
    tiles = []
    for u in unseen:
        right, found = judge(u["boxes"], u["labels"], u["scores"], u["true_boxes"], u["true_labels"], min_score)
        n_dets, n_right = n_dets + len(right), n_right + sum(right.values())
        n_true, n_found = n_true + len(found), n_found + sum(found)
        t, bs = _fit(u["image"], list(u["true_boxes"]) + [list(b) for b in u["boxes"]])
        k = len(u["true_boxes"])
        for j, ok in enumerate(found):
            if not ok:
                _box(t, bs[j], YELLOW, "missed", thick=1)
        for i, ok in right.items():
            _box(t, bs[k + i], GREEN if ok else RED, f"{names.get(int(u['labels'][i]), '?')} {u['scores'][i]:.2f}")
        _caption(t, u.get("what", ""))
        tiles.append(t)
    rows.append(
        _heading(
            f"what I detect on instances I never saw: {n_right} of {n_dets} detections right (green), "
            f"{n_true - n_found} of {n_true} objects missed (yellow)",
            width,
        )
    )
    for k in range(0, len(tiles), per_row):
        chunk = tiles[k : k + per_row]
        while len(chunk) < per_row:
            chunk.append(np.full((TILE[1], TILE[0], 3), 30, np.uint8))
        rows.append(np.concatenate(chunk, axis=1))
    return np.concatenate(rows, axis=0)


def write_sheet(path: str, sheet: np.ndarray) -> str:
    atomic_write_bytes(path, encode_png(sheet))
    return path
