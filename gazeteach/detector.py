"""Detector training and evaluation on torchvision's detection API.

Models (all built with weights=None, weights_backbone=None: nothing is downloaded):
  tiny                      a 5-stage conv backbone (stride 16, 128 ch) under torchvision's
                            FasterRCNN; trains in minutes on a 2-core CPU (default in the sim)
  ssdlite320                ssdlite320_mobilenet_v3_large
  fasterrcnn_mobilenet_320  fasterrcnn_mobilenet_v3_large_320_fpn (the seed's mobile model)
  fasterrcnn_resnet50       fasterrcnn_resnet50_fpn (the seed's main model; GPU)
Evaluation is COCO bbox AP via faster-coco-eval.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict

import numpy as np

from .config import TrainConfig
from .storage import atomic_write_bytes, atomic_write_json

MODELS = ("tiny", "ssdlite320", "fasterrcnn_mobilenet_320", "fasterrcnn_resnet50")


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
    if name == "fasterrcnn_resnet50":
        return D.fasterrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=num_classes)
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
        anns: dict[int, list] = {}
        for a in coco["annotations"]:
            anns.setdefault(a["image_id"], []).append(a)
        imgs, boxes, labels, ids = [], [], [], []
        wanted = None if image_ids is None else set(image_ids)
        for im in coco["images"]:
            if wanted is not None and im["id"] not in wanted:
                continue
            img = load_rgb(os.path.join(root, im["file_name"]))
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


def _augment():
    """Photometric distortion, zoom-out, IoU crop, horizontal flip: the seed's augmentation
    (HRI'23 [seed L3366]; torchvision references' "ssd" policy), from torchvision.transforms.v2."""
    from torchvision.transforms import v2 as T
    return T.Compose([T.RandomPhotometricDistort(p=0.5), T.RandomZoomOut(fill=(124, 116, 104), side_range=(1.0, 2.0), p=0.3),
                      T.RandomIoUCrop(), T.RandomHorizontalFlip(0.5), T.SanitizeBoundingBoxes()])


def _to_targets(ds: DetectionSet, idx, aug):
    torch, _ = _torch()
    from torchvision import tv_tensors
    imgs, tgts = [], []
    for i in idx:
        img = tv_tensors.Image(torch.from_numpy(ds.images[i]).permute(2, 0, 1))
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
    prec = E.eval["precision"]  # [T, R, K, A, M]
    per = {}
    for ki, c in enumerate(E.params.catIds):
        name = next(x["name"] for x in categories if x["id"] == c)
        p_all = prec[:, :, ki, 0, -1]
        p50 = prec[0, :, ki, 0, -1]
        per[name] = {"AP": float(np.mean(p_all[p_all > -1])) if (p_all > -1).any() else float("nan"),
                     "AP50": float(np.mean(p50[p50 > -1])) if (p50 > -1).any() else float("nan")}
    out = {k2: float(v) for k2, v in out.items()}
    out["per_class"] = per
    return out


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
                   job=None, log=print, init_from: str | None = None) -> dict:
    """SGD with warm-up and step decay; a checkpoint per epoch; the best epoch by validation AP50
    (then AP). ``init_from``: a previous checkpoint to warm-start from (then ``cfg.warm_epochs``).
    Returns {"best_epoch", "history", "val": metrics of the best epoch, "model_path"}."""
    torch, _ = _torch()
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model = build_model(cfg.model, len(categories) + 1, cfg.image_size)
    epochs = cfg.epochs
    if init_from:
        warm_start(model, init_from)
        epochs = cfg.warm_epochs
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(1, math.ceil(len(train) / cfg.batch_size))
    total = steps_per_epoch * epochs
    milestones = [int(f * total) for f in cfg.lr_steps]

    def lr_at(it):
        w = min(1.0, (it + 1) / max(1, cfg.warmup_iters))
        return cfg.lr * (0.001 + 0.999 * w) * (0.1 ** sum(it >= m for m in milestones))

    aug = _augment()
    os.makedirs(out_dir, exist_ok=True)
    history, best, best_key, it = [], None, (-1.0, -1.0), 0
    if job is not None:
        job.history = history             # read live (the dashboard's loss / AP curve)
    meta = {"model": cfg.model, "categories": categories, "image_size": cfg.image_size, "config": asdict(cfg)}
    for epoch in range(epochs):
        model.train()
        order = rng.permutation(len(train))
        t0, losses = time.time(), []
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
                raise FloatingPointError(f"training diverged at epoch {epoch + 1} (loss {loss.item()}); lower train.lr")
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            it += 1
            if job is not None:
                job.progress = it / total
                job.status = f"epoch {epoch + 1}/{epochs} loss {np.mean(losses):.3f}"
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
            best_key, best = key, {"epoch": epoch + 1, "val": val_m}
            atomic_write_bytes(os.path.join(out_dir, "best.pt"), ckpt)
    result = {"best_epoch": best["epoch"], "val": best["val"], "history": history,
              "model_path": os.path.join(out_dir, "best.pt"), "device": str(device),
              "train_images": len(train), "val_images": len(val), "warm_start_from": init_from}
    atomic_write_json(os.path.join(out_dir, "metrics.json"), result)
    return result


def _state_bytes(model, meta: dict) -> bytes:
    import io
    torch, _ = _torch()
    buf = io.BytesIO()
    torch.save({"state_dict": model.state_dict(), "meta": meta}, buf)
    return buf.getvalue()


def load_model(path: str):
    torch, _ = _torch()
    ck = torch.load(path, map_location="cpu", weights_only=False)
    meta = ck["meta"]
    model = build_model(meta["model"], len(meta["categories"]) + 1, meta["image_size"])
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, meta
