import errno
import os

import numpy as np
import pytest

from gazeteach.geometry import Intrinsics, look_at
from gazeteach.labels import projection_roi
from gazeteach.storage import FrameWriter, Session, StorageError, atomic_write_bytes, complete_frames
from gazeteach.types import RGBDFrame

K = Intrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)


def _cube(c, h=0.05, n=10):
    g = np.linspace(-h, h, n)
    X, Y, Z = np.meshgrid(g, g, g)
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) + c


def test_projection_label_centred_and_clipped():
    T = look_at([0, 0, 1.0], [0, 0, 0], up=(0, 1, 0))
    box, info = projection_roi(_cube([0, 0, 0]), T, K)
    assert abs((box[0] + box[2]) / 2 - 160) < 1 and abs((box[1] + box[3]) / 2 - 120) < 1
    box2, _ = projection_roi(_cube([0.6, 0, 0]), T, K)  # partly outside the image
    assert box2[2] == 320 and box2[0] < 320
    box3, info3 = projection_roi(_cube([0, 0, 2.0]), T, K)  # behind the camera
    assert box3 is None and info3["in_front"] == 0


def test_projection_label_respects_occlusion():
    T = look_at([0, 0, 1.0], [0, 0, 0], up=(0, 1, 0))
    depth = np.full((240, 320), 0.3, np.float32)  # a wall 0.3 m in front
    box, info = projection_roi(_cube([0, 0, 0]), T, K, depth, 20, occlusion_margin_m=0.17)
    assert box is None and info["visible"] == 0
    depth[:] = 0.97  # the object's own front face
    box, _ = projection_roi(_cube([0, 0, 0]), T, K, depth, 20, occlusion_margin_m=0.17)
    assert box is not None


def test_atomic_write_reports_a_full_disk(tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(StorageError, match="free disk space"):
        atomic_write_bytes(str(tmp_path / "x.bin"), b"abc")
    assert os.listdir(tmp_path) == []  # no temp file left behind


def test_frame_writer_writes_complete_frames(tmp_path):
    s = Session(str(tmp_path / "s"))
    d = s.new_object_dir("coffee mug")
    assert os.path.basename(os.path.dirname(d)).startswith("coffee_mug-")
    w = FrameWriter(d)
    for i in range(3):
        f = RGBDFrame(np.zeros((24, 32, 3), np.uint8), np.full((24, 32), 0.5, np.float32), K, np.eye(4), i * 0.1, "cam")
        w.put(i, f, {"index": i})
    w.close()
    assert complete_frames(d) == [0, 1, 2]
    assert not [f for _, _, fs in os.walk(d) for f in fs if f.endswith(".tmp")]


def test_checksums_find_a_changed_frame(tmp_path):
    """Each frame's pose file carries the SHA-256 of its images: one flipped byte in a complete frame
    makes it corrupt, and an image whose pose never came is partial (a kill between the files)."""
    from gazeteach.storage import verify_frames

    d = Session(str(tmp_path / "s")).new_object_dir("mug")
    w = FrameWriter(d)
    rng = np.random.default_rng(0)
    for i in range(4):
        rgb = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
        w.put(i, RGBDFrame(rgb, np.full((24, 32), 0.5, np.float32), K, np.eye(4), i * 0.1, "cam"), {"index": i})
    w.close()
    v = verify_frames(d)
    assert v == {"complete": [0, 1, 2, 3], "corrupt": [], "partial": []}
    for sub in ("rgb", "depth"):
        path = os.path.join(d, sub, f"{2 if sub == 'rgb' else 3:04d}.png")
        with open(path, "r+b") as fh:
            fh.seek(100)
            b = fh.read(1)
            fh.seek(100)
            fh.write(bytes([b[0] ^ 0xFF]))
    open(os.path.join(d, "rgb", "9999.png"), "wb").close()  # a frame whose pose never came
    v = verify_frames(d)
    assert v["corrupt"] == [2, 3] and v["complete"] == [0, 1] and v["partial"] == [9999]


def test_session_dir_is_not_clobbered(tmp_path):
    (tmp_path / "mine.txt").write_text("precious")
    with pytest.raises(StorageError, match="--overwrite"):
        Session(str(tmp_path))
    with pytest.raises(StorageError, match="not a gazeteach session"):
        Session(str(tmp_path), overwrite=True)
    assert (tmp_path / "mine.txt").read_text() == "precious"


def test_thin_learned_keeps_every_nth_frame_of_learned_objects_only():
    from gazeteach.dataset import thin_learned

    coco = {"images": [{"id": i, "object_dir": "a/a00" if i < 10 else "b/b00"} for i in range(16)]}
    ids = [i for i in range(16) if i not in (4, 5)]  # 4 and 5 validate
    assert thin_learned(coco, ids, {"a/a00"}, 2) == [0, 2, 6, 8] + list(range(10, 16))
    assert thin_learned(coco, ids, {"a/a00"}, 1) == ids
    assert thin_learned(coco, ids, set(), 3) == ids
