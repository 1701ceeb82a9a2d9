"""A world at rest is not integrated (sim/world.py SimWorld.step): it stops stepping physics once
the arm holds still and nothing moves, and wakes when the arm is commanded or an object is moved
from outside. The person's view of an unchanged scene is not rendered again."""

import numpy as np
import pytest

from sim.person import PersonConfig, SimPerson, TeachItem
from sim.world import PANDA_PARK, SimWorld


@pytest.fixture
def world():
    w = SimWorld()
    w.add_object("mug", "mug", 0, (0.5, 0.1))
    w.settle(0.3)
    yield w
    w.close()


def parked(t):
    return PANDA_PARK


def pose(w, name):
    pos, orn = w.p.getBasePositionAndOrientation(w.objects[name].uid, physicsClientId=w.cid)
    return np.array(pos), np.array(orn)


def test_a_still_world_stops_integrating_and_keeps_its_clock(world):
    for _ in range(5):
        world.step(0.1, parked)
    assert world.at_rest
    rev, (p0, _) = world.revision, pose(world, "mug")
    for _ in range(20):
        world.step(0.1, parked)
    assert world.revision == rev  # no physics step in 2 s
    assert world.time == pytest.approx(2.5)
    assert np.array_equal(pose(world, "mug")[0], p0)


def test_an_object_moved_from_outside_wakes_it_and_falls_to_the_table(world):
    for _ in range(5):
        world.step(0.1, parked)
    assert world.at_rest
    (x, y, z), orn = pose(world, "mug")
    world.p.resetBasePositionAndOrientation(world.objects["mug"].uid, [x, y, z + 0.1], orn, physicsClientId=world.cid)
    world.step(0.1, parked)
    assert not world.at_rest
    for _ in range(20):
        world.step(0.1, parked)
    assert world.at_rest
    assert pose(world, "mug")[0][2] == pytest.approx(z, abs=0.003)  # back on the table, not hanging in the air


def test_an_arm_moving_clear_of_the_objects_keeps_it_at_rest_and_one_reaching_into_them_wakes_it(world):
    for _ in range(5):
        world.step(0.1, parked)
    assert world.at_rest
    q = PANDA_PARK + 0.2  # still folded away, far from the mug
    rev = world.revision
    world.step(0.1, lambda t: q)
    assert world.at_rest and world.revision > rev  # posed, not integrated
    assert np.allclose(world.arm_q(), q, atol=1e-6)
    (x, y, _), _ = pose(world, "mug")
    p = world.p
    reach = np.array(p.calculateInverseKinematics(world.robot, world.ee_link, [x, y, 0.06], physicsClientId=world.cid))
    reach = reach[: len(world.arm_joints)]
    path = lambda t: q + min(1.0, (t - world_t0) / 1.0) * (reach - q)  # noqa: E731
    world_t0 = world.time
    woke = False
    for _ in range(12):
        world.step(0.1, path)
        woke = woke or not world.at_rest
    assert woke  # the hand came down onto the mug: physics ran


def test_the_person_does_not_render_an_unchanged_scene_again(world, monkeypatch):
    for _ in range(5):
        world.step(0.1, parked)
    person = SimPerson(world, PersonConfig(), [TeachItem("mug", ["mug"])], seed=3)
    person.begin_object(0)
    renders = []  # what was rendered: the eye's view (person.view) or the headset's spatial mesh
    real = world.render
    monkeypatch.setattr(world, "render", lambda T, spec: renders.append(spec) or real(T, spec))

    def count():
        eye = sum(s == person.cfg.view for s in renders)
        return eye, len(renders) - eye

    t = 0.0
    for _ in range(40):  # 4 s: the eye view's cache would refresh every 1 s, the mesh every 3.5 s
        person.gaze(t, t + 0.1)
        world.step(0.1, parked)
        t += 0.1
    assert count() == (1, 1)
    world.move_object("mug", (0.55, 0.05))
    for _ in range(15):
        person.gaze(t, t + 0.1)
        world.step(0.1, parked)
        t += 0.1
    eye, mesh = count()
    assert eye >= 2 and mesh >= 2  # a changed scene is looked at anew, and meshed anew
