"""Labelling every recorded frame: projection or gaze-assisted saliency, the wrist registration."""

from __future__ import annotations

from dataclasses import field
from typing import Literal

from .base import LabelMethod, section, setting


@section
class RegisterConfig:
    """The wrist registration (gazeteach/registration.py): the segmented cloud moved onto what the
    first wrist views see, before the labels are projected."""

    wrist: bool = setting(
        True,
        doc=(
            "before labelling, move each object's segmented cloud onto the surface its first wrist views see "
            "(translation-only point-to-plane ICP, `gazeteach/registration.py`): a body camera calibrated "
            "centimetres off otherwise puts every label beside the object. bench recording, person and robot "
            "imperfect, seeds 0/1/2: label IoU 0.62 / 0.72 / 0.66 -> 0.89 / 0.86 / 0.87, objects recorded 5 / "
            "3 / 4 -> 7 / 5 / 5 of 10 (measured)"
        ),
    )
    views: int = setting(
        8,
        ge=1,
        doc=(
            "the first recorded frames the registration looks at, so a move later in the recording is still "
            "found by `moved_fraction` (our choice)"
        ),
    )
    margin_m: float = setting(
        0.05,
        ge=0,
        doc=("m; the wrist's depth points within this of the cloud's box are the object's surface (our choice)"),
    )
    above_table_m: float = setting(
        0.01,
        ge=0,
        doc=("m; points lower than this over the table as the wrist sees it are the table's"),
    )
    min_shift_m: float = setting(
        0.01,
        ge=0,
        doc=(
            "m; a smaller offset is left as it is: with exact cameras the offsets are 0.5-2 mm (bench "
            "recording --quick and the default scenario, measured), so an exactly calibrated robot labels as "
            "without the registration"
        ),
    )
    max_shift_m: float = setting(
        0.06,
        gt=0,
        doc=(
            "m; a larger offset is not applied: it is more than a calibration error, another object more "
            "likely (our choice)"
        ),
    )
    min_matched: float = setting(
        0.5,
        ge=0,
        le=1,
        doc=("share of the cloud that must lie on the seen surface after the shift for it to be applied (our choice)"),
    )


@section
class SaliencyConfig:
    """Gaze-assisted saliency (GA-/DGA-GBVS, gazeteach/saliency/gbvs.py): the labels of IROS'23."""

    map_width: int = setting(
        64,
        ge=8,
        doc=(
            "px, internal GBVS map width (the toolbox's cap is 32 [seed L1924]; 64 runs ~12 ms a view with "
            "the separable graph, bench saliency)"
        ),
    )
    sigma_frac: float = setting(
        0.2,
        gt=0,
        le=1,
        doc=("sigma = frac * mean(map width, height); Harel: 1/10 to 1/5 [seed L3690]"),
    )
    k: int = setting(
        3,
        ge=1,
        doc=(
            'steps from the gaze start vector (IROS\'23: k = 1, "adjusted to the gaze data" [seed L3717-3719]; '
            "3 measured best, see saliency/gbvs.py)"
        ),
    )
    graph: Literal["separable", "sparse", "dense"] = setting(
        "separable",
        doc=("separable / sparse / dense (gazeteach/saliency/gbvs.py)"),
    )
    bins: int = setting(16, ge=2, doc="log-feature levels of the separable graph (cc 0.999 with 64 levels)")


@section
class MultiviewConfig:
    """One object, one shape, every view (gazeteach/multiview.py): the object carved from all its
    wrist views' depth inside its prior box, projected into every frame as its label."""

    voxel_m: float = setting(
        0.0025, gt=0, doc="m; the carving grid (2.5 mm: a 2 cm-high knife has 6 layers above the table band)"
    )
    max_voxels: int = setting(
        400_000, ge=1000, doc="the grid grows its voxel until the prior box holds at most this many (time, memory)"
    )
    max_views: int = setting(36, ge=1, doc="wrist frames carved, evenly spaced over the recording (time; our choice)")
    margin_m: float = setting(
        0.02, ge=0, doc="m; the prior box (gaze or segmented box) is grown by this on every side before carving"
    )
    above_table_m: float = setting(
        0.004,
        ge=0,
        doc=(
            "m; the grid starts this far over the table the wrist sees (its depth noise; a voxel lower is never "
            "seen in front of the table), the box then reaches down to the table"
        ),
    )
    depth_margin_m: float = setting(
        0.003,
        ge=0,
        doc=(
            "m; a voxel is free when a view's depth lies more than this behind it (sensor noise). Seed 0's 20 "
            "kept OMD sessions, own-label IoU: 3 mm 0.889, 5 mm 0.878 (measured offline)"
        ),
    )
    min_free_views: int = setting(
        1,
        ge=1,
        doc=(
            "views that must see a voxel in free space before it is carved. Seed 0's 20 kept OMD sessions "
            "(D435), own-label IoU: 1 0.889, 2 0.885, 3 0.882 (measured offline)"
        ),
    )
    edge_px: int = setting(
        1,
        ge=0,
        doc=(
            "px; a ray is free only when every pixel this close has a return beyond the voxel, so the D435's "
            "flying pixels at an edge carve nothing. Seed 0's 20 kept OMD sessions, own-label IoU: 0 px 0.792 "
            "(forks, knives, scissors carved away: 0.24-0.47), 1 px 0.889, 2 px 0.860 (measured offline)"
        ),
    )
    max_rise_m: float = setting(
        0.1,
        ge=0,
        doc=(
            "m; the carving grid's top rises to what at least min_views views see over the prior box's footprint "
            "(plus margin_m), at most this far over the prior box: a gaze box's top is where the gaze landed on the "
            "object's front, under an upright shuttlecock's or a ball's top (0: never raised; our choice of cap)"
        ),
    )
    min_in_view: float = setting(
        0.2, ge=0, le=1, doc="a view carves when at least this share of the grid projects into its image"
    )
    min_views: int = setting(5, ge=1, doc="views that must carve, else the per-frame labels stand (the issue's 5)")
    min_voxels: int = setting(8, ge=1, doc="voxels that must be left, else the views carved the object away")
    min_points: int = setting(50, ge=1, doc="depth points over the table a view needs to take part in the agreement")
    min_agreement: float = setting(
        0.8,
        ge=0,
        le=1,
        doc=(
            "median share of each view's depth points near the carved box (within margin_m) that lie in it, "
            "else the views disagree (the object moved) and the per-frame labels stand. Synthetic views "
            "(tests/test_multiview.py): 0.9-1.0 for a box that stays, 0.6 for one moved 4 cm halfway"
        ),
    )
    boxes: bool = setting(
        True,
        doc=(
            "where the carving is refused and the labels are saliency ones: one box fitted to the frames' own "
            "boxes (multiview.carve_boxes), and the frames far from it get its projection (the issue's third way). "
            "Seed 0's 20 kept OMD sessions: label IoU 0.889 -> 0.895, the shuttlecock #0 0.674 -> 0.803 (measured "
            "offline, bench/README); the projection of the fitted box for every frame instead: 0.865"
        ),
    )
    box_outlier_iou: float = setting(
        0.3,
        ge=0,
        le=1,
        doc=(
            "a frame whose saliency box overlaps the fitted box's projection by less than this IoU gets the "
            "projection. Seed 0's kept sessions, label IoU: 0.3 0.895, 0.4 0.895, 0.5 0.894, 0.6 0.891"
        ),
    )
    box_loss_scale: float = setting(
        0.05,
        gt=0,
        doc=(
            "the soft-L1 loss's scale in the box fit, as a share of each frame's box diagonal: an edge off by more "
            "weighs as an outlier (our choice)"
        ),
    )
    box_agreement: float = setting(
        0.6,
        ge=0,
        le=1,
        doc=(
            "share of the frames' boxes that must overlap the fitted box's projection by IoU 0.5, else they "
            "disagree (the object moved) and the per-frame labels stand. Synthetic views (tests/test_multiview.py): "
            "0.56 for a box moved 5 cm halfway; seed 0's shuttlecock #0 0.64, refused at 0.7"
        ),
    )


@section
class LabelConfig:
    method: LabelMethod = setting(
        "projection",
        doc=(
            "projection of the segmented cloud (HRI'23) / ga-gbvs / dga-gbvs (IROS'23: the gaze points of "
            "each view refined by gaze-assisted saliency, Otsu box)"
        ),
    )
    min_visible_points: int = setting(20, ge=1, doc="projected points needed for a label (our choice)")
    occlusion_margin: float = setting(
        1.0,
        ge=0,
        doc=("x object diagonal: a point this far behind the depth is self-occluded, not hidden"),
    )
    moved_gap_m: float = setting(
        0.02,
        gt=0,
        doc=("m; a cloud point this far in front of the measured depth is in empty space"),
    )
    moved_fraction: float = setting(
        0.25,
        gt=0,
        le=1,
        doc=(
            'the object\'s own label is "moved" (not trained on) when more of its points than this are in '
            "empty space: the object was pushed after it was segmented. Measured (quick scenario, mug, 56 "
            "frames): still 0.026 median, 0.07 max; pushed 2 cm 0.47 median, 5 cm 0.68 (label IoU 0.86 -> "
            "0.62 / 0.37)"
        ),
    )
    mirror_cloud: bool = setting(
        True,
        doc=(
            "project the segmented cloud and its mirror image about the top's centre (the body camera saw one "
            "side only): label IoU 0.85 -> 0.93, p10 0.71 -> 0.90 (105 frames, bench recording seed 1, "
            "measured); the top is gazeteach.segmentation.TOP_BAND_M"
        ),
    )
    online: bool = setting(
        True,
        doc=(
            "saliency labels: compute each frame's own label during Record when the labeller keeps up; frames "
            "it could not take are labelled by Label"
        ),
    )
    online_queue: int = setting(4, ge=1, doc="frames waiting for the online labeller before it skips one (our choice)")
    stray_gap: float = setting(
        0.05,
        ge=0,
        le=1,
        doc=(
            "x image size: Otsu foreground farther than this from every gaze point of the view is stray and "
            "left out of the box (the seed keeps all; our choice)"
        ),
    )

    refine: Literal["none", "multiview"] = setting(
        "none",
        doc=(
            "none: every frame labelled on its own (the seed); multiview: the object carved from all its wrist "
            "views, its projection every frame's label (gazeteach/multiview.py; where it cannot be made the "
            "per-frame labels stand, their outliers replaced by one fitted box's projection where label.multiview."
            "boxes, and the report counts it)"
        ),
    )
    multiview: MultiviewConfig = field(default_factory=MultiviewConfig)
    register: RegisterConfig = field(default_factory=RegisterConfig)  # the wrist registration: register_* before
    saliency: SaliencyConfig = field(default_factory=SaliencyConfig)  # GA-/DGA-GBVS: saliency_* before
