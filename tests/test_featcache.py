"""TL-F's cached features: the same loss and the same detections as the uncached path, and the
cache is reused by the epochs and by later trainings."""

import numpy as np
import pytest
import torch

from gazeteach import featcache
from gazeteach.config import TrainConfig
from gazeteach.detector import DetectionSet, apply_transfer, build_model, predict, predict_cached, train_detector

from conftest import StopAfter

CATS = [{"id": 1, "name": "red"}, {"id": 2, "name": "blue"}]


def _scene(seed):
    rng = np.random.default_rng(seed)
    img = rng.integers(90, 200, (96, 128, 3)).astype(np.uint8)
    boxes, labels = [], []
    for c in (1, 2):
        w, h = rng.integers(20, 40, 2)
        x, y = rng.integers(0, 128 - w), rng.integers(0, 96 - h)
        img[y : y + h, x : x + w] = (220, 30, 30) if c == 1 else (30, 30, 220)
        boxes.append([x, y, x + w, y + h])
        labels.append(c)
    return img, np.array(boxes, np.float32), np.array(labels)


def _tensors(img, boxes, labels):
    return (
        torch.from_numpy(img).permute(2, 0, 1).float() / 255.0,
        {"boxes": torch.from_numpy(boxes), "labels": torch.from_numpy(labels)},
    )


def _tlf_model():
    torch.manual_seed(0)
    model = build_model("fasterrcnn_lite0", 3, 96, load=False)  # random weights: equality needs none
    apply_transfer(model, "tlf")
    return model.train()


def test_a_cached_entry_gives_the_uncached_loss_and_gradient():
    model = _tlf_model()
    x, t = _tensors(*_scene(1))
    torch.manual_seed(5)
    ref = model([x], [t])
    ref_loss = ref["loss_classifier"] + ref["loss_box_reg"]
    ref_loss.backward()
    ref_grad = model.roi_heads.box_predictor.cls_score.weight.grad.clone()
    model.zero_grad()
    torch.manual_seed(5)  # the same seed: the same RoIs sampled
    cached = featcache.roi_loss(model, [featcache.roi_entry(model, x, t)])
    loss = cached["loss_classifier"] + cached["loss_box_reg"]
    loss.backward()
    assert loss.item() == pytest.approx(ref_loss.item(), rel=1e-5, abs=1e-6)
    assert torch.allclose(model.roi_heads.box_predictor.cls_score.weight.grad, ref_grad, atol=1e-6)
    assert ref_loss.item() > 0


def test_a_batch_of_cached_entries_gives_the_batch_loss():
    model = _tlf_model()
    model.roi_heads.fg_bg_sampler.batch_size_per_image = 10**6  # every proposal trains: no sampling chance
    batch = [_tensors(*_scene(s)) for s in (2, 3)]
    ref = model([b[0] for b in batch], [b[1] for b in batch])
    cached = featcache.roi_loss(model, [featcache.roi_entry(model, x, t) for x, t in batch])
    for k in ("loss_classifier", "loss_box_reg"):
        assert cached[k].item() == pytest.approx(ref[k].item(), rel=1e-5, abs=1e-6)


def test_cached_predictions_equal_the_full_forward():
    model = _tlf_model().eval()
    ds = DetectionSet(*map(list, zip(*[_scene(s) for s in (4, 5, 6)])))
    cache = featcache.FeatureCache()
    a = predict(model, ds.images, score_threshold=0.0)
    b = predict_cached(model, ds, cache, score_threshold=0.0)
    assert len(cache.eval) == 3
    for p, q in zip(a, b):
        assert np.allclose(p["boxes"], q["boxes"], atol=1e-3) and np.array_equal(p["labels"], q["labels"])
        assert np.allclose(p["scores"], q["scores"], atol=1e-5)


def test_training_reuses_its_cache_across_epochs_and_trainings(tmp_path):
    src = _tlf_model()
    torch.save({"state_dict": src.state_dict(), "meta": {}}, tmp_path / "w.pt")
    ds = DetectionSet(*map(list, zip(*[_scene(s) for s in range(10, 16)])))
    cfg = TrainConfig(
        model="fasterrcnn_lite0",
        image_size=96,
        epochs=3,
        batch_size=2,
        warmup_iters=2,
        cache_augmentations=2,
        hue_jitter=0.0,
        grayscale=0.0,
        transfer="tlf",
    )
    cache = featcache.FeatureCache()
    r1 = train_detector(
        ds, ds, CATS, cfg, str(tmp_path / "a"), log=lambda s: None, weights_path=str(tmp_path / "w.pt"), cache=cache
    )
    assert r1["feature_cache"]["computed"] == 6 * 2  # 6 images x 2 kept augmentations
    assert r1["feature_cache"]["reused"] == 6  # epoch 3 reuses augmentation 1
    assert len(cache.eval) == 6
    r2 = train_detector(
        ds, ds, CATS, cfg, str(tmp_path / "b"), log=lambda s: None, weights_path=str(tmp_path / "w.pt"), cache=cache
    )
    assert r2["feature_cache"]["computed"] == 12  # nothing new to compute
    assert [h["loss"] for h in r1["history"]] == [h["loss"] for h in r2["history"]]


def test_a_killed_tlf_training_resumes_to_the_uninterrupted_result(tmp_path):
    torch.save({"state_dict": _tlf_model().state_dict(), "meta": {}}, tmp_path / "w.pt")
    ds = DetectionSet(*map(list, zip(*[_scene(s) for s in range(20, 26)])))
    cfg = TrainConfig(
        model="fasterrcnn_lite0",
        image_size=96,
        epochs=3,
        batch_size=2,
        warmup_iters=2,
        cache_augmentations=2,
        transfer="tlf",
    )
    w = str(tmp_path / "w.pt")
    train_detector(ds, ds, CATS, cfg, str(tmp_path / "full"), log=lambda s: None, weights_path=w)

    with pytest.raises(KeyboardInterrupt):  # 3 steps an epoch: cut in epoch 3
        train_detector(ds, ds, CATS, cfg, str(tmp_path / "cut"), log=lambda s: None, weights_path=w, job=StopAfter(7))
    res = train_detector(ds, ds, CATS, cfg, str(tmp_path / "cut"), log=lambda s: None, weights_path=w, resume=True)
    assert [h["epoch"] for h in res["history"]] == [1, 2, 3]
    a = torch.load(tmp_path / "full" / "epoch_003.pt", weights_only=False)["state_dict"]
    b = torch.load(tmp_path / "cut" / "epoch_003.pt", weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def _s_model():
    torch.manual_seed(0)
    model = build_model("fasterrcnn_lite0", 3, 96, load=False)
    apply_transfer(model, "s")
    return model.train()


def test_cached_body_features_give_the_uncached_loss():
    model = _s_model()
    assert featcache.level(model) == "body"
    x, t = _tensors(*_scene(7))
    torch.manual_seed(3)
    ref = model([x], [t])
    torch.manual_seed(3)  # the same draws: the training transform's size choice, RPN and RoI sampling
    cached = featcache.body_loss(model, [featcache.body_entry(model, x, t)])
    assert set(cached) == set(ref)
    for k in ref:
        assert cached[k].item() == pytest.approx(ref[k].item(), rel=1e-6, abs=1e-7), k
    sum(cached.values()).backward()  # the FPN learns through the cached maps
    assert model.backbone.fpn.inner_blocks[0][0].weight.grad.abs().sum() > 0
    # a batch: the body ran image by image, not as a batch (float sums differ in the last bits, which
    # can reorder near-tied proposals of this untrained RPN), so the losses agree closely, not exactly
    batch = [_tensors(*_scene(s)) for s in (7, 8)]
    torch.manual_seed(3)
    ref = model([b[0] for b in batch], [b[1] for b in batch])
    torch.manual_seed(3)
    entries = [featcache.body_entry(model, x, t) for x, t in batch]
    cached = featcache.body_loss(model, entries)
    for k in ref:
        assert cached[k].item() == pytest.approx(ref[k].item(), rel=0.05), k


def test_batches_of_cached_body_features_share_one_padded_size():
    sizes = {0: (160, 224), 1: (160, 160), 2: (160, 224), 3: (160, 224), 4: (160, 160)}
    assert featcache.grouped_batches([0, 1, 2, 3, 4], sizes.get, 2) == [[0, 2], [1, 4], [3]]
    model = _s_model().eval()
    ds = DetectionSet(*map(list, zip(*[_scene(s) for s in (4, 5)])))
    a = predict(model, ds.images, score_threshold=0.0)
    b = predict_cached(model, ds, featcache.FeatureCache(), score_threshold=0.0)
    for p, q in zip(a, b):
        assert np.allclose(p["boxes"], q["boxes"], atol=1e-3) and np.allclose(p["scores"], q["scores"], atol=1e-5)


def test_running_out_of_memory_while_caching_keeps_the_epochs_before(tmp_path, monkeypatch):
    from gazeteach.detector import TrainingError

    ds = DetectionSet(*map(list, zip(*[_scene(s) for s in range(30, 36)])))
    cfg = TrainConfig(
        model="fasterrcnn_lite0",
        image_size=96,
        epochs=3,
        batch_size=2,
        warmup_iters=2,
        cache_augmentations=2,
        transfer="s",
    )
    real, calls = featcache.body_entry, {"n": 0}

    def full(*a, **k):
        calls["n"] += 1
        if calls["n"] > 12:  # epoch 1: 6 training and 6 validation entries; epoch 2 needs new ones
            raise MemoryError()
        return real(*a, **k)

    monkeypatch.setattr(featcache, "body_entry", full)
    with pytest.raises(TrainingError, match="out of memory at epoch 2") as e:
        train_detector(ds, ds, CATS, cfg, str(tmp_path), log=lambda s: None)
    assert "kept" in str(e.value) and (tmp_path / "epoch_001.pt").exists() and not (tmp_path / "epoch_002.pt").exists()


def test_a_killed_s_training_resumes_to_the_uninterrupted_result(tmp_path):
    ds = DetectionSet(*map(list, zip(*[_scene(s) for s in range(40, 46)])))
    cfg = TrainConfig(
        model="fasterrcnn_lite0",
        image_size=96,
        epochs=3,
        batch_size=2,
        warmup_iters=2,
        cache_augmentations=1,
        transfer="s",
    )
    train_detector(ds, ds, CATS, cfg, str(tmp_path / "full"), log=lambda s: None)

    class HaltInEpoch3:  # a halted Train leaf, in epoch 3's second step
        progress, status, n = 0, "", 0

        def check(self):
            self.n += self.status.startswith("epoch 3")
            if self.n > 1:
                raise KeyboardInterrupt("halted")

    with pytest.raises(KeyboardInterrupt):
        train_detector(ds, ds, CATS, cfg, str(tmp_path / "cut"), log=lambda s: None, job=HaltInEpoch3())
    assert (tmp_path / "cut" / "epoch_002.pt").exists() and not (tmp_path / "cut" / "epoch_003.pt").exists()
    train_detector(ds, ds, CATS, cfg, str(tmp_path / "cut"), log=lambda s: None, resume=True)
    a = torch.load(tmp_path / "full" / "epoch_003.pt", weights_only=False)["state_dict"]
    b = torch.load(tmp_path / "cut" / "epoch_003.pt", weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_progress_counts_the_batches_that_padded_size_groups_make(tmp_path):
    scenes = [_scene(s) for s in range(50, 56)]
    tall = [
        (np.ascontiguousarray(im.transpose(1, 0, 2)), b[:, [1, 0, 3, 2]], lb) for im, b, lb in scenes[:3]
    ]  # transposed
    ds = DetectionSet(*map(list, zip(*(tall + scenes[3:]))))  # 3 tall + 3 wide: at least 2 + 2 batches
    cfg = TrainConfig(
        model="fasterrcnn_lite0",
        image_size=96,
        epochs=2,
        batch_size=2,
        warmup_iters=2,
        cache_augmentations=1,
        transfer="s",
    )
    calls = []
    train_detector(
        ds, ds, CATS, cfg, str(tmp_path), log=lambda s: None, progress=lambda i, n, loss: calls.append((i, n))
    )
    steps = len(calls)
    assert steps > 2 * 3  # more batches than the nominal 3 an epoch
    assert [i for i, _ in calls] == list(range(1, steps + 1))
    assert all(i <= n for i, n in calls) and calls[-1] == (steps, steps)


def _with_cross_label(img, boxes, labels):
    """The scene's frame once a later object is taught: its second box becomes a cross label (not
    the frame's own object). Before, the frame had its own box only."""
    return (img, boxes[:1], labels[:1], np.array([True])), (img, boxes, labels, np.array([True, False]))


def test_the_training_crop_is_chosen_on_the_frames_own_box():
    from gazeteach.detector.data import _augment, _to_targets

    aug = _augment(hue=0.3, grayscale=0.3)
    for s in range(60, 72):
        before, after = _with_cross_label(*_scene(s))
        outs = []
        for img, b, lb, own in (before, after):
            torch.manual_seed(s)
            outs.append(_to_targets(DetectionSet([img], [b], [lb], own=[own]), [0], aug))
        (im0, t0), (im1, t1) = [(o[0][0], o[1][0]) for o in outs]
        assert torch.equal(im0, im1)  # the same augmented image: the cross label did not move the crop
        assert torch.equal(t0["boxes"], t1["boxes"][t1["labels"] == 1])  # the own box went the same way
    # without an own mask every box chooses the crop (the dataset of a bench, an old COCO file)
    img, b, lb = _scene(60)
    assert DetectionSet([img], [b], [lb]).own[0].tolist() == [True, True]


def test_a_retargeted_body_entry_is_the_fresh_entry_of_the_new_labels():
    model = _s_model()
    img, boxes, labels = _scene(9)
    x, t_own = _tensors(img, boxes[:1], labels[:1])
    _, t_all = _tensors(img, boxes, labels)
    fresh = featcache.body_entry(model, x, t_all)
    again = featcache.body_entry_with_target(featcache.body_entry(model, x, t_own), t_all)
    assert again["size"] == fresh["size"] and again["canvas"] == fresh["canvas"]
    assert all(torch.equal(a, b) for a, b in zip(again["feats"], fresh["feats"]))
    assert torch.allclose(again["target"]["boxes"], fresh["target"]["boxes"])
    assert torch.equal(again["target"]["labels"], fresh["target"]["labels"])


def test_a_frame_that_gains_a_label_keeps_its_cached_body_maps(tmp_path):
    """The Train phase after a later object: frames that now show it are retargeted, not computed."""
    scenes = [_with_cross_label(*_scene(s)) for s in range(80, 84)]
    first, later = (
        DetectionSet(*map(list, zip(*[sc[k][:3] for sc in scenes])), own=[sc[k][3] for sc in scenes]) for k in (0, 1)
    )
    cfg = TrainConfig(
        model="fasterrcnn_lite0", image_size=96, epochs=1, batch_size=2, warmup_iters=2, cache_augmentations=1
    )
    cache = featcache.FeatureCache()
    r1 = train_detector(first, first, CATS, cfg, str(tmp_path / "a"), log=lambda s: None, cache=cache)
    assert r1["feature_cache"]["computed"] == 4 and r1["feature_cache"]["retargeted"] == 0
    mb = r1["feature_cache"]["mb"]
    r2 = train_detector(later, later, CATS, cfg, str(tmp_path / "b"), log=lambda s: None, cache=cache)
    assert r2["feature_cache"]["computed"] == 4 and r2["feature_cache"]["retargeted"] == 4
    assert r2["feature_cache"]["mb"] == pytest.approx(mb, abs=0.05)  # the maps are shared, not copied
    # the retargeted entries train as freshly made ones do: the same losses from an empty cache
    r3 = train_detector(
        later, later, CATS, cfg, str(tmp_path / "c"), log=lambda s: None, cache=featcache.FeatureCache()
    )
    assert r3["feature_cache"]["computed"] == 4
    assert [h["loss"] for h in r2["history"]] == pytest.approx([h["loss"] for h in r3["history"]], rel=1e-5)
