"""Segment the looked-at object from the body camera's cloud (HRI'22 / HRI'23, with open3d).

crop around the gaze -> voxel grid -> RANSAC plane whose normal is near "up" -> drop the table
-> DBSCAN clusters -> clusters near the fixation rays, split where touching objects merged
(colour, then footprint neck) -> the part the fixations point at -> boxes.

Choosing the part (``choose``): "likelihood" (default) scores every candidate part by how well
it explains the whole set of fixations as seen from the person's eye: fixations fall on the
part's silhouette, all shifted by one unknown systematic offset (eye-tracker offset plus
calibration error, Gaussian prior), plus a few stray glances. It uses the spread of the
fixations, not only where each one lands, so a person looking at an object just behind another
is not mistaken for looking at the front one. "vote": each fixation votes for the part nearest
its ray in angle (HRI'22's nearest-neighbour seed, made robust by voting).
"""

from __future__ import annotations

import threading

import numpy as np

from .config import SegmentConfig
from .failures import Reason, TeachingError
from .geometry import Intrinsics, clip_box, invert, project, transform_points
from .types import ObjectEstimate


class SegmentationError(TeachingError):
    """No object under the gaze (``reason``: a ``Reason`` member); the message tells the person
    what happened and what to do."""


def _o3d():
    import open3d as o3d  # lazy: 1 s import

    return o3d


# open3d's RANSAC draws its samples from one process-wide generator, seeded from the clock unless
# told, and its OpenMP threads take turns at it: the same cloud gave 30 different planes in 30 calls
# unseeded, and 3 in 30 seeded on 2 threads (open3d 0.20; tests/test_segmentation.py). A plane that
# moves by a micrometre moves every label after it, so a seeded session did not repeat (bench
# learning --quick, 2026-12-22: one of eight objects). Seeded, on one thread, it repeats; the fit
# itself is unchanged. The lock keeps two segmentations in two threads from reseeding each other.
RANSAC_SEED = 0  # our choice: any fixed number
_RANSAC_LOCK = threading.Lock()


def ransac_plane(cloud, distance_m: float, iterations: int, probability: float):
    """open3d's segment_plane (3-point RANSAC), repeatable: seeded, on one thread."""
    o3d = _o3d()
    with _RANSAC_LOCK:
        threads = o3d.utility.get_max_threads()
        o3d.utility.set_max_threads(1)
        o3d.utility.random.seed(RANSAC_SEED)
        try:
            return cloud.segment_plane(distance_m, 3, iterations, probability)
        finally:
            o3d.utility.set_max_threads(threads)


def segment_object(
    points: np.ndarray,
    fixations,
    cfg: SegmentConfig,
    up=(0.0, 0.0, 1.0),
    T_base_cam: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
    colors: np.ndarray | None = None,
    exclude=(),
    check=None,
) -> ObjectEstimate:
    """``points``: scene cloud (base_link); ``fixations``: Fixation objects (base_link rays and,
    where the ray met the scene, their 3D points); ``colors``: the points' RGB (uint8), used to
    split touching objects. The crop is centred on the median of the fixations' 3D points.
    ``exclude``: boxes (aabb_min, aabb_max) the person rejected; a part with at least
    ``cfg.reject_overlap`` of its voxels inside one is no candidate, so a rejected box is never
    shown again. ``check``: called between stages (a cancelled job raises from it).

    The stages (HRI'22's 3D segmentation, shared/reference): the valid points; the gaze's centre;
    the crop about it; the support plane; the clusters above it near the gaze; the clusters a
    fixation ray passes, split into parts (colour, footprint); the rejected parts out; the part
    the gaze chooses; its full-resolution points; their box on the plane."""
    o3d = _o3d()
    check = check or (lambda: None)
    pts, rgb = _valid_points(points, colors)
    fixations, center = _gaze_centre(fixations, cfg)
    up = np.asarray(up, float) / np.linalg.norm(up)
    crop, down = _crop(o3d, pts, rgb, center, cfg)
    check()
    plane = _support_plane(down, up, cfg)
    check()
    vox = np.asarray(down.points)
    height = vox @ plane[:3] + plane[3]
    band_of, sigma_of = _plane_band(vox, height, T_base_cam, cfg)
    # objects are clustered near the gaze only; the wider crop is for the table plane
    near_gaze = (np.abs(vox[:, 0] - center[0]) <= cfg.cluster_half_m) & (
        np.abs(vox[:, 1] - center[1]) <= cfg.cluster_half_m
    )
    is_above = (height > band_of(vox)) & near_gaze
    above, labels, above_rgb = _clusters(
        o3d, vox[is_above], np.asarray(down.colors)[is_above] if rgb is not None else None, cfg
    )
    # candidates: clusters some fixation ray passes within candidate_deg of
    near = clusters_near_rays(above, labels, fixations, cfg.candidate_deg)
    if near.size == 0:
        raise SegmentationError(Reason.GAZE_ON_TABLE, "your gaze is on the table, not on an object; look at the object")
    part, n_parts, split_into = _split_parts(above, above_rgb, labels, near, cfg)
    check()
    _drop_rejected(above, part, exclude, cfg)
    best, votes = _choose(above, part, n_parts, fixations, cfg)
    cluster = above[part == best]
    obj = _object_points(o3d, crop, cluster, plane, band_of, sigma_of, cfg)
    lo, hi, table_z = _box_on_plane(obj, plane, sigma_of, cfg)
    obb_c, obb_e, yaw = _yaw_box(obj, lo[2], hi[2])
    box2d = None
    if T_base_cam is not None and intrinsics is not None:
        uv, z = project(transform_points(invert(T_base_cam), obj), intrinsics)
        uv = uv[z > 0]
        if len(uv):
            box2d = clip_box(
                (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()), intrinsics.width, intrinsics.height
            )
    parts = split_into[int(labels[part == best][0])]
    return ObjectEstimate(obj, lo, hi, obb_c, obb_e, yaw, box2d, votes=int(votes), table_z=table_z, parts=parts)


def _valid_points(points, colors):
    """The finite points (and their colours), at least 100 of them."""
    pts = np.asarray(points, float).reshape(-1, 3)
    finite = np.isfinite(pts[:, 0]) & np.isfinite(pts[:, 1]) & np.isfinite(pts[:, 2])
    all_finite = bool(finite.all())
    if not all_finite:
        pts = pts[finite]
    rgb = None
    if colors is not None:
        rgb = np.asarray(colors).reshape(-1, 3)
        if len(rgb) != len(finite):
            raise ValueError(f"{len(rgb)} colours for {len(finite)} points")
        if not all_finite:
            rgb = rgb[finite]
    if len(pts) < 100:
        raise SegmentationError(
            Reason.EMPTY_CLOUD,
            f"the body camera's cloud has only {len(pts)} valid points; "
            "check the camera (is it covered, or the scene out of range?)",
        )
    return pts, rgb


def _gaze_centre(fixations, cfg: SegmentConfig):
    """(the fixations with finite rays, the median of their 3D points in the workspace)."""
    fixations = [f for f in fixations if np.all(np.isfinite(f.direction)) and np.all(np.isfinite(f.origin))]
    g = np.array([f.point for f in fixations if f.point is not None and np.all(np.isfinite(f.point))]).reshape(-1, 3)
    if len(g) == 0:
        raise SegmentationError(Reason.NO_GAZE_POINTS, "none of your fixations landed on the scene; look at the object")
    lo_ws, hi_ws = np.asarray(cfg.workspace_min, float), np.asarray(cfg.workspace_max, float)
    g = g[np.all((g >= lo_ws) & (g <= hi_ws), axis=1)]
    if len(g) == 0:
        raise SegmentationError(
            Reason.GAZE_OFF_TABLE,
            "your gaze is not on the table in front of the robot; look at an object the robot can reach",
        )
    return fixations, np.median(g, axis=0)


def _crop(o3d, pts: np.ndarray, rgb, center: np.ndarray, cfg: SegmentConfig):
    """(the points within crop_half_m of the centre, them voxel-downsampled as an open3d cloud)."""
    h = cfg.crop_half_m
    in_crop = (
        (np.abs(pts[:, 0] - center[0]) <= h)
        & (np.abs(pts[:, 1] - center[1]) <= h)
        & (np.abs(pts[:, 2] - center[2]) <= h)
    )  # per column: 15x faster than np.all(axis=1)
    crop = pts[in_crop]
    if len(crop) < 100:
        raise SegmentationError(
            Reason.EMPTY_CLOUD,
            "there is almost nothing in the camera's view where you look; look at an object on the table",
        )
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(crop))
    if rgb is not None:
        pcd.colors = o3d.utility.Vector3dVector(rgb[in_crop].astype(float) / (255.0 if rgb.dtype == np.uint8 else 1.0))
    return crop, pcd.voxel_down_sample(cfg.voxel_m)


def _clusters(o3d, above: np.ndarray, above_rgb, cfg: SegmentConfig):
    """DBSCAN clusters of the voxels above the plane, the small ones dropped: (voxels, labels, colours)."""
    if len(above) < cfg.cluster_min_points:
        raise SegmentationError(Reason.GAZE_ON_TABLE, "there is only the table where you look; look at the object")
    objs = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above))
    labels = np.asarray(objs.cluster_dbscan(eps=cfg.cluster_eps_m, min_points=cfg.cluster_min_points))
    sizes = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, int)
    keep = labels >= 0
    keep[keep] = sizes[labels[keep]] >= cfg.min_cluster_voxels
    if not keep.any():
        raise SegmentationError(Reason.NO_OBJECTS, "no object stands out from the table where you look")
    return above[keep], labels[keep], above_rgb[keep] if above_rgb is not None else None


def _split_parts(above: np.ndarray, above_rgb, labels: np.ndarray, near, cfg: SegmentConfig):
    """Each candidate cluster split into parts (by colour, then by footprint; ``split.adjacent``):
    (part id per voxel, -1 for no candidate; the number of parts; parts per cluster)."""
    part = np.full(len(above), -1)
    n_parts, split_into = 0, {}
    for k in near:
        idx = np.flatnonzero(labels == k)
        sub = np.zeros(len(idx), int)
        if cfg.split.adjacent:
            if above_rgb is not None:
                sub = split_by_colour(above[idx], above_rgb[idx], cfg)
            sub2 = np.zeros_like(sub)
            for c in np.unique(sub):
                m = sub == c
                sub2[m] = split_footprint(above[idx][m], cfg) + sub2.max() + (1 if c > 0 else 0)
            sub = np.unique(sub2, return_inverse=True)[1]
        part[idx] = sub + n_parts
        split_into[int(k)] = int(sub.max() + 1)
        n_parts += int(sub.max() + 1)
    return part, n_parts, split_into


def _drop_rejected(above: np.ndarray, part: np.ndarray, exclude, cfg: SegmentConfig):
    """No part mostly inside a box the person rejected is a candidate (``part`` set to -1 in place)."""
    rejected = 0
    for lo_r, hi_r in exclude:
        lo_r, hi_r = np.asarray(lo_r, float), np.asarray(hi_r, float)
        inside = np.all((above >= lo_r) & (above <= hi_r), axis=1)
        for j in np.unique(part[part >= 0]):
            m = part == j
            if inside[m].mean() >= cfg.reject_overlap:
                part[m] = -1
                rejected += 1
    if rejected and not (part >= 0).any():
        raise SegmentationError(
            Reason.ALL_REJECTED,
            f"you rejected every object I find where you look ({rejected}); look at the object you want to teach",
        )


def _choose(above: np.ndarray, part: np.ndarray, n_parts: int, fixations, cfg: SegmentConfig):
    """(the part the gaze means, its votes): by the fixations' likelihood (the hit points decide
    where it cannot tell two apart) or by their votes (``cfg.choose``)."""
    cand = part >= 0
    if cfg.choose not in ("likelihood", "vote"):
        raise ValueError(f"segment.choose must be 'likelihood' or 'vote', not {cfg.choose!r}")
    voted = vote_clusters(above[cand], part[cand], fixations, cfg.association_deg)
    counts = np.bincount(voted, minlength=n_parts)
    sizes_p = np.bincount(part[cand], minlength=n_parts)
    by_vote = int(max(range(n_parts), key=lambda j: (counts[j], sizes_p[j])))  # most votes, then largest
    if cfg.choose == "likelihood":
        scores: dict = {}
        best, votes = choose_part(above[cand], part[cand], fixations, cfg, above[~cand], scores)
        ranked = sorted(scores, key=lambda j: -scores[j]["log_likelihood"])
        if (
            len(ranked) > 1
            and counts[by_vote] > 0
            and by_vote in ranked[:2]
            and scores[ranked[0]]["log_likelihood"] - scores[ranked[1]]["log_likelihood"] < cfg.likelihood_margin
        ):
            best, votes = by_vote, int(counts[by_vote])  # the silhouettes cannot tell: the hit points decide
        return best, votes
    if voted.size == 0:
        raise SegmentationError(Reason.GAZE_ON_TABLE, "your gaze is on the table, not on an object; look at the object")
    return by_vote, int(counts[by_vote])


def _object_points(o3d, crop: np.ndarray, cluster: np.ndarray, plane, band_of, sigma_of, cfg: SegmentConfig):
    """The full-resolution points of the chosen part: cropped points near its voxels, above the
    plane's band, the sparse outliers of a noisy sensor out."""
    from scipy.spatial import cKDTree

    lo_c, hi_c = cluster.min(axis=0) - 2 * cfg.voxel_m, cluster.max(axis=0) + 2 * cfg.voxel_m
    near_part = (
        (crop[:, 0] >= lo_c[0])
        & (crop[:, 0] <= hi_c[0])
        & (crop[:, 1] >= lo_c[1])
        & (crop[:, 1] <= hi_c[1])
        & (crop[:, 2] >= lo_c[2])
        & (crop[:, 2] <= hi_c[2])
    )
    cand_pts = crop[near_part]
    cand_pts = cand_pts[cand_pts @ plane[:3] + plane[3] > band_of(cand_pts)]
    d, _ = cKDTree(cluster).query(cand_pts, distance_upper_bound=cfg.voxel_m * 1.5)
    obj = cand_pts[np.isfinite(d)]
    if len(obj) < len(cluster):
        obj = cluster
    if cfg.noise_outlier_std > 0 and float(sigma_of(obj.mean(axis=0))[0]) > 0:
        # a noisy sensor lifts a few table points just past the band, beside the object: sparse
        # points with a far mean distance to their neighbours go (open3d's statistical outlier removal)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obj))
        _, kept = pc.remove_statistical_outlier(cfg.noise_outlier_neighbours, cfg.noise_outlier_std)
        if len(kept) >= cfg.min_cluster_voxels:
            obj = obj[np.asarray(kept, int)]
    return obj


def _box_on_plane(obj: np.ndarray, plane, sigma_of, cfg: SegmentConfig):
    """(lo, hi, the table's height under it): the points' AABB, its top lowered by the measured
    noise, reaching down to the support plane, its hidden side completed (``complete_footprint``)."""
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    # the highest of many noisy points of a top lies ~2-3 sigma above it: take the measured noise off
    # (exact depth measures none), never below the 95th percentile of the heights (our choice)
    h_obj = obj @ plane[:3] + plane[3]
    top = int(np.argmax(h_obj))
    hi = hi.copy()
    hi[2] -= min(cfg.top_noise_sigmas * float(sigma_of(obj[top])[0]), float(h_obj.max() - np.percentile(h_obj, 95)))
    c_xy = (lo + hi) / 2
    # objects rest on the support plane: the box reaches down to it (the bottom rim is hidden
    # in the plane's inlier band)
    table_z = float(-(plane[0] * c_xy[0] + plane[1] * c_xy[1] + plane[3]) / plane[2])
    lo = lo.copy()
    lo[2] = min(lo[2], table_z)
    if cfg.complete_footprint:
        lo, hi = complete_footprint(obj, lo, hi)
    return lo, hi, table_z


def _plane_band(vox: np.ndarray, height: np.ndarray, T_base_cam, cfg: SegmentConfig):
    """(band, sigma): functions of points. ``band``: the height above the plane below which a
    point is the table; ``sigma``: the depth noise measured there (m). ``plane_band`` fixed:
    ``plane_distance_m`` (HRI'22's 5 mm) and no noise. measured: the depth noise of this frame's
    table, for a sensor whose error grows with the distance squared (stereo and structured light:
    sigma = a z^2): the voxels within ``plane_band_window_m`` of the plane give a = 1.4826
    MAD(h / z^2) (a robust sigma), and the band is ``plane_band_sigmas`` sigma, never under
    ``plane_distance_m``. A noise under ``noise_min_sigma_m`` at 1 m is none: exact depth keeps 5 mm
    and every box exactly as before."""
    fixed = cfg.plane_distance_m
    none = (lambda p: fixed), (lambda p: np.zeros(len(np.atleast_2d(p))))
    if cfg.plane_band == "fixed" or T_base_cam is None:
        return none
    cam = np.asarray(T_base_cam, float)[:3, 3]
    z2 = np.sum((vox - cam) ** 2, axis=1)
    near = np.abs(height) < cfg.plane_band_window_m
    if near.sum() < 50:
        return none
    r = height[near] / z2[near]
    a = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    if a < cfg.noise_min_sigma_m:  # under 0.5 mm at 1 m: no noise to speak of (exact depth), the fixed band
        return none

    def sigma(p):
        return a * np.sum((np.atleast_2d(np.asarray(p, float)) - cam) ** 2, axis=1)

    return (lambda p: np.maximum(fixed, cfg.plane_band_sigmas * sigma(p))), sigma


def _support_plane(down, up, cfg: SegmentConfig) -> np.ndarray:
    """RANSAC plane whose normal is within plane_max_tilt_deg of ``up`` (normal pointing up).
    open3d's segment_plane has no axis constraint, so a tilted plane is taken out and the search
    repeated (like PCL's SACMODEL_PERPENDICULAR_PLANE, HRI'22)."""
    rest = down
    for _ in range(3):
        if len(rest.points) < 50:
            break
        model, inl = ransac_plane(rest, cfg.plane_distance_m, cfg.plane_iterations, cfg.plane_probability)
        n = np.asarray(model[:3]) / np.linalg.norm(model[:3])
        if np.degrees(np.arccos(min(1.0, abs(float(n @ up))))) <= cfg.plane_max_tilt_deg:
            plane = np.asarray(model, float) / np.linalg.norm(model[:3])
            return -plane if plane[:3] @ up < 0 else plane
        rest = rest.select_by_index(inl, invert=True)
    raise SegmentationError(Reason.NO_PLANE, "no table surface was found around where you look")


def split_by_colour(points: np.ndarray, rgb: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Touching objects of different colours: two colour classes (OpenCV k-means on rg
    chromaticity, which shading does not change), each split into spatially connected parts
    (scipy connected components over the ``cluster_eps_m`` neighbour graph); parts smaller than
    ``min_cluster_voxels`` (mixed voxels at the contact, highlights) join their nearest large
    part. Returns a part label per point (all 0: one object)."""
    import cv2
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    one = np.zeros(len(points), int)
    if len(points) < 2 * cfg.min_cluster_voxels:
        return one
    s = rgb.sum(axis=1, keepdims=True)
    chroma = (rgb / np.maximum(s, 1e-6))[:, :2].astype(np.float32)
    cv2.setRNGSeed(0)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-4)
    _, lbl, centres = cv2.kmeans(chroma, 2, None, crit, 3, cv2.KMEANS_PP_CENTERS)
    if np.linalg.norm(centres[0] - centres[1]) < cfg.split.chroma_delta:
        return one
    lbl = lbl.ravel()
    pairs = cKDTree(points).query_pairs(cfg.cluster_eps_m, output_type="ndarray")
    pairs = pairs[lbl[pairs[:, 0]] == lbl[pairs[:, 1]]]
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    big = np.bincount(comp)[comp] >= cfg.min_cluster_voxels
    if len(np.unique(comp[big])) < 2:
        return one
    if not big.all():
        _, j = cKDTree(points[big]).query(points[~big])
        comp[~big] = comp[big][j]
    return np.unique(comp, return_inverse=True)[1]


def split_footprint(points: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Touching objects that DBSCAN merged: split the cluster's footprint on the table where it
    narrows (see _footprint_parts). Tried first on the cluster's part higher than
    ``split.upper_m`` above the table, so a thin base plate joining two objects does not hide
    the neck between them (the lower points then join the nearest upper part), then on the
    whole cluster (for objects lower than that).
    Returns a part label per point (all 0: one object)."""
    from scipy.spatial import cKDTree

    upper = points[:, 2] - points[:, 2].min() >= cfg.split.upper_m
    if upper.sum() >= 2 * cfg.min_cluster_voxels and not upper.all():
        lab_up = _footprint_parts(points[upper], cfg)
        if lab_up.max() > 0:
            _, j = cKDTree(points[upper][:, :2]).query(points[:, :2])
            return lab_up[j]
    return _footprint_parts(points, cfg)


def _footprint_parts(points: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Touching objects that DBSCAN merged: split the cluster's footprint on the table where it
    narrows. Returns a part label per point (all 0: one object).

    The footprint (points dropped onto the table, ``split.cell_m`` grid) gets its distance
    transform (OpenCV); its local maxima at least ``split.min_peak_m`` thick are object
    candidates. Two stay one object when the footprint still joins them where it is at least
    ``split.saddle_ratio`` times the smaller one's inscribed radius thick, or at most one cell
    thinner than it, so a ring, a bent bar or a mug with its handle is not cut up; cells then go
    to the nearest inscribed disc. Written here because neither library merges basins by
    prominence (OpenCV's watershed floods by colour differences, scipy's watershed_ift floods the
    whole footprint from one marker on a smooth distance map, measured); the merge is a small
    union-find.
    """
    import cv2
    from scipy import ndimage

    one = np.zeros(len(points), int)
    if len(points) < 2 * cfg.min_cluster_voxels:
        return one
    g = cfg.split.cell_m
    lo = points[:, :2].min(axis=0) - 3 * g
    ij = np.floor((points[:, :2] - lo) / g).astype(int)
    nx, ny = ij.max(axis=0) + 4
    occ = np.zeros((ny, nx), np.uint8)
    occ[ij[:, 1], ij[:, 0]] = 1
    occ = cv2.morphologyEx(occ, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    # a hollow object (a mug's rim, a bowl) stands on a solid footprint
    occ = ndimage.binary_fill_holes(occ).astype(np.uint8)
    dist = cv2.distanceTransform(occ, cv2.DIST_L2, 5) * g
    k = 2 * max(1, int(round(cfg.split.min_peak_m / g))) + 1
    peaks = (dist >= cv2.dilate(dist, np.ones((k, k), np.uint8)) - 1e-9) & (dist >= cfg.split.min_peak_m)
    n, markers = cv2.connectedComponents(peaks.astype(np.uint8), connectivity=8)
    if n - 1 < 2:
        return one
    # one representative per peak: its centre and inscribed radius
    centre = np.array(ndimage.center_of_mass(peaks, markers, np.arange(1, n)))  # (row, col)
    radius = np.array(ndimage.maximum(dist, markers, np.arange(1, n)))
    m = n - 1
    parent = list(range(m))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    # two peaks are one object when the footprint joins them above the neck level
    # ratio * smaller radius ({dist >= level} connects them), or when the neck is at most one grid
    # cell thinner than the smaller part: on a thin bar (a banana seen from one side, ~3 cells of
    # inscribed radius) one cell of quantisation is a ratio of 0.7 (measured), not a neck
    for i in range(m):
        for j in range(i + 1, m):
            r_min = min(radius[i], radius[j])
            level = min(cfg.split.saddle_ratio * r_min, r_min - g)
            _, comp = cv2.connectedComponents((dist >= level).astype(np.uint8), connectivity=8)
            (ri, ci), (rj, cj) = np.round(centre[i]).astype(int), np.round(centre[j]).astype(int)
            if comp[ri, ci] == comp[rj, cj]:
                parent[find(i)] = find(j)
    group = np.array([find(i) for i in range(m)])
    if len(set(group.tolist())) < 2:
        return one
    # each cell goes to the peak whose inscribed disc it is nearest to (|x - c| - r: an
    # additively weighted Voronoi split, which puts the border of two touching discs at the contact)
    rr, cc = np.nonzero(occ)
    d = np.hypot(rr[:, None] - centre[None, :, 0], cc[:, None] - centre[None, :, 1]) * g - radius[None, :]
    cell = np.zeros(occ.shape, int)
    cell[rr, cc] = group[np.argmin(d, axis=1)]
    return np.unique(cell[ij[:, 1], ij[:, 0]], return_inverse=True)[1]


def _eye_frame(fixations):
    """The person's eye (mean fixation origin) and an angular frame around the mean gaze."""
    o = np.mean([f.origin for f in fixations], axis=0)
    fwd = np.mean([f.direction for f in fixations], axis=0)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-6 else np.array([0.0, 1.0, 0.0])
    upv = np.cross(right, fwd)
    return o, np.stack([right, upv, fwd])


def _angles(R, v):
    """(N, 3) vectors -> (N, 2) angles in degrees (right, up) around the frame's forward axis."""
    c = v @ R.T
    return np.degrees(np.stack([np.arctan2(c[:, 0], c[:, 2]), np.arctan2(c[:, 1], c[:, 2])], 1))


def choose_part(
    points: np.ndarray,
    part: np.ndarray,
    fixations,
    cfg: SegmentConfig,
    occluders: np.ndarray | None = None,
    detail: dict | None = None,
):
    """The part that best explains the fixations as seen from the eye. Returns (part, fixations
    that fell on it after the best offset).

    Model: a fixation is a point drawn uniformly from the target's silhouette (convex hull of its
    points and their footprint on the table, in the eye's angular image, nearer parts painted
    over farther ones), blurred by ``gaze_blur_deg``, shifted by one offset o common to all
    fixations with a Gaussian prior (``gaze_offset_sigma_deg``, up to ``gaze_offset_max_deg``);
    a fraction ``gaze_stray_fraction`` are glances anywhere. The score of a part is the
    likelihood of all fixations, summed over o (evaluated on the raster grid).
    """
    import cv2

    o, R = _eye_frame(fixations)
    fa = _angles(R, np.array([f.direction for f in fixations]))
    res = cfg.gaze_raster_deg
    margin = cfg.gaze_offset_max_deg + 3 * cfg.gaze_blur_deg + 1.0
    a0 = fa.min(axis=0) - margin
    size = np.ceil((fa.max(axis=0) + margin - a0) / res).astype(int) + 1
    W, H = int(size[0]), int(size[1])
    owner = np.full((H, W), -1, np.int32)
    ids = np.unique(part)
    # paint far to near: each part's silhouette is the hull of its points and their drop to the table
    shapes = []
    for j in ids:
        p = points[part == j]
        floor = p.copy()
        floor[:, 2] = p[:, 2].min()
        pp = np.concatenate([p, floor])
        shapes.append((float(np.linalg.norm(p.mean(axis=0) - o)), int(j), pp))
    if occluders is not None and len(occluders):
        shapes.append((float(np.linalg.norm(occluders.mean(axis=0) - o)), -2, None))
    for _dist, j, pp in sorted(shapes, key=lambda t: -t[0]):
        if pp is None:
            continue
        uv = (_angles(R, pp - o) - a0) / res
        hull = cv2.convexHull(np.round(uv).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillConvexPoly(owner, hull, int(j))
    if occluders is not None and len(occluders):
        # other objects' points in front of a candidate's silhouette hide it there
        uv = np.round((_angles(R, occluders - o) - a0) / res).astype(int)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        uv, d_occ = uv[ok], np.linalg.norm(occluders[ok] - o, axis=1)
        part_dist = np.full(int(ids.max()) + 1, -np.inf)
        for dd, j, _ in shapes:
            if j >= 0:
                part_dist[j] = dd
        j = owner[uv[:, 1], uv[:, 0]]
        hide = (j >= 0) & (d_occ < part_dist[np.clip(j, 0, None)])
        owner[uv[hide, 1], uv[hide, 0]] = -2
    fcell = (fa - a0) / res
    kmax = int(np.ceil(cfg.gaze_offset_max_deg / res))
    sh = np.arange(-kmax, kmax + 1)
    SX, SY = np.meshgrid(sh, sh)
    r2 = (SX**2 + SY**2) * res * res
    inside = r2 <= cfg.gaze_offset_max_deg**2
    SX, SY, r2 = SX[inside], SY[inside], r2[inside]
    log_prior = -0.5 * r2 / cfg.gaze_offset_sigma_deg**2
    log_prior -= np.log(np.exp(log_prior).sum())
    stray = cfg.gaze_stray_fraction / float(W * H)
    sigma = cfg.gaze_blur_deg / res
    best, best_score, best_on = None, -np.inf, 0
    for j in ids:
        mask = (owner == j).astype(np.float32)
        area = mask.sum()
        if area == 0:
            continue
        dens = cv2.GaussianBlur(mask, (0, 0), sigma) / area
        # intended cell = fixation cell - offset
        u = np.round(fcell[:, 0][:, None] - SX[None, :]).astype(int)
        v = np.round(fcell[:, 1][:, None] - SY[None, :]).astype(int)
        ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        d = np.where(ok, dens[np.clip(v, 0, H - 1), np.clip(u, 0, W - 1)], 0.0)
        ll = np.log((1 - cfg.gaze_stray_fraction) * d + stray)  # (fixations, offsets)
        tot = ll.sum(axis=0) + log_prior
        m = tot.max()
        score = m + np.log(np.exp(tot - m).sum())
        if detail is not None:
            k = int(np.argmax(tot))
            detail[int(j)] = {
                "log_likelihood": float(score),
                "area_deg2": float(area * res * res),
                "offset_deg": (float(SX[k] * res), float(SY[k] * res)),
            }
        if score > best_score:
            k = int(np.argmax(tot))
            best, best_score, best_on = int(j), score, int((d[:, k] * area > 0.5 / (2 * np.pi * sigma**2)).sum())
    if best is None:
        raise SegmentationError(Reason.GAZE_ON_TABLE, "your gaze is on the table, not on an object; look at the object")
    return best, best_on


# m: the "top" of an object, whose centre is the axis its hidden side is mirrored about (our choice: one
# band for the segmented box and for the label's cloud; it was a setting of each, never tuned)
TOP_BAND_M = 0.01


def top_centre(points: np.ndarray, top_band_m: float = TOP_BAND_M) -> np.ndarray:
    """Centre (x, y) of the points within ``top_band_m`` of the highest one: for the household
    objects we teach (mostly symmetric about a vertical axis, seen from above) their axis."""
    top = points[points[:, 2] >= points[:, 2].max() - top_band_m]
    return (top[:, :2].min(axis=0) + top[:, :2].max(axis=0)) / 2


def mirrored(points: np.ndarray, top_band_m: float = TOP_BAND_M) -> np.ndarray:
    """The points and their mirror images through the vertical axis at the top's centre: one
    camera sees only the near side of an object; this stands in for the far side."""
    c = top_centre(points, top_band_m)
    m = points.copy()
    m[:, :2] = 2 * c - m[:, :2]
    return np.concatenate([points, m])


def complete_footprint(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, top_band_m: float = TOP_BAND_M):
    """The AABB of the points is short on the side the camera did not see: mirror the footprint
    about the top's centre (see ``mirrored``), growing the box, never shrinking it."""
    c = top_centre(points, top_band_m)
    lo, hi = lo.copy(), hi.copy()
    lo[:2] = np.minimum(lo[:2], 2 * c - hi[:2])
    hi[:2] = np.maximum(hi[:2], 2 * c - lo[:2])
    return lo, hi


def clusters_near_rays(points: np.ndarray, labels: np.ndarray, fixations, max_angle_deg: float) -> np.ndarray:
    """Labels of every cluster with a point within ``max_angle_deg`` of some fixation ray."""
    cos_thr = np.cos(np.radians(max_angle_deg))
    hit = np.zeros(len(points), bool)
    for f in fixations:
        v = points - f.origin
        hit |= (v @ f.direction) >= cos_thr * np.linalg.norm(v, axis=1)
    return np.unique(labels[hit])


def vote_clusters(points: np.ndarray, labels: np.ndarray, fixations, max_angle_deg: float) -> np.ndarray:
    """For each fixation, the label of the cluster whose nearest point is closest in angle to the
    ray (if within ``max_angle_deg``). Returns the voted labels (one per voting fixation)."""
    out = []
    cos_thr = np.cos(np.radians(max_angle_deg))
    for f in fixations:
        v = points - f.origin
        cosang = (v @ f.direction) / np.linalg.norm(v, axis=1)
        i = int(np.argmax(cosang))
        if cosang[i] >= cos_thr:
            out.append(labels[i])
    return np.asarray(out, int)


def _yaw_box(points: np.ndarray, z0: float, z1: float):
    """Gravity-aligned oriented box: the minimum-area rectangle of the footprint (OpenCV)."""
    import cv2

    (cx, cy), (w, l), ang = cv2.minAreaRect(points[:, :2].astype(np.float32))
    return np.array([cx, cy, (z0 + z1) / 2]), np.array([w, l, z1 - z0]), float(np.radians(ang))
