"""The configuration model (gazeteach/config/): strict types, ranges from the physics named in the
error, the checks across settings, and old names refused with the new one."""

import dataclasses

import pytest

from gazeteach.config import ConfigError, SessionConfig, load_config


def _set(*items):
    return SessionConfig().set_from_strings(list(items))


@pytest.mark.parametrize(
    "item,named",
    [
        ("tree.confirm_timeout_s=-1", "tree.confirm_timeout_s"),  # a negative timeout
        ("arc.radius_min_term_m=0", "arc.radius_min_term_m"),  # a radius of 0
        ("record.rate_hz=0", "record.rate_hz"),  # a rate of 0 Hz
        ("train.hue_jitter=0.7", "train.hue_jitter"),  # beyond torchvision's 0.5
        ("segment.plane_probability=1.5", "segment.plane_probability"),
        ("train.rehearsal_stride=0", "train.rehearsal_stride"),  # every 0th frame: a division by zero
        ("tree.train=yes", "tree.train"),  # a strict boolean
        ("tree.train=1", "tree.train"),
        ("train.epochs=2.5", "train.epochs"),  # no silent truncation
        ('train.epochs="3"', "train.epochs"),
        ("label.method=saliency", "label.method"),
    ],
)
def test_a_bad_value_is_refused_with_the_settings_name(item, named):
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        _set(item)


def test_good_values_pass_and_a_float_takes_an_integer():
    c = _set("tree.confirm_timeout_s=5", "tree.train=false", "train.epochs=3", "arc.extra_rings_deg=[20, 65]")
    assert c.tree.confirm_timeout_s == 5.0 and isinstance(c.tree.confirm_timeout_s, float)
    assert c.tree.train is False and c.train.epochs == 3 and c.arc.extra_rings_deg == (20.0, 65.0)


def test_every_default_is_in_its_range_and_every_number_has_one():
    from gazeteach.config import docs

    c = SessionConfig()  # constructing validates every default
    unranged, n = [], 0
    for sec in [f.name for f in dataclasses.fields(c)] + [docs.ROS]:
        for path, _cls, _name, info in docs.settings(sec):
            n += 1
            if info.annotation in (int, float) and not info.metadata:
                unranged.append(path)
            assert info.description, f"{path} has no description"
    # numbers that may be negative, or anything (a height in base_link)
    assert unranged == ["segment.gaze_box.table_z_m"], unranged
    assert n == 176 + 64  # the session's settings and the ROS parameters


def test_the_checks_across_settings_are_the_models():
    c = SessionConfig()
    with pytest.raises(ConfigError, match="workspace_min"):
        dataclasses.replace(c, segment=dataclasses.replace(c.segment, workspace_min=(2.0, -0.9, -0.1)))
    with pytest.raises(ConfigError, match="segment.method gaze"):
        dataclasses.replace(c, tree=dataclasses.replace(c.tree, dialogue="iros23"))
    with pytest.raises(ConfigError, match="lr_steps"):
        _set("train.lr_steps=[0.9, 0.5]").check()
    ok = dataclasses.replace(
        c, tree=dataclasses.replace(c.tree, dialogue="iros23"), segment=dataclasses.replace(c.segment, method="gaze")
    )
    assert ok.tree.dialogue == "iros23"


def test_an_old_name_fails_with_the_new_one(tmp_path):
    f = tmp_path / "old.yaml"
    f.write_text("tree: {move_attempts: 2}\n")
    with pytest.raises(ConfigError, match="tree.move_attempts is now tree.move_retries"):
        load_config(str(f))
    f.write_text("label: {complete_hidden_side: false}\n")
    with pytest.raises(ConfigError, match="label.complete_hidden_side is now label.mirror_cloud"):
        load_config(str(f))
    with pytest.raises(ConfigError, match=r"segment.top_band_m is no longer a setting \(.*TOP_BAND_M"):
        SessionConfig().update({"segment": {"top_band_m": 0.02}})
    f.write_text("tree: {move_retries: 0, confirm_timeout_s: 12}\nrecord: {views: 36}\n")
    c = load_config(str(f))
    assert c.tree.move_retries == 0 and c.record.views == 36 and ("tree", "move_retries") in c.explicit


def test_a_sub_section_is_set_by_its_path_and_an_old_prefix_names_it():
    c = _set("segment.proposal.mode=fast", "segment.gaze_box.max_m=0.3")
    assert c.segment.proposal.mode == "fast" and c.segment.gaze_box.max_m == 0.3
    assert ("segment", "proposal.mode") in c.explicit
    c2 = SessionConfig().update({"segment": {"split": {"adjacent": False}}})
    assert c2.segment.split.adjacent is False
    with pytest.raises(ConfigError, match="segment.gaze_box_max_m is now segment.gaze_box.max_m"):
        SessionConfig().update({"segment": {"gaze_box_max_m": 0.3}})
    with pytest.raises(ConfigError, match="segment.proposal.mode"):
        _set("segment.proposal.mode=slow")


def test_an_unknown_setting_or_section_is_refused():
    with pytest.raises(ConfigError, match="unknown setting tree.tick"):
        _set("tree.tick=5")
    with pytest.raises(ConfigError, match="unknown section"):
        SessionConfig().update({"trees": {"tick_hz": 5}})


def test_nan_and_infinity_are_refused():
    with pytest.raises(ConfigError, match="tree.confirm_timeout_s"):
        _set("tree.confirm_timeout_s=NaN")
    with pytest.raises(ConfigError, match="arc.radius_max_m"):
        _set("arc.radius_max_m=Infinity")


def test_the_scenarios_person_is_the_same_kind_of_model():
    from sim.person import PersonConfig
    from sim.scenario import ScenarioError, parse_scenario

    base = {"objects": [{"name": "m", "class": "mug", "xy": [0.5, 0.1]}], "teach": [{"object": "m"}]}
    for bad, named in [
        ({"gaze_rate_hz": 0}, "person.gaze_rate_hz"),  # a rate of 0 Hz
        ({"latency_s": -0.1}, "person.latency_s"),
        ({"per_person": "yes"}, "person.per_person"),  # a strict boolean
        ({"head_sway_period_s": [8, 3]}, "head_sway_period_s"),  # a range the wrong way round
    ]:
        with pytest.raises(ScenarioError, match=named):
            parse_scenario(base | {"person": bad}, "t")
    p = parse_scenario(base | {"person": {"gaze_rate_hz": 30, "fixation_s": [0.2, 0.5]}}, "t").person
    assert p.gaze_rate_hz == 30.0 and p.fixation_s == (0.2, 0.5) and isinstance(p, PersonConfig)
    assert PersonConfig.__pydantic_fields__["judge_box"].description  # described, as the session's settings
