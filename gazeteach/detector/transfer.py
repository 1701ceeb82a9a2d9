"""Transfer learning: which layers train under each ``train.transfer`` variant, and the detector
weights it starts from."""

from __future__ import annotations

from ..config import TrainConfig
from .errors import WeightsError
from .model import _torch


def class_layer_prefixes(model) -> tuple[str, ...]:
    """The last classification layers, which TL-F re-initialises and trains [seed L3279-3280]:
    Faster R-CNN's box predictor (class scores and the per-class box regression), the
    classification convolution of FCOS / RetinaNet, SSD's classification head."""
    from torchvision.models import detection as D

    if isinstance(model, D.FasterRCNN):
        return ("roi_heads.box_predictor.",)
    if isinstance(model, (D.FCOS, D.RetinaNet)):
        return ("head.classification_head.cls_logits.",)
    if isinstance(model, D.SSD):
        return ("head.classification_head.",)
    raise ValueError(f"no class layers known for {type(model).__name__}")


def imagenet_prefixes(model) -> tuple[str, ...]:
    """The layers that come from ImageNet: the EfficientNet-Lite body (frozen in S). The other
    models have no ImageNet weights here (nor a body built with train.backbone=scratch), so S
    trains all of them."""
    from ..backbone import BackboneFPN

    bb = getattr(model, "backbone", None)
    return ("backbone.body.",) if isinstance(bb, BackboneFPN) and bb.imagenet else ()


def apply_transfer(model, transfer: str) -> dict:
    """Freeze what the training variant freezes (``requires_grad``); returns the counts."""
    if transfer not in ("tlf", "tlu", "s"):
        raise ValueError(f"train.transfer {transfer!r}: use tlf, tlu or s")
    cls = class_layer_prefixes(model)
    body = imagenet_prefixes(model)
    frozen = 0
    for n, p in model.named_parameters():
        train = (
            n.startswith(cls)
            if transfer == "tlf"
            else True
            if transfer == "tlu"
            else not n.startswith(body)
            if body
            else True
        )
        p.requires_grad_(train)
        frozen += not train
    return {"transfer": transfer, "frozen": frozen, "trainable": sum(1 for p in model.parameters() if p.requires_grad)}


def load_detector_weights(model, path: str) -> dict:
    """Detector weights for TL-F / TL-U from a local file (a gazeteach checkpoint, a torchvision
    state dict, or a torchvision references checkpoint {"model": ...}): every tensor with the same
    name and shape is loaded except the class layers, which keep their fresh initialisation (the
    seed re-initialises them). Raises WeightsError when the file does not hold this
    architecture."""
    torch, _ = _torch()
    try:
        raw = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise WeightsError(f"weights file {path} does not exist") from None
    except Exception as e:
        raise WeightsError(f"cannot read weights file {path}: {e}") from None
    sd = raw.get("state_dict") or raw.get("model") or raw if isinstance(raw, dict) else None
    if not isinstance(sd, dict) or not sd:
        raise WeightsError(f"{path} holds no state dict (a dict of tensors, or one under 'state_dict' / 'model')")
    own = model.state_dict()
    cls = class_layer_prefixes(model)
    wanted = [k for k in own if not k.startswith(cls)]
    loaded = {
        k: v
        for k, v in sd.items()
        if k in own and not k.startswith(cls) and hasattr(v, "shape") and tuple(v.shape) == tuple(own[k].shape)
    }
    if len(loaded) < 0.9 * len(wanted):
        example = next(iter(sd), "?")
        raise WeightsError(
            f"{path} does not fit this model: it matches {len(loaded)} of its {len(wanted)} tensors "
            f"outside the class layers (the file has {len(sd)} tensors, e.g. {example!r}); "
            "train.model must be the architecture the weights were trained for"
        )
    own.update(loaded)
    model.load_state_dict(own)
    return {"loaded": len(loaded), "fresh": len(own) - len(loaded)}


def warm_start(model, path: str) -> list[str]:
    """Load a previous checkpoint into a model with as many or more classes: equal-shape tensors
    are copied; the Faster R-CNN box predictor keeps the old classes' rows (classes are appended
    in teaching order, so old ids stay valid) and the new rows keep their fresh initialisation.
    Returns the names of tensors that were only partly or not at all copied."""
    torch, _ = _torch()
    old = torch.load(path, map_location="cpu", weights_only=False)["state_dict"]
    new = model.state_dict()
    partial = []
    for k, v in new.items():
        o = old.get(k)
        if o is None:
            partial.append(k)
        elif o.shape == v.shape:
            new[k] = o
        elif (
            k.startswith("roi_heads.box_predictor.")
            and o.ndim == v.ndim
            and o.shape[1:] == v.shape[1:]
            and o.shape[0] < v.shape[0]
        ):
            v = v.clone()
            v[: o.shape[0]] = o
            new[k] = v
            partial.append(k)
        else:
            partial.append(k)
    model.load_state_dict(new)
    return partial


def detector_weights(cfg: TrainConfig, provider=None, job=None, log=lambda s: None) -> str | None:
    """The weights file TL-F / TL-U start from: ``cfg.weights`` itself, or for "pretrain" what
    the application's ``provider(model, image_size, job=, log=)`` makes (the sim pretraining:
    the library does not know the simulator). None for S."""
    if cfg.transfer == "s":
        return None
    if cfg.weights == "pretrain":
        if provider is None:
            raise WeightsError(
                "train.weights=pretrain needs the pretraining that 'gazeteach teach' / 'train' / 'bench' "
                "provide; elsewhere pass a weights file (train.weights=FILE) or use train.transfer=s"
            )
        return provider(cfg.model, cfg.image_size, job=job, log=log)
    if not cfg.weights:
        raise WeightsError(
            f"train.transfer={cfg.transfer} needs detector weights (train.weights=pretrain or a file); "
            "train.transfer=s trains the heads from scratch on the ImageNet backbone"
        )
    return cfg.weights
