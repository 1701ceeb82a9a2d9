"""Wrist registration: where the wrist camera sees the segmented object, before it is labelled.

The segmented cloud is in base_link through the body camera's estimated pose; the wrist frames
are in base_link through the arm's forward kinematics and the hand-eye estimate. A body camera
calibrated centimetres off (HRI'22's camera->robot error is 2-4.5 mm and 1.6-1.9 deg [seed
L2963-2979], about 3 cm at the table) puts the cloud beside the object the wrist sees, and every
projected label is off by as much. The first recorded wrist views measure that offset: the
translation that moves the cloud onto the surface they see.

Translation only (our choice): at the object, a rotation error of the far body camera is almost a
pure shift (1.9 deg at 1 m: 3 cm of shift against under 2 mm of turn over a 10 cm object), and a
partial cloud against partial views constrains a rotation poorly. Written by hand (a few lines of
point-to-plane ICP on scipy's cKDTree, open3d's normals) because open3d's ICP estimates the full
rigid motion. Used by the Label phase (``gazeteach.dataset.register_object``).
"""

from __future__ import annotations

import numpy as np

from .geometry import backproject, transform_points


def wrist_points(views, lo: np.ndarray, hi: np.ndarray, margin_m: float, above_m: float):
    """The wrist views' depth points (base_link) inside the box [lo, hi] grown by ``margin_m``,
    more than ``above_m`` over the table as the wrist sees it, and that table height. The table
    is the median height of the points in the grown box's rim outside the box's footprint (a box
    from a body camera that is off can stand centimetres above or below the table the wrist sees).
    ``views``: (depth, T_base_cam, K) per frame."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    glo, ghi = lo - margin_m, hi + margin_m
    out = []
    for depth, T_base_cam, K in views:
        pts, _ = backproject(depth, K)
        if len(pts):
            p = transform_points(np.asarray(T_base_cam, float), pts)
            out.append(p[np.all((p >= glo) & (p <= ghi), axis=1)])
    p = np.concatenate(out) if out else np.zeros((0, 3))
    rim = ~np.all((p[:, :2] >= lo[:2]) & (p[:, :2] <= hi[:2]), axis=1)
    table = float(np.median(p[rim, 2])) if rim.any() else float(lo[2])
    return p[p[:, 2] > table + above_m], table


def register_translation(cloud: np.ndarray, target: np.ndarray, radii=(0.05, 0.02), iterations: int = 30) -> dict:
    """The translation t that moves ``cloud`` onto the surface sampled by ``target``: point-to-plane
    ICP in translation alone. Each cloud point pairs with its nearest target point within the
    radius and pulls along that point's surface normal, so the side of a can fixes x and y and its
    top fixes z (plain point-to-point pairs on a side pull towards no height and drag z to the
    start). Returns t, the share of cloud points with a target point within the last radius
    (``matched``) and their RMS distance."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    cloud, target = np.asarray(cloud, float), np.asarray(target, float)
    if len(cloud) == 0 or len(target) < 10:
        return {"t": [0.0, 0.0, 0.0], "matched": 0.0, "rms_m": float("nan")}
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target)).voxel_down_sample(0.003)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.012, max_nn=30))
    q, n = np.asarray(pc.points), np.asarray(pc.normals)
    tree = cKDTree(q)
    t = np.zeros(3)
    for r in radii:
        for _ in range(iterations):
            d, j = tree.query(cloud + t, distance_upper_bound=r)
            ok = np.isfinite(d)
            if ok.sum() < 10:
                break
            nn, gap = n[j[ok]], q[j[ok]] - (cloud[ok] + t)
            A = nn.T @ nn  # sum of n n^T: a direction no normal spans stays put (the small ridge)
            step = np.linalg.solve(A + 1e-6 * len(nn) * np.eye(3), nn.T @ np.sum(nn * gap, axis=1))
            t += step
            if np.linalg.norm(step) < 1e-4:
                break
    d, _ = tree.query(cloud + t, distance_upper_bound=radii[-1])
    ok = np.isfinite(d)
    return {
        "t": t.tolist(),
        "matched": float(ok.mean()),
        "rms_m": float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("nan"),
    }


def register_to_wrist(cloud, views, lo, hi, cfg) -> dict:
    """The offset of the segmented cloud from what the wrist views see, and whether to apply it
    (``cfg``: the label.register_* settings). Applied only when it is larger than
    ``register.min_shift_m`` (smaller ones are within the segmentation's own error, and an exact
    calibration then changes nothing), at most ``register.max_shift_m``, and with at least
    ``register.min_matched`` of the cloud on the seen surface."""
    target, table = wrist_points(views, lo, hi, cfg.register.margin_m, cfg.register.above_table_m)
    r = register_translation(cloud, target)
    shift = float(np.linalg.norm(r["t"]))
    r |= {"shift_m": round(shift, 4), "target_points": int(len(target)), "table_z_seen": table, "views": len(views)}
    if r["matched"] < cfg.register.min_matched:
        r["applied"], r["why"] = False, f"only {r['matched']:.0%} of the cloud lies on the surface the wrist sees"
    elif shift > cfg.register.max_shift_m:
        r["applied"], r["why"] = False, f"the shift {shift * 100:.1f} cm is larger than label.register.max_shift_m"
    elif shift < cfg.register.min_shift_m:
        r["applied"], r["why"] = False, "the cloud already lies where the wrist sees the object"
    else:
        r["applied"], r["why"] = True, "the cloud moved onto the surface the wrist sees"
    return r
