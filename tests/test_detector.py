import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from gazeteach.config import TrainConfig
from gazeteach.detector import (
    DatasetError,
    DetectionSet,
    TrainingError,
    WeightsError,
    apply_transfer,
    build_model,
    coco_evaluate,
    detector_weights,
    evaluation_table,
    load_detector_weights,
    load_model,
    predict,
    train_detector,
    warm_start,
)

from conftest import StopAfter

CATS = [{"id": 1, "name": "red"}, {"id": 2, "name": "blue"}]
# the synthetic classes differ by colour alone, and these tests train the small model from scratch (S on a model
# without ImageNet weights): no colour augmentation, no weights
SCRATCH = {"model": "tiny", "transfer": "s", "weights": "", "hue_jitter": 0.0, "grayscale": 0.0}


def _synthetic(n, seed):
    rng = np.random.default_rng(seed)
    imgs, boxes, labels = [], [], []
    for k in range(n):
        img = np.full((96, 128, 3), 200, np.uint8)
        w, h = rng.integers(24, 48, 2)
        x, y = rng.integers(0, 128 - w), rng.integers(0, 96 - h)
        c = 1 + k % 2
        img[y : y + h, x : x + w] = (220, 30, 30) if c == 1 else (30, 30, 220)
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
    cfg = TrainConfig(epochs=6, image_size=96, batch_size=4, warmup_iters=10, **SCRATCH)
    res = train_detector(_synthetic(32, 1), _synthetic(8, 2), CATS, cfg, str(tmp_path), log=lambda s: None)
    h = res["history"]
    assert h[-1]["loss"] < h[0]["loss"]
    assert sorted(os.listdir(tmp_path)) == (
        ["best.pt"] + [f"epoch_{k:03d}.pt" for k in range(1, 7)] + ["last.pt", "metrics.json"]
    )
    model, meta = load_model(res["model_path"])
    assert meta["categories"] == CATS and meta["epoch"] == res["best_epoch"]
    # best.pt is the best epoch's model: on the validation images it scores what that epoch recorded
    val = _synthetic(8, 2)
    preds = predict(model, val.images, score_threshold=cfg.score_threshold, flip=False)  # as validation: no flip
    m = coco_evaluate(val, preds, CATS)
    assert abs(m["AP50"] - res["val"]["AP50"]) < 0.02 and abs(m["AP"] - res["val"]["AP"]) < 0.02
    # train.select AP: the best validation AP, then AP50, ties to the later epoch
    assert res["best_epoch"] == max(h, key=lambda e: (e["val_AP"], e["val_AP50"], e["epoch"]))["epoch"]


@pytest.mark.parametrize("select,best", [("AP", 3), ("AP50", 2)])
def test_the_best_epoch_is_picked_by_train_select(tmp_path, select, best):
    """Epochs whose validation AP50 saturates while AP still rises (SimOMD seed 0: 0.974 / 0.626 at
    epoch 7, 0.973 / 0.667 at epoch 9): AP picks the later, AP50 the earlier; a tie goes to the later."""
    from gazeteach.detector.train import _Progress, _save_epoch

    meta = {"model": "m", "categories": CATS, "config": {"select": select}}
    net, state = torch.nn.Linear(1, 1), _Progress()
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    vals = [{"AP50": 0.90, "AP": 0.50}, {"AP50": 0.974, "AP": 0.626}, {"AP50": 0.973, "AP": 0.667}]
    picked = []
    for epoch, v in enumerate([*vals, dict(vals[best - 1])]):  # the last epoch ties with the best
        _save_epoch(str(tmp_path), net, opt, meta, state, epoch, v)
        saved = torch.load(tmp_path / "best.pt", weights_only=False)["meta"]["epoch"]
        assert saved == state.best["epoch"]
        picked.append(saved)
    assert picked == [1, 2, best, 4]


def test_a_model_overfits_a_tiny_dataset_and_then_detects_it(tmp_path):
    tiny = _synthetic(8, 5)
    # the default model, heads from scratch on the ImageNet backbone (S)
    cfg = TrainConfig(
        epochs=40,
        image_size=96,
        batch_size=4,
        warmup_iters=10,
        lr_steps=(0.8, 0.95),
        transfer="s",
        hue_jitter=0.0,
        grayscale=0.0,
    )  # AP50 .81-.95 over training seeds 1-4 (measured)
    res = train_detector(tiny, tiny, CATS, cfg, str(tmp_path), log=lambda s: None)
    model, _ = load_model(res["model_path"])
    m = coco_evaluate(tiny, predict(model, tiny.images), CATS)
    print("overfit AP50", m["AP50"], "AP", m["AP"])
    assert m["AP50"] > 0.6


def test_warm_start_keeps_old_classes(tmp_path):
    old = build_model("tiny", 3, 96)
    torch.save({"state_dict": old.state_dict(), "meta": {}}, tmp_path / "old.pt")
    new = build_model("tiny", 4, 96)
    partial = warm_start(new, str(tmp_path / "old.pt"))
    assert set(partial) == {
        "roi_heads.box_predictor.cls_score.weight",
        "roi_heads.box_predictor.cls_score.bias",
        "roi_heads.box_predictor.bbox_pred.weight",
        "roi_heads.box_predictor.bbox_pred.bias",
    }
    o, n = old.state_dict(), new.state_dict()
    assert torch.equal(n["roi_heads.box_predictor.cls_score.weight"][:3], o["roi_heads.box_predictor.cls_score.weight"])
    assert torch.equal(
        n["roi_heads.box_predictor.bbox_pred.weight"][:12], o["roi_heads.box_predictor.bbox_pred.weight"]
    )
    assert torch.equal(n["backbone.0.0.weight"], o["backbone.0.0.weight"])


def test_known_detections_give_the_exact_ap():
    ds = _synthetic(2, 0)  # one box per image, classes red, blue
    b0, b1 = ds.boxes[0][0], ds.boxes[1][0]
    preds = [
        {"boxes": np.array([b0]), "labels": np.array([1]), "scores": np.array([0.9])},  # a hit
        {"boxes": np.array([b1 + 200]), "labels": np.array([2]), "scores": np.array([0.8])},
    ]  # blue: a miss
    m = coco_evaluate(ds, preds, CATS)
    assert m["per_class"]["red"]["AP50"] == 1.0 and m["per_class"]["blue"]["AP50"] == 0.0
    assert m["AP50"] == pytest.approx(0.5)
    # one class, a hit ranked below a false positive: precision 1/2 at recall 1 -> 101-point AP = 0.5
    ds2 = DetectionSet([ds.images[0]], [ds.boxes[0]], [np.array([1])])
    preds2 = [{"boxes": np.array([b0 + 60, b0]), "labels": np.array([1, 1]), "scores": np.array([0.9, 0.8])}]
    m2 = coco_evaluate(ds2, preds2, CATS[:1])
    assert m2["AP50"] == pytest.approx(0.5) and m2["AR1"] == pytest.approx(0.0) and m2["AR10"] == pytest.approx(1.0)
    # a lone hit ranked first, then a false positive: precision 1 up to recall 1 -> AP 1
    preds3 = [{"boxes": np.array([b0, b0 + 60]), "labels": np.array([1, 1]), "scores": np.array([0.9, 0.8])}]
    assert coco_evaluate(ds2, preds3, CATS[:1])["AP50"] == pytest.approx(1.0)
    assert "mean" in evaluation_table(m) and "red" in evaluation_table(m)


def test_curves_plot(tmp_path):
    ds = _synthetic(4, 0)
    perfect = [{"boxes": b, "labels": l, "scores": np.ones(len(l))} for b, l in zip(ds.boxes, ds.labels)]
    m = coco_evaluate(ds, perfect, CATS)
    assert len(m["curves"]["iou"]) == 10 and m["curves"]["ap_vs_iou"][0] == pytest.approx(1.0)
    from bench.plots import plot_curves

    plot_curves(m, str(tmp_path / "c.png"))
    assert os.path.getsize(tmp_path / "c.png") > 5000


def test_resume_continues_from_the_last_epoch(tmp_path):
    cfg = TrainConfig(epochs=3, image_size=96, batch_size=4, warmup_iters=5, **SCRATCH)
    train, val = _synthetic(12, 1), _synthetic(4, 2)

    with pytest.raises(KeyboardInterrupt):
        train_detector(train, val, CATS, cfg, str(tmp_path), job=StopAfter(3 + 3 + 1), log=lambda s: None)
    assert os.path.exists(tmp_path / "epoch_002.pt") and not os.path.exists(tmp_path / "epoch_003.pt")
    first = torch.load(tmp_path / "epoch_001.pt", weights_only=False)["state_dict"]
    res = train_detector(train, val, CATS, cfg, str(tmp_path), resume=True, log=lambda s: None)
    assert [h["epoch"] for h in res["history"]] == [1, 2, 3]
    again = torch.load(tmp_path / "epoch_001.pt", weights_only=False)["state_dict"]
    assert all(torch.equal(first[k], again[k]) for k in first)  # epoch 1 was not trained again


def test_bad_training_input_is_refused_clearly(tmp_path, monkeypatch):
    cfg = TrainConfig(epochs=2, image_size=96, batch_size=4, warmup_iters=5, **SCRATCH)
    with pytest.raises(DatasetError, match="no training images"):
        train_detector(DetectionSet([], [], []), DetectionSet([], [], []), CATS, cfg, str(tmp_path / "e"))
    # a one-class dataset with 3 frames trains
    three = _synthetic(6, 4)
    one = DetectionSet(three.images[::2], three.boxes[::2], three.labels[::2])
    assert train_detector(one, one, CATS[:1], cfg, str(tmp_path / "one"), log=lambda s: None)["best_epoch"] >= 1
    # a corrupt image and a broken annotation name what is wrong
    from gazeteach.storage import atomic_write_bytes, encode_png

    root = tmp_path / "ds"
    (root / "a").mkdir(parents=True)
    atomic_write_bytes(str(root / "a" / "0.png"), encode_png(three.images[0]))
    (root / "a" / "1.png").write_bytes(b"not a png")
    coco = {
        "images": [{"id": 1, "file_name": "a/0.png"}, {"id": 2, "file_name": "a/1.png"}],
        "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 1, 10, 10]}],
        "categories": CATS,
    }
    with pytest.raises(DatasetError, match="a/1.png"):
        DetectionSet.from_coco(coco, str(root))
    coco["annotations"][0]["bbox"] = [1, 1, float("nan"), 10]
    with pytest.raises(DatasetError, match="bad bbox"):
        DetectionSet.from_coco(coco, str(root))
    coco["annotations"][0].update(bbox=[1, 1, 5, 5], category_id=7)
    with pytest.raises(DatasetError, match="category 7"):
        DetectionSet.from_coco(coco, str(root))
    # running out of memory: a clear error, and the epochs before stay on disk
    from torchvision.models.detection import FasterRCNN

    calls = {"n": 0}
    orig = FasterRCNN.forward

    def oom(self, *a, **k):
        calls["n"] += 1
        if calls["n"] > 3:  # epoch 2 of 3 steps each
            raise torch.OutOfMemoryError("CUDA out of memory (simulated)")
        return orig(self, *a, **k)

    monkeypatch.setattr(FasterRCNN, "forward", oom)
    with pytest.raises(TrainingError, match="out of memory at epoch 2") as e:
        train_detector(
            _synthetic(12, 1), DetectionSet([], [], []), CATS, cfg, str(tmp_path / "oom"), log=lambda s: None
        )
    assert "kept" in str(e.value) and os.path.exists(tmp_path / "oom" / "epoch_001.pt")


def test_transfer_learning_loads_all_but_the_class_layers_and_refuses_the_wrong_architecture(tmp_path):
    src = build_model("tiny", 2, 96)
    torch.save({"state_dict": src.state_dict(), "meta": {}}, tmp_path / "objectness.pt")
    dst = build_model("tiny", 5, 96)
    fresh = dst.roi_heads.box_predictor.cls_score.weight.clone()
    info = load_detector_weights(dst, str(tmp_path / "objectness.pt"))
    assert info["fresh"] == 4  # the 4 class-layer tensors stay fresh
    assert torch.equal(dst.state_dict()["backbone.0.0.weight"], src.state_dict()["backbone.0.0.weight"])
    assert torch.equal(dst.roi_heads.box_head.fc6.weight, src.roi_heads.box_head.fc6.weight)
    assert torch.equal(dst.roi_heads.box_predictor.cls_score.weight, fresh)
    same = build_model("tiny", 2, 96)  # same class count: still re-initialised (TL-F)
    before = same.roi_heads.box_predictor.bbox_pred.weight.clone()
    load_detector_weights(same, str(tmp_path / "objectness.pt"))
    assert torch.equal(same.roi_heads.box_predictor.bbox_pred.weight, before)
    other = build_model("ssdlite320", 3, 96)
    torch.save(other.state_dict(), tmp_path / "ssd.pt")
    with pytest.raises(WeightsError, match="does not fit this model"):
        load_detector_weights(build_model("tiny", 3, 96), str(tmp_path / "ssd.pt"))
    with pytest.raises(WeightsError, match="does not exist"):
        load_detector_weights(build_model("tiny", 3, 96), str(tmp_path / "none.pt"))
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(WeightsError, match="cannot read"):
        load_detector_weights(build_model("tiny", 3, 96), str(tmp_path / "junk.pt"))


def _trainable(model) -> set[str]:
    return {n.split(".weight")[0].split(".bias")[0] for n, p in model.named_parameters() if p.requires_grad}


def test_each_training_variant_freezes_exactly_what_the_seed_says():
    m = build_model("fasterrcnn_lite0", 4, 96, load=False)
    apply_transfer(m, "tlf")  # TL-F: only the last classification layers train [seed L3279-3280]
    assert _trainable(m) == {"roi_heads.box_predictor.cls_score", "roi_heads.box_predictor.bbox_pred"}
    apply_transfer(m, "tlu")  # TL-U: everything trains
    assert all(p.requires_grad for p in m.parameters())
    apply_transfer(m, "s")  # S: the ImageNet body is kept, everything after it trains
    groups = {}
    for n, p in m.named_parameters():
        groups.setdefault(n.split(".")[0] + "." + n.split(".")[1], set()).add(p.requires_grad)
    assert groups == {
        "backbone.body": {False},
        "backbone.fpn": {True},
        "rpn.head": {True},
        "roi_heads.box_head": {True},
        "roi_heads.box_predictor": {True},
    }
    f = build_model("fcos_lite0", 4, 96, load=False)
    apply_transfer(f, "tlf")
    assert _trainable(f) == {"head.classification_head.cls_logits"}
    with pytest.raises(ValueError, match="tlf, tlu or s"):
        apply_transfer(f, "frozen")


def test_tlf_and_tlu_need_detector_weights_and_say_where_they_come_from(tmp_path):
    from gazeteach.config import TrainConfig as TC

    with pytest.raises(WeightsError, match="needs the pretraining"):
        detector_weights(TC(transfer="tlf", weights="pretrain"))
    with pytest.raises(WeightsError, match="needs detector weights"):
        detector_weights(TC(transfer="tlu", weights=""))
    assert detector_weights(TC(transfer="s", weights="pretrain")) is None
    assert (
        detector_weights(TC(transfer="tlf", weights="pretrain"), lambda m, s, job=None, log=None: f"{m}-{s}.pt")
        == f"fasterrcnn_lite0-{TC().image_size}.pt"
    )
    cfg = TrainConfig(epochs=1, image_size=96, **(SCRATCH | {"transfer": "tlf"}))
    with pytest.raises(WeightsError, match="none were given"):
        train_detector(_synthetic(4, 1), _synthetic(2, 2), CATS, cfg, str(tmp_path / "x"), log=lambda s: None)


def test_frozen_features_keep_their_batch_norm_statistics(tmp_path):
    src = build_model("tiny", 2, 96)
    with torch.no_grad():
        src.backbone[0][1].running_mean.fill_(0.25)
    torch.save({"state_dict": src.state_dict(), "meta": {}}, tmp_path / "objectness.pt")
    cfg = TrainConfig(epochs=1, image_size=96, batch_size=4, warmup_iters=2, **(SCRATCH | {"transfer": "tlf"}))
    res = train_detector(
        _synthetic(8, 1),
        DetectionSet([], [], []),
        CATS,
        cfg,
        str(tmp_path / "tl"),
        log=lambda s: None,
        weights_path=str(tmp_path / "objectness.pt"),
    )
    model, _ = load_model(res["model_path"])
    assert torch.allclose(model.backbone[0][1].running_mean, torch.tensor(0.25))
    assert torch.equal(model.backbone[0][0].weight, src.backbone[0][0].weight)  # frozen
    assert torch.equal(model.roi_heads.box_head.fc6.weight, src.roi_heads.box_head.fc6.weight)  # frozen too (TL-F)
    cats3 = CATS + [{"id": 3, "name": "green"}]  # the next object warm-starts and keeps the features frozen
    res2 = train_detector(
        _synthetic(8, 2),
        DetectionSet([], [], []),
        cats3,
        cfg,
        str(tmp_path / "tl2"),
        log=lambda s: None,
        init_from=res["model_path"],
    )
    model2, _ = load_model(res2["model_path"])
    assert torch.equal(model2.backbone[0][0].weight, src.backbone[0][0].weight)
    assert torch.allclose(model2.backbone[0][1].running_mean, torch.tensor(0.25))
    assert not torch.equal(
        model2.roi_heads.box_predictor.cls_score.weight[:3], model.roi_heads.box_predictor.cls_score.weight
    )  # the class layers went on training
    tlu = train_detector(
        _synthetic(8, 1),
        DetectionSet([], [], []),
        CATS,
        replace(cfg, transfer="tlu"),
        str(tmp_path / "tlu"),
        log=lambda s: None,
        weights_path=str(tmp_path / "objectness.pt"),
    )
    model3, _ = load_model(tlu["model_path"])
    assert not torch.equal(model3.backbone[0][0].weight, src.backbone[0][0].weight)  # TL-U trains it all


def test_pretraining_is_made_once_and_cached_by_its_settings(tmp_path, monkeypatch):
    import sim.pretrain as P

    monkeypatch.setenv("GAZETEACH_CACHE", str(tmp_path))
    path = P.pretrained_weights("tiny", 96, scenes=2, epochs=1)
    _, meta = load_model(path)
    assert meta["categories"] == [{"id": 1, "name": "object"}]

    def no_render(*a, **k):
        raise AssertionError("rendered again although cached")

    monkeypatch.setattr(P, "render_pretrain_set", no_render)
    assert P.pretrained_weights("tiny", 96, scenes=2, epochs=1) == path
    assert P.weights_path("tiny", 96, scenes=3, epochs=1) != path  # other settings, other file
    # the key covers what shapes the weights: the distractor list, the object models, the world
    monkeypatch.setitem(P.DISTRACTORS, "duck", ("duck_vhacd.urdf", 0.5))
    assert P.weights_path("tiny", 96, scenes=2, epochs=1) != path
    monkeypatch.setitem(P.DISTRACTORS, "duck", ("duck_vhacd.urdf", 0.7))
    assert P.weights_path("tiny", 96, scenes=2, epochs=1) == path
    import sim.objects
    import sim.world

    for mod in (sim.objects, sim.world):
        edited = tmp_path / os.path.basename(mod.__file__)
        edited.write_text(open(mod.__file__).read() + "\n# an edit\n")
        monkeypatch.setattr(mod, "__file__", str(edited))
        assert P.weights_path("tiny", 96, scenes=2, epochs=1) != path
        monkeypatch.undo()
        monkeypatch.setenv("GAZETEACH_CACHE", str(tmp_path))


def test_halting_the_train_phase_stops_its_pretraining_and_caches_nothing(tmp_path, monkeypatch):
    import sim.pretrain as P
    from gazeteach.worker import Cancelled

    monkeypatch.setenv("GAZETEACH_CACHE", str(tmp_path))

    class Job:
        calls, status = 0, ""

        def check(self):
            Job.calls += 1
            if Job.calls > 2:
                raise Cancelled()

    job = Job()
    with pytest.raises(Cancelled):
        P.pretrained_weights("tiny", 96, scenes=2, epochs=2, job=job)
    assert job.status.startswith("pretraining") and not os.path.exists(P.weights_path("tiny", 96, scenes=2, epochs=2))


def test_hue_shift_turns_colours_like_torchvision_and_repeats_with_the_seed():
    from torchvision.transforms.v2 import functional as F

    from gazeteach.detector.data import _hue_shift

    img = np.zeros((8, 8, 3), np.uint8)
    img[:4] = (200, 40, 30)
    img[4:] = (30, 90, 210)
    torch.manual_seed(3)
    a = _hue_shift(img, 0.5)
    torch.manual_seed(3)
    d = (float(torch.rand(())) * 2 - 1) * 0.5
    b = F.adjust_hue(torch.from_numpy(img).permute(2, 0, 1), d).permute(1, 2, 0).numpy()
    assert abs(d) > 0.05 and np.abs(a.astype(int) - b.astype(int)).max() <= 8  # 8-bit HSV rounding
    torch.manual_seed(3)
    assert np.array_equal(_hue_shift(img, 0.5), a)
    assert np.array_equal(_hue_shift(img, 0.0), img)


def test_each_lite_faster_rcnn_has_its_sizes_and_an_x2_checkpoint_loads_back_as_x2(tmp_path):
    for name, (channels, sampling, rois) in (("fasterrcnn_lite0", (64, 1, 64)), ("fasterrcnn_lite0_x2", (128, 2, 128))):
        m = build_model(name, 3, 96, load=False)
        assert m.backbone.out_channels == channels, name
        assert m.roi_heads.box_roi_pool.sampling_ratio == sampling, name
        assert m.roi_heads.fg_bg_sampler.batch_size_per_image == rois, name
        assert m.roi_heads.box_head.fc6.in_features == channels * 49, name
    cfg = TrainConfig(model="fasterrcnn_lite0_x2", transfer="s", epochs=1, image_size=96, batch_size=4, warmup_iters=2)
    cfg = replace(cfg, cache_augmentations=0, hue_jitter=0.0, grayscale=0.0)
    res = train_detector(_synthetic(4, 1), _synthetic(2, 2), CATS, cfg, str(tmp_path), log=lambda s: None)
    back, meta = load_model(res["model_path"])  # the lean model's state would not load into it
    assert meta["model"] == "fasterrcnn_lite0_x2" and back.roi_heads.box_roi_pool.sampling_ratio == 2
    assert back.backbone.out_channels == 128


def test_box_voting_averages_the_boxes_nms_drops_within_a_class_and_keeps_its_choice():
    from gazeteach.detector.model import box_vote

    boxes = torch.tensor(
        [
            [10.0, 10, 50, 50],  # the best-scoring box of class 1
            [14.0, 10, 54, 50],  # the same object, class 1: IoU 0.82, NMS drops it, voting averages it in
            [10.0, 14, 50, 54],  # the same object, class 2: kept by NMS, never averaged into class 1
            [80.0, 80, 120, 120],  # another class-1 object: kept on its own
            [12.0, 40, 52, 80],  # class 1, IoU 0.27 with the first: kept on its own
        ]
    )
    scores = torch.tensor([0.9, 0.3, 0.8, 0.6, 0.5])
    labels = torch.tensor([1, 1, 2, 1, 1])
    alone, s0, l0 = box_vote(boxes, scores, labels, 0.5, 0.0, 20)
    voted, s1, l1 = box_vote(boxes, scores, labels, 0.5, 0.5, 20)
    # the same boxes kept (NMS's choice, its scores and labels), the best one and nothing else moved
    assert s1.tolist() == s0.tolist() == pytest.approx([0.9, 0.8, 0.6, 0.5])
    assert l1.tolist() == l0.tolist() == [1, 2, 1, 1]
    assert alone.tolist() == boxes[[0, 2, 3, 4]].tolist()
    assert voted[0].tolist() == pytest.approx([(10 * 0.9 + 14 * 0.3) / 1.2, 10, (50 * 0.9 + 54 * 0.3) / 1.2, 50])
    assert np.allclose(voted[1:], boxes[[2, 3, 4]])
    assert len(box_vote(boxes, scores, labels, 0.5, 0.5, 2)[0]) == 2  # the top-k cap holds


def test_a_voting_faster_rcnn_keeps_torchvisions_detections_and_only_moves_boxes():
    from torchvision.models.detection.roi_heads import RoIHeads

    torch.manual_seed(0)
    model = build_model("tiny", 3, 96, box_vote=0.5).eval()
    plain = build_model("tiny", 3, 96).eval()
    plain.load_state_dict(model.state_dict())
    plain.roi_heads.__class__ = RoIHeads  # torchvision's own NMS
    img = (np.random.default_rng(3).random((96, 128, 3)) * 255).astype(np.uint8)
    ref = predict(plain, [img], flip=False)[0]
    assert len(ref["boxes"]) > 3  # a random model's many boxes above 0.05: something to vote on
    model.roi_heads.vote_iou = 0.0
    same = predict(model, [img], flip=False)[0]
    assert all(np.array_equal(same[k], ref[k]) for k in ("boxes", "scores", "labels"))
    model.roi_heads.vote_iou = 0.5
    voted = predict(model, [img], flip=False)[0]
    assert np.array_equal(voted["scores"], ref["scores"]) and np.array_equal(voted["labels"], ref["labels"])
    assert not np.allclose(voted["boxes"], ref["boxes"])


class _BlobDetector:
    """A stand-in detector: the box of an image's bright pixels, class 1, score 0.9; the heads'
    settings as a voting Faster R-CNN has them."""

    def __init__(self):
        self.roi_heads = type("Heads", (), {"nms_thresh": 0.5, "vote_iou": 0.5, "detections_per_img": 20})()
        self.roi_heads.keep_all = False
        self.test_flip = True

    def eval(self):
        return self

    def __call__(self, xs):
        out = []
        for x in xs:
            ys, xs_ = torch.nonzero(x[0] > 0.5, as_tuple=True)
            box = torch.tensor([[xs_.min(), ys.min(), xs_.max() + 1, ys.max() + 1]], dtype=torch.float32)
            out.append({"boxes": box, "scores": torch.tensor([0.9]), "labels": torch.tensor([1])})
        return out


def test_flipped_detections_are_mapped_back_onto_the_image():
    img = np.zeros((60, 100, 3), np.uint8)
    img[20:30, 5:25] = 255  # off-centre: mirrored, it lands elsewhere
    model = _BlobDetector()
    for flip in (False, True):
        r = predict(model, [img], flip=flip)[0]
        assert r["boxes"].tolist() == [[5, 20, 25, 30]], flip  # mapped back, both passes are one box
        assert not model.roi_heads.keep_all


def test_the_box_vote_and_flip_travel_with_the_checkpoint_and_an_older_one_loads_as_nms_alone(tmp_path):
    from gazeteach.detector.checkpoints import _state_bytes

    model = build_model("tiny", 3, 96, box_vote=0.6, flip=True)
    for name, cfg in (("new.pt", {"box_vote": 0.6, "test_flip": True}), ("old.pt", {})):
        meta = {"model": "tiny", "categories": CATS, "image_size": 96, "config": cfg}
        (tmp_path / name).write_bytes(_state_bytes(model, meta))
    new, _ = load_model(str(tmp_path / "new.pt"))
    old, _ = load_model(str(tmp_path / "old.pt"))
    assert (new.roi_heads.vote_iou, new.test_flip) == (0.6, True)
    assert (old.roi_heads.vote_iou, old.test_flip) == (0.0, False)  # as it was trained and measured
