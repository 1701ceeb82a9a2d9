"""The object under the gaze: 3D segmentation, proposals, or the box of the gaze hits (Segment)."""

from __future__ import annotations

from dataclasses import field
from typing import Literal

from .base import section, setting


@section
class SplitConfig:
    """Adjacent objects (HRI'22's main failure [seed L3042]): split by colour, then by the
    footprint's neck (gazeteach/segmentation.py)."""

    adjacent: bool = setting(True, doc="on by default (measured: gazeteach bench segmentation)")
    chroma_delta: float = setting(
        0.06,
        gt=0,
        doc=(
            "rg-chromaticity distance between two colour classes that makes them two objects (our choice; "
            "grey vs a saturated colour differ by 0.1-0.3)"
        ),
    )
    cell_m: float = setting(0.005, gt=0, doc="m; footprint grid cell (= voxel size)")
    min_peak_m: float = setting(
        0.012,
        gt=0,
        doc=(
            'm; a part must be at least this "thick" (inscribed radius) to stand alone; the thinnest sim '
            "objects (banana-like bars) are 2.8 cm wide"
        ),
    )
    upper_m: float = setting(
        0.02,
        ge=0,
        doc=(
            "m; second try on the footprint of what stands higher than this (a cone's base plate, 1 cm, "
            "joined it to a touching mug; measured)"
        ),
    )
    saddle_ratio: float = setting(
        0.75,
        gt=0,
        doc=(
            "parts whose neck is wider than this x the smaller part's inscribed radius are one object. Two "
            "tangent discs give ~0.55 on the 4 mm grid (the cusp closes up), a ring or a bent bar ~0.9 "
            "(measured in tests/test_segmentation)"
        ),
    )


@section
class ProposalConfig:
    """segment.method proposals (IROS'20, gazeteach/localisation/): the gaze mapped by the table
    markers, selective search."""

    map_height_m: float = setting(
        0.05,
        ge=0,
        doc=(
            "m above the markers: the plane the gaze homography maps (0 = the seed's marker plane; measured: "
            "bench localisation, homography_err_px@h)"
        ),
    )
    mode: Literal["quality", "fast"] = setting(
        "quality",
        doc=("selective search mode (the seed's [L2366]) / fast"),
    )
    choices: int = setting(
        3,
        ge=1,
        doc=(
            "boxes lifted to estimates per search (IROS'20: 2nd or 3rd if better [L2266]); the first is "
            "shown, a rejected one is excluded next time"
        ),
    )
    dedup_iou: float = setting(
        0.9,
        ge=0,
        le=1,
        doc=(
            "drop a box this close to an earlier one (1 = keep all). Measured on 12 bench scenes: 2242 -> 812 "
            "boxes, 361 -> 51 holding the gaze, the best box's index there 61 -> 9, best of the first 3 "
            "unchanged (0.63); 0.8: best IoU 0.85 -> 0.79"
        ),
    )
    gaze_top_m: float = setting(
        0.2,
        ge=0,
        doc=(
            "m; distil by the stretch of the gaze ray from the table up to this height (a box holding any "
            "point of it is kept), not by its one point on the mapping plane: the gaze on a tall object's top "
            "maps behind it. 0.2 m, the tallest object the arm can circle (the cube table below: 0.3 m, 28 "
            "%). Our addition; 0 = the seed's one point. 120 bench scenes, best of 3 IoU (seed 0 / seed 1): "
            "point .760/.598, 0.1 m .845/.794, 0.2 m .810/.772, 0.3 m .807/.749; bench localisation reports "
            "the point rule beside it"
        ),
    )
    max_object_m: float = setting(
        0.4,
        ge=0,
        doc=(
            "m; a box holding the gaze whose lifted size (footprint width or height) is larger is dropped: it "
            "is not one object the arm can circle (a 0.2 m cube: 42-58 % of the ring reachable, 0.4 m: 0 %, "
            "measured with plan_arc at two table places; the sim's objects lift to <= 0.18 m). Our addition; "
            "0 = the seed's rule alone. bench localisation reports both"
        ),
    )


@section
class GazeBoxConfig:
    """segment.method gaze (IROS'23, gazeteach/localisation/gazebox.py): the box of the headset's gaze hit points."""

    iqr_scale: float = setting(
        3.0,
        gt=0,
        doc=(
            "the gaze box's size is this x the hit points' interquartile range per axis, its centre their "
            "median (IROS'23 [seed L3620-3660])"
        ),
    )
    min_points: int = setting(
        60,
        ge=1,
        doc=(
            "hit points on the table an observation window needs, else the person is asked to look again "
            "(ours: 2 s of a 30 Hz tracker)"
        ),
    )
    min_extent_m: float = setting(
        0.01,
        gt=0,
        doc=("m; smallest side of a gaze box (ours: a knife lying flat is 1-2 cm high)"),
    )
    max_m: float = setting(
        0.4,
        gt=0,
        doc=(
            "m; an object larger than this (its own size, 2 x the hits' IQR: an even spread over L has an IQR "
            "of L / 2) is not one the arm can circle: the person is asked to look only at the object (= "
            "proposal.max_object_m). The arc's radius comes from the 3 x IQR box, as the seed's does, up to "
            "`arc.radius_max_m`"
        ),
    )
    table_z_m: float = setting(
        0.0,
        doc=(
            "m; the table top in base_link: the gaze box stands on it, its bottom at the top, since gaze "
            "meets only an object's upper surfaces (the sim's table; a robot that stands elsewhere sets it)"
        ),
    )
    below_table_m: float = setting(
        0.02,
        ge=0,
        doc=(
            "m; gaze hits this far under the table top still count (the spatial mesh's own error); lower "
            "ones, and those outside the workspace, are glances off the table and dropped"
        ),
    )


@section
class SegmentConfig:
    workspace_min: tuple[float, ...] = setting(
        (0.0, -0.9, -0.1),
        doc=(
            "m, base_link: the near corner of where objects to teach can be (a Panda reaches 0.855 m; our "
            'choice, generous); fixations outside the workspace are "off the table"'
        ),
    )
    workspace_max: tuple[float, ...] = setting((1.2, 0.9, 0.8), doc="m, base_link: the far corner of that workspace")
    cloud_stride: int = setting(
        2,
        ge=1,
        doc=("px; every 2nd body-camera pixel: at 1 m a pixel spans 1.9 mm, half the voxel"),
    )
    depth_frames: int = setting(
        16,
        ge=1,
        doc=(
            "temporal depth fusion (gazeteach/depth.py): Track Gaze keeps up to this many new body frames of "
            "the gaze window, one a tick (1.6 s at 10 Hz of the 3 s window), and maps and segments their "
            "per-pixel median of returns; 1 = the first frame alone. A stereo camera's noise is mostly new "
            "every frame (RealSense's SDK has a temporal filter for it); the sim's D435 model draws it afresh "
            "every frame, so on a real sensor expect less gain. bench segmentation, seed 0, D435: iou3d 0.776 "
            "with 1 frame, 0.842 with 8, 0.861 with 16; exact depth is the same every frame and unchanged"
        ),
    )
    depth_min_share: float = setting(
        0.25,
        gt=0,
        le=1,
        doc=(
            "a fused pixel needs returns in this share of the frames (ours; at 0.5 half the occlusion-edge "
            "pixels, which a D435 drops one frame in two, went: iou2d 0.836 against 0.850)"
        ),
    )
    crop_half_m: float = setting(0.5, gt=0, doc="m; pass-through box around the gaze (original: +-0.5 m, anchors §1.6)")
    cluster_half_m: float = setting(
        0.3,
        gt=0,
        doc=(
            "m; objects are clustered within this of the gaze (x, y): table-top objects are under 60 cm "
            "across (our choice; halves DBSCAN's work, measured)"
        ),
    )
    voxel_m: float = setting(
        0.005,
        gt=0,
        doc=(
            "m; original 2 mm; 5 mm keeps one body frame under 30 ms (library-facts §4; 4 vs 5 mm: same IoU, "
            "measured with gazeteach bench segmentation)"
        ),
    )
    plane_distance_m: float = setting(0.005, gt=0, doc="m; RANSAC inlier distance (original: 0.005)")
    plane_band: Literal["fixed", "measured"] = setting(
        "measured",
        doc=(
            "what counts as the table: fixed (`plane_distance_m`, HRI'22's 5 mm) or measured: this frame's "
            "depth noise on the table, sigma = a z^2 (stereo and structured light), a = 1.4826 MAD(h / z^2) "
            "of the voxels near the plane, band = `plane_band_sigmas` sigma and never under 5 mm. Exact depth "
            "measures no noise and keeps 5 mm. bench segmentation --quick, seed 0, with the D435 model: iou3d "
            "0.656 fixed, 0.721 measured, 0.797 with the two settings below; exact depth 0.895 either way."
        ),
    )
    plane_band_sigmas: float = setting(
        3.0,
        gt=0,
        doc=(
            "robust sigmas of the table noise in the band (ours; on seed 0 quick with D435: 2.5 gave 0.790, 3 "
            "0.795, 4 0.790)"
        ),
    )
    plane_band_window_m: float = setting(
        0.02,
        gt=0,
        doc=("m; the voxels this near the plane measure the noise (ours: 4x a D435's 5 mm at 1.3 m)"),
    )
    noise_min_sigma_m: float = setting(
        0.0005,
        ge=0,
        doc=(
            "m; a measured noise under this at 1 m is none: the fixed band, no cleaning, no top correction, "
            "so exact depth gives every box exactly as before (a D435 measures 3.1 mm)"
        ),
    )
    noise_outlier_neighbours: int = setting(
        20,
        ge=1,
        doc=(
            "the cleaning: open3d `remove_statistical_outlier` nb_neighbors (open3d's example value): a noisy "
            "sensor lifts a few table points past the band beside the object"
        ),
    )
    noise_outlier_std: float = setting(
        3.0,
        ge=0,
        doc=(
            "its std_ratio; 0 = no cleaning. bench segmentation, seed 0, D435 fused over 16 frames: iou3d / "
            "iou2d 0.861 / 0.851 at open3d's example value 2, 0.863 / 0.871 at 3, 0.851 / 0.888 without (one "
            "frame, quick: 0.785 without, 0.795 at 2)"
        ),
    )
    top_noise_sigmas: float = setting(
        2.5,
        ge=0,
        doc=(
            "the box top is the highest point less this x the measured noise (the highest of ~100 normal "
            "samples lies ~2.5 sigma up), never below the heights' 95th percentile (ours). Seed 0 quick, "
            "D435: 0.721 -> 0.785"
        ),
    )
    plane_iterations: int = setting(1000, ge=1, doc="RANSAC iterations, at most (original: 1000)")
    plane_probability: float = setting(
        0.9999,
        gt=0,
        le=1,
        doc=("RANSAC stops early once a plane this certain is found (open3d's criterion)"),
    )
    plane_max_tilt_deg: float = setting(
        30.0,
        ge=0,
        le=90,
        doc=('deg between the plane normal and "up" (HRI\'22: 30 deg [seed L2826])'),
    )
    reject_overlap: float = setting(
        0.5,
        ge=0,
        le=1,
        doc=(
            "share of a part's voxels inside a rejected box that excludes it from the next attempt (our "
            "choice: a majority; a neighbour's box may clip an edge)"
        ),
    )
    reject_iou2d: float = setting(
        0.5,
        ge=0,
        le=1,
        doc=(
            "proposals: a box with this IoU with a rejected one is not shown again (our choice: the PASCAL "
            "match threshold)"
        ),
    )
    cluster_eps_m: float = setting(
        0.015,
        gt=0,
        doc=(
            "m; DBSCAN eps = 3 voxels (original: 5 mm at 2 mm voxels); 12.5 mm cut a far mug's near wall from "
            "its inner wall at cloud_stride 2 (measured)"
        ),
    )
    cluster_min_points: int = setting(
        5,
        ge=1,
        doc=(
            "DBSCAN min_points (voxels); oblique sides of objects are sampled sparsely at cloud_stride 2, and "
            "10 broke them into fragments (measured)"
        ),
    )
    min_cluster_voxels: int = setting(30, ge=1, doc="smallest cluster that can be an object (our choice)")
    choose: Literal["likelihood", "vote"] = setting(
        "likelihood",
        doc=("likelihood (silhouette fit of all fixations, see segmentation.py) / vote"),
    )
    candidate_deg: float = setting(
        6.0,
        gt=0,
        le=90,
        doc=("deg; clusters a fixation ray passes this close to are candidates (our choice: offset_max + blur)"),
    )
    gaze_offset_sigma_deg: float = setting(
        1.5,
        gt=0,
        le=90,
        doc=(
            "deg; prior std of the systematic gaze error (issue 2's default offset 1.5 deg; HoloLens 2 eye "
            "tracking is specified at ~1.5 deg)"
        ),
    )
    gaze_offset_max_deg: float = setting(4.0, ge=0, le=90, doc="deg; largest systematic error considered")
    gaze_blur_deg: float = setting(
        0.5,
        gt=0,
        le=90,
        doc=("deg; fixation scatter around the intended point (jitter 0.3 deg, averaged)"),
    )
    gaze_stray_fraction: float = setting(
        0.1,
        ge=0,
        lt=1,
        doc=("fixations that are glances elsewhere (the sim person: 10 %)"),
    )
    likelihood_margin: float = setting(
        1.0,
        ge=0,
        doc=(
            "nats; closer than this, the silhouettes cannot tell two parts apart and the per-fixation votes "
            "(which see the rays' hit depth) decide (our choice)"
        ),
    )
    gaze_raster_deg: float = setting(0.25, gt=0, le=10, doc="deg; resolution of the eye's angular image")
    association_deg: float = setting(
        4.0,
        gt=0,
        le=90,
        doc=(
            "deg between a fixation ray and a cluster's nearest point for a vote. Gaze error is angular: 1.5 "
            "deg offset + ~1 deg calibration (sim defaults); HRI'23 used 2 cm around the hit point, the "
            "original code 14 cm"
        ),
    )
    complete_footprint: bool = setting(
        True,
        doc=(
            "mirror the footprint about the top's centre (one view sees the near side only; the truth here is "
            "the whole object's box, measured: bench segmentation); the top: gazeteach.segmentation.TOP_BAND_M, 1 cm"
        ),
    )
    method: Literal["cloud", "proposals", "gaze", "auto"] = setting(
        "cloud",
        doc=(
            "cloud (HRI'22 3D segmentation) / proposals (IROS'20 2D proposals) / gaze (IROS'23: the box of "
            "the headset's gaze hit points, no depth; gazeteach/localisation/gazebox.py) / auto (ours, per "
            "object: cloud where the body camera's depth returns on the gaze hit points, the gaze box where "
            "it does not or the segmentation finds nothing; trees/teach.py)"
        ),
    )
    auto_depth_share: float = setting(
        0.5,
        gt=0,
        le=1,
        doc=(
            "segment.method auto: segment the cloud when at least this share of the gaze hit points in the "
            "body camera's view has a depth return at their pixel (gazeteach.depth.depth_returns; our choice: "
            "most of what was looked at is seen; bench learning --pipelines multiview prints each object's)"
        ),
    )
    auto_depth_tol_m: float = setting(
        0.03,
        gt=0,
        doc=(
            "m; segment.method auto: a depth return counts within this of the hit point's own depth (ours: "
            "a D435's noise at 1 m is about 1 cm, the gaze's hit on an edge a little more)"
        ),
    )

    split: SplitConfig = field(default_factory=SplitConfig)  # adjacent objects: split_* before
    proposal: ProposalConfig = field(default_factory=ProposalConfig)  # segment.method proposals: proposal_* before
    gaze_box: GazeBoxConfig = field(default_factory=GazeBoxConfig)  # segment.method gaze: gaze_box_* before
