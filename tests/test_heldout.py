"""The session report's unseen-instance evaluation never sees an instance that was on the table."""

import numpy as np

import sim.heldout as H
from sim.world import SimWorld


def test_unseen_instances_are_other_instances_of_the_taught_classes():
    scene = [("mug", 1), ("mug", 0), ("ball", 3), ("box", 2)]
    assert H.unseen_instances(scene, ["mug", "ball"], 2) == [("mug", 2), ("mug", 3), ("ball", 0), ("ball", 1)]
    assert H.unseen_instances(scene, ["box"], 10) == [("box", i) for i in (0, 1, 3, 4, 5)]  # all the others


def test_instance_views_render_only_the_named_instance(monkeypatch):
    added = []
    real = SimWorld.add_object

    def spy(self, name, class_name, instance, *a, **k):
        added.append((class_name, instance))
        return real(self, name, class_name, instance, *a, **k)

    monkeypatch.setattr(SimWorld, "add_object", spy)
    imgs, boxes, labels = H.instance_views([("mug", 2), ("ball", 0)], {"mug": 1, "ball": 2}, 3, seed=0)
    assert added == [("mug", 2), ("ball", 0)]
    assert len(imgs) == 6 and all(i.shape == (240, 320, 3) for i in imgs)
    assert [set(l.tolist()) for l in labels] == [{1}] * 3 + [{2}] * 3
    assert all(len(b) == 1 and np.all(b[:, 2:] > b[:, :2]) for b in boxes)
