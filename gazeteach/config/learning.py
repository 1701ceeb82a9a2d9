"""The detector's training and the learner beside the dialogue."""

from __future__ import annotations

from typing import Literal

from .base import Model, section, setting


@section
class TrainConfig:
    model: Model = setting(
        "fasterrcnn_lite0",
        doc=(
            "ImageNet EfficientNet-Lite0 + FPN + Faster R-CNN (gazeteach/backbone.py), sized for 2 CPU cores; "
            "fasterrcnn_lite0_x2: twice its FPN channels, RoIAlign samples and box-head RoIs, tighter boxes for "
            "2.5x the training (OMD seed 0, rendered boxes: test mAP75 0.565 -> 0.675, 419 -> 1058 s, measured); "
            "or fcos_lite0, tiny, or one of the seed's torchvision models (MODELS)"
        ),
    )
    transfer: Literal["s", "tlf", "tlu"] = setting(
        "s",
        doc=(
            "the seed's training variants [seed L3279-3280, L3428-3450]: tlf = start from the detector "
            "weights (train.weights), class layers fresh, everything else frozen; tlu = the same start, "
            "everything trains; s = ImageNet backbone (frozen), everything after it from scratch. SimOMD seed "
            "0 (bench learning): S mAP50 .85 in 197 s; TL-U .88 in 698 s; TL-F after the sim pretraining .35 "
            "(measured)"
        ),
    )
    weights: str = setting(
        "pretrain",
        doc=(
            'detector weights for tlf / tlu: "pretrain" = the sim pretraining of this model on irrelevant '
            "objects ('gazeteach pretrain', the seed's COCO-without-the- taught-classes step [seed "
            "L3362-3364]; made on first use and cached), or a local weights file (ours or torchvision's); not "
            "used by s"
        ),
    )
    backbone: Literal["imagenet", "scratch"] = setting(
        "imagenet",
        doc=(
            "imagenet = the backbone starts from the wheel's ImageNet weights (the seed's backbones); scratch "
            "= random (only when asked for)"
        ),
    )
    cache_augmentations: int = setting(
        4,
        ge=0,
        doc=(
            "augmented copies of each image whose frozen layers' output (S: the body's maps; TL-F: the box "
            "head's) is computed once and reused by the epochs; 0 = none, a fresh augmentation every epoch. "
            "S: 197 s vs 415 s, test mAP50 .85 vs .84 (SimOMD seed 0, measured)"
        ),
    )
    epochs: int = setting(10, ge=1, doc="the seed: 26 epochs with pretrained features, best at epoch 3")
    warm_epochs: int = setting(4, ge=1, doc="when a later object warm-starts from the previous model (our choice)")
    warm_start: bool = setting(True, doc="Train after object k starts from the model after object k-1")
    rehearsal_stride: int = setting(
        1,
        ge=1,
        doc=(
            "A warm-started training sees every n-th frame of the objects its start already learned, and "
            "every frame of the new one (equidistant, as the seed thinned its sequences for Table C [seed "
            "L3490], where 50 % of the frames cost 0.2 mAP50 points). Measured on the default scenario's "
            "recorded session (issue 24): stride 2 cut the four Train phases from 194 s to 155-165 s, but "
            "unseen-instance mAP50 fell from 0.545 / 0.514 to 0.502 / 0.395 (train.seed 42 / 1). So every "
            "frame stays the default."
        ),
    )
    batch_size: int = setting(4, ge=1, doc="images per step (the 0.005 learning rate is scaled to it)")
    lr: float = setting(
        0.005,
        gt=0,
        doc=(
            "SGD, one recipe for every variant as the seed [seed L3364]: torchvision's detection reference "
            "(0.02 for batch 16) scaled to batch 4. 0.01 diverged now and then (S on a tiny set, TL-U on "
            "SimOMD; measured)"
        ),
    )
    momentum: float = setting(0.9, ge=0, lt=1, doc="original")
    weight_decay: float = setting(0.0001, ge=0, doc="original")
    warmup_iters: int = setting(50, ge=0, doc="linear warm-up (original: min(1000, len(loader)-1))")
    lr_steps: tuple[float, ...] = setting((0.67, 0.9), doc="fractions of the epochs (original milestones 16/22 of 26)")
    image_size: int = setting(
        240,
        ge=32,
        doc=(
            "px, shorter side fed to the detector: the wrist frames' own 240 (320x240). At 160 OMD's 2 cm "
            "wide knives and forks shrink to a few pixels: a detector trained on the true boxes of the same "
            "720 frames scored unseen mAP50 0.661 at 160 and 0.835 at 240 (bench learning --pipelines, seed "
            "0's IROS'23 frames)"
        ),
    )
    val_fraction: float = setting(
        0.15,
        ge=0,
        lt=1,
        doc=(
            "of each object's sweep: one contiguous stretch for best-epoch selection (not near-duplicates of "
            "training frames, as evenly spaced frames were)"
        ),
    )
    select: Literal["AP", "AP50"] = setting(
        "AP",
        doc=(
            "the validation figure that picks the best epoch (best.pt), ties to the later epoch; the other "
            "breaks ties. AP (COCO's primary, IoU 0.5:0.95): the robot's own held-out views saturate AP50 "
            "(SimOMD seed 0, bench learning: epochs 7-10 at val AP50 0.971-0.974, AP 0.626-0.667). Seed 0's "
            "models, measured: SimOMD AP50 picks epoch 7 (test mAP50 / mAP75 0.893 / 0.729, voted), AP "
            "epoch 9 (0.926 / 0.763); OMD seed 0's multiview x2 and lean models pick the same epoch either way"
        ),
    )
    seed: int = setting(42, ge=0, doc="original")
    score_threshold: float = setting(
        0.05, ge=0, le=1, doc="detections below this score are dropped (torchvision's default)"
    )
    box_vote: float = setting(
        0.5,
        ge=0,
        le=1,
        doc=(
            "IoU: a Faster R-CNN's kept box becomes the score-weighted mean of its class's boxes that overlap "
            "it this much, the ones NMS would drop (box voting, Gidaris & Komodakis ICCV 2015, at their 0.5); "
            "0 = torchvision's NMS alone. At inference only: nothing in the training changes. OMD seed 0's "
            "multiview frames, test mAP50 / mAP75: x2 0.878 / 0.594 -> 0.887 / 0.725, lean 0.825 / 0.459 -> "
            "0.823 / 0.604 (the same trained models; 0.45-0.75 measured, 0.5 as good as any)"
        ),
    )
    test_flip: bool = setting(
        False,
        doc=(
            "a Faster R-CNN also detects on the mirrored image and the two passes' boxes are merged by one "
            "NMS and vote (test-time augmentation; the validation that picks the epoch does not flip). Off: "
            "on every seed-0 model measured it trades mAP50 on the old classes for mAP75 on OMD's. Voted at "
            "0.5, test mAP50 / mAP75 off -> on: SimOMD (bench learning, imperfect) epochs 7 / 9 / 10 "
            "0.893 / 0.729 -> 0.875 / 0.736, 0.926 / 0.763 -> 0.914 / 0.787, 0.928 / 0.774 -> 0.917 / 0.803; "
            "OMD's multiview frames x2 0.887 / 0.725 -> 0.888 / 0.742, lean 0.823 / 0.604 -> 0.841 / 0.662; "
            "a 640x480 redetection 61 -> 110 ms (lean), 73 -> 140 ms (x2)"
        ),
    )
    hue_jitter: float = setting(
        0.5,
        ge=0,
        le=0.5,
        doc=(
            "colour augmentation beyond the seed's: hue shift range (0-0.5). Instances of a class differ in "
            "colour: SimOMD 4 classes, pretrained: test AP50 0.52 -> 0.56 with 0.5 / 0.3 (measured); 0 / 0 is "
            "the seed's augmentation"
        ),
    )
    grayscale: float = setting(0.3, ge=0, le=1, doc="probability of a grey training image (our choice)")


@section
class LearnConfig:
    mode: Literal["background", "sequential"] = setting(
        "background",
        doc=(
            "background: after Label the object is handed to the learner, a process of its own beside the "
            "dialogue (Learn In Background, a Parallel at the root), and the dialogue goes on to the next "
            "object; Await Training waits for the last training at the end. sequential: Train in the "
            "dialogue, the person waits for it (HRI'23's order; the seed trains offline after the session). "
            "bench teaching compares the two"
        ),
    )
    coalesce: Literal["finish", "restart"] = setting(
        "finish",
        doc=(
            "a request while a training runs: finish it, then train once more on everything (finish); or stop "
            "it at its next step and train on everything at once (restart). bench teaching seed 0 "
            "(`--variants restart`): restart superseded every training until the last object's, which then "
            "trained 10 epochs on all 476 images from the start, so no detector landed before the end; its "
            "session took 474 s for mAP50 0.602, finish 370 s for 0.617 with a model after every object"
        ),
    )
    threads: int = setting(
        2,
        ge=1,
        doc=(
            "torch threads of the learner process. Chosen on bench teaching seed 0 at the real-time pace: "
            "with 2 the session took 370 s (1: 366 s), the person waited as little (median 0.11 s / 0.14 s) "
            "and the last detector scored unseen mAP50 0.617 (1: 0.483); sequential Train runs on torch's "
            "default of 2 as well, so both modes train with the same numerics. 1 leaves the supervisor a "
            "core; on 2 cores it bought no shorter session (lockstep `make demo` at d4514ad: 328 s with 1, "
            "339 s with 2). Seeds 1 and 2: bench/README.md, teaching"
        ),
    )
    overhead_s: float = setting(
        8.0,
        ge=0,
        doc=(
            "s, lockstep only: a training lands on the simulated clock `overhead_s + s_per_image_epoch * "
            "images * epochs` after it started, and the world waits for it then if it is not done, so when a "
            "model lands depends on the seeds alone. The free-running and real-time paces land a model when "
            "it is trained"
        ),
    )
    s_per_image_epoch: float = setting(
        0.06,
        ge=0,
        doc=(
            "s per training image and epoch, lockstep only (above); one learner thread beside the dialogue "
            "took 0.03-0.1 s here depending on the load. `make demo` alone (d4514ad): its four trainings are "
            "modelled at 78 / 64 / 92 / 122 s and took 65 / 56 / 69 / 95 s with 1 thread, 70 / 62 / 83 / 84 s "
            "with 2: pessimistic, so the world seldom waits for a training, and a model held back until its "
            "modelled time costs no wall time once the tree only waits for it (the fast-forward, "
            "ARCHITECTURE.md)"
        ),
    )
    prototypes: bool = setting(
        True,
        doc=(
            "build the prototype recogniser of every object so far as soon as it is handed over (Learn "
            "Prototypes), in seconds: the robot recognises it before any training"
        ),
    )
    rescore: bool = setting(
        True,
        doc=(
            "redetection (Detect, `gazeteach detect DIR`) re-scores a trained detector's boxes by the newest "
            "prototype bank: each score becomes the geometric mean of the detector's and the bank's (the mean "
            "cosine to the class's 3 nearest bank crops). The report gives the unseen-instance mAP both ways; "
            "bench teaching's `rescored_map50` is the measure (bench/README.md, teaching); bench learning --pipelines "
            "gives both (OMD multiview, x2, seeds 0-2: unseen mAP50 0.862 / 0.861 / 0.862 alone, 0.871 / 0.877 / 0.885 "
            "re-scored; bench/README.md)"
        ),
    )
    proto_overhead_s: float = setting(
        1.0,
        ge=0,
        doc=(
            "s, lockstep only: the prototype bank lands `proto_overhead_s + proto_s_per_crop * new crops` "
            "after the request"
        ),
    )
    proto_s_per_crop: float = setting(
        0.03,
        ge=0,
        doc=("s per crop pooled (about 45 per object: every 3rd labelled frame), lockstep only"),
    )
