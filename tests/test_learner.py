"""The learner behind its directory interface, in its own process: a request in, a model and
progress out; stopped, killed, or refused an unwritable directory, it says so and the next
request trains again. And the worker machinery the tick loop waits with."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from gazeteach.config import TrainConfig
from gazeteach.learner import ERROR, PROGRESS, RESULT, Learner, plan, read_request, write_request
from gazeteach.storage import atomic_write_json, encode_png, read_json

TINY = TrainConfig(epochs=1, image_size=64, batch_size=4, cache_augmentations=1, transfer="s", warmup_iters=2)


def tiny_dataset(root, n=8, classes=("mug", "ball")):
    """A dataset directory the way Label leaves one: per object a sweep of frames with one box."""
    rng = np.random.default_rng(0)
    images, anns = [], []
    for c, name in enumerate(classes):
        d = os.path.join(root, name, f"{name}00", "rgb")
        os.makedirs(d)
        for i in range(n):
            img = np.full((96, 128, 3), 120, np.uint8) + rng.integers(0, 20, (96, 128, 3), dtype=np.uint8)
            x0, y0 = 30 + 3 * i, 20 + 2 * c
            img[y0 : y0 + 40, x0 : x0 + 40] = (200, 40, 40) if c == 0 else (40, 40, 200)
            path = os.path.join(d, f"{i:04d}.png")
            with open(path, "wb") as fh:
                fh.write(encode_png(img))
            images.append(
                {
                    "id": len(images) + 1,
                    "file_name": os.path.relpath(path, root),
                    "width": 128,
                    "height": 96,
                    "object_dir": f"{name}/{name}00",
                    "frame": i,
                }
            )
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": len(images),
                    "category_id": c + 1,
                    "bbox": [x0, y0, 40, 40],
                    "area": 1600,
                    "iscrowd": 0,
                    "own": True,
                }
            )
    cats = [{"id": k + 1, "name": n, "supercategory": "object"} for k, n in enumerate(classes)]
    atomic_write_json(os.path.join(root, "coco.json"), {"images": images, "annotations": anns, "categories": cats})
    return root


@pytest.fixture(scope="module")
def learner():
    """One learner process for the module's cases (starting one costs a torch import and a model
    build): they run in order on one worker, the kill last."""
    lr = Learner(threads=1)
    yield lr
    lr.close()


def request(tmp_path, k: int) -> str:
    """Object k's training request on the tiny dataset (made once per test), as Hand To Learner writes it."""
    ds = str(tmp_path / "dataset")
    if not os.path.exists(ds):
        tiny_dataset(ds)
    d = str(tmp_path / "model" / f"after_object_{k:02d}")
    write_request(d, ds, TINY, None, None)
    return d


def wait_answer(lr, timeout=300.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        a = lr.poll(0.2)
        if a is not None:
            return a
    raise AssertionError("the learner did not answer")


def test_a_request_without_labels_is_refused_with_a_reason(tmp_path):
    root = tmp_path / "dataset"
    root.mkdir()
    atomic_write_json(str(root / "coco.json"), {"images": [], "annotations": [], "categories": []})
    with pytest.raises(ValueError, match="no labelled frames"):
        write_request(str(tmp_path / "m"), str(root), TINY, None, None)


@pytest.mark.slow
@pytest.mark.xdist_group("learner")
def test_the_learner_trains_a_request_in_its_own_process_and_reuses_it(tmp_path, learner):
    ds = tiny_dataset(str(tmp_path / "dataset"))
    d1 = str(tmp_path / "model" / "after_object_01")
    req = write_request(d1, ds, TINY, None, None)
    assert req["images"] == 16 and req["classes"] == ["mug", "ball"]
    # the snapshot is what the training sees: a dataset that grows later does not change it
    atomic_write_json(os.path.join(ds, "coco.json"), {"images": [], "annotations": [], "categories": []})
    learner.train(d1)
    pid = learner.pid
    assert pid is not None and pid != os.getpid()
    assert wait_answer(learner) == ("done", "")
    res = read_json(os.path.join(d1, RESULT))
    assert os.path.exists(res["model_path"]) and res["train_images"] == len(
        plan(*read_request(d1)[1:2], TINY, None)["train_ids"]
    )
    assert read_json(os.path.join(d1, PROGRESS))["status"] == "done"
    from gazeteach.detector import load_model

    _, meta = load_model(res["model_path"])
    assert [c["name"] for c in meta["categories"]] == ["mug", "ball"]
    # a second request: the same process, and its frozen-feature cache serves the same frames again
    d2 = str(tmp_path / "model" / "after_object_02")
    os.makedirs(d2)
    for f in ("request.json", "coco.json"):
        with open(os.path.join(d1, f)) as a, open(os.path.join(d2, f), "w") as b:
            b.write(a.read())
    learner.train(d2)
    assert learner.pid == pid
    assert wait_answer(learner) == ("done", "")
    assert read_json(os.path.join(d2, RESULT))["feature_cache"]["reused"] > 0


@pytest.mark.slow
@pytest.mark.xdist_group("learner")
def test_a_stopped_training_and_an_unwritable_model_directory_are_errors_that_say_why(tmp_path, learner):
    d1 = request(tmp_path, 1)
    learner.train(d1)
    learner.stop()
    assert wait_answer(learner) == ("cancelled", "")
    assert read_json(os.path.join(d1, ERROR))["reason"] == "cancelled"
    # the model directory cannot take the epoch's checkpoint (a directory in its place; root ignores modes)
    d2 = request(tmp_path, 2)
    os.makedirs(os.path.join(d2, "epoch_001.pt", "x"))
    learner.train(d2)
    kind, why = wait_answer(learner)
    assert kind == "error" and "epoch_001.pt" in why
    assert read_json(os.path.join(d2, ERROR))["reason"] == "train_error"
    assert not os.path.exists(os.path.join(d2, RESULT))


@pytest.mark.slow
@pytest.mark.xdist_group("learner")
def test_a_killed_learner_says_so_and_the_next_request_starts_a_new_one(tmp_path, learner):
    d1 = request(tmp_path, 1)
    learner.train(d1)
    t_end = time.monotonic() + 300
    while not os.path.exists(os.path.join(d1, PROGRESS)) and time.monotonic() < t_end:
        time.sleep(0.1)  # mid-training: it has started writing progress
    first = learner.pid
    os.kill(first, signal.SIGKILL)
    kind, why = wait_answer(learner)
    assert kind == "died" and "signal 9" in why
    assert not os.path.exists(os.path.join(d1, RESULT))
    d2 = request(tmp_path, 2)
    learner.train(d2)
    assert learner.pid != first
    assert wait_answer(learner) == ("done", "")


def test_wait_any_wakes_on_whichever_job_ends_first():
    from gazeteach.worker import Job, wait_all, wait_any

    release = [threading.Event(), threading.Event()]
    jobs = [Job(f"j{k}", lambda job, ev: ev.wait(30), release[k]).start() for k in range(2)]
    t0 = time.monotonic()
    release[1].set()  # the second job ends; the first still runs
    assert wait_any(jobs, 20.0) and time.monotonic() - t0 < 15.0
    assert not wait_all(jobs, 0.05)
    release[0].set()
    assert wait_all(jobs, 20.0)
    assert wait_any([], 0.0) is False
