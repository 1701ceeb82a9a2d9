"""Frozen features computed once: how Train saves the work of layers that do not learn.

Two levels, by what the training variant freezes:

- ``roi`` (TL-F [seed L3279-3280]): everything of a Faster R-CNN but its last classification
  layers (``roi_heads.box_predictor``) is frozen. For one augmented image the backbone, FPN,
  RPN, RoI pooling and box head give the same output every epoch, and so does the choice of the
  RoIs a step trains on once the sampling is seeded. So the box-head features of the sampled
  RoIs, their class labels and regression targets are kept, and a step is only the predictor
  and torchvision's ``fastrcnn_loss`` on them.
- ``body`` (S, and the pretraining: the ImageNet body is frozen, FPN, RPN and heads learn): the
  body's feature maps of each augmented image are kept; a step runs the FPN and everything
  after it. Batches hold images of one padded size (torchvision's detection references group
  batches by aspect ratio the same way), so a cached batch is exactly the uncached one.

Both give the same loss as the uncached forward (tests/test_featcache.py). Entries are made once
per image and per kept augmentation (``train.cache_augmentations``); validation images get
eval-mode entries. An entry is keyed by the image's bytes, its boxes and labels, the
augmentation index, the seed and a digest of the frozen tensors, so one cache object can serve
several trainings (the Train phase after each object) and a resumed training rebuilds exactly
what it had. The augmented image depends only on the image and the boxes of the frame's own
object (the crop is chosen on them, detector._augment): a frame that gains a label when a later
object is taught keeps its body maps, and only its target is made again (``retargeted``).
Written by hand: torchvision has no cached-feature training; what runs on the
cached tensors are torchvision's own modules and losses.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
import torch
from torchvision.models.detection.image_list import ImageList
from torchvision.models.detection.roi_heads import fastrcnn_loss


def frozen_digest(model) -> str:
    """A digest of every frozen tensor (parameters that do not train, and all buffers)."""
    h = hashlib.sha1()
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    for n, t in model.state_dict().items():
        if n in trainable:
            continue
        h.update(n.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def image_digest(img: np.ndarray, boxes: np.ndarray, labels: np.ndarray) -> str:
    h = hashlib.sha1(np.ascontiguousarray(img).tobytes())
    h.update(np.asarray(boxes, np.float32).tobytes())
    h.update(np.asarray(labels, np.int64).tobytes())
    h.update(str(img.shape).encode())
    return h.hexdigest()[:20]


def entry_seed(seed: int, digest: str, aug: int) -> int:
    return int(hashlib.sha1(f"{seed}:{digest}:{aug}".encode()).hexdigest()[:12], 16)


class FeatureCache:
    """Cached entries: training ones by (frozen digest, image digest, augmentation, seed),
    evaluation ones by (level, frozen digest, image digest)."""

    def __init__(self):
        self.train: dict[tuple, tuple] = {}
        self.eval: dict[tuple, tuple] = {}
        # body entries by what their augmented image depends on (the image and its own boxes): a frame that
        # gains a label (a later object in view) keeps its maps, only its target is made again
        self.frames: dict[tuple, dict] = {}
        self.computed = self.reused = self.retargeted = 0

    @property
    def nbytes(self) -> int:
        seen: set[int] = set()  # retargeted entries share their maps: each tensor counts once

        def size(x) -> int:
            if isinstance(x, torch.Tensor):
                if x.data_ptr() in seen:
                    return 0
                seen.add(x.data_ptr())
                return x.element_size() * x.numel()
            if isinstance(x, dict):
                return sum(size(v) for v in x.values())
            if isinstance(x, (list, tuple)):
                return sum(size(v) for v in x)
            return 0

        return sum(size(e) for d in (self.train, self.eval) for e in d.values())

    def clear(self):
        self.train.clear()
        self.eval.clear()
        self.frames.clear()


def level(model) -> str | None:
    """ "roi" for a Faster R-CNN whose only trainable layers are the box predictor (TL-F), "body"
    for one whose EfficientNet-Lite body is frozen while the FPN trains (S), else None."""
    from torchvision.models.detection import FasterRCNN

    from .backbone import BackboneFPN

    if not isinstance(model, FasterRCNN):
        return None
    named = list(model.named_parameters())
    if all((not p.requires_grad) == (not n.startswith("roi_heads.box_predictor.")) for n, p in named):
        return "roi"
    if (
        isinstance(model.backbone, BackboneFPN)
        and not any(p.requires_grad for p in model.backbone.body.parameters())
        and any(p.requires_grad for p in model.backbone.fpn.parameters())
    ):
        return "body"
    return None


def supports(model) -> bool:
    return level(model) == "roi"


def _features(model, images):
    """The backbone's maps as GeneralizedRCNN hands them on (a single map becomes level "0")."""
    f = model.backbone(images.tensors)
    return OrderedDict([("0", f)]) if isinstance(f, torch.Tensor) else f


@torch.no_grad()
def roi_entry(model, img: torch.Tensor, target: dict):
    """One augmented image (float [0, 1], C x H x W) in training mode: the sampled RoIs' box-head
    features, their labels and regression targets (what roi_heads hands its predictor)."""
    images, targets = model.transform([img], [target])
    features = _features(model, images)
    proposals, _ = model.rpn(images, features, targets)
    proposals, _, labels, regression_targets = model.roi_heads.select_training_samples(proposals, targets)
    feats = model.roi_heads.box_head(model.roi_heads.box_roi_pool(features, proposals, images.image_sizes))
    return feats, labels[0], regression_targets[0]


def roi_loss(model, entries) -> dict:
    """The box predictor's losses on cached entries, as roi_heads computes them."""
    feats = torch.cat([e[0] for e in entries])
    class_logits, box_regression = model.roi_heads.box_predictor(feats)
    loss_cls, loss_box = fastrcnn_loss(class_logits, box_regression, [e[1] for e in entries], [e[2] for e in entries])
    return {"loss_classifier": loss_cls, "loss_box_reg": loss_box}


@torch.no_grad()
def eval_entry(model, img: torch.Tensor):
    """One image in eval mode: its proposals, their box-head features and the sizes that
    post-processing needs."""
    images, _ = model.transform([img])
    features = _features(model, images)
    proposals, _ = model.rpn(images, features)
    feats = model.roi_heads.box_head(model.roi_heads.box_roi_pool(features, proposals, images.image_sizes))
    return feats, proposals[0], tuple(images.image_sizes[0]), tuple(img.shape[-2:])


@torch.no_grad()
def predict_entry(model, entry) -> dict:
    """Detections of the current predictor on a cached eval entry (same as model(img) in eval)."""
    feats, proposals, size, original = entry
    class_logits, box_regression = model.roi_heads.box_predictor(feats)
    boxes, scores, labels = model.roi_heads.postprocess_detections(class_logits, box_regression, [proposals], [size])
    det = [{"boxes": boxes[0], "scores": scores[0], "labels": labels[0]}]
    return model.transform.postprocess(det, [size], [original])[0]


@torch.no_grad()
def body_entry(model, img: torch.Tensor, target: dict | None = None) -> dict:
    """One (augmented) image through the transform and the frozen body: the feature maps (no
    batch axis), the resized image size, the padded canvas, the resized target."""
    images, targets = model.transform([img], [target] if target is not None else None)
    feats = model.backbone.body(images.tensors)
    return {
        "feats": [f[0] for f in feats],
        "size": tuple(images.image_sizes[0]),
        "canvas": tuple(images.tensors.shape[-2:]),
        "target": targets[0] if targets is not None else None,
        "original": tuple(img.shape[-2:]),
    }


def body_entry_with_target(entry: dict, target: dict) -> dict:
    """A body entry of the same augmented image with another target: the maps are shared, the
    boxes resized as the model's transform resizes them (torchvision's resize_boxes)."""
    from torchvision.models.detection.transform import resize_boxes

    boxes = resize_boxes(target["boxes"], entry["original"], entry["size"])
    return {**entry, "target": {**target, "boxes": boxes}}


def _from_body(model, entries):
    """The FPN on stacked cached body maps (all of one canvas), and the ImageList the RPN and
    heads need (only its shape and sizes are read)."""
    canvas = entries[0]["canvas"]
    if any(e["canvas"] != canvas for e in entries):
        raise ValueError("a batch of cached body features must share one padded size")
    feats = [torch.stack([e["feats"][k] for e in entries]) for k in range(len(entries[0]["feats"]))]
    features = model.backbone.fpn(OrderedDict((str(k), f) for k, f in enumerate(feats)))
    images = ImageList(torch.zeros(1, 1, 1, 1).expand(len(entries), 3, *canvas), [e["size"] for e in entries])
    return features, images


def body_loss(model, entries) -> dict:
    """The losses of a Faster R-CNN forward on cached body maps (as GeneralizedRCNN's)."""
    features, images = _from_body(model, entries)
    targets = [e["target"] for e in entries]
    proposals, rpn_losses = model.rpn(images, features, targets)
    _, det_losses = model.roi_heads(features, proposals, images.image_sizes, targets)
    return {**det_losses, **rpn_losses}


@torch.no_grad()
def body_predict(model, entry) -> dict:
    features, images = _from_body(model, [entry])
    proposals, _ = model.rpn(images, features)
    dets, _ = model.roi_heads(features, proposals, images.image_sizes)
    return model.transform.postprocess(dets, images.image_sizes, [entry["original"]])[0]


def grouped_batches(order, canvas_of, batch_size: int) -> list[list[int]]:
    """Batches in ``order`` whose images share one padded size: each image joins its size's
    open batch, which is emitted when full; the partial ones at the end follow."""
    open_: dict = {}
    out = []
    for i in order:
        b = open_.setdefault(canvas_of(i), [])
        b.append(i)
        if len(b) == batch_size:
            out.append(b)
            open_[canvas_of(i)] = []
    return out + [b for b in open_.values() if b]
