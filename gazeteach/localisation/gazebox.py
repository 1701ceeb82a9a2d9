"""The gaze-only 3D box (IROS'23, seed L3620-3660): no depth and no segmentation.

The person looks at the object for an observation window, trying to cover its surface. Each gaze
sample's hit point, where the headset's own spatial mesh meets the ray (``GazeBatch.hit``), is
mapped into base_link by the headset calibration. The box is centred on the **median** of those
points and is **3 x their interquartile range** wide along each axis, as the seed gives it. The
median and the IQR are robust to the stray glances a window holds, which is why the seed chose
them; numpy's percentiles do the work.

Our additions, each a parameter (``SegmentConfig.gaze_box_*``):
- points outside the workspace or under the table top are glances off the table, and are dropped
  before the statistics (the issue's "gaze points off the table are discarded");
- the box stands on the table top (``gaze_table_z_m``): its bottom is the top;
- ``object_extent``, 2 x IQR, estimates the object's own size for the size limit (the arc circles
  the 3 x IQR box, as the seed's does, no wider than ``ArcConfig.radius_max_m``);
- an axis whose points barely spread gets a minimum extent;
- too few points, or a box larger than one object the arm can circle, is an error that asks the
  person to look again.
"""

from __future__ import annotations

import numpy as np

from ..failures import Reason, TeachingError
from ..geometry import clip_box, invert, project, transform_points
from ..types import ObjectEstimate
from .proposals import box_face_points


class GazeBoxError(TeachingError):
    """No gaze box (``reason``: a ``Reason`` member); the message is for the person."""


def on_table(points: np.ndarray, cfg) -> np.ndarray:
    """Mask of the finite points inside the workspace and no lower than the table top (less
    ``gaze_box.below_table_m``, the mesh's own error)."""
    p = np.asarray(points, float).reshape(-1, 3)
    ok = np.all(np.isfinite(p), axis=1)
    lo, hi = np.asarray(cfg.workspace_min, float), np.asarray(cfg.workspace_max, float)
    with np.errstate(invalid="ignore"):
        ok &= np.all((p >= lo) & (p <= hi), axis=1)
        ok &= p[:, 2] >= cfg.gaze_box.table_z_m - cfg.gaze_box.below_table_m
    return ok


def gaze_box(points: np.ndarray, cfg, samples: int | None = None, T_base_cam=None, intrinsics=None) -> ObjectEstimate:
    """The IROS'23 box of one observation window's gaze hit points (N, 3, base_link; NaN rows
    where the headset found no hit). ``samples``: how many gaze samples the window had in all, for
    the message; ``T_base_cam`` and ``intrinsics``: a camera to give the box's outline in (box2d).
    Raises GazeBoxError."""
    p = np.asarray(points, float).reshape(-1, 3)
    n_all = len(p) if samples is None else int(samples)
    keep = on_table(p, cfg)
    q = p[keep]
    if len(q) < cfg.gaze_box.min_points:
        hits = int(np.all(np.isfinite(p), axis=1).sum())
        raise GazeBoxError(
            Reason.FEW_GAZE_POINTS,
            f"only {len(q)} of {n_all} gaze samples met the table or an object on it ({hits} met anything; "
            f"{cfg.gaze_box.min_points} are needed); look at the object again, all over its surface",
        )
    centre = np.median(q, axis=0)
    q25, q75 = np.percentile(q, [25.0, 75.0], axis=0)
    iqr = q75 - q25
    size = np.maximum(cfg.gaze_box.iqr_scale * iqr, cfg.gaze_box.min_extent_m)
    lo, hi = centre - size / 2, centre + size / 2
    table = cfg.gaze_box.table_z_m
    # the object stands on the table and the gaze meets only its upper surfaces: the box reaches down
    # to the top (a 6 mm knife's hits, 1 cm up by the calibration, gave a box clear above the knife)
    lo[2] = table
    hi[2] = max(hi[2], table + cfg.gaze_box.min_extent_m)
    # the object's own size: points spread evenly over a length L have an IQR of L / 2, so 2 x IQR
    # estimates L where the seed's 3 x IQR box is 1.5 L. The "can the arm circle it" test is about the
    # object, so it takes this (a 27 cm frisbee: a 40 cm box). The arc keeps the box's wider distance,
    # which labelled small objects better (seed 0: stapler 0.80 -> 0.93), up to ArcConfig.radius_max_m
    own_hi = max(centre[2] + iqr[2], table + cfg.gaze_box.min_extent_m)
    own = np.maximum(np.array([2 * iqr[0], 2 * iqr[1], own_hi - table]), cfg.gaze_box.min_extent_m)
    big = float(np.max(own))
    if cfg.gaze_box.max_m > 0 and big > cfg.gaze_box.max_m:
        raise GazeBoxError(
            Reason.BOX_TOO_LARGE,
            f"your gaze spread over {100 * big:.0f} cm, more than one object the arm can circle "
            f"({100 * cfg.gaze_box.max_m:.0f} cm); look only at the object you want to teach",
        )
    pts = box_face_points(lo, hi)
    box2d = None
    if T_base_cam is not None and intrinsics is not None:
        uv, z = project(transform_points(invert(T_base_cam), pts), intrinsics)
        uv = uv[z > 0]
        if len(uv):
            box2d = clip_box((*uv.min(axis=0), *uv.max(axis=0)), intrinsics.width, intrinsics.height)
    return ObjectEstimate(
        pts,
        lo,
        hi,
        (lo + hi) / 2,
        hi - lo,
        0.0,
        box2d,
        votes=int(len(q)),
        table_z=float(table),
        source="gaze",
        object_extent=own,
    )
