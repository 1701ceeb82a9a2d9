"""Simulated head-mounted gaze recordings for gaze-only detection (IRC'22's task, seed-saliency.md §5).

The person stands at the table with a head-mounted scene camera and looks around: in turn at an
object on the table for a while (several fixations on its visible surface) or at nothing in
particular (the table top, the floor, the robot). Each sample is a scene-camera pixel with the
eye tracker's systematic offset, jitter and blinks, plus a gaze depth (a 3D eye tracker's
vergence estimate, with relative noise); it is labelled with the object looked at, whose box in
the scene image is the annotation. The IRC'22 recordings were 5 subjects in the wild; these are
their sim analogue on the segmentation benchmark's scenes.
"""

from __future__ import annotations

import numpy as np

# Episode lengths and the share looking at objects: our choice (IRC'22: 27 % of frames held an object,
# [L1460-L1486]; we use about half, so both classes are learnt from enough windows).
OBJECT_EPISODE_S = (1.0, 3.0)
OTHER_EPISODE_S = (0.6, 2.0)
P_OBJECT = 0.5
DEPTH_NOISE = 0.05  # relative std of the gaze depth (vergence-based 3D gaze; our choice)


def record(
    view_rgb_seg_depth,
    K,
    rng,
    duration_s: float,
    rate_hz: float = 50.0,
    offset_deg: float = 1.5,
    jitter_deg: float = 0.3,
    fixation_s=(0.15, 0.6),
    saccade_s=(0.03, 0.06),
    blink_rate_hz: float = 0.25,
    object_ids=None,
):
    """(t, px (N, 2), depth (N,), target (N,) object id or -1, boxes {id: (x, y, w, h)}).

    ``view_rgb_seg_depth`` = (seg, depth) of the scene camera's rendered view; ``object_ids``: the
    ids in ``seg`` that count as objects."""
    seg, depth = view_rgb_seg_depth
    H, W = seg.shape
    objs = [i for i in (object_ids or []) if (seg == i).sum() >= 30]
    boxes, pix = {}, {}
    for i in objs:
        r, c = np.nonzero(seg == i)
        boxes[i] = (float(c.min()), float(r.min()), float(c.max() + 1 - c.min()), float(r.max() + 1 - r.min()))
        pix[i] = (c + 0.5, r + 0.5)
    import cv2

    on_obj = np.isin(seg, objs).astype(np.uint8)
    free = cv2.dilate(on_obj, np.ones((21, 21), np.uint8)) == 0  # at least 10 px from any object
    fr, fc = np.nonzero(free & (depth > 0))
    px_per_rad = K.fy
    a = rng.uniform(0, 2 * np.pi)
    offset = np.tan(np.radians(offset_deg)) * px_per_rad * np.array([np.cos(a), np.sin(a)])
    jit = np.tan(np.radians(jitter_deg)) * px_per_rad
    dt = 1.0 / rate_hz
    ts, out_px, out_d, out_t = [], [], [], []
    t, prev = 0.0, None
    blink_until = -1.0
    while t < duration_s:
        look_obj = objs and rng.uniform() < P_OBJECT
        tgt = int(objs[rng.integers(len(objs))]) if look_obj else -1
        t_end = t + rng.uniform(*(OBJECT_EPISODE_S if look_obj else OTHER_EPISODE_S))
        while t < min(t_end, duration_s):
            if tgt >= 0:
                k = rng.integers(len(pix[tgt][0]))
                point = np.array([pix[tgt][0][k], pix[tgt][1][k]])
            else:
                k = rng.integers(len(fr))
                point = np.array([fc[k] + 0.5, fr[k] + 0.5])
            z_true = float(depth[min(int(point[1]), H - 1), min(int(point[0]), W - 1)])
            sac = rng.uniform(*saccade_s) if prev is not None else 0.0
            fix_end = t + sac + rng.uniform(*fixation_s)
            t0 = t
            while t < fix_end and t < duration_s:
                if prev is not None and t < t0 + sac:
                    s = (t - t0) / sac
                    p = (1 - s) * prev[0] + s * point
                    z = (1 - s) * prev[1] + s * z_true
                else:
                    p, z = point, z_true
                if t >= blink_until and rng.uniform() < blink_rate_hz * dt:
                    blink_until = t + rng.uniform(0.1, 0.3)
                if t < blink_until:
                    q, zq = np.full(2, np.nan), np.nan
                else:
                    q = p + offset + rng.normal(0, jit, 2)
                    zq = z * (1 + rng.normal(0, DEPTH_NOISE))
                ts.append(t)
                out_px.append(q)
                out_d.append(zq)
                out_t.append(tgt)
                t += dt
            prev = (point, z_true)
    return np.array(ts), np.array(out_px).reshape(-1, 2), np.array(out_d), np.array(out_t, int), boxes
