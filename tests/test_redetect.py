"""Redetection: the person looks at an object, the robot names it (issue: learning and redetection)."""

import numpy as np
import pytest

from app.redetect import run_redetect
from behaviours.detect import pick_looked_at
from gazeteach.config import SessionConfig, TrainConfig
from gazeteach.detector import DetectionSet, train_detector

from conftest import scenario_from


def test_the_detection_holding_the_fixations_is_named():
    dets = [
        {"box": [0, 0, 50, 50], "class": "mug", "score": 0.9},
        {"box": [100, 100, 150, 150], "class": "ball", "score": 0.6},
        {"box": [95, 95, 160, 160], "class": "box", "score": 0.8},
    ]
    g = np.array([[120, 120], [130, 125], [10, 10]])
    assert pick_looked_at(dets, g)["class"] == "box"  # 2 fixations in each; the higher score
    assert pick_looked_at(dets, np.array([[20, 20], [30, 30], [120, 120]]))["class"] == "mug"
    assert pick_looked_at(dets, np.array([[300, 300]])) is None
    assert pick_looked_at([], g) is None


@pytest.mark.slow
def test_redetect_names_a_taught_object_in_the_sim(tmp_path):
    """A detector trained on wrist views of the quick scene's mug and ball, and validated on other
    ones; the simulated person looks at the mug (then the ball) and the tree names what they look
    at in the body camera's image, a view from farther away than any training view."""
    from sim.pretrain import views_around
    from sim.world import SimWorld

    sc = scenario_from("quick")
    w = SimWorld()
    try:
        for o in sc.objects:
            w.add_object(o.name, o.class_name, o.instance, o.xy, o.yaw)
        w.settle(0.5)
        near = (2.0, 4.5)  # object diagonals (at least 0.125 m) between the training camera and the object
        imgs, boxes = views_around(w, ["mug", "ball"], np.random.default_rng(0), 48, dist=near, el_deg=(35, 70))
        val_imgs, val_boxes = views_around(w, ["mug", "ball"], np.random.default_rng(1), 8, dist=near, el_deg=(35, 70))
        for name in ("mug", "ball"):  # the redetection's view is none of those
            lo, hi = w.object_aabb(name)
            r = np.linalg.norm(w.T_base_body[:3, 3] - (lo + hi) / 2) / max(0.125, float(np.linalg.norm(hi - lo)))
            assert r > near[1], (name, r)
    finally:
        w.close()
    cid = {"mug": 1, "ball": 2}

    def dataset(images, per_image):
        return DetectionSet(
            images,
            [np.array([b[n] for n in b if n in cid], np.float32).reshape(-1, 4) for b in per_image],
            [np.array([cid[n] for n in b if n in cid], np.int64) for b in per_image],
        )

    ds = dataset(imgs, boxes)
    cats = [{"id": 1, "name": "mug"}, {"id": 2, "name": "ball"}]
    res = train_detector(
        ds,
        dataset(val_imgs, val_boxes),
        cats,
        TrainConfig(epochs=10, image_size=160, weights="", hue_jitter=0.0, grayscale=0.0),
        str(tmp_path / "m"),
        log=lambda s: None,
    )
    cfg = SessionConfig()
    r = run_redetect("sim", sc, res["model_path"], cfg, index=0, scene3d=str(tmp_path / "detect.rrd"))
    assert r["final_status"] == "SUCCESS" and r["named"]["class"] == "mug" and r["correct"], r
    from app.scene3d import read_entities  # the detector's boxes on the body view, in the 3D recording

    ents = read_entities(str(tmp_path / "detect.rrd"))
    assert ents["/world/body_camera/detections"] and "/world/body_camera/rgb" in ents
    r = run_redetect("sim", sc, res["model_path"], SessionConfig(), index=1)
    assert r["named"] is not None and r["correct"], r
    # re-scored by a prototype bank of the same training views (learn.rescore): still the ball, and its
    # score is now the geometric mean of the detector's and the bank's, so it moves
    from gazeteach.prototypes import ProtoConfig, features, save_bank

    pc = ProtoConfig()
    feats, labs = [], []
    for img, per_image in list(zip(imgs, boxes))[:: pc.stride]:
        for n, b in per_image.items():
            if n in cid:
                feats.append(features(img, [b], pc))
                labs.append(cid[n])
    bank = save_bank(
        str(tmp_path / "bank.npz"),
        {"features": np.concatenate(feats), "labels": np.array(labs), "categories": cats, "objects": [], "too_few": []},
        pc,
    )
    rb = run_redetect("sim", sc, res["model_path"], SessionConfig(), index=1, bank=bank)
    assert rb["named"] is not None and rb["correct"] and rb["named"]["score"] != r["named"]["score"], (rb, r)
    off = SessionConfig().set_from_strings(["learn.rescore=false"])
    ro = run_redetect("sim", sc, res["model_path"], off, index=1, bank=bank)
    assert ro["named"]["score"] == r["named"]["score"]  # learn.rescore off: the detector's own score


@pytest.mark.slow
def test_redetect_without_a_model_says_so(tmp_path):
    r = run_redetect("sim", scenario_from("quick"), "", SessionConfig(), index=0)
    assert r["final_status"] == "FAILURE" and r["failure"]["reason"] == "no_model"
