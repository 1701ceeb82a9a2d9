"""The detector's pretraining (the seed's COCO-without-the-taught-classes step) never sees an
object of a class the robot is taught: only distractors and rocks are in its scenes."""

from sim.objects import DISTRACTORS, FAMILIES


def test_pretraining_scenes_hold_no_taught_class(monkeypatch):
    from sim import pretrain
    from sim.world import SimWorld

    placed = []
    add_object, add_distractor = SimWorld.add_object, SimWorld.add_distractor

    def obj(self, name, class_name, *a, **k):
        placed.append(class_name)
        return add_object(self, name, class_name, *a, **k)

    def distractor(self, name, kind, *a, **k):
        placed.append(kind)
        return add_distractor(self, name, kind, *a, **k)

    monkeypatch.setattr(SimWorld, "add_object", obj)
    monkeypatch.setattr(SimWorld, "add_distractor", distractor)
    ds = pretrain.render_pretrain_set(scenes=4, views=2, seed=1)
    assert placed and set(placed) <= set(DISTRACTORS) | {"rock"}
    assert not set(placed) & set(FAMILIES) and not set(DISTRACTORS) & set(FAMILIES)
    assert len(ds) > 0 and all(set(lb.tolist()) == {1} for lb in ds.labels)  # one class-agnostic class
