"""bench learning --pipelines (bench/pipelines.py): the seed's three teaching pipelines on the
same SimOMD objects."""

import pytest

from bench.pipelines import PIPELINES, hard_for_depth, label_ious, localisation, pipeline_config, refined, tables
from gazeteach.config import SessionConfig


def test_pipelines_are_the_seeds_three_and_two_beyond():
    assert list(PIPELINES) == ["hri23", "iros23", "iros23-dga", "multiview", "multiview-auto"]
    hri, iros, dga, mv, auto = (pipeline_config(SessionConfig(), p) for p in PIPELINES)
    assert (auto.segment.method, auto.label.refine) == ("auto", "multiview")  # the localiser that picks
    assert (mv.tree.dialogue, mv.segment.method, mv.label.method, mv.label.refine) == (
        "iros23",
        "gaze",
        "ga-gbvs",
        "multiview",
    )
    assert iros.label.refine == hri.label.refine == "none"
    assert (hri.tree.dialogue, hri.segment.method, hri.label.method) == ("hri23", "cloud", "projection")
    assert (iros.tree.dialogue, iros.segment.method, iros.label.method) == ("iros23", "gaze", "ga-gbvs")
    assert dga.label.method == "dga-gbvs"
    with pytest.raises(ValueError, match="unknown pipeline"):
        pipeline_config(SessionConfig(), "hri22")


def test_what_makes_an_instance_hard_for_depth():
    assert hard_for_depth("knife", 0) == ["flat", "glossy"]
    assert hard_for_depth("knife", 1) == ["flat"]
    assert hard_for_depth("gamepad", 0) == ["dark"] and hard_for_depth("gamepad", 1) == []
    assert hard_for_depth("stapler", 0) == ["dark"] and hard_for_depth("stapler", 2) == ["glossy"]  # chrome
    assert hard_for_depth("table_tennis_ball", 0) == []


def test_localisation_groups_first_boxes():
    rows = [
        {"hard": ["flat"], "outcome": "FAILURE", "located": [{"iou3d": 0.2, "centre_inside": True}]},
        {"hard": ["flat", "glossy"], "outcome": "FAILURE", "located": []},
        {"hard": [], "outcome": "SUCCESS", "located": [{"iou3d": 0.8, "centre_inside": True}, {"iou3d": 0.1}]},
    ]
    loc = localisation(rows)
    assert loc["flat"] == {"objects": 2, "iou3d_at_0_5": 0.0, "centre_inside": 0.5, "iou3d_mean": 0.1, "taught": 0.0}
    assert loc["rest"]["iou3d_at_0_5"] == 1.0 and loc["rest"]["taught"] == 1.0 and loc["hard"]["objects"] == 2
    assert "dark" not in loc


def test_label_ious_and_the_refined_share_count_taught_objects():
    rows = [
        {"class": "knife", "hard": ["flat"], "outcome": "SUCCESS", "label_ious": [0.8, 0.6], "multiview": None},
        {
            "class": "knife",
            "hard": [],
            "outcome": "SUCCESS",
            "label_ious": [0.9],
            "multiview": {"ok": True, "seconds": 1.0},
        },
        {"class": "fork", "hard": [], "outcome": "FAILURE", "label_ious": [], "multiview": None},
        {
            "class": "fork",
            "hard": ["flat"],
            "outcome": "SUCCESS",
            "label_ious": [0.5],
            "multiview": {"ok": False, "why": "4 wrist views see the object's box; at least 5", "seconds": 0.5},
        },
        {  # the carving refused, the saliency labels made consistent by a fitted box (label.multiview.boxes)
            "class": "knife",
            "hard": [],
            "outcome": "SUCCESS",
            "label_ious": [0.8],
            "multiview": {
                "ok": False,
                "why": "the views disagree: a median 0.70",
                "seconds": 0.25,
                "boxes": {"ok": True, "replaced": 2, "frames": 30, "seconds": 1.25},
            },
        },
    ]
    ious = label_ious(rows)
    assert ious["per_class"] == pytest.approx({"knife": 0.8, "fork": 0.5})
    assert ious["flat"] == pytest.approx(0.6) and ious["all"] == pytest.approx(0.725)
    mv = refined(rows)
    assert (mv["refined"], mv["fell_back"], mv["seconds_max"]) == (1, 2, 1.5) and mv["why"] == sorted(
        [rows[3]["multiview"]["why"], "the views disagree"]
    )
    assert (mv["box_fits"], mv["box_fit_replaced"], mv["box_fit_frames"]) == (1, 2, 30)
    assert refined(rows[:1]) is None


@pytest.mark.slow
def test_forks_are_taught_by_gaze_and_not_by_segmentation(tmp_path):
    """The seed's reason for IROS'23, on OMD's flattest class with the D435 model: HRI'23's
    segmentation gives no box the person confirms, the gaze box gives labels."""
    from bench.pipelines import run_pipelines

    # lockstep: the sessions depend on their seeds only, not on how busy the machine is. Without it, CI's
    # load gave the first fork a 33 cm gaze box whose projection took in the robot's dark base, which
    # GA-GBVS boxed (label IoU 0.33); in lockstep, under the same load, 0.86 and 0.90 (measured)
    cfg = SessionConfig().set_from_strings(["train.epochs=1", "record.views=12", "tree.lockstep=true"])
    out = run_pipelines(
        ["hri23", "iros23"], quick=True, cfg=cfg, n_classes=1, progress=None, keep=str(tmp_path), gt=["iros23"]
    )
    assert out["classes"] == ["fork"]
    hri, iros = out["pipelines"]["hri23"], out["pipelines"]["iros23"]
    assert hri["taught"] == 0 and hri["metrics"] is None  # measured: one fork without depth, one rejected
    assert iros["taught"] == 2
    for r in iros["objects"]:
        assert sum(r["label_ious"]) / len(r["label_ious"]) > 0.7  # GA-GBVS labels: 0.89-0.90 measured
    assert "fork" in tables(out) and out["metrics"]["taught_iros23"] == 2
    assert "AP50 %, OMD (" in tables(out)  # the class set the run taught, not another's name
    # --gt: the same frames' rendered boxes train a detector of their own, scored on the same test set
    assert "metrics_gt" in iros and "metrics_gt" not in hri
    assert out["metrics"]["map50_iros23_gt"] == iros["metrics_gt"]["AP50"] and "rendered boxes" in tables(out)
    # as redetection finds them (learn.rescore): the boxes re-scored by the bank of both forks' labelled frames
    assert out["metrics"]["map50_iros23_rescored"] == iros["metrics_rescored"]["AP50"]
    assert out["metrics"]["min_class_ap50_iros23"] == iros["metrics"]["per_class"]["fork"]["AP50"]
    assert "iros23 as redetection finds" in tables(out) and "hri23 as redetection" not in tables(out)
    assert (tmp_path / "iros23" / "bank.npz").exists() and not (tmp_path / "hri23" / "bank.npz").exists()


def _one_object_session(root, cls, colour, frames):
    """A bench one-object session's dataset: ``frames`` labelled frames of one box of ``colour``,
    its class as the session's only category (id 1, as every session numbers its own)."""
    import os

    import cv2
    import numpy as np

    from gazeteach.storage import atomic_write_json

    ds = os.path.join(root, "dataset")
    os.makedirs(os.path.join(ds, cls, f"{cls}00", "rgb"))
    images, annotations = [], []
    for i in range(frames):
        img = np.full((120, 160, 3), 200, np.uint8)
        img[30 + i : 90 + i, 40:120] = colour
        name = f"{cls}/{cls}00/rgb/{i:04d}.png"
        cv2.imwrite(os.path.join(ds, name), img[:, :, ::-1])
        images.append({"id": i + 1, "file_name": name, "width": 160, "height": 120, "object_dir": f"{cls}/{cls}00"})
        bbox = [40.0, 30.0 + i, 80.0, 60.0]
        annotations.append({"id": i + 1, "image_id": i + 1, "category_id": 1, "bbox": bbox, "own": True})
    atomic_write_json(
        os.path.join(ds, "coco.json"),
        {"images": images, "annotations": annotations, "categories": [{"id": 1, "name": cls}]},
    )
    return ds, img


def test_the_bench_bank_holds_every_session_s_objects_under_the_test_set_s_class_ids(tmp_path):
    """bench learning --pipelines re-scores the detector as redetection does (learn.rescore): by the
    bank of every taught object. Each one-object session calls its class 1; the bank must not."""
    import numpy as np

    from bench.pipelines import bank_of
    from gazeteach.prototypes import PrototypeRecogniser

    cat_id = {"fork": 1, "knife": 2, "stapler": 3}
    knife, knife_img = _one_object_session(tmp_path / "object00", "knife", (20, 20, 200), 12)
    fork, fork_img = _one_object_session(tmp_path / "object01", "fork", (200, 30, 20), 12)
    short, _ = _one_object_session(tmp_path / "object02", "stapler", (20, 200, 20), 5)
    rec = PrototypeRecogniser(bank_of([knife, fork, short], cat_id, str(tmp_path / "bank.npz")))
    assert sorted(np.bincount(rec.labels).tolist()) == [0, 4, 4]  # every 3rd of 12 frames, knife 2 and fork 1
    assert {c["name"]: c["id"] for c in rec.categories} == {"fork": 1, "knife": 2}
    assert [t["frames"] for t in rec.too_few] == [5]  # the stapler's 5 frames: under prototypes.MIN_FRAMES
    from gazeteach.prototypes import features

    box = np.array([[40, 41, 120, 101]], np.float32)
    assert rec.score(features(knife_img, box, rec.cfg))[0][0] == 2
    assert rec.score(features(fork_img, box, rec.cfg))[0][0] == 1
    assert bank_of([short], cat_id, str(tmp_path / "none.npz")) is None  # nothing with frames enough


def test_the_flat_figures_give_the_lowest_class_and_the_re_scored_detector_beside_the_detector_alone():
    from bench.pipelines import TARGETS, flat_metrics

    def met(ap50s):
        return {
            "AP50": sum(ap50s) / 2,
            "AP75": 0.6,
            "AP": 0.5,
            "per_class": {c: {"AP50": v} for c, v in zip("ab", ap50s)},
        }

    rows = [
        {"class": "a", "hard": [], "outcome": "SUCCESS", "label_ious": [0.9], "multiview": {"ok": True, "seconds": 1.5}}
    ]
    res = {"taught": 1, "objects": rows, "localisation": {}, "sim_s_per_taught_object": 1.0}
    res |= {"wall_s_per_taught_object": 1.0, "multiview": refined(rows)}
    m = flat_metrics(
        {"pipelines": {"multiview": res | {"metrics": met([0.9, 0.4]), "metrics_rescored": met([0.8, 0.7])}}}
    )
    assert m["min_class_ap50_multiview"] == 0.4 and m["min_class_ap50_multiview_rescored"] == 0.7
    assert (m["map50_multiview"], m["map50_multiview_rescored"]) == (0.65, 0.75)
    assert m["multiview_s_max_multiview"] == 1.5
    assert {k for k in TARGETS if k.endswith("_multiview_rescored")} <= set(m)  # the targets are measured
    alone = flat_metrics({"pipelines": {"iros23": res | {"metrics": None, "multiview": None}}})
    assert alone["min_class_ap50_iros23"] == 0.0 and "map50_iros23_rescored" not in alone  # nothing taught
