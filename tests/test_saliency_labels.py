"""Saliency labels in the session: online during Record, the Label phase, relabelling, the
heatmap command, and their bad input (issue: saliency-aware gaze labels)."""

import os
import time

import cv2
import numpy as np
import pytest
from py_trees.common import Status

from app.cli import main as cli
from app.report import label_iou_for
from app.session import build_session, finish_session
from gazeteach import dataset
from gazeteach.config import ConfigError, LabelConfig, SessionConfig
from gazeteach.geometry import Intrinsics
from gazeteach.labels import gaze_in_view, saliency_roi
from gazeteach.storage import complete_frames, read_json

from conftest import scenario_from


def _scene():
    rng = np.random.default_rng(0)
    img = np.full((240, 320, 3), 110, np.uint8)
    img[80:160, 60:140] = [200, 60, 40]
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


@pytest.mark.slow
def test_saliency_labels_online_in_a_session_then_relabelled(tmp_path, capsys):
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    cfg.label.method = "ga-gbvs"
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    final = h.loop.run(max_sim_s=300)
    assert final == Status.SUCCESS
    obj_dir = h.results()[0]["object_dir"]
    meta = read_json(os.path.join(obj_dir, "object.json"))
    frames = complete_frames(obj_dir)
    assert meta["online_labels"]["online"] > 0  # made while the arm moved
    assert meta["online_labels"]["online"] + meta["online_labels"]["skipped"] == len(frames)
    methods = [l["method"] for i in frames for l in read_json(os.path.join(obj_dir, "roi", f"{i:04d}.json"))["labels"]]
    assert methods and methods.count("ga-gbvs") / len(methods) > 0.9
    # each saliency label's map is kept beside it (the 3D view shows it on the frame)
    own = {
        i: [l for l in read_json(os.path.join(obj_dir, "roi", f"{i:04d}.json"))["labels"] if l["own"]] for i in frames
    }
    by_map = {i for i, ls in own.items() if ls and ls[0]["method"] == "ga-gbvs"}
    maps = {
        int(f[:4]): cv2.imread(os.path.join(obj_dir, "saliency", f), cv2.IMREAD_GRAYSCALE)
        for f in os.listdir(os.path.join(obj_dir, "saliency"))
    }
    assert by_map and by_map <= set(maps) and all(maps[i].max() == 255 for i in by_map)  # the map in [0, 1], scaled
    assert np.mean(label_iou_for(obj_dir, "mug")) > 0.7
    finish_session(h, Status.SUCCESS, 0)
    # relabel the recorded session with the other methods
    for method in ("projection", "dga-gbvs"):
        assert cli(["label", str(tmp_path / "s"), "--method", method]) == 0
        roi = read_json(os.path.join(obj_dir, "roi", f"{frames[0]:04d}.json"))
        assert roi["method"] == method
        assert np.mean(label_iou_for(obj_dir, "mug")) > 0.7
    assert "frames labelled (dga-gbvs" in capsys.readouterr().out
    # relabelled with the multi-view refinement, the carving refused (no voxel count is enough): the
    # saliency boxes are made consistent by one fitted box, as the Label phase does
    refuse = ["--set", "label.refine=multiview", "--set", "label.multiview.min_voxels=100000000"]
    assert cli(["label", str(tmp_path / "s"), "--method", "ga-gbvs", *refuse]) == 0
    hull = read_json(os.path.join(obj_dir, "object.json"))["hull"]
    assert not hull["ok"] and "carve the box empty" in hull["why"] and "ok" in hull["boxes"], hull
    out = capsys.readouterr().out
    assert "multi-view shape from" in out and "one box fitted to the saliency boxes" in out, out
    with pytest.raises(SystemExit):
        cli(["label", str(tmp_path / "s"), "--method", "magic"])


def test_saliency_roi_without_usable_gaze_says_why():
    img, cfg = _scene(), LabelConfig(method="ga-gbvs")
    assert saliency_roi(img, [], "ga-gbvs", cfg) == (None, {"reason": "no_gaze_in_view", "gaze": 0})
    for bad in ([[100, 120, -0.5]], [[-5, 10, 0.4]], [[np.nan, 10, 0.4]], [[400, 10, 0.4]]):
        assert saliency_roi(img, bad, "ga-gbvs", cfg)[1]["reason"] == "no_gaze_in_view"
    box, info = saliency_roi(img, [[100, 120, 0.4], [90, 110, 0.4]], "ga-gbvs", cfg)
    assert box is not None and np.all(np.isfinite(box)) and info["gaze"] == 2
    # a textureless image: the map is the gaze's own spread, a finite box around it
    flat = np.full((240, 320, 3), 90, np.uint8)
    box, _ = saliency_roi(flat, [[160, 120, 0.4]], "dga-gbvs", cfg)
    assert box is not None and box[0] < 160 < box[2] and box[1] < 120 < box[3]


def test_gaze_behind_the_camera_or_outside_is_not_projected():
    K = Intrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)
    T = np.eye(4)  # camera at the origin looking along +z
    g = gaze_in_view([[0, 0, 0.5], [0, 0, -0.5], [5, 0, 0.5], [np.nan, 0, 1]], T, K)
    assert g.shape == (1, 3) and np.allclose(g[0], [160, 120, 0.5])


def test_an_object_in_view_without_gaze_keeps_its_projection_label():
    K = Intrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)
    rng = np.random.default_rng(0)
    cloud = rng.uniform([-0.03, -0.03, 0.47], [0.03, 0.03, 0.53], (300, 3))
    obj = {
        "class": "cup",
        "cloud": cloud,
        "aabb_min": cloud.min(0).tolist(),
        "aabb_max": cloud.max(0).tolist(),
        "gaze_points": [],
        "dir": "/x/dataset/cup/cup00",
    }
    labels = dataset.label_frame(_scene(), None, np.eye(4), K, [obj], obj["dir"], LabelConfig(method="ga-gbvs"))
    assert len(labels) == 1 and labels[0]["method"] == "projection" and labels[0]["fallback"] == "no_gaze_in_view"
    obj["gaze_points"] = [[0.0, 0.0, 0.5]]
    labels = dataset.label_frame(_scene(), None, np.eye(4), K, [obj], obj["dir"], LabelConfig(method="ga-gbvs"))
    assert labels[0]["method"] == "ga-gbvs" and "fallback" not in labels[0]


def test_the_online_labeller_skips_frames_it_cannot_keep_up_with(tmp_path, monkeypatch):
    def slow(*a, **k):
        time.sleep(0.05)
        return []

    monkeypatch.setattr(dataset, "label_frame", slow)
    (tmp_path / "roi").mkdir()
    lab = dataset.OnlineLabeller({"dir": str(tmp_path)}, LabelConfig(method="ga-gbvs", online_queue=1))
    from types import SimpleNamespace

    frame = SimpleNamespace(rgb=None, depth=None, T_base_cam=np.eye(4), intrinsics=None)
    taken = [lab.submit(i, frame) for i in range(20)]
    stats = lab.close()
    assert stats["error"] is None
    assert stats["skipped"] > 0 and stats["online"] == sum(taken) and stats["online"] + stats["skipped"] == 20
    assert len(os.listdir(tmp_path / "roi")) == stats["online"]


def test_label_method_must_be_known():
    with pytest.raises(ConfigError, match="label.method"):
        SessionConfig().set_from_strings(["label.method=magic"])
    with pytest.raises(ConfigError, match=r"label\.saliency\.graph"):
        SessionConfig().set_from_strings(["label.saliency.graph=fast"])


def test_heatmap_command(tmp_path, capsys):
    img = tmp_path / "scene.png"
    cv2.imwrite(str(img), _scene())
    gaze = tmp_path / "gaze.csv"
    gaze.write_text("x,y\n100,120\n105,118\n")
    out = tmp_path / "hm.png"
    assert cli(["heatmap", str(img), str(gaze), "-o", str(out)]) == 0
    panel = cv2.imread(str(out))
    assert panel.shape == (240, 640, 3)
    assert "2/2 gaze points in the image" in capsys.readouterr().out
    gaze.write_text("x,y\n100,120\nabc,3\n")
    assert cli(["heatmap", str(img), str(gaze), "-o", str(out)]) == 2
    assert "line 3" in capsys.readouterr().err
    gaze.write_text("900,900\n")  # nothing inside: plain GBVS, said so
    assert cli(["heatmap", str(img), str(gaze), "-o", str(out)]) == 0
    assert "no gaze point inside the image" in capsys.readouterr().err
    assert cli(["heatmap", str(tmp_path / "none.png"), str(gaze), "-o", str(out)]) == 2
