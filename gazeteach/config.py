"""Configuration: dataclasses with defaults; each parameter names its unit and source.

Override from a YAML or TOML file (``--config FILE``), a scenario's ``session:`` block, or the
CLI (``--set record.rate_hz=4``). Unknown keys are errors, not silently ignored.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields


class ConfigError(ValueError):
    pass


@dataclass
class TreeConfig:
    tick_hz: float = 10.0  # Hz, tree tick on the backend clock (our choice; Nav2 ticks at 100 Hz, HRI'22 boxes at 2 Hz)
    calibration_timeout_s: float = 60.0  # s; HRI'22 calibration takes 15-40 s by hand [seed L2850]
    calibration_max_age_s: float = 1.0  # s; the transform must be this fresh (TF republished at 10 Hz in the original)
    confirm_timeout_s: float = 30.0  # s to confirm or reject a shown box (our choice)
    class_name_timeout_s: float = 60.0  # s to type or say a name (our choice)
    class_name_attempts: int = 3  # invalid names tolerated before Get Class fails
    train: bool = True  # False: record and label only (train later, e.g. on a GPU machine)
    gaze_attempts: int = 5  # tries at the box (rejected boxes, failed segmentations) per object
    recalibrations: int = 3  # calibrations lost while gazing that are waited out, per try (our choice)
    recalibration_timeout_s: float = 30.0  # s to wait for a lost calibration to come back (our choice: half of
    # calibration_timeout_s; the person redoes a QR look, not the whole setup)
    move_attempts: int = 2  # times the person is asked to move an unreachable object closer
    move_timeout_s: float = 60.0  # s for the person to move it and say done (our choice)


@dataclass
class GazeConfig:
    window_s: float = 3.0  # s of gaze per attempt (IROS'23 used 10 s; 3 s holds >= 5 fixations of 150-600 ms)
    min_fixations: int = 3  # fixations with a 3D point needed to vote (our choice)
    timeout_s: float = 20.0  # s to collect them before Track Gaze fails
    idt_dispersion_deg: float = 2.5  # deg; I-DT threshold. Salvucci & Goldberg use ~1 deg, but 0.3 deg jitter
    # alone spans ~2.3 deg (yaw+pitch range) in a 0.5 s window (measured)
    idt_min_duration_s: float = 0.1  # s; shortest fixation (fixations last >= 150 ms; ~100 ms minimum is standard)
    merge_gap_s: float = 0.075  # s; consecutive fixations closer than this in time ... (Tobii I-VT default)
    merge_deg: float = 1.0  # deg; ... and in direction are one fixation (Tobii: 0.5 deg; our jitter of
    # 0.3 deg per axis cuts fixations apart at 0.5-1 deg, measured)
    ray_tolerance_m: float = 0.008  # m; a cloud point this close to the ray is a hit (~4 body-camera pixels at 1 m)


@dataclass
class SegmentConfig:
    workspace_min: tuple = (0.0, -0.9, -0.1)  # m, base_link: where objects to teach can be (a Panda reaches 0.855 m;
    workspace_max: tuple = (1.2, 0.9, 0.8)  # our choice, generous); fixations elsewhere are "off the table"
    cloud_stride: int = 2  # px; every 2nd body-camera pixel: at 1 m a pixel spans 1.9 mm, half the voxel
    crop_half_m: float = 0.5  # m; pass-through box around the gaze (original: +-0.5 m, anchors §1.6)
    cluster_half_m: float = 0.3  # m; objects are clustered within this of the gaze (x, y): table-top objects
    # are under 60 cm across (our choice; halves DBSCAN's work, measured)
    voxel_m: float = 0.005  # m; original 2 mm; 5 mm keeps one body frame under 30 ms (library-facts §4;
    # 4 vs 5 mm: same IoU, measured with gazeteach bench segmentation)
    plane_distance_m: float = 0.005  # m; RANSAC inlier distance (original: 0.005)
    plane_iterations: int = 1000  # RANSAC iterations, at most (original: 1000)
    plane_probability: float = 0.9999  # RANSAC stops early once a plane this certain is found (open3d's criterion)
    plane_max_tilt_deg: float = 30.0  # deg between the plane normal and "up" (HRI'22: 30 deg [seed L2826])
    reject_overlap: float = 0.5  # share of a part's voxels inside a rejected box that excludes it from the
    # next attempt (our choice: a majority; a neighbour's box may clip an edge)
    reject_iou2d: float = 0.5  # proposals: a box with this IoU with a rejected one is not shown again
    # (our choice: the PASCAL match threshold)
    cluster_eps_m: float = 0.015  # m; DBSCAN eps = 3 voxels (original: 5 mm at 2 mm voxels); 12.5 mm cut a far
    # mug's near wall from its inner wall at cloud_stride 2 (measured)
    cluster_min_points: int = 5  # DBSCAN min_points (voxels); oblique sides of objects are sampled sparsely
    # at cloud_stride 2, and 10 broke them into fragments (measured)
    min_cluster_voxels: int = 30  # smallest cluster that can be an object (our choice)
    choose: str = "likelihood"  # likelihood (silhouette fit of all fixations, see segmentation.py) | vote
    candidate_deg: float = 6.0  # deg; clusters a fixation ray passes this close to are candidates (our choice:
    # offset_max + blur)
    gaze_offset_sigma_deg: float = 1.5  # deg; prior std of the systematic gaze error (issue 2's default offset 1.5 deg;
    # HoloLens 2 eye tracking is specified at ~1.5 deg)
    gaze_offset_max_deg: float = 4.0  # deg; largest systematic error considered
    gaze_blur_deg: float = 0.5  # deg; fixation scatter around the intended point (jitter 0.3 deg, averaged)
    gaze_stray_fraction: float = 0.1  # fixations that are glances elsewhere (the sim person: 10 %)
    likelihood_margin: float = 1.0  # nats; closer than this, the silhouettes cannot tell two parts apart and
    # the per-fixation votes (which see the rays' hit depth) decide (our choice)
    gaze_raster_deg: float = 0.25  # deg; resolution of the eye's angular image
    association_deg: float = 4.0  # deg between a fixation ray and a cluster's nearest point for a vote.
    # Gaze error is angular: 1.5 deg offset + ~1 deg calibration (sim defaults);
    # HRI'23 used 2 cm around the hit point, the original code 14 cm
    complete_hidden_side: bool = True  # mirror the footprint about the top's centre (one view sees the near side
    # only; the truth here is the whole object's box, measured: bench segmentation)
    top_band_m: float = 0.01  # m; the "top" of an object for that centre (our choice)
    # Adjacent objects (the seed's main failure, HRI'22 [seed L3042]): the chosen cluster's footprint on the
    # table is split first by colour (two chromaticity classes), then by a watershed on the footprint's distance
    # transform (parts joined by a narrow neck are separate objects); the part the fixations vote for is kept.
    split_adjacent: bool = True  # on by default (measured: gazeteach bench segmentation)
    split_chroma_delta: float = 0.06  # rg-chromaticity distance between two colour classes that makes them two
    # objects (our choice; grey vs a saturated colour differ by 0.1-0.3)
    split_cell_m: float = 0.005  # m; footprint grid cell (= voxel size)
    split_min_peak_m: float = 0.012  # m; a part must be at least this "thick" (inscribed radius) to stand alone;
    # the thinnest sim objects (banana-like bars) are 2.8 cm wide
    split_upper_m: float = 0.02  # m; second try on the footprint of what stands higher than this (a cone's
    # base plate, 1 cm, joined it to a touching mug; measured)
    # --segment-method proposals (IROS'20, RGB only; gazeteach.localisation): gaze mapped by table markers,
    # selective search distilled by the gaze; the best box not rejected yet is shown (a rejection re-gazes)
    method: str = "cloud"  # cloud (HRI'22 3D segmentation) | proposals (IROS'20 2D proposals)
    proposal_map_height_m: float = 0.05  # m above the markers: the plane the gaze homography maps (0 = the seed's
    # marker plane; measured: bench localisation, homography_err_px@h)
    proposal_mode: str = "quality"  # selective search mode (the seed's [L2366]) | fast
    proposal_choices: int = 3  # boxes lifted to estimates per search (IROS'20: 2nd or 3rd if better
    # [L2266]); the first is shown, a rejected one is excluded next time
    proposal_dedup_iou: float = 0.9  # drop a box this close to an earlier one (1 = keep all). Measured on 12 bench
    # scenes: 2242 -> 812 boxes, 361 -> 51 holding the gaze, the best box's index
    # there 61 -> 9, best of the first 3 unchanged (0.63); 0.8: best IoU 0.85 -> 0.79
    proposal_gaze_top_m: float = 0.2  # m; distil by the stretch of the gaze ray from the table up to this height
    # (a box holding any point of it is kept), not by its one point on the
    # mapping plane: the gaze on a tall object's top maps behind it. 0.2 m, the
    # tallest object the arm can circle (the cube table below: 0.3 m, 28 %).
    # Our addition; 0 = the seed's one point. 120 bench scenes, best of 3 IoU
    # (seed 0 / seed 1): point .760/.598, 0.1 m .845/.794, 0.2 m .810/.772,
    # 0.3 m .807/.749; bench localisation reports the point rule beside it
    proposal_max_object_m: float = 0.4  # m; a box holding the gaze whose lifted size (footprint width or height) is
    # larger is dropped: it is not one object the arm can circle (a 0.2 m cube:
    # 42-58 % of the ring reachable, 0.4 m: 0 %, measured with plan_arc at two
    # table places; the sim's objects lift to <= 0.18 m). Our addition; 0 = the
    # seed's rule alone. bench localisation reports both
    split_saddle_ratio: float = 0.75  # parts whose neck is wider than this x the smaller part's inscribed radius
    # are one object. Two tangent discs give ~0.55 on the 4 mm grid (the cusp
    # closes up), a ring or a bent bar ~0.9 (measured in tests/test_segmentation)


@dataclass
class ArcConfig:
    radius_factor: float = 1.5  # r = factor * max(min_term, box diagonal). Seed and original: 2.0; a Panda
    # beside the table then reaches only 50-56 % of the ring for 18-25 cm tall
    # objects, 61-81 % with 1.5 (measured); the object still fits the wrist FOV
    radius_min_term_m: float = 0.125  # m; seed: r = max(2 diag, 2 d_cam_EE) [seed L3248]. The original's 0.2 m was
    # the Jaco's camera-to-EE distance; our camera sits at the Panda's grasp
    # target, and at 0.2 m a Panda reaches < 55 % of the ring (measured)
    elevation_deg: float = 45.0  # deg camera elevation above the box centre (HRI'23 [seed L3247])
    fallback_elevations_deg: tuple = (60.0, 70.0)  # deg, tried in turn for a waypoint the arm cannot reach at
    # elevation_deg; () for the original's single ring. A Panda beside the table
    # reaches 56-58 % of the 45 deg ring for objects past 0.5 m, 69-100 % with
    # these (measured)
    waypoints: int = 36  # original: 36 x 10 deg
    extra_rings_deg: tuple = ()  # deg; more full rings at these elevations, recorded after the main one
    # (e.g. [20, 65] for views from low and from above; off like the original)
    roll_candidates_deg: tuple = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)  # deg about the optical
    # axis tried per waypoint (the view is the same; our choice)
    min_reachable: float = 0.6  # fraction; original succeeded when > 60 % reachable
    ik_position_tol_m: float = 0.005  # m; FK check of every IK solution (library-facts §3.4)
    ik_orientation_tol_deg: float = 3.0  # deg
    ik_restarts: int = 4  # random re-seeds per waypoint after the neighbour seed fails
    ik_quick_restarts: int = 3  # IK continuation steps for the cheap tries (each roll and elevation)
    collision_margin_m: float = 0.015  # m clearance to table and obstacles
    max_joint_step_rad: float = 1.2  # rad; larger jumps between neighbour waypoints are re-solved


@dataclass
class TrajectoryConfig:
    velocity_scale: float = 0.5  # of the datasheet limits; original recorded at velocity scaling 0.5
    acceleration_scale: float = 0.1  # of the datasheet limits (our choice: smooth camera motion)
    jerk_scale: float = 0.01  # of the datasheet limits (our choice)
    via_velocity_fraction: float = 0.8  # via velocities clipped to this fraction of vmax (library-facts §2.3)


@dataclass
class RecordConfig:
    rate_hz: float = 5.0  # Hz; HRI'23: ~300 images in ~1 min [seed L3267]
    views: int = 0  # > 0: exactly this many frames, evenly spaced over the sweep, instead of
    # rate_hz (the original stopped at 36 waypoints, one image each)
    speed_scale: float = 0.4  # extra scale on the trajectory limits while recording (original 0.5)
    settle_s: float = 0.3  # s the arm rests at the arc start before frames are taken
    motion_retries: int = 1  # a sweep the arm stops part way (protective stop, controller abort) is
    # resumed from where it stopped this many times (our choice; Nav2 retries
    # a failed action a bounded number of times before giving up)


@dataclass
class LabelConfig:
    method: str = "projection"  # projection of the segmented cloud (HRI'23) | ga-gbvs | dga-gbvs (IROS'23:
    # the gaze points of each view refined by gaze-assisted saliency, Otsu box)
    min_visible_points: int = 20  # projected points needed for a label (our choice)
    occlusion_margin: float = 1.0  # x object diagonal: a point this far behind the depth is self-occluded, not hidden
    moved_gap_m: float = 0.02  # m; a cloud point this far in front of the measured depth is in empty space
    moved_fraction: float = 0.25  # the object's own label is "moved" (not trained on) when more of its points
    # than this are in empty space: the object was pushed after it was
    # segmented. Measured (quick scenario, mug, 56 frames): still 0.026 median,
    # 0.07 max; pushed 2 cm 0.47 median, 5 cm 0.68 (label IoU 0.86 -> 0.62 / 0.37)
    complete_hidden_side: bool = True  # project the segmented cloud and its mirror image about the top's centre (the
    # body camera saw one side only): label IoU 0.85 -> 0.93, p10 0.71 -> 0.90
    # (105 frames, bench recording seed 1, measured)
    top_band_m: float = 0.01  # m, as segment.top_band_m
    online: bool = True  # saliency labels: compute each frame's own label during Record when the
    # labeller keeps up; frames it could not take are labelled by Label
    online_queue: int = 4  # frames waiting for the online labeller before it skips one (our choice)
    saliency_map_width: int = 64  # px, internal GBVS map width (the toolbox's cap is 32 [seed L1924]; 64 runs
    # ~12 ms a view with the separable graph, bench saliency)
    saliency_sigma_frac: float = 0.2  # sigma = frac * mean(map width, height); Harel: 1/10 to 1/5 [seed L3690]
    saliency_k: int = 3  # steps from the gaze start vector (IROS'23: k = 1, "adjusted to the gaze
    # data" [seed L3717-3719]; 3 measured best, see saliency/gbvs.py)
    saliency_graph: str = "separable"  # separable | sparse | dense (gazeteach/saliency/gbvs.py)
    saliency_bins: int = 16  # log-feature levels of the separable graph (cc 0.999 with 64 levels)
    stray_gap: float = 0.05  # x image size: Otsu foreground farther than this from every gaze point of
    # the view is stray and left out of the box (the seed keeps all; our choice)


@dataclass
class TrainConfig:
    model: str = "fasterrcnn_lite0"  # ImageNet EfficientNet-Lite0 + FPN + Faster R-CNN (gazeteach/backbone.py);
    # or fcos_lite0, tiny, or one of the seed's torchvision models (MODELS)
    transfer: str = "s"  # the seed's training variants [seed L3279-3280, L3428-3450]: tlf = start from
    # the detector weights (train.weights), class layers fresh, everything else
    # frozen; tlu = the same start, everything trains; s = ImageNet backbone
    # (frozen), everything after it from scratch. SimOMD seed 0 (bench learning):
    # S mAP50 .85 in 197 s; TL-U .88 in 698 s; TL-F after the sim pretraining .35
    # (measured)
    weights: str = "pretrain"  # detector weights for tlf / tlu: "pretrain" = the sim pretraining of this model
    # on irrelevant objects ('gazeteach pretrain', the seed's COCO-without-the-
    # taught-classes step [seed L3362-3364]; made on first use and cached), or
    # a local weights file (ours or torchvision's); not used by s
    backbone: str = "imagenet"  # imagenet = the backbone starts from the wheel's ImageNet weights (the
    # seed's backbones); scratch = random (only when asked for)
    cache_augmentations: int = 4  # augmented copies of each image whose frozen layers' output (S: the body's
    # maps; TL-F: the box head's) is computed once and reused by the epochs;
    # 0 = none, a fresh augmentation every epoch. S: 197 s vs 415 s, test mAP50
    # .85 vs .84 (SimOMD seed 0, measured)
    epochs: int = 10  # the seed: 26 epochs with pretrained features, best at epoch 3
    warm_epochs: int = 4  # when a later object warm-starts from the previous model (our choice)
    warm_start: bool = True  # Train after object k starts from the model after object k-1
    batch_size: int = 4
    lr: float = 0.005  # SGD, one recipe for every variant as the seed [seed L3364]: torchvision's
    # detection reference (0.02 for batch 16) scaled to batch 4. 0.01 diverged
    # now and then (S on a tiny set, TL-U on SimOMD; measured)
    momentum: float = 0.9  # original
    weight_decay: float = 1e-4  # original
    warmup_iters: int = 50  # linear warm-up (original: min(1000, len(loader)-1))
    lr_steps: tuple = (0.67, 0.9)  # fractions of the epochs (original milestones 16/22 of 26)
    image_size: int = 160  # px, shorter side fed to the detector (the wrist frames are 320x240)
    val_fraction: float = 0.15  # of each object's sweep: one contiguous stretch for best-epoch selection
    # (not near-duplicates of training frames, as evenly spaced frames were)
    seed: int = 42  # original
    score_threshold: float = 0.05
    hue_jitter: float = 0.5  # colour augmentation beyond the seed's: hue shift range (0-0.5). Instances of
    # a class differ in colour: SimOMD 4 classes, pretrained: test AP50 0.52 -> 0.56
    # with 0.5 / 0.3 (measured); 0 / 0 is the seed's augmentation
    grayscale: float = 0.3  # probability of a grey training image (our choice)


@dataclass
class SessionConfig:
    tree: TreeConfig = field(default_factory=TreeConfig)
    gaze: GazeConfig = field(default_factory=GazeConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    arc: ArcConfig = field(default_factory=ArcConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    label: LabelConfig = field(default_factory=LabelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    def update(self, overrides: dict, where: str = "config") -> "SessionConfig":
        for section, values in (overrides or {}).items():
            if section not in {f.name for f in fields(self)}:
                raise ConfigError(f"{where}: unknown section {section!r}; sections: {[f.name for f in fields(self)]}")
            sub = getattr(self, section)
            if not isinstance(values, dict):
                raise ConfigError(f"{where}: section {section!r} must be a mapping")
            for k, v in values.items():
                names = {f.name: f for f in fields(sub)}
                if k not in names:
                    raise ConfigError(f"{where}: unknown setting {section}.{k}; known: {sorted(names)}")
                v = _coerce(getattr(sub, k), v, f"{where}: {section}.{k}")
                allowed = CHOICES.get(f"{section}.{k}")
                if allowed and v not in allowed:
                    raise ConfigError(f"{where}: {section}.{k} = {v!r} is not one of {list(allowed)}")
                setattr(sub, k, v)
        return self

    def set_from_strings(self, items: list[str]) -> "SessionConfig":
        for item in items or []:
            if "=" not in item or "." not in item.split("=", 1)[0]:
                raise ConfigError(f"--set {item!r}: use section.key=value, e.g. record.rate_hz=4")
            key, val = item.split("=", 1)
            section, k = key.split(".", 1)
            try:
                v = json.loads(val)
            except json.JSONDecodeError:
                v = val
            self.update({section: {k: v}}, where="--set")
        return self


LABEL_METHODS = ("projection", "ga-gbvs", "dga-gbvs")
MODELS = (
    "fasterrcnn_lite0",
    "fcos_lite0",
    "tiny",
    "ssdlite320",
    "fasterrcnn_mobilenet_320",
    "fasterrcnn_mobilenet",
    "fasterrcnn_resnet50",
    "fcos_resnet50",
    "retinanet_resnet50",
    "ssd300_vgg16",
)
CHOICES = {
    "segment.method": ("cloud", "proposals"),
    "segment.proposal_mode": ("quality", "fast"),
    "label.method": LABEL_METHODS,
    "label.saliency_graph": ("separable", "sparse", "dense"),
    "train.model": MODELS,
    "train.transfer": ("tlf", "tlu", "s"),
    "train.backbone": ("imagenet", "scratch"),
}


def _coerce(current, value, where: str):
    try:
        if isinstance(current, bool):
            if isinstance(value, str):
                return value.lower() in ("1", "true", "yes", "on")
            return bool(value)
        if isinstance(current, int):
            return int(value)
        if isinstance(current, float):
            return float(value)
        if isinstance(current, tuple):
            return tuple(value)
        if isinstance(current, str):
            return str(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: cannot use {value!r} for a {type(current).__name__} setting") from None
    return value


def load_config(path: str | None = None) -> SessionConfig:
    cfg = SessionConfig()
    if path:
        if not os.path.exists(path):
            raise ConfigError(f"config file {path!r} does not exist")
        with open(path, "rb") as fh:
            raw = fh.read()
        if path.endswith(".toml"):
            import tomllib

            data = tomllib.loads(raw.decode())
        else:
            import yaml

            data = yaml.safe_load(raw) or {}
        cfg.update(data, where=path)
    return cfg
