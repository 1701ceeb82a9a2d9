"""Configuration: dataclasses with defaults; each parameter names its unit and source.

Override from a YAML or TOML file (``--config FILE``), a scenario's ``session:`` block, or the
CLI (``--set record.rate_hz=4``). Unknown keys are errors, not silently ignored.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from typing import Literal, get_args, get_type_hints

# the allowed values of the settings that name a method, checked by SessionConfig.update
LabelMethod = Literal["projection", "ga-gbvs", "dga-gbvs"]
Model = Literal[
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
]


class ConfigError(ValueError):
    pass


@dataclass
class TreeConfig:
    tick_hz: float = 10.0  # Hz, tree tick on the backend clock (our choice; Nav2 ticks at 100 Hz, HRI'22 boxes at 2 Hz)
    calibration_timeout_s: float = 60.0  # s; HRI'22 calibration takes 15-40 s by hand [seed L2850]
    calibration_max_age_s: float = 1.0  # s; the transform must be this fresh (TF republished at 10 Hz in the original)
    confirm_timeout_s: float = 30.0  # s to confirm or reject a shown box (our choice)
    # hri23: gaze, segment, the box confirmed (HRI'23); iros23: "select", a gaze observation window, the
    # class prompt opening by itself, no confirm (IROS'23 [seed L3620-3660]; needs segment.method gaze)
    dialogue: Literal["hri23", "iros23"] = "hri23"
    select_timeout_s: float = 30.0  # s; iros23: to say "select" when asked (our choice, = confirm_timeout_s)
    class_name_timeout_s: float = 60.0  # s to type or say a name (our choice)
    class_name_attempts: int = 3  # invalid names tolerated before Get Class fails
    train: bool = True  # False: record and label only (train later, e.g. on a GPU machine)
    gaze_attempts: int = 5  # tries at the box (rejected boxes, failed segmentations) per object
    recalibrations: int = 3  # calibrations lost while gazing that are waited out, per try (our choice)
    recalibration_timeout_s: float = 30.0  # s for a lost calibration to return (ours: half of calibration_timeout_s)
    move_attempts: int = 2  # times the person is asked to move an unreachable object closer
    move_timeout_s: float = 60.0  # s for the person to move it and say done (our choice)
    # sim pacing. lockstep (the default): after each tick the world waits for the robot's workers, so a run
    # is a function of its seeds and settings on any machine. False: the free-running pace, for timing
    # figures only (the world goes on while the robot computes; how far depends on the machine's speed)
    lockstep: bool = True


@dataclass
class GazeConfig:
    window_s: float = 3.0  # s of gaze per attempt (IROS'23 used 10 s; 3 s holds >= 5 fixations of 150-600 ms)
    observation_s: float = 10.0  # s; segment.method gaze: the observation window of the box (IROS'23 [seed L3630])
    min_fixations: int = 3  # fixations with a 3D point needed to vote (our choice)
    timeout_s: float = 20.0  # s to collect them before Track Gaze fails
    idt_dispersion_deg: float = 2.5  # deg; I-DT threshold (Salvucci & Goldberg ~1 deg: too tight, measured)
    idt_min_duration_s: float = 0.1  # s; shortest fixation (fixations last >= 150 ms; ~100 ms minimum is standard)
    merge_gap_s: float = 0.075  # s; consecutive fixations closer than this in time ... (Tobii I-VT default)
    merge_deg: float = 1.0  # deg; ... and in direction are one fixation (Tobii 0.5 deg: too small, measured)
    ray_tolerance_m: float = 0.008  # m; a cloud point this close to the ray is a hit (~4 body-camera pixels at 1 m)


@dataclass
class SegmentConfig:
    workspace_min: tuple = (0.0, -0.9, -0.1)  # m, base_link: where objects to teach can be (our choice, generous)
    workspace_max: tuple = (1.2, 0.9, 0.8)  # m, base_link; fixations beyond are off the table (a Panda reaches 0.855 m)
    cloud_stride: int = 2  # px; every 2nd body-camera pixel: at 1 m a pixel spans 1.9 mm, half the voxel
    # temporal depth fusion (gazeteach/depth.py): Track Gaze keeps up to this many body frames of the gaze
    # window (one a tick: 1.6 s at 10 Hz of a 3 s window) and segments their per-pixel median; 1 = the first
    # frame alone. D435, seed 0: iou3d 0.776 with 1, 0.842 with 8, 0.861 with 16 (bench segmentation; ours)
    depth_frames: int = 16
    depth_min_share: float = 0.25  # a pixel needs returns in this share of them (ours: iou2d 0.836 at 0.5)
    crop_half_m: float = 0.5  # m; pass-through box around the gaze (original: +-0.5 m, anchors §1.6)
    cluster_half_m: float = 0.3  # m; objects are clustered within this of the gaze in x, y (our choice; halves DBSCAN)
    voxel_m: float = 0.005  # m; original 2 mm; 5 mm keeps a body frame under 30 ms at the same IoU (bench segmentation)
    plane_distance_m: float = 0.005  # m; RANSAC inlier distance (original: 0.005)
    # the table band objects must rise above: fixed (plane_distance_m) or measured (the frame's own depth
    # noise on the table, sigma = a z^2, x plane_band_sigmas; never under plane_distance_m; gazeteach/segmentation.py)
    plane_band: Literal["fixed", "measured"] = "measured"
    plane_band_sigmas: float = 3.0  # robust sigmas of the table's depth noise (our choice: 99.7 % of a normal)
    plane_band_window_m: float = 0.02  # m; the points this near the plane that measure the noise (ours: 4x a D435's)
    noise_min_sigma_m: float = 0.0005  # m; measured noise at 1 m under which there is none (exact depth; ours)
    noise_outlier_neighbours: int = 20  # the cleaning: open3d remove_statistical_outlier's nb_neighbors (its example's)
    noise_outlier_std: float = 3.0  # ... and std_ratio; 0 = no cleaning (fused D435, seed 0: iou3d / iou2d 0.861 /
    # 0.851 at open3d's example's 2, 0.863 / 0.871 at 3, 0.851 / 0.888 without; bench segmentation)
    top_noise_sigmas: float = 2.5  # the box top is the highest point less this x the measured noise (ours: the max of
    # ~100 normal samples lies 2.5 sigma up); 0 = the highest point
    plane_iterations: int = 1000  # RANSAC iterations, at most (original: 1000)
    plane_probability: float = 0.9999  # RANSAC stops early once a plane this certain is found (open3d's criterion)
    plane_max_tilt_deg: float = 30.0  # deg between the plane normal and "up" (HRI'22: 30 deg [seed L2826])
    reject_overlap: float = 0.5  # share of a part's voxels in a rejected box that excludes it next time (our choice)
    reject_iou2d: float = 0.5  # proposals: a box with this IoU with a rejected one is not shown again (PASCAL's match)
    cluster_eps_m: float = 0.015  # m; DBSCAN eps, 3 voxels (original 5 mm at 2 mm voxels; 12.5 mm split mugs, measured)
    cluster_min_points: int = 5  # DBSCAN min_points (voxels); 10 broke sparse oblique sides into fragments (measured)
    min_cluster_voxels: int = 30  # smallest cluster that can be an object (our choice)
    choose: Literal["likelihood", "vote"] = "likelihood"  # silhouette fit of all fixations | per-fixation votes
    candidate_deg: float = 6.0  # deg; clusters a fixation ray passes this close to are candidates (offset_max + blur)
    gaze_offset_sigma_deg: float = 1.5  # deg; prior std of the systematic gaze error (HoloLens 2 spec: ~1.5 deg)
    gaze_offset_max_deg: float = 4.0  # deg; largest systematic error considered
    gaze_blur_deg: float = 0.5  # deg; fixation scatter around the intended point (jitter 0.3 deg, averaged)
    gaze_stray_fraction: float = 0.1  # fixations that are glances elsewhere (the sim person: 10 %)
    likelihood_margin: float = 1.0  # nats; closer than this the silhouettes cannot decide and the votes do (our choice)
    gaze_raster_deg: float = 0.25  # deg; resolution of the eye's angular image
    association_deg: float = 4.0  # deg; a fixation ray this close to a cluster votes for it (offset + calibration)
    complete_hidden_side: bool = True  # mirror the footprint about the top's centre: one view sees its near side
    top_band_m: float = 0.01  # m; the "top" of an object for that centre (our choice)
    # Adjacent objects (HRI'22's main failure [seed L3042]): split by colour, then by the footprint's neck.
    split_adjacent: bool = True  # on by default (measured: gazeteach bench segmentation)
    split_chroma_delta: float = 0.06  # rg-chromaticity distance of colour classes that makes two objects (ours)
    split_cell_m: float = 0.005  # m; footprint grid cell (= voxel size)
    split_min_peak_m: float = 0.012  # m; inscribed radius a part needs to stand alone (thinnest sim bars: 2.8 cm)
    split_upper_m: float = 0.02  # m; second try on what stands above this (a 1 cm base plate joined objects, measured)
    split_saddle_ratio: float = 0.75  # a neck wider than this x the smaller part's inscribed radius joins them
    # segment.method proposals (IROS'20, gazeteach/localisation): gaze by table markers, selective search.
    # cloud (HRI'22 3D segmentation) | proposals (IROS'20, RGB only) | gaze (IROS'23: the box of the gaze hits)
    method: Literal["cloud", "proposals", "gaze"] = "cloud"
    proposal_map_height_m: float = 0.05  # m above the markers: the plane the gaze homography maps (0 = the seed's)
    proposal_mode: Literal["quality", "fast"] = "quality"  # selective search mode (the seed's [L2366]) | fast
    proposal_choices: int = 3  # boxes lifted to estimates per search (IROS'20: 2nd or 3rd if better [seed L2266])
    proposal_dedup_iou: float = 0.9  # drop a box this close to an earlier one (1 = keep all; bench localisation)
    proposal_gaze_top_m: float = 0.2  # m; distil by the gaze ray up to this height (our addition; 0 = the seed's point)
    proposal_max_object_m: float = 0.4  # m; drop boxes lifted larger than one object to circle (our addition; 0 = off)
    # segment.method gaze (IROS'23, gazeteach/localisation/gazebox.py): the box of the headset's gaze hit points
    gaze_box_iqr_scale: float = 3.0  # box size = this x the hit points' interquartile range, per axis (IROS'23)
    gaze_box_min_points: int = 60  # hit points on the table a window needs (ours: 2 s of a 30 Hz tracker)
    gaze_box_min_extent_m: float = 0.01  # m; smallest box side (ours: a knife lying flat is 1-2 cm high)
    gaze_box_max_m: float = 0.4  # m; a larger box is not one object the arm can circle (= proposal_max_object_m)
    gaze_table_z_m: float = 0.0  # m; the table top in base_link: nothing under it (the sim's table; ours)
    gaze_box_below_table_m: float = 0.02  # m; hits this far under the top still count (the mesh's error; ours)


@dataclass
class ArcConfig:
    radius_factor: float = 1.5  # r = factor * max(min_term, diagonal) (seed 2.0; 1.5 reaches 61-81 % of the ring)
    radius_min_term_m: float = 0.125  # m; seed: r = max(2 diag, 2 d_cam_EE) [seed L3248]; 0.2 m reached < 55 %
    radius_max_m: float = 0.65  # m, 0 = none; the widest arc (our choice): a 3 x IQR gaze box of a 27 cm frisbee
    # asks 0.85 m, which the Panda cannot circle; segmented boxes stay under it (HRI'23's frisbee: 0.57 m)
    elevation_deg: float = 45.0  # deg camera elevation above the box centre (HRI'23 [seed L3247])
    fallback_elevations_deg: tuple = (60.0, 70.0)  # deg, tried where elevation_deg is out of reach (() = one ring)
    waypoints: int = 36  # original: 36 x 10 deg
    extra_rings_deg: tuple = ()  # deg; more full rings at these elevations after the main one (off, as the original)
    roll_candidates_deg: tuple = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)  # deg about the optical axis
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
    views: int = 0  # > 0: exactly this many frames evenly over the sweep instead of rate_hz (original: 36)
    speed_scale: float = 0.4  # extra scale on the trajectory limits while recording (original 0.5)
    settle_s: float = 0.3  # s the arm rests at the arc start before frames are taken
    motion_retries: int = 1  # a sweep the arm stops part way is resumed this often (our choice, as Nav2's retries)


@dataclass
class LabelConfig:
    method: LabelMethod = "projection"  # projection of the segmented cloud (HRI'23) | gaze-assisted saliency (IROS'23)
    min_visible_points: int = 20  # projected points needed for a label (our choice)
    occlusion_margin: float = 1.0  # x object diagonal: a point this far behind the depth is self-occluded, not hidden
    moved_gap_m: float = 0.02  # m; a cloud point this far in front of the measured depth is in empty space
    moved_fraction: float = 0.25  # share of the object's points in empty space that marks a label moved (measured)
    complete_hidden_side: bool = True  # project the cloud and its mirror image too (label IoU 0.85 -> 0.93)
    # wrist registration (gazeteach/registration.py): the cloud moved onto what the first wrist views see
    register_wrist: bool = True
    register_views: int = 8  # the first recorded frames it looks at (our choice: before a later move)
    register_margin_m: float = 0.05  # m around the cloud's box where the wrist's depth points count (our choice)
    register_above_table_m: float = 0.01  # m; points lower are the table's
    register_min_shift_m: float = 0.01  # m; smaller ones are left (exact cameras: 0.5-2 mm, measured)
    register_max_shift_m: float = 0.06  # m; a larger one is not a calibration error but another object (our choice)
    register_min_matched: float = 0.5  # share of the cloud on the seen surface needed to apply it (our choice)
    top_band_m: float = 0.01  # m, as segment.top_band_m
    online: bool = True  # saliency labels: label each frame during Record while the labeller keeps up (our choice)
    online_queue: int = 4  # frames waiting for the online labeller before it skips one (our choice)
    saliency_map_width: int = 64  # px, internal GBVS map width (the toolbox caps at 32 [seed L1924]; bench saliency)
    saliency_sigma_frac: float = 0.2  # sigma = frac * mean(map width, height); Harel: 1/10 to 1/5 [seed L3690]
    saliency_k: int = 3  # steps from the gaze start vector (IROS'23: 1 [seed L3717-3719]; 3 measured best)
    saliency_graph: Literal["separable", "sparse", "dense"] = "separable"  # GBVS graph (gazeteach/saliency/gbvs.py)
    saliency_bins: int = 16  # log-feature levels of the separable graph (cc 0.999 with 64 levels)
    stray_gap: float = 0.05  # x image size: foreground this far from every gaze point is left out (ours)


@dataclass
class TrainConfig:
    model: Model = "fasterrcnn_lite0"  # ImageNet EfficientNet-Lite0 + FPN + Faster R-CNN (gazeteach/detector/model.py)
    transfer: Literal["s", "tlf", "tlu"] = "s"  # the seed's variants [seed L3279-3280, L3428-3450]
    weights: str = "pretrain"  # tlf/tlu start: pretrain (the seed's COCO step [seed L3362-3364]) or a file
    backbone: Literal["imagenet", "scratch"] = "imagenet"  # imagenet: the wheel's weights (the seed's); scratch: random
    cache_augmentations: int = 4  # augmented copies whose frozen layers are computed once (0 = fresh per epoch)
    epochs: int = 10  # the seed: 26 epochs with pretrained features, best at epoch 3
    warm_epochs: int = 4  # when a later object warm-starts from the previous model (our choice)
    warm_start: bool = True  # Train after object k starts from the model after object k-1
    # a warm-started training sees every n-th frame of the objects its start already learned, all of the new
    # one's (rehearsal; equidistant as the seed thinned for its Table C [seed L3490]: 50 % of the frames gave
    # mAP50 66.7 against 66.9). 1: every frame (2 lost unseen mAP50 here, docs/config.md)
    rehearsal_stride: int = 1
    batch_size: int = 4  # images per step (the 0.005 learning rate is scaled to it)
    lr: float = 0.005  # SGD, one recipe for every variant [seed L3364]: torchvision's reference scaled to batch 4
    momentum: float = 0.9  # original
    weight_decay: float = 1e-4  # original
    warmup_iters: int = 50  # linear warm-up (original: min(1000, len(loader)-1))
    lr_steps: tuple = (0.67, 0.9)  # fractions of the epochs (original milestones 16/22 of 26)
    image_size: int = 240  # px, shorter side fed to the detector: the wrist frames' own 240 (320x240). At 160,
    # OMD's 2 cm wide knives and forks shrink to a few pixels: trained on the true boxes of the same 720 frames,
    # unseen mAP50 0.661 at 160 and 0.835 at 240 (bench learning --pipelines, seed 0's IROS'23 frames)
    val_fraction: float = 0.15  # of each object's sweep: one contiguous stretch for best-epoch selection (our choice)
    seed: int = 42  # original
    score_threshold: float = 0.05  # detections below this score are dropped (torchvision's default)
    hue_jitter: float = 0.5  # hue shift range (0-0.5) beyond the seed's augmentation: instances differ in colour
    grayscale: float = 0.3  # probability of a grey training image (our choice)


@dataclass
class LearnConfig:
    # background: after Label the object goes to the learner, a process beside the dialogue (gazeteach/learner.py),
    # and the dialogue goes on to the next object; sequential: Train in the dialogue, the person waits (HRI'23's
    # order; the seed trains offline after the session)
    mode: Literal["background", "sequential"] = "background"
    # a request while a training runs: finish it, then one more on all the data; or restart: stop it at its next
    # step and train on all the data at once. bench teaching seed 0: restart landed no detector before the last
    # object's (every training was superseded), then trained 10 epochs on all 476 images from the start: session
    # 474 s, mAP50 0.602, against finish's 370 s, 0.617 and a model after every object (bench/README.md, teaching)
    coalesce: Literal["finish", "restart"] = "finish"
    # torch threads of the learner process. Chosen on bench teaching seed 0 (real-time, 2 cores): 2 threads gave
    # unseen mAP50 0.617 (0.707 re-scored) against 0.483 (0.574) with 1, the same session wall (370 / 366 s) and
    # person wait; lockstep make demo 339 / 328 s (d4514ad). Sequential Train runs torch's default (2) too, so both
    # modes train with the same numerics (bench/README.md, teaching)
    threads: int = 2
    # lockstep: a training lands on the simulated clock after overhead_s + s_per_image_epoch * images * epochs (the
    # world waits for it then if it is not done), so when a model lands depends on the seeds alone; measured
    # here with one learner thread beside the dialogue (bench teaching)
    overhead_s: float = 8.0
    s_per_image_epoch: float = 0.06
    # the prototype recogniser (gazeteach/prototypes.py), built on the supervisor beside the dialogue; lockstep:
    # it lands proto_overhead_s + proto_s_per_crop * new crops after the request (measured: bench teaching)
    prototypes: bool = True
    # redetection re-scores a trained detector's boxes by the newest prototype bank (prototypes.rescore: the geometric
    # mean of the two scores), where the session has one (bench teaching's rescored_map50, bench/README.md)
    rescore: bool = True
    proto_overhead_s: float = 1.0
    proto_s_per_crop: float = 0.03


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
    learn: LearnConfig = field(default_factory=LearnConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    def copy(self) -> "SessionConfig":
        """An independent copy that remembers which settings were given explicitly."""
        import copy

        return copy.deepcopy(self)

    def update(self, overrides: dict, where: str = "config") -> "SessionConfig":
        """Set what ``overrides`` names ({section: {key: value}}), each value checked; the settings
        it names count as given explicitly (``defaults`` leaves them alone)."""
        return self._apply(overrides, where, keep_explicit=False)

    def defaults(self, overrides: dict, where: str = "config") -> "SessionConfig":
        """A lower layer under what was given explicitly: a scenario's ``session:`` block applies to
        every setting that no config file, manifest or ``--set`` named (the command line wins over a
        scenario's file, which wins over the defaults: DESIGN.md, docs/config.md)."""
        return self._apply(overrides, where, keep_explicit=True)

    @property
    def explicit(self) -> set:
        """(section, key) of every setting given by ``update`` (a file, the manifest, --set)."""
        return self.__dict__.setdefault("_explicit", set())

    def _apply(self, overrides: dict, where: str, keep_explicit: bool) -> "SessionConfig":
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
                if keep_explicit:
                    if (section, k) in self.explicit:
                        continue
                else:
                    self.explicit.add((section, k))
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


LABEL_METHODS, MODELS = get_args(LabelMethod), get_args(Model)


def _choices() -> dict:
    """section.key -> the allowed values, from the fields' Literal types."""
    out = {}
    for f in fields(SessionConfig):
        for name, hint in get_type_hints(f.default_factory).items():
            if getattr(hint, "__origin__", None) is Literal:
                out[f"{f.name}.{name}"] = get_args(hint)
    return out


CHOICES = _choices()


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
