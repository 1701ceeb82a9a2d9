import os

import numpy as np
import torch

from gazeteach.config import TrainConfig
from gazeteach.detector import DetectionSet, build_model, coco_evaluate, load_model, predict, train_detector, warm_start

CATS = [{"id": 1, "name": "red"}, {"id": 2, "name": "blue"}]


def _synthetic(n, seed):
    rng = np.random.default_rng(seed)
    imgs, boxes, labels = [], [], []
    for k in range(n):
        img = np.full((96, 128, 3), 200, np.uint8)
        w, h = rng.integers(24, 48, 2)
        x, y = rng.integers(0, 128 - w), rng.integers(0, 96 - h)
        c = 1 + k % 2
        img[y:y + h, x:x + w] = (220, 30, 30) if c == 1 else (30, 30, 220)
        imgs.append(img)
        boxes.append(np.array([[x, y, x + w, y + h]], np.float32))
        labels.append(np.array([c]))
    return DetectionSet(imgs, boxes, labels)


def test_coco_evaluation_of_perfect_and_empty_predictions():
    ds = _synthetic(6, 0)
    perfect = [{"boxes": b, "labels": l, "scores": np.ones(len(l))} for b, l in zip(ds.boxes, ds.labels)]
    m = coco_evaluate(ds, perfect, CATS)
    assert m["AP50"] == 1.0 and m["AP"] == 1.0 and m["per_class"]["red"]["AP50"] == 1.0
    empty = [{"boxes": np.zeros((0, 4)), "labels": np.zeros(0, int), "scores": np.zeros(0)} for _ in ds.images]
    assert coco_evaluate(ds, empty, CATS)["AP50"] == 0.0


def test_training_learns_and_checkpoints(tmp_path):
    torch.set_num_threads(2)
    cfg = TrainConfig(epochs=6, image_size=96, batch_size=4, warmup_iters=10)
    res = train_detector(_synthetic(32, 1), _synthetic(8, 2), CATS, cfg, str(tmp_path), log=lambda s: None)
    h = res["history"]
    assert h[-1]["loss"] < h[0]["loss"]
    assert sorted(os.listdir(tmp_path)) == ["best.pt"] + [f"epoch_{k:03d}.pt" for k in range(1, 7)] + ["metrics.json"]
    model, meta = load_model(res["model_path"])
    assert meta["categories"] == CATS
    assert len(predict(model, _synthetic(2, 3).images)) == 2


def test_warm_start_keeps_old_classes(tmp_path):
    old = build_model("tiny", 3, 96)
    torch.save({"state_dict": old.state_dict(), "meta": {}}, tmp_path / "old.pt")
    new = build_model("tiny", 4, 96)
    partial = warm_start(new, str(tmp_path / "old.pt"))
    assert set(partial) == {"roi_heads.box_predictor.cls_score.weight", "roi_heads.box_predictor.cls_score.bias",
                            "roi_heads.box_predictor.bbox_pred.weight", "roi_heads.box_predictor.bbox_pred.bias"}
    o, n = old.state_dict(), new.state_dict()
    assert torch.equal(n["roi_heads.box_predictor.cls_score.weight"][:3], o["roi_heads.box_predictor.cls_score.weight"])
    assert torch.equal(n["roi_heads.box_predictor.bbox_pred.weight"][:12], o["roi_heads.box_predictor.bbox_pred.weight"])
    assert torch.equal(n["backbone.0.0.weight"], o["backbone.0.0.weight"])
