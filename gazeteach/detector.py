"""Detector training and evaluation on torchvision's detection API.

Models (all built with weights=None, weights_backbone=None: nothing is downloaded):
  tiny                      a 5-stage conv backbone (stride 16, 128 ch) under torchvision's
                            FasterRCNN; trains in minutes on a 2-core CPU (default in the sim)
  ssdlite320                ssdlite320_mobilenet_v3_large
  fasterrcnn_mobilenet_320  fasterrcnn_mobilenet_v3_large_320_fpn (the seed's mobile model)
  fasterrcnn_mobilenet      fasterrcnn_mobilenet_v3_large_fpn
  fasterrcnn_resnet50       fasterrcnn_resnet50_fpn (the seed's main model; GPU)
  fcos_resnet50             fcos_resnet50_fpn
  retinanet_resnet50        retinanet_resnet50_fpn
  ssd300_vgg16              ssd300_vgg16
(the seed's six torchvision models [seed-pipeline §3.5], plus tiny and ssdlite320).

Transfer learning (``train.weights``: a local checkpoint, ours or torchvision's): every tensor
whose name and shape match is loaded, the layers that depend on the number of classes stay
freshly initialised, and with ``train.freeze_features`` the backbone (and FPN) is frozen, as
the seed's TL-F [seed L3279-3280]; the RPN and box heads train.
Evaluation is COCO bbox AP via faster-coco-eval.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict

import numpy as np

from .config import MODELS, TrainConfig  # noqa: F401 (MODELS: one list for the config check and the builder)
from .storage import atomic_write_bytes, atomic_write_json



class DatasetError(ValueError):
    """A dataset that cannot be trained on or evaluated; the message names the file and the fix."""


class WeightsError(ValueError):
    """A weights file that does not fit the model."""


class TrainingError(RuntimeError):
    """Training stopped (out of memory, diverged); the checkpoints written so far are kept."""


def _torch():
    import torch
    import torchvision
    return torch, torchvision


def build_model(name: str, num_classes: int, image_size: int):
    """num_classes includes the background class 0."""
    torch, tv = _torch()
    from torchvision.models import detection as D
    if name == "tiny":
        from torch import nn
        from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
        from torchvision.models.detection.rpn import AnchorGenerator
        from torchvision.ops import MultiScaleRoIAlign

        def block(i, o, s):
            return nn.Sequential(nn.Conv2d(i, o, 3, s, 1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True))
        backbone = nn.Sequential(block(3, 24, 2), block(24, 32, 1), block(32, 48, 2), block(48, 48, 1),
                                 block(48, 96, 2), block(96, 96, 1), block(96, 128, 2), block(128, 128, 1))
        backbone.out_channels = 128
        anchors = AnchorGenerator(sizes=((16, 32, 64, 128, 192),), aspect_ratios=((0.5, 1.0, 2.0),))
        pool = MultiScaleRoIAlign(featmap_names=["0"], output_size=7, sampling_ratio=2)
        return D.FasterRCNN(backbone, num_classes=None, rpn_anchor_generator=anchors, box_roi_pool=pool,
                            box_head=TwoMLPHead(128 * 49, 256), box_predictor=FastRCNNPredictor(256, num_classes),
                            min_size=image_size, max_size=int(image_size * 4 / 3) + 1,
                            rpn_pre_nms_top_n_train=300, rpn_post_nms_top_n_train=150,
                            rpn_pre_nms_top_n_test=150, rpn_post_nms_top_n_test=50,
                            box_batch_size_per_image=64, box_detections_per_img=20)
    if name == "ssdlite320":
        return D.ssdlite320_mobilenet_v3_large(weights=None, weights_backbone=None, num_classes=num_classes)
    if name == "fasterrcnn_mobilenet_320":
        return D.fasterrcnn_mobilenet_v3_large_320_fpn(weights=None, weights_backbone=None, num_classes=num_classes,
                                                       rpn_pre_nms_top_n_train=300, rpn_post_nms_top_n_train=150,
                                                       box_batch_size_per_image=128)
    if name == "fasterrcnn_mobilenet":
        return D.fasterrcnn_mobilenet_v3_large_fpn(weights=None, weights_backbone=None, num_classes=num_classes)
    if name == "fasterrcnn_resnet50":
        return D.fasterrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=num_classes)
    if name == "fcos_resnet50":
        return D.fcos_resnet50_fpn(weights=None, weights_backbone=None, num_classes=num_classes)
    if name == "retinanet_resnet50":
        return D.retinanet_resnet50_fpn(weights=None, weights_backbone=None, num_classes=num_classes)
    if name == "ssd300_vgg16":
        return D.ssd300_vgg16(weights=None, weights_backbone=None, num_classes=num_classes)
    raise ValueError(f"unknown model {name!r}; choose one of {', '.join(MODELS)}")


class DetectionSet:
    """Images (H, W, 3 uint8) with boxes (x0, y0, x1, y1) and 1-based labels, held in memory."""

    def __init__(self, images, boxes, labels, ids=None):
        self.images, self.boxes, self.labels = images, boxes, labels
        self.ids = ids if ids is not None else list(range(len(images)))

    def __len__(self):
        return len(self.images)

    @staticmethod
    def from_coco(coco: dict, root: str, image_ids=None, max_side: int | None = None) -> "DetectionSet":
        from .storage import load_rgb
        import cv2
        if (not isinstance(coco, dict) or not isinstance(coco.get("images"), list)
                or not isinstance(coco.get("annotations"), list) or not isinstance(coco.get("categories", []), list)
                or not all(isinstance(x, dict) for x in coco["images"] + coco["annotations"] + coco.get("categories", []))
                or not all("id" in im and "file_name" in im for im in coco["images"])
                or not all("image_id" in a for a in coco["annotations"])
                or not all("id" in c for c in coco.get("categories", []))):
            raise DatasetError("the COCO file is not a COCO dataset (it needs lists 'images' with id and file_name, "
                               "'annotations' with image_id, and 'categories' with id); relabel the session "
                               "('gazeteach label DIR')")
        anns: dict[int, list] = {}
        for a in coco["annotations"]:
            anns.setdefault(a["image_id"], []).append(a)
        imgs, boxes, labels, ids = [], [], [], []
        wanted = None if image_ids is None else set(image_ids)
        from .storage import StorageError
        cat_ids = {c["id"] for c in coco.get("categories", [])}
        for a in coco["annotations"]:
            bb = a.get("bbox")
            if (not isinstance(bb, list) or len(bb) != 4 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in bb)
                    or bb[2] <= 0 or bb[3] <= 0):
                raise DatasetError(f"annotation {a.get('id')} of image {a.get('image_id')} has a bad bbox {bb!r} (want "
                                   "[x, y, w, h] with w, h > 0); relabel the session ('gazeteach label DIR')")
            if a.get("category_id") not in cat_ids:
                raise DatasetError(f"annotation {a.get('id')} names category {a.get('category_id')!r}, which the "
                                   "dataset does not define")
        for im in coco["images"]:
            if wanted is not None and im["id"] not in wanted:
                continue
            try:
                img = load_rgb(os.path.join(root, im["file_name"]))
            except StorageError:
                raise DatasetError(f"image {im['file_name']} (id {im['id']}) is missing or corrupt; remove the frame "
                                   "or record the object again") from None
            s = 1.0
            if max_side and max(img.shape[:2]) > max_side:
                s = max_side / max(img.shape[:2])
                img = cv2.resize(img, (round(img.shape[1] * s), round(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
            b = [[a["bbox"][0] * s, a["bbox"][1] * s, (a["bbox"][0] + a["bbox"][2]) * s, (a["bbox"][1] + a["bbox"][3]) * s]
                 for a in anns.get(im["id"], [])]
            imgs.append(img)
            boxes.append(np.array(b, np.float32).reshape(-1, 4))
            labels.append(np.array([a["category_id"] for a in anns.get(im["id"], [])], np.int64))
            ids.append(im["id"])
        return DetectionSet(imgs, boxes, labels, ids)


def _augment(hue: float = 0.0, grayscale: float = 0.0):
    """Photometric distortion, zoom-out, IoU crop, horizontal flip: the seed's augmentation
    (HRI'23 [seed L3366]; torchvision references' "ssd" policy), from torchvision.transforms.v2.
    ``grayscale`` (probability) and a hue shift (``hue``, 0-0.5 of the colour circle; done by
    _hue_shift) add colour changes beyond it (train.hue_jitter, train.grayscale): instances of a
    class that differ in colour then look alike to the detector."""
    from torchvision.transforms import v2 as T
    extra = [T.RandomGrayscale(p=grayscale)] if grayscale > 0 else []
    aug = T.Compose([T.RandomPhotometricDistort(p=0.5), *extra,
                     T.RandomZoomOut(fill=(124, 116, 104), side_range=(1.0, 2.0), p=0.3),
                     T.RandomIoUCrop(), T.RandomHorizontalFlip(0.5), T.SanitizeBoundingBoxes()])
    aug.hue = min(0.5, hue)
    return aug


def _hue_shift(img: np.ndarray, hue: float) -> np.ndarray:
    """The image's hue turned by a uniform random fraction of the colour circle in [-hue, hue]
    (torch's RNG, so a seeded run repeats). OpenCV's HSV conversion: 5 ms less per 213x160 image
    than torchvision's ColorJitter(hue) on this CPU (measured), a quarter of the augmentation."""
    import cv2
    torch, _ = _torch()
    d = int(round((float(torch.rand(())) * 2 - 1) * hue * 180))     # OpenCV's 8-bit hue runs 0..179
    if d == 0:
        return img
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + d) % 180).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def _to_targets(ds: DetectionSet, idx, aug):
    torch, _ = _torch()
    from torchvision import tv_tensors
    imgs, tgts = [], []
    for i in idx:
        im = ds.images[i]
        if aug is not None and getattr(aug, "hue", 0) > 0:
            im = _hue_shift(np.ascontiguousarray(im), aug.hue)
        img = tv_tensors.Image(torch.from_numpy(im).permute(2, 0, 1))
        h, w = ds.images[i].shape[:2]
        boxes = tv_tensors.BoundingBoxes(torch.from_numpy(ds.boxes[i]), format="XYXY", canvas_size=(h, w))
        t = {"boxes": boxes, "labels": torch.from_numpy(ds.labels[i])}
        if aug is not None:
            for _ in range(3):   # RandomIoUCrop can leave no box; retry, then fall back to the original
                img2, t2 = aug(img, t)
                if len(t2["boxes"]):
                    img, t = img2, t2
                    break
        imgs.append(img.float() / 255.0)
        tgts.append({"boxes": t["boxes"].as_subclass(torch.Tensor).float(), "labels": t["labels"]})
    return imgs, tgts


def predict(model, images, batch: int = 8, score_threshold: float = 0.05):
    torch, _ = _torch()
    model.eval()
    out = []
    with torch.no_grad():
        for k in range(0, len(images), batch):
            x = [torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1).float() / 255.0 for im in images[k:k + batch]]
            for r in model(x):
                keep = r["scores"] >= score_threshold
                out.append({k2: v[keep].numpy() for k2, v in r.items()})
    return out


def coco_evaluate(ds: DetectionSet, preds, categories: list[dict]) -> dict:
    """COCO bbox metrics (faster-coco-eval): AP, AP50, AP75, AR1/10/100 and per-class AP/AP50."""
    from faster_coco_eval import COCO, COCOeval_faster
    import contextlib
    import io
    images = [{"id": int(i), "width": int(im.shape[1]), "height": int(im.shape[0])} for i, im in zip(ds.ids, ds.images)]
    anns, k = [], 1
    for i, b, l in zip(ds.ids, ds.boxes, ds.labels):
        for bb, ll in zip(b, l):
            anns.append({"id": k, "image_id": int(i), "category_id": int(ll), "iscrowd": 0,
                         "bbox": [float(bb[0]), float(bb[1]), float(bb[2] - bb[0]), float(bb[3] - bb[1])],
                         "area": float((bb[2] - bb[0]) * (bb[3] - bb[1]))})
            k += 1
    dets = []
    for i, p in zip(ds.ids, preds):
        for bb, ll, s in zip(p["boxes"], p["labels"], p["scores"]):
            dets.append({"image_id": int(i), "category_id": int(ll), "score": float(s),
                         "bbox": [float(bb[0]), float(bb[1]), float(bb[2] - bb[0]), float(bb[3] - bb[1])]})
    names = ["AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "AR1", "AR10", "AR100"]
    if not anns:
        return {n: float("nan") for n in names} | {"per_class": {}}
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO({"images": images, "annotations": anns, "categories": categories})
        if not dets:
            return {n: 0.0 for n in names} | {"per_class": {c["name"]: {"AP": 0.0, "AP50": 0.0} for c in categories}}
        dt = gt.loadRes(dets)
        E = COCOeval_faster(gt, dt, "bbox")
        E.evaluate(); E.accumulate(); E.summarize()
    s = E.stats
    out = {"AP": s[0], "AP50": s[1], "AP75": s[2], "AP_small": s[3], "AP_medium": s[4], "AP_large": s[5],
           "AR1": s[6], "AR10": s[7], "AR100": s[8]}
    prec = E.eval["precision"]  # [T, R, K, A, M]: IoU thresholds, 101 recall points, classes, areas, max dets
    rec = E.eval["recall"]      # [T, K, A, M]

    def _mean(a):
        a = np.asarray(a)
        return float(np.mean(a[a > -1])) if (a > -1).any() else float("nan")
    per = {}
    for ki, c in enumerate(E.params.catIds):
        name = next(x["name"] for x in categories if x["id"] == c)
        per[name] = {"AP": _mean(prec[:, :, ki, 0, -1]), "AP50": _mean(prec[0, :, ki, 0, -1]),
                     "AP75": _mean(prec[5, :, ki, 0, -1]), "AR1": _mean(rec[:, ki, 0, 0]),
                     "AR10": _mean(rec[:, ki, 0, 1]), "AR100": _mean(rec[:, ki, 0, 2])}
    out = {k2: float(v) for k2, v in out.items()}
    out["per_class"] = per
    ious = [round(float(t), 2) for t in E.params.iouThrs]
    names_k = [next(x["name"] for x in categories if x["id"] == c) for c in E.params.catIds]
    out["curves"] = {"iou": ious, "recall_points": [round(float(r), 2) for r in E.params.recThrs],
                     "pr50": {n: [float(v) for v in prec[0, :, k, 0, -1]] for k, n in enumerate(names_k)},
                     "ap_vs_iou": [float(np.nanmean([_mean(prec[t, :, k, 0, -1]) for k in range(len(names_k))]))
                                   for t in range(len(ious))],
                     "recall_vs_iou": [float(np.nanmean([_mean(rec[t, k, 0, 2]) for k in range(len(names_k))]))
                                       for t in range(len(ious))]}
    return out


def evaluation_table(m: dict, title: str = "") -> str:
    """Per-class AP50 / AP75 / AP and AR1 / AR10 / AR100 in percent, with the class means (mAP,
    mAR), laid out like the seed's tables."""
    cols = ("AP50", "AP75", "AP", "AR1", "AR10", "AR100")
    per = m.get("per_class", {})
    w = max([len("class")] + [len(n) for n in per])
    lines = ([title] if title else []) + [f"{'class':{w}s} " + " ".join(f"{c:>6s}" for c in cols)]
    for n, v in per.items():
        lines.append(f"{n:{w}s} " + " ".join(f"{100 * v.get(c, float('nan')):6.1f}" for c in cols))
    if per:
        lines.append(f"{'mean':{w}s} " + " ".join(f"{100 * float(np.nanmean([v.get(c, np.nan) for v in per.values()])):6.1f}"
                                                 for c in cols))
    return "\n".join(lines)


def plot_curves(m: dict, path: str, title: str = ""):
    """The seed's three figures in one PNG: precision-recall at IoU 0.5 per class (and mean),
    AP against the IoU threshold, recall against the IoU threshold."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = m.get("curves")
    if not c:
        raise ValueError("no curves in these metrics (nothing was evaluated)")
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    r = np.asarray(c["recall_points"])
    stack = []
    for n, p in c["pr50"].items():
        p = np.asarray(p, float)
        p[p < 0] = np.nan
        stack.append(p)
        ax[0].plot(r, p, lw=1, label=n)
    if stack:
        ax[0].plot(r, np.nanmean(stack, axis=0), "k", lw=2.5, label="mean")
    ax[0].set(xlabel="recall", ylabel="precision", title="precision-recall, IoU 0.5", ylim=(0, 1.02))
    ax[0].legend(fontsize=6, ncol=2)
    ax[1].plot(c["iou"], c["ap_vs_iou"], "o-")
    ax[1].set(xlabel="IoU threshold", ylabel="mAP", title="AP vs IoU", ylim=(0, 1))
    ax[2].plot(c["iou"], c["recall_vs_iou"], "o-", color="C2")
    ax[2].set(xlabel="IoU threshold", ylabel="mAR100", title="recall vs IoU", ylim=(0, 1))
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _is_feature(name: str) -> bool:
    """The feature layers frozen by TL-F: the backbone (with its FPN) of every torchvision detector."""
    return name.startswith("backbone.")


def load_pretrained(model, path: str, freeze_features: bool = True) -> dict:
    """Transfer learning from a local weights file (a gazeteach checkpoint, a torchvision
    state dict, or a torchvision references checkpoint {"model": ...}): tensors with the same
    name and shape are loaded; the class-count layers keep their fresh initialisation; with
    ``freeze_features`` the backbone stops training. Raises WeightsError when the file does not
    hold this architecture's feature layers."""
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
    feats = [k for k in own if _is_feature(k)]
    loaded = {k: v for k, v in sd.items() if k in own and hasattr(v, "shape") and tuple(v.shape) == tuple(own[k].shape)}
    got = sum(1 for k in feats if k in loaded)
    if not feats or got < 0.9 * len(feats):
        example = next(iter(sd), "?")
        raise WeightsError(f"{path} does not fit this model: it matches {got} of its {len(feats)} feature tensors "
                           f"(the file has {len(sd)} tensors, e.g. {example!r}); train.model must be the "
                           "architecture the weights were trained for")
    own.update(loaded)
    model.load_state_dict(own)
    frozen = 0
    if freeze_features:
        for n, p in model.named_parameters():
            if _is_feature(n):
                p.requires_grad_(False)
                frozen += 1
    return {"loaded": len(loaded), "fresh": len(own) - len(loaded), "frozen": frozen}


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
        elif k.startswith("roi_heads.box_predictor.") and o.ndim == v.ndim and o.shape[1:] == v.shape[1:] \
                and o.shape[0] < v.shape[0]:
            v = v.clone()
            v[:o.shape[0]] = o
            new[k] = v
            partial.append(k)
        else:
            partial.append(k)
    model.load_state_dict(new)
    return partial


def train_detector(train: DetectionSet, val: DetectionSet, categories: list[dict], cfg: TrainConfig, out_dir: str,
                   job=None, log=print, init_from: str | None = None, resume: bool = False, progress=None) -> dict:
    """SGD with warm-up and step decay; a checkpoint per epoch (epoch_NNN.pt, and last.pt with
    the optimiser for ``resume``); the best epoch by validation AP50 (then AP) as best.pt.
    ``init_from``: a previous checkpoint to warm-start from (then ``cfg.warm_epochs``);
    ``cfg.weights``: transfer learning from a weights file (load_pretrained).
    ``progress(it, total, loss)``: called every step (a progress bar).
    Returns {"best_epoch", "history", "val": metrics of the best epoch, "model_path", ...}."""
    torch, _ = _torch()
    if len(train) == 0:
        raise DatasetError("there are no training images (no labelled frames); record and label an object first")
    if not categories:
        raise DatasetError("the dataset has no categories")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model = build_model(cfg.model, len(categories) + 1, cfg.image_size)
    epochs = cfg.epochs
    transfer = None
    if init_from:
        warm_start(model, init_from)
        epochs = cfg.warm_epochs
        if cfg.weights and cfg.freeze_features:   # the previous model's features came frozen from the weights: keep them
            for n, p in model.named_parameters():
                if _is_feature(n):
                    p.requires_grad_(False)
    elif cfg.weights:
        transfer = load_pretrained(model, resolve_weights(cfg, job=job, log=log), cfg.freeze_features)
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(1, math.ceil(len(train) / cfg.batch_size))
    total = steps_per_epoch * epochs
    milestones = [int(f * total) for f in cfg.lr_steps]

    def lr_at(it):
        w = min(1.0, (it + 1) / max(1, cfg.warmup_iters))
        return cfg.lr * (0.001 + 0.999 * w) * (0.1 ** sum(it >= m for m in milestones))

    aug = _augment(cfg.hue_jitter, cfg.grayscale)
    os.makedirs(out_dir, exist_ok=True)
    history, best, best_key, it, start = [], None, (-1.0, -1.0), 0, 0
    last_path = os.path.join(out_dir, "last.pt")
    if resume and os.path.exists(last_path):
        ck = torch.load(last_path, map_location="cpu", weights_only=False)
        if ck["meta"]["model"] != cfg.model or ck["meta"]["categories"] != categories:
            raise TrainingError(f"{last_path} is a {ck['meta']['model']} run on other classes; train into a new directory")
        model.load_state_dict(ck["state_dict"])
        opt.load_state_dict(ck["optimizer"])
        history, best, best_key, it, start = ck["history"], ck["best"], tuple(ck["best_key"]), ck["it"], ck["meta"]["epoch"]
        rng = np.random.default_rng(cfg.seed + start)
        log(f"  resuming after epoch {start} of {epochs}")
    if job is not None:
        job.history = history             # read live (the dashboard's loss / AP curve)
    meta = {"model": cfg.model, "categories": categories, "image_size": cfg.image_size, "config": asdict(cfg)}
    frozen_bn = [m for n, m in model.named_modules() if _is_feature(n + ".") and isinstance(m, torch.nn.BatchNorm2d)
                 and not any(p.requires_grad for p in m.parameters())]
    for epoch in range(start, epochs):
        model.train()
        for m in frozen_bn:          # frozen features keep their batch-norm statistics too (TL-F)
            m.eval()
        order = rng.permutation(len(train))
        t0, losses = time.time(), []
        try:
            for k in range(steps_per_epoch):
                if job is not None:
                    job.check()
                idx = order[k * cfg.batch_size:(k + 1) * cfg.batch_size]
                imgs, tgts = _to_targets(train, idx, aug)
                imgs = [im.to(device) for im in imgs]
                tgts = [{kk: v.to(device) for kk, v in t.items()} for t in tgts]
                for g in opt.param_groups:
                    g["lr"] = lr_at(it)
                loss_dict = model(imgs, tgts)
                loss = sum(loss_dict.values())
                if not torch.isfinite(loss):
                    raise TrainingError(f"training diverged at epoch {epoch + 1} (loss {loss.item()}); lower train.lr. "
                                        f"The checkpoints of the epochs before are kept in {out_dir}")
                opt.zero_grad()
                loss.backward()
                opt.step()
                losses.append(loss.item())
                it += 1
                if job is not None:
                    job.progress = it / total
                    job.status = f"epoch {epoch + 1}/{epochs} loss {np.mean(losses):.3f}"
                if progress is not None:
                    progress(it, total, float(np.mean(losses)))
        except (torch.OutOfMemoryError, MemoryError) as e:
            raise TrainingError(f"out of memory at epoch {epoch + 1} ({type(e).__name__}); lower train.batch_size or "
                                f"train.image_size. The checkpoints of the epochs before are kept in {out_dir} "
                                "(continue with resume)") from None
        val_m = coco_evaluate(val, predict(model, val.images, score_threshold=cfg.score_threshold), categories) if len(val) else {}
        rec = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "seconds": time.time() - t0,
               "val_AP50": val_m.get("AP50"), "val_AP": val_m.get("AP")}
        history.append(rec)
        log(f"  epoch {epoch + 1}/{epochs}  loss {rec['loss']:.3f}  val AP50 {rec['val_AP50'] if rec['val_AP50'] is not None else float('nan'):.3f}  "
            f"({rec['seconds']:.0f} s)")
        ckpt = _state_bytes(model, meta | {"epoch": epoch + 1})
        atomic_write_bytes(os.path.join(out_dir, f"epoch_{epoch + 1:03d}.pt"), ckpt)
        key = (val_m.get("AP50") or 0.0, val_m.get("AP") or 0.0) if val_m else (epoch, 0.0)
        if key >= best_key:
            best_key, best = key, {"epoch": epoch + 1, "val": {k2: v for k2, v in val_m.items() if k2 != "curves"}}
            atomic_write_bytes(os.path.join(out_dir, "best.pt"), ckpt)
        atomic_write_bytes(last_path, _state_bytes(model, meta | {"epoch": epoch + 1},
                                                   optimizer=opt.state_dict(), history=history, best=best,
                                                   best_key=list(best_key), it=it))
    result = {"best_epoch": best["epoch"], "val": best["val"], "history": history,
              "model_path": os.path.join(out_dir, "best.pt"), "device": str(device),
              "train_images": len(train), "val_images": len(val), "warm_start_from": init_from,
              "transfer": transfer, "weights": cfg.weights or None}
    atomic_write_json(os.path.join(out_dir, "metrics.json"), result)
    return result


def resolve_weights(cfg: TrainConfig, job=None, log=lambda s: None) -> str:
    """train.weights: a file, or "pretrain" for the cached pretraining of this model on sim scenes
    of irrelevant objects (``gazeteach pretrain``; made now when missing, minutes, and halted with
    the job)."""
    if cfg.weights == "pretrain":
        from sim.pretrain import pretrained_weights
        return pretrained_weights(cfg.model, cfg.image_size, log=log, job=job)
    return cfg.weights


def _state_bytes(model, meta: dict, **extra) -> bytes:
    import io
    torch, _ = _torch()
    buf = io.BytesIO()
    torch.save({"state_dict": model.state_dict(), "meta": meta, **extra}, buf)
    return buf.getvalue()


def load_model(path: str):
    torch, _ = _torch()
    ck = torch.load(path, map_location="cpu", weights_only=False)
    meta = ck["meta"]
    model = build_model(meta["model"], len(meta["categories"]) + 1, meta["image_size"])
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, meta
