"""Detection data: a COCO dataset's images and boxes (DetectionSet), its checks, and the training augmentation."""

from __future__ import annotations

import math
import os

import numpy as np

from .errors import DatasetError
from .model import _torch, as_rgb


def _check_coco(coco) -> None:
    """Raise DatasetError unless ``coco`` has COCO's shape (what from_coco reads)."""
    if (
        not isinstance(coco, dict)
        or not isinstance(coco.get("images"), list)
        or not isinstance(coco.get("annotations"), list)
        or not isinstance(coco.get("categories", []), list)
        or not all(isinstance(x, dict) for x in coco["images"] + coco["annotations"] + coco.get("categories", []))
        or not all("id" in im and "file_name" in im for im in coco["images"])
        or not all("image_id" in a for a in coco["annotations"])
        or not all("id" in c for c in coco.get("categories", []))
    ):
        raise DatasetError(
            "the COCO file is not a COCO dataset (it needs lists 'images' with id and file_name, "
            "'annotations' with image_id, and 'categories' with id); relabel the session "
            "('gazeteach label DIR')"
        )


class DetectionSet:
    """Images (H, W, 3 uint8; grey ones are repeated into 3 channels) with boxes (x0, y0, x1, y1)
    and 1-based labels, held in memory. ``own``: per image, which of its boxes are the object the
    frame was recorded of (the training crop is chosen on them, _augment); None: every box."""

    def __init__(self, images, boxes, labels, ids=None, own=None):
        images = [as_rgb(im) for im in images]
        self.images, self.boxes, self.labels = images, boxes, labels
        self.ids = ids if ids is not None else list(range(len(images)))
        self.own = own if own is not None else [np.ones(len(b), bool) for b in boxes]

    def __len__(self):
        return len(self.images)

    @staticmethod
    def read_coco(path: str) -> dict:
        """A COCO file from disk, checked: one that is not JSON (cut short, overwritten) or not COCO's
        shape is a DatasetError that names the file and what to do."""
        import json

        try:
            with open(path, "rb") as fh:
                coco = json.loads(fh.read().decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as e:
            raise DatasetError(
                f"{path} is not a readable JSON file ({e}); relabel the session ('gazeteach label DIR')"
            ) from None
        _check_coco(coco)
        return coco

    @staticmethod
    def from_coco(coco: dict, root: str, image_ids=None, max_side: int | None = None) -> "DetectionSet":
        import cv2

        from ..storage import load_rgb

        _check_coco(coco)
        anns: dict[int, list] = {}
        for a in coco["annotations"]:
            anns.setdefault(a["image_id"], []).append(a)
        imgs, boxes, labels, ids, own = [], [], [], [], []
        wanted = None if image_ids is None else set(image_ids)
        from ..storage import StorageError

        cat_ids = {c["id"] for c in coco.get("categories", [])}
        for a in coco["annotations"]:
            bb = a.get("bbox")
            if (
                not isinstance(bb, list)
                or len(bb) != 4
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in bb)
                or bb[2] <= 0
                or bb[3] <= 0
            ):
                raise DatasetError(
                    f"annotation {a.get('id')} of image {a.get('image_id')} has a bad bbox {bb!r} (want "
                    "[x, y, w, h] with w, h > 0); relabel the session ('gazeteach label DIR')"
                )
            if a.get("category_id") not in cat_ids:
                raise DatasetError(
                    f"annotation {a.get('id')} names category {a.get('category_id')!r}, which the "
                    "dataset does not define"
                )
        for im in coco["images"]:
            if wanted is not None and im["id"] not in wanted:
                continue
            try:
                img = load_rgb(os.path.join(root, im["file_name"]))
            except StorageError:
                raise DatasetError(
                    f"image {im['file_name']} (id {im['id']}) is missing or corrupt; remove the frame "
                    "or record the object again"
                ) from None
            s = 1.0
            if max_side and max(img.shape[:2]) > max_side:
                s = max_side / max(img.shape[:2])
                img = cv2.resize(img, (round(img.shape[1] * s), round(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
            b = [
                [
                    a["bbox"][0] * s,
                    a["bbox"][1] * s,
                    (a["bbox"][0] + a["bbox"][2]) * s,
                    (a["bbox"][1] + a["bbox"][3]) * s,
                ]
                for a in anns.get(im["id"], [])
            ]
            imgs.append(img)
            boxes.append(np.array(b, np.float32).reshape(-1, 4))
            labels.append(np.array([a["category_id"] for a in anns.get(im["id"], [])], np.int64))
            own.append(np.array([bool(a.get("own", True)) for a in anns.get(im["id"], [])], bool))
            ids.append(im["id"])
        return DetectionSet(imgs, boxes, labels, ids, own)


def _augment(hue: float = 0.0, grayscale: float = 0.0):
    """Photometric distortion, zoom-out, IoU crop, horizontal flip: the seed's augmentation
    (HRI'23 [seed L3366]; torchvision references' "ssd" policy), from torchvision.transforms.v2.
    ``grayscale`` (probability) and a hue shift (``hue``, 0-0.5 of the colour circle; done by
    _hue_shift) add colour changes beyond it (train.hue_jitter, train.grayscale): instances of a
    class that differ in colour then look alike to the detector.

    The crop is chosen on the frame's own object's boxes (the sample's "own" mask), the other
    taught objects in view are cut wherever it falls (our choice). So a frame's augmented image
    does not change when a later object adds a label to it, and its frozen features are reused
    (featcache). The pipeline takes a dict sample: image, boxes, labels, own."""
    import torch
    from torchvision import tv_tensors
    from torchvision.transforms import v2 as T
    from torchvision.transforms.v2 import functional as F

    class IoUCropOnOwn(T.RandomIoUCrop):
        own: "torch.Tensor | None" = None  # set per sample by _to_targets

        def make_params(self, flat_inputs):
            boxes = next(x for x in flat_inputs if isinstance(x, tv_tensors.BoundingBoxes))
            own = self.own
            if own is None or not bool(own.any()) or bool(own.all()):
                return super().make_params(flat_inputs)
            mine = tv_tensors.wrap(boxes.as_subclass(torch.Tensor)[own], like=boxes)
            p = super().make_params([mine if x is boxes else x for x in flat_inputs])
            if p:  # every box, not only the own ones, is kept or marked by where its centre falls
                b = F.convert_bounding_box_format(
                    boxes.as_subclass(torch.Tensor), boxes.format, tv_tensors.BoundingBoxFormat.XYXY
                )
                cx, cy = 0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])
                x0, y0 = p["left"], p["top"]
                p["is_within_crop_area"] = (x0 < cx) & (cx < x0 + p["width"]) & (y0 < cy) & (cy < y0 + p["height"])
            return p

    extra = [T.RandomGrayscale(p=grayscale)] if grayscale > 0 else []
    crop = IoUCropOnOwn()
    aug = T.Compose(
        [
            T.RandomPhotometricDistort(p=0.5),
            *extra,
            T.RandomZoomOut(fill=(124, 116, 104), side_range=(1.0, 2.0), p=0.3),
            crop,
            T.RandomHorizontalFlip(0.5),
            T.SanitizeBoundingBoxes(labels_getter=lambda s: (s["labels"], s["own"])),
        ]
    )
    aug.hue, aug.crop = min(0.5, hue), crop
    return aug


def _hue_shift(img: np.ndarray, hue: float) -> np.ndarray:
    """The image's hue turned by a uniform random fraction of the colour circle in [-hue, hue]
    (torch's RNG, so a seeded run repeats). OpenCV's HSV conversion: 5 ms less per 213x160 image
    than torchvision's ColorJitter(hue) on this CPU (measured), a quarter of the augmentation."""
    import cv2

    torch, _ = _torch()
    d = int(round((float(torch.rand(())) * 2 - 1) * hue * 180))  # OpenCV's 8-bit hue runs 0..179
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
            own = torch.from_numpy(np.asarray(ds.own[i], bool))
            aug.crop.own = own
            for _ in range(3):  # the crop can leave none of the own boxes; retry, then fall back to the original
                s = aug({"image": img, **t, "own": own})
                if s["own"].any() if own.any() else len(s["boxes"]):
                    img, t = s["image"], s
                    break
            aug.crop.own = None
        imgs.append(img.float() / 255.0)
        tgts.append({"boxes": t["boxes"].as_subclass(torch.Tensor).float(), "labels": t["labels"]})
    return imgs, tgts
