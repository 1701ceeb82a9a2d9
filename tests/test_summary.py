"""The session's picture and the progress lines (issue: the first ten minutes)."""

import io

import numpy as np

from gazeteach.progress import Progress
from gazeteach.summary import TILE, contact_sheet, judge


def test_judge_matches_by_class_and_iou_once_per_true_box():
    true_b, true_l = [[10, 10, 50, 50], [60, 60, 90, 90]], [1, 2]
    boxes = [[11, 11, 50, 49], [12, 10, 50, 50], [60, 60, 90, 90], [0, 0, 5, 5], [61, 61, 90, 90]]
    labels = [1, 1, 1, 2, 2]
    scores = [0.9, 0.8, 0.7, 0.6, 0.3]
    right, found = judge(boxes, labels, scores, true_b, true_l, min_score=0.5)
    assert right == {0: True, 1: False, 2: False, 3: False}  # a second hit, a wrong class, a miss
    assert 4 not in right and found == [True, False]  # below min_score: not drawn, box 2 missed


def test_contact_sheet_has_a_row_per_object_and_the_unseen_views():
    rgb = np.full((240, 320, 3), 128, np.uint8)
    objects = [
        {"class": "mug", "body": rgb, "box": [10, 10, 100, 100], "views": [(rgb, [5, 5, 50, 50]), (rgb, None)]},
        {"class": "ball", "body": None, "box": None, "views": []},
    ]
    unseen = [
        {
            "image": rgb,
            "true_boxes": [[10, 10, 60, 60]],
            "true_labels": [1],
            "boxes": np.array([[10, 10, 60, 60]]),
            "labels": np.array([1]),
            "scores": np.array([0.9]),
            "what": "unseen mug #3",
        }
    ] * 5
    sheet = contact_sheet(objects, unseen, {1: "mug", 2: "ball"}, per_row=4)
    assert sheet.dtype == np.uint8 and sheet.shape[1] == 4 * TILE[0]
    assert sheet.shape[0] == 26 + 2 * TILE[1] + 26 + 2 * TILE[1]  # heading, 2 objects, heading, 5 views in 2 rows
    green = (sheet[..., 1] > 180) & (sheet[..., 0] < 80)
    assert green.any()  # the right detections are drawn green


def test_progress_on_a_log_prints_readable_lines():
    out = io.StringIO()
    p = Progress("training", stream=out, log_every=0.25)
    for it in range(1, 101):
        p(it, 100, 0.5)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and 4 <= len(lines) <= 6
    assert lines[-1] == "training: 100/100 (100 %) loss 0.500"
