"""Detector training and evaluation on torchvision's detection API.

Models:
  fasterrcnn_lite0          ImageNet EfficientNet-Lite0 (gazeteach/backbone.py, weights from the PyPI wheel)
                            -> FPN (strides 8/16/32 and a pooled level) -> Faster R-CNN (default), sized
                            for 2 CPU cores (model.LITE_SIZES)
  fasterrcnn_lite0_x2       the same with twice the FPN channels, RoIAlign samples and box-head RoIs:
                            tighter boxes (OMD mAP75 0.565 -> 0.675), 2.5x the training time
  fcos_lite0                the same backbone and FPN -> FCOS
  tiny                      a 5-stage conv backbone (stride 16, 128 ch) under torchvision's
                            FasterRCNN, no ImageNet weights (fast tests)
  ssdlite320                ssdlite320_mobilenet_v3_large
  fasterrcnn_mobilenet_320  fasterrcnn_mobilenet_v3_large_320_fpn (the seed's mobile model)
  fasterrcnn_mobilenet      fasterrcnn_mobilenet_v3_large_fpn
  fasterrcnn_resnet50       fasterrcnn_resnet50_fpn (the seed's main model; GPU)
  fcos_resnet50             fcos_resnet50_fpn
  retinanet_resnet50        retinanet_resnet50_fpn
  ssd300_vgg16              ssd300_vgg16
(the seed's six torchvision models [seed-pipeline §3.5] are built with weights=None,
weights_backbone=None: nothing is downloaded).

Training variants (``train.transfer``), the seed's table of S / TL-U / TL-F [seed L3428-3450]:
  tlf  detector weights loaded (``train.weights``), the last classification layers
       re-initialised, every other layer frozen [seed L3279-3280]
  tlu  the same start, every layer trains
  s    the ImageNet backbone (frozen), every layer after it trained from scratch
Under TL-F the frozen part's output is computed once per image and kept augmentation
(gazeteach/featcache.py). Evaluation is COCO bbox AP via faster-coco-eval.

Inference (model.predict): a Faster R-CNN's NMS votes its boxes (train.box_vote, model.box_vote)
and, with train.test_flip, the mirrored image's boxes are merged in; both travel in the
checkpoint's config.
"""

from __future__ import annotations

from ..config import MODELS
from .checkpoints import checkpoint_meta, load_model
from .data import DetectionSet
from .errors import DatasetError, TrainingError, WeightsError
from .evaluate import coco_evaluate, evaluation_table
from .model import as_rgb, build_model, predict
from .train import predict_cached, train_detector
from .transfer import (
    apply_transfer,
    class_layer_prefixes,
    detector_weights,
    imagenet_prefixes,
    load_detector_weights,
    warm_start,
)

__all__ = [
    "MODELS",
    "DatasetError",
    "DetectionSet",
    "TrainingError",
    "WeightsError",
    "apply_transfer",
    "as_rgb",
    "build_model",
    "checkpoint_meta",
    "class_layer_prefixes",
    "coco_evaluate",
    "detector_weights",
    "evaluation_table",
    "imagenet_prefixes",
    "load_detector_weights",
    "load_model",
    "predict",
    "predict_cached",
    "train_detector",
    "warm_start",
]
