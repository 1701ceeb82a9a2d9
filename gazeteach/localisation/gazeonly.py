"""Gaze-only object detection (IRC'22, seed-saliency.md §5): no image at all.

A time window of gaze samples (scene-camera pixels, and in 3D also the gaze depth) becomes a
normalised histogram over a G x G (x G) grid (eq. A.1.1 and A.1.2), flattened into one feature
vector. A classifier says whether the window looks at an object; a regressor gives the object's
box (x, y, w, h) from the same feature. The seed used MATLAB's default models (KNN, bagged trees,
Gaussian SVM; Gaussian process regression); here scikit-learn's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The seed's values mentioned in the text: windows 100 and 250 ms, grids 15 and 30 (50 at most)
# [L1560, L1584, L1628]; the sweep itself is in a figure the source lacks (§5.3).
WINDOWS_MS = (100, 250, 500, 1000)  # 1000 added: the seed found larger windows better for KNN and trees [L1523]
GRIDS_2D = (5, 10, 15, 30)  # 5 added below the seed's values: scenes held out, coarse cells generalise (measured)
GRIDS_3D = (5, 10, 15)
DEPTH_CELLS = 2  # G_z = 2 G: the equation has its own G_z; depth needs finer cells than the image
# to tell an object from the table behind it (our choice; 2 beat 1 and 5, measured)
MAX_DEPTH_M = 2.5  # R_z: the largest gaze depth the features resolve (the seed's Pistol maximum is not given;
# our table scenes are 0.7-1.6 m from the eye). Deeper gaze falls in the last cell.


def heatmap_feature(
    px: np.ndarray,
    depth: np.ndarray | None,
    resolution: tuple,
    grid: int,
    max_depth: float = MAX_DEPTH_M,
    grid_z: int | None = None,
) -> np.ndarray:
    """Eq. (A.1.1)/(A.1.2): samples (N, 2) pixels [+ (N,) depth m] -> flattened G x G (x G)
    histogram divided by its sum. ``depth=None`` is the 2D heatmap (depth cell fixed).

    Cells: floor(p / R * G) clipped to [0, G-1] (the seed's round() gives G+1 indices 0..G while
    its sum runs over 1..G; §6.16). Invalid samples are skipped; a window with none gives zeros
    (the seed's normalisation would divide by 0)."""
    p = np.asarray(px, float).reshape(-1, 2)
    Rx, Ry = resolution
    ok = np.all(np.isfinite(p), axis=1)
    dims = 2 if depth is None else 3
    if depth is not None:
        z = np.asarray(depth, float).reshape(-1)
        ok &= np.isfinite(z) & (z > 0)
    gz = grid if grid_z is None else int(grid_z)
    h = np.zeros((grid, grid) if dims == 2 else (grid, grid, gz))
    if ok.any():
        ix = np.clip((p[ok, 0] / Rx * grid).astype(int), 0, grid - 1)
        iy = np.clip((p[ok, 1] / Ry * grid).astype(int), 0, grid - 1)
        idx = (iy, ix)
        if depth is not None:
            iz = np.clip((z[ok] / max_depth * gz).astype(int), 0, gz - 1)
            idx = (iy, ix, iz)
        np.add.at(h, idx, 1.0)
        h /= h.sum()
    return h.reshape(-1)


@dataclass
class Windows:
    """Gaze windows of a recording: features are built from these on demand."""

    px: list  # per window: (n, 2) scene-camera pixels
    depth: list  # per window: (n,) gaze depth, m
    looked: np.ndarray  # (W,) bool: the window looks at an object (the sample at its centre does)
    box: np.ndarray  # (W, 4) x, y, w, h of that object's box in the scene image (NaN when none)
    group: np.ndarray  # (W,) recording/scene id (cross-validation keeps a scene on one side)
    resolution: tuple  # (R_x, R_y) scene-camera pixels


def cut_windows(
    t: np.ndarray,
    px: np.ndarray,
    depth: np.ndarray,
    target: np.ndarray,
    boxes: dict,
    window_s: float,
    resolution: tuple,
    group: int,
) -> Windows:
    """Non-overlapping windows of ``window_s`` over one recording (the seed's stride is not given,
    §6.17). ``target`` per sample: object id looked at or -1; ``boxes``: id -> (x, y, w, h); the
    label and box are those of the sample nearest the window's centre (the seed: the annotated
    object closest to the central timestamp [L1518-L1520])."""
    t = np.asarray(t, float)
    out_px, out_d, looked, box = [], [], [], []
    if len(t):
        edges = np.arange(t[0], t[-1] + 1e-9, window_s)
        for a in edges:
            sel = np.flatnonzero((t >= a) & (t < a + window_s))
            if len(sel) < 2:
                continue
            c = sel[np.argmin(np.abs(t[sel] - (a + window_s / 2)))]
            tgt = int(target[c])
            out_px.append(px[sel])
            out_d.append(depth[sel])
            looked.append(tgt >= 0)
            box.append(boxes[tgt] if tgt >= 0 else (np.nan,) * 4)
    n = len(looked)
    return Windows(
        out_px, out_d, np.array(looked, bool), np.array(box, float).reshape(n, 4), np.full(n, group), resolution
    )


def concat_windows(ws: list[Windows]) -> Windows:
    return Windows(
        sum((w.px for w in ws), []),
        sum((w.depth for w in ws), []),
        np.concatenate([w.looked for w in ws]),
        np.concatenate([w.box for w in ws]),
        np.concatenate([w.group for w in ws]),
        ws[0].resolution,
    )


def features(w: Windows, grid: int, three_d: bool) -> np.ndarray:
    return np.array(
        [
            heatmap_feature(p, d if three_d else None, w.resolution, grid, grid_z=DEPTH_CELLS * grid)
            for p, d in zip(w.px, w.depth)
        ]
    )


def classifier(name: str, seed: int = 0):
    """scikit-learn stand-ins for the seed's MATLAB defaults (R2021b, default parameters [L1491])."""
    from sklearn.ensemble import BaggingClassifier
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.svm import SVC
    from sklearn.tree import DecisionTreeClassifier

    if name == "knn":
        # MATLAB's fitcknn uses 1 neighbour; 5 is steadier on noisy simulated gaze (measured: bench localisation)
        return KNeighborsClassifier(n_neighbors=5)
    if name == "bagged_trees":
        # MATLAB's bagged-tree ensemble: 30 learners (the Classification Learner preset)
        return BaggingClassifier(DecisionTreeClassifier(), n_estimators=30, random_state=seed, n_jobs=1)
    if name == "svm":
        return SVC(kernel="rbf", gamma="scale")
    raise ValueError(f"unknown gaze-only classifier {name!r}; use knn, bagged_trees or svm")


def regressor(name: str, seed: int = 0):
    from sklearn.ensemble import BaggingRegressor
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    from sklearn.tree import DecisionTreeRegressor

    if name == "gp":
        # hyperparameters fitted by marginal likelihood (MATLAB's fitrgp default does the same)
        k = ConstantKernel(1.0) * RBF(length_scale=1.0) + WhiteKernel(0.1)
        return GaussianProcessRegressor(kernel=k, normalize_y=True, random_state=seed)
    if name == "bagged_trees":
        return BaggingRegressor(DecisionTreeRegressor(), n_estimators=30, random_state=seed, n_jobs=1)
    raise ValueError(f"unknown gaze-only regressor {name!r}; use gp or bagged_trees")


def cross_validate(
    w: Windows,
    grid: int,
    three_d: bool,
    clf: str = "knn",
    reg: str | None = "gp",
    folds: int = 5,
    max_reg_train: int = 1500,
    max_clf_train: int = 4000,
    seed: int = 0,
) -> dict:
    """Accuracy of the classifier and mean absolute box error (% of the image size) of the
    regressor, k-fold split by scene (GroupKFold: a scene's windows are never on both sides; the
    seed's split is not given, §6.17). The regressor trains on windows that look at an object.
    A fold trains on at most ``max_clf_train`` / ``max_reg_train`` random windows (a kernel SVM is
    quadratic and a GP cubic in them: 9 min for one SVM fold set on 14 400 windows, measured);
    every test window is scored."""
    from sklearn.model_selection import GroupKFold

    X = features(w, grid, three_d)
    y = w.looked
    n_groups = len(np.unique(w.group))
    k = min(folds, n_groups)
    if k < 2:
        raise ValueError("cross-validation needs windows from at least 2 scenes")
    acc, errs = [], []
    Rx, Ry = w.resolution
    scale = np.array([Rx, Ry, Rx, Ry], float)
    rng = np.random.default_rng(seed)
    for tr, te in GroupKFold(n_splits=k).split(X, y, w.group):
        if len(tr) > max_clf_train:
            tr = np.sort(rng.choice(tr, max_clf_train, replace=False))
        if len(np.unique(y[tr])) < 2:
            continue
        m = classifier(clf, seed).fit(X[tr], y[tr])
        acc.append(float(np.mean(m.predict(X[te]) == y[te])))
        if reg is None:
            continue
        tr1, te1 = tr[y[tr]], te[y[te]]
        if len(tr1) < 5 or not len(te1):
            continue
        if len(tr1) > max_reg_train:  # a GP is cubic in its training set
            tr1 = rng.choice(tr1, max_reg_train, replace=False)
        r = regressor(reg, seed).fit(X[tr1], w.box[tr1] / scale)
        errs.append(np.abs(r.predict(X[te1]) - w.box[te1] / scale).mean(axis=0) * 100.0)
    e = np.mean(errs, axis=0) if errs else np.full(4, np.nan)
    return {
        "accuracy": float(np.mean(acc)) if acc else float("nan"),
        "box_err_pct": {"x": float(e[0]), "y": float(e[1]), "w": float(e[2]), "h": float(e[3])},
        "box_err_mean_pct": float(np.mean(e)),
        "windows": int(len(y)),
        "looked_fraction": float(np.mean(y)),
    }
