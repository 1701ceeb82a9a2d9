import pytest

from sim.scenario import ScenarioError, available, load_scenario, parse_scenario

BASE = {"objects": [{"name": "m", "class": "mug", "xy": [0.45, 0.1]}], "teach": [{"object": "m"}]}


def test_shipped_scenarios_load():
    assert {"default", "quick"} <= set(available())
    d = load_scenario("default")
    assert len(d.teach) >= 4 and len({o.class_name for o in d.objects if o.name in {t.object for t in d.teach}}) >= 4
    assert len(load_scenario("quick").teach) == 2


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*default"):
        load_scenario("nope")


def test_malformed_yaml(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("objects: [ {name: m, class: mug\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(str(p))


@pytest.mark.parametrize(
    "change,fragment",
    [
        ({"objects": [{"name": "m", "class": "unicorn", "xy": [0.45, 0.1]}]}, "unknown class 'unicorn'"),
        ({"objects": [{"name": "m", "class": "mug", "xy": [3.0, 0.1]}]}, "not on the table"),
        ({"objects": [{"name": "m", "class": "mug", "xy": "here"}]}, "xy = 'here': Input should be a valid tuple"),
        (
            {
                "objects": [
                    {"name": "m", "class": "mug", "xy": [0.45, 0.1]},
                    {"name": "n", "class": "mug", "xy": [0.46, 0.1]},
                ]
            },
            "overlap",
        ),
        ({"teach": [{"object": "ghost"}]}, "not on the table"),
        ({"teach": []}, "at least one"),
        ({"colour": "red"}, "unknown key"),
        ({"person": {"gaze_hz": 3}}, "unknown setting"),
        # each entry is its section of the config model: strict types, ranges, NaN refused, the setting named
        ({"objects": [{"class": "mug", "xy": [0.45, 0.1], "instance": 9}]}, r"objects\[0\]: instance = 9"),
        ({"objects": [{"class": "mug", "xy": [0.45, 0.1], "yaw": float("nan")}]}, "yaw = nan"),
        ({"objects": [{"class": "mug"}]}, r"objects\[0\]: xy is missing"),
        ({"objects": [{"class": "mug", "xy": [0.45, 0.1], "size": 2}]}, "unknown setting.*size"),
        ({"distractors": [{"kind": "duck", "xy": [0.45, 0.1, 0.0]}]}, r"distractors\[0\]: xy"),
        ({"teach": [{"object": "m", "rejects": -1}]}, r"teach\[0\]: rejects = -1.*greater than or equal to 0"),
        ({"teach": [{"object": "m", "silent": "yes"}]}, "silent = 'yes'"),
        ({"teach": [{"object": "m", "names": ["mug"]}]}, "the answers are 'name'"),
        ({"teach": [{"object": "m", "glances": {"ghost": 0.2}}]}, "'ghost' is not another object"),
        ({"teach": [{"object": "m", "move_to": [0.5]}]}, "move_to"),
        ({"seed": 1.5}, "seed must be an integer"),
        ({"world": {"arm_dof": "7"}}, "world.arm_dof = '7'"),
        ({"world": {"renderer": "vulkan"}}, "world.renderer = 'vulkan'"),
        ({"world": {"table_x": [0, 2]}}, r"world: unknown setting\(s\) \['table_x'\]"),
        ({"world": {"preset": "perfect"}}, "world.preset 'perfect'"),
        ({"world": {"hand_eye_error_m": -0.001}}, "world.hand_eye_error_m = -0.001"),
        ({"heldout": {"views_per_object": -1}}, "heldout.views_per_object = -1"),
        ({"faults": {"gaze_nan_rate": 2}}, "gaze_nan_rate = 2"),
        ({"faults": {"gaze_dropouts": [[5, 3]]}}, "start first"),
        ({"faults": {"ik_fail": 0.3}}, "unknown setting.*ik_fail"),
    ],
)
def test_bad_scenarios_say_what_is_wrong(change, fragment):
    with pytest.raises(ScenarioError, match=fragment):
        parse_scenario({**BASE, **change})


def test_a_scenario_s_lists_and_presets_become_its_sections():
    sc = parse_scenario(
        {
            **BASE,
            "world": {"preset": "imperfect", "park_q": [0, 0.3, 0, -2.8, 0, 3.1, 0.785]},
            "heldout": {"views_per_object": 4},
            "faults": {"gaze_dropouts": [[1, 2]], "arm_stop_motions": [2]},
            "teach": [{"object": "m", "name": ["", "mug"], "move_to": [0.5, 0.0]}],
        }
    )
    assert sc.world.park_q == (0, 0.3, 0, -2.8, 0, 3.1, 0.785) and sc.world.hand_eye_error_m == 0.002
    assert sc.world.table_x == (0.25, 1.0)  # not a scenario's to set
    assert (sc.heldout.views_per_object, sc.heldout.unseen_per_class) == (4, 2)
    assert sc.faults.gaze_dropouts == [(1.0, 2.0)] and sc.faults.calibration_stuck_after_s == float("inf")
    assert sc.teach[0].names == ["", "mug"] and sc.teach[0].move_to == (0.5, 0.0)
    assert (
        sc.objects[0].name == "m"
        and parse_scenario({**BASE, "objects": [{"class": "mug", "xy": [0.45, 0.1]}], "teach": [{"object": "mug_0"}]})
        .objects[0]
        .name
        == "mug_0"
    )


def test_not_a_mapping():
    with pytest.raises(ScenarioError, match="mapping"):
        parse_scenario(["objects"])


def test_every_object_instance_is_a_finite_mesh_of_its_own():
    import numpy as np

    from sim.objects import FAMILIES, INSTANCES_PER_CLASS, make_object

    for cls in FAMILIES:
        sizes = []
        for i in range(INSTANCES_PER_CLASS):
            m = make_object(cls, i)
            assert all(np.isfinite(x.vertices).all() for x in m.visual + m.collision), (cls, i)
            lo, hi = m.local_aabb
            sizes.append(tuple(np.round(hi - lo, 4)))
        assert len(set(sizes)) == INSTANCES_PER_CLASS, cls  # instances differ in size


def test_pretraining_rocks_are_closed_outward_hulls_on_the_table():
    import numpy as np

    from sim.objects import rock

    for s in range(20):
        m = rock(s).visual[0]
        v, f = m.vertices, m.faces
        assert np.isfinite(v).all() and abs(v[:, 2].min()) < 1e-12 and 0.01 < np.ptp(v, axis=0).max() < 0.13
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert (counts == 2).all()  # closed: every edge has two faces
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        assert (np.einsum("ij,ij->i", n, v[f].mean(axis=1) - v.mean(axis=0)) > 0).all()  # faces point outward
    assert rock(3).colors != rock(4).colors
