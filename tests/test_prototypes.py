"""The prototype recogniser (gazeteach/prototypes.py): built from labelled crops of one object, it
finds that object in views it was not built from and calls what it was not taught unknown."""

import numpy as np
import pytest

from gazeteach.prototypes import MIN_FRAMES, ProtoConfig, PrototypeError, PrototypeRecogniser, features, save_bank


def iou(a, b):
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.fixture(scope="module")
def mug_bank(tmp_path_factory):
    from sim.heldout import instance_views

    cfg = ProtoConfig()
    imgs, boxes, _ = instance_views([("mug", 0)], {"mug": 1}, 16, seed=1)
    f = np.concatenate([features(im, b, cfg) for im, b in zip(imgs[:12], boxes[:12])])
    path = str(tmp_path_factory.mktemp("bank") / "after_object_01.npz")
    bank = {
        "features": f,
        "labels": np.ones(len(f), np.int64),
        "categories": [{"id": 1, "name": "mug"}],
        "objects": ["mug/mug00"],
        "too_few": [{"object": "ball/ball00", "frames": 4}],
    }
    return save_bank(path, bank, cfg), imgs[12:14], boxes[12:14]


def test_the_taught_object_is_found_in_views_the_bank_was_not_built_from(mug_bank):
    path, imgs, boxes = mug_bank
    r = PrototypeRecogniser(path)
    for p, b in zip(r.predict(imgs), boxes):
        assert len(p["boxes"]) and p["labels"][0] == 1
        assert iou(p["boxes"][0], b[0]) >= 0.7  # the best detection is the mug, not the distractor beside it
    said = r.describe()
    assert "mug" in said and "one class" in said and "ball/ball00 (4 frames)" in said


def test_an_untaught_object_is_unknown(mug_bank):
    from sim.heldout import instance_views

    path, _, _ = mug_bank
    r = PrototypeRecogniser(path)
    imgs, _, _ = instance_views([("ball", 1), ("banana", 1)], {"ball": 1, "banana": 2}, 1, seed=5)
    assert all(len(p["boxes"]) == 0 for p in r.predict(imgs))  # each with a distractor beside it, too
    r.cfg.unknown_below = 0.0  # the same views with no rejection: the recogniser would have named them mug
    assert all(len(p["boxes"]) > 0 for p in r.predict(imgs))


def test_a_bank_without_an_object_says_what_it_lacks(tmp_path):
    path = save_bank(
        str(tmp_path / "b.npz"),
        {
            "features": np.zeros((0, 1280), np.float32),
            "labels": np.zeros(0, np.int64),
            "categories": [],
            "objects": [],
            "too_few": [{"object": "mug/mug00", "frames": 3}],
        },
        ProtoConfig(),
    )
    with pytest.raises(PrototypeError, match=f"needs {MIN_FRAMES} labelled frames.*mug/mug00"):
        PrototypeRecogniser(path)


def test_the_rescorer_keeps_a_box_on_the_taught_object_and_lowers_one_beside_it(mug_bank):
    """A detector's two mug detections on an unseen view, one on the mug and one on the background
    beside it, equally scored: the bank's second stage ranks the one on the mug first."""
    from gazeteach.prototypes import rescore

    path, imgs, boxes = mug_bank
    r = PrototypeRecogniser(path)
    mug = np.asarray(boxes[0][0], np.float32)
    w = mug[2] - mug[0]
    beside = mug + np.array([1.5 * w, 0, 1.5 * w, 0], np.float32)
    beside[[0, 2]] = np.clip(beside[[0, 2]], 0, imgs[0].shape[1] - 1)
    det = [{"boxes": np.stack([beside, mug]), "labels": np.array([1, 1]), "scores": np.array([0.8, 0.8], np.float32)}]
    (out,) = rescore(r, imgs[:1], det)
    assert out["scores"][1] > 0.7 and out["scores"][1] > out["scores"][0] + 0.1, out["scores"]
    assert rescore(r, imgs[:1], [{"boxes": np.zeros((0, 4)), "labels": [], "scores": []}])[0]["boxes"].shape == (0, 4)
