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
        ({"objects": [{"name": "m", "class": "mug", "xy": "here"}]}, "'xy' must be two"),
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
    ],
)
def test_bad_scenarios_say_what_is_wrong(change, fragment):
    with pytest.raises(ScenarioError, match=fragment):
        parse_scenario({**BASE, **change})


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
