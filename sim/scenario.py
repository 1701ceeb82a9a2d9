"""Scenario files (YAML under sim/scenarios/): what is on the table, what the person teaches.

name: quick
seed: 3
objects:    [{name: mug, class: mug, instance: 0, xy: [0.55, 0.15], yaw: 0.4}, ...]
distractors: [{name: duck, kind: duck, xy: [0.7, -0.3]}]
teach:      [{object: mug, name: mug}, {object: ball, name: [" ", "ball"], rejects: 1}]
            # per item also: silent: true (never answers), glances: {ball: 0.4} (a share of the
            # fixations on another object), move_to: [x, y] (where the person puts the object
            # when the robot asks to move it closer)
person:     {preset: imperfect, offset_deg: 1.5, ...}   # PersonConfig overrides on a preset (ideal)
session:    {record: {rate_hz: 4}, ...}  # gazeteach SessionConfig overrides
heldout:    {views_per_object: 8, unseen_per_class: 2}   # views per instance; other instances per class
extends:    default   # optional: that scenario's entries, with this file's top-level ones put in their place
world:      {robot_urdf: franka_panda/panda.urdf, arm_dof: 7, ee_link: 11, park_q: [...], ready_q: [...],
             joint_vmax: [...], renderer: tiny,
             preset: imperfect, hand_eye_error_m: 0.002, ...}   # camera errors (sim/world.py)
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import yaml

from gazeteach.config import ConfigError, fill, make, section, setting

from .faults import FaultConfig, FaultError
from .objects import ALL_FAMILIES, DISTRACTORS, INSTANCES_PER_CLASS
from .person import PersonConfig, TeachItem
from .world import ROBOT_IMPERFECT, WorldConfig

# person.preset: ideal (the defaults: a head that never moves, exact errors) or imperfect (sim/person/config.py)
PERSON_PRESETS = {"ideal": PersonConfig, "imperfect": PersonConfig.imperfect}
# world.preset: ideal (the robot knows its cameras exactly) or imperfect (sim/world.py ROBOT_IMPERFECT)
WORLD_PRESETS = {"ideal": {}, "imperfect": ROBOT_IMPERFECT}
# the world settings a scenario may give: the arm and what the robot does not know; the table and the
# cameras stay fixed, as the layouts, the held-out views and every benchmark assume them
WORLD_KEYS = (
    *("robot_urdf", "arm_dof", "ee_link", "park_q", "ready_q", "joint_vmax", "joint_amax", "joint_jmax"),
    *("renderer", "body_eye", "body_target", "markers", "body_calibration", "depth_model"),
    *("body_extrinsic_error_m", "body_extrinsic_error_deg", "hand_eye_error_m", "hand_eye_error_deg"),
)
KEYS = ("name", "seed", "objects", "distractors", "teach", "person", "session", "heldout", "world", "faults")

SCENARIO_DIR = os.path.join(os.path.dirname(__file__), "scenarios")
MIN_SPACING = 0.05  # m between the footprints' edges (our choice: objects must not overlap)


class ScenarioError(ConfigError):
    """A scenario that cannot be run; the message says which entry is wrong and how to fix it."""


Metres2 = tuple[float, float]


@section
class ObjectSpec:
    class_name: str = setting(..., "its class (a family of sim/objects.py); the file's key is `class`")
    name: str = setting("", "its name in the scene; '' = class_instance")
    instance: int = setting(0, "which instance of the class", ge=0, lt=INSTANCES_PER_CLASS)
    xy: Metres2 = setting(..., "m, base_link: where it stands on the table")
    yaw: float = setting(0.0, "rad about z")


@section
class DistractorSpec:
    kind: str = setting(..., "a pybullet_data object (sim/objects.py DISTRACTORS)")
    name: str = setting("", "its name in the scene; '' = its kind")
    xy: Metres2 = setting(..., "m, base_link")
    yaw: float = setting(0.0, "rad about z")


@section
class Heldout:
    views_per_object: int = setting(
        12, "rendered views per taught instance (seen) and per unseen instance (0: no held-out test)", ge=0
    )
    unseen_per_class: int = setting(2, "other instances of each taught class in the unseen test", ge=0)


@dataclass
class Scenario:
    name: str
    seed: int
    objects: list[ObjectSpec]
    distractors: list[DistractorSpec]
    teach: list[TeachItem]
    person: PersonConfig
    session: dict = field(default_factory=dict)  # checked by the session's config (gazeteach.config)
    heldout: Heldout = field(default_factory=Heldout)
    world: WorldConfig = field(default_factory=WorldConfig)
    source: str = ""
    faults: FaultConfig | None = None  # what goes wrong on purpose (None: nothing)


def available() -> list[str]:
    return sorted(f[:-5] for f in os.listdir(SCENARIO_DIR) if f.endswith(".yaml"))


def load_scenario(name_or_path: str) -> Scenario:
    data, path = _load_yaml(name_or_path)
    return parse_scenario(data, source=path)


def _load_yaml(name_or_path: str, chain: tuple = ()) -> tuple[dict, str]:
    """The scenario's mapping; one with ``extends: NAME`` is NAME's with its own top-level entries
    put in place of NAME's (a world block replaces the whole world block)."""
    if os.path.sep in name_or_path or name_or_path.endswith((".yaml", ".yml")):
        path = name_or_path
        if not os.path.exists(path):
            raise ScenarioError(f"scenario file {path!r} does not exist")
    else:
        path = os.path.join(SCENARIO_DIR, f"{name_or_path}.yaml")
        if not os.path.exists(path):
            raise ScenarioError(
                f"unknown scenario {name_or_path!r}; available: {', '.join(available())} "
                "(or give the path of a .yaml file)"
            )
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh)
    except yaml.YAMLError as e:
        raise ScenarioError(f"scenario file {path!r} is not valid YAML: {e}") from None
    if isinstance(data, dict) and "extends" in data:
        base = data.pop("extends")
        if not isinstance(base, str) or base in chain:
            raise ScenarioError(f"{path}: extends {base!r} is not a scenario name, or extends itself")
        parent, _ = _load_yaml(base, (*chain, base))
        data = parent | data
    return data, path


def _mapping(v, where: str) -> dict:
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ScenarioError(f"{where} must be a mapping, got {type(v).__name__}")
    return dict(v)


def _entries(data: dict, key: str, source: str, required: str = "") -> list[dict]:
    raw = data.get(key) or []
    if not isinstance(raw, list) or (required and not raw):
        raise ScenarioError(f"{source}: '{key}' must be a {'non-empty ' if required else ''}list{required}")
    return raw


def _preset(block: dict, presets: dict, where: str):
    name = block.pop("preset", "ideal")
    if name not in presets:
        raise ScenarioError(f"{where}.preset {name!r} is not one of {list(presets)}")
    return presets[name]


def parse_scenario(data, source: str = "<dict>") -> Scenario:
    """The scenario in ``data`` (a scenario file's mapping), every entry checked by its section of
    the config model; a ScenarioError names the entry and the setting."""
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario {source!r} must be a YAML mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(KEYS)}")
    world = _mapping(data.get("world"), f"{source}: world")
    world = _preset(world, WORLD_PRESETS, f"{source}: world") | world
    refused = sorted(set(world) - set(WORLD_KEYS))
    if refused:
        raise ScenarioError(f"{source}: world: unknown setting(s) {refused}; allowed: {sorted(WORLD_KEYS)}")

    names: set[str] = set()

    def entry(cls, raw, where: str, default_name):
        if isinstance(raw, dict) and "class" in raw:
            raw = {("class_name" if k == "class" else k): v for k, v in raw.items()}
        spec = make(cls, raw, where, error=ScenarioError)
        spec.name = str(spec.name or default_name(spec))
        if spec.name in names:
            raise ScenarioError(f"{where}: the name {spec.name!r} is used twice")
        names.add(spec.name)
        return spec

    objects = []
    for i, o in enumerate(_entries(data, "objects", source, " of objects on the table")):
        spec = entry(ObjectSpec, o, f"{source}: objects[{i}]", lambda s: f"{s.class_name}_{s.instance}")
        if spec.class_name not in ALL_FAMILIES:
            raise ScenarioError(
                f"{source}: objects[{i}]: unknown class {spec.class_name!r}; known: {', '.join(sorted(ALL_FAMILIES))}"
            )
        objects.append(spec)
    distractors = []
    for i, o in enumerate(_entries(data, "distractors", source)):
        spec = entry(DistractorSpec, o, f"{source}: distractors[{i}]", lambda s: s.kind)
        if spec.kind not in DISTRACTORS:
            raise ScenarioError(
                f"{source}: distractors[{i}]: unknown distractor {spec.kind!r}; known: {', '.join(sorted(DISTRACTORS))}"
            )
        distractors.append(spec)
    teach = [
        _teach_item(t, f"{source}: teach[{i}]", objects, names)
        for i, t in enumerate(_entries(data, "teach", source, " of the objects the person teaches (at least one)"))
    ]
    person = _mapping(data.get("person"), f"{source}: person")
    pcfg = fill(_preset(person, PERSON_PRESETS, f"{source}: person")(), person, source, "person", error=ScenarioError)
    try:
        pcfg.validate()
    except ValueError as e:
        raise ScenarioError(f"{source}: {e}") from None
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ScenarioError(f"{source}: seed must be an integer, got {seed!r}")
    sc = Scenario(
        str(data.get("name", os.path.splitext(os.path.basename(source))[0])),
        seed,
        objects,
        distractors,
        teach,
        pcfg,
        _mapping(data.get("session"), f"{source}: session"),
        make(Heldout, _mapping(data.get("heldout"), f"{source}: heldout"), source, "heldout", error=ScenarioError),
        make(WorldConfig, world, source, "world", error=ScenarioError),
        source,
    )
    if data.get("faults"):
        try:
            sc.faults = FaultConfig.from_dict(data["faults"], where=f"{source}: faults")
        except FaultError as e:
            raise ScenarioError(str(e)) from None
    _check_layout(sc)
    return sc


def _teach_item(t, where: str, objects: list[ObjectSpec], names: set[str]) -> TeachItem:
    """A ``teach:`` item: ``name`` one answer or a list of them (default: the object's class)."""
    if not isinstance(t, dict):
        raise ScenarioError(f"{where} must be a mapping, got {type(t).__name__}")
    if "names" in t:
        raise ScenarioError(f"{where}: unknown setting names; the answers are 'name' (one, or a list in order)")
    t = dict(t)
    obj = t.get("object")
    on_table = {o.name: o for o in objects}
    if obj not in on_table:
        raise ScenarioError(f"{where}: object {obj!r} is not on the table; objects: {sorted(on_table)}")
    nm = t.pop("name", on_table[obj].class_name)
    t["names"] = [str(x) for x in nm] if isinstance(nm, list) else [str(nm)]
    item = make(TeachItem, t, where, error=ScenarioError)
    for other in item.glances:
        if other not in names or other == obj:
            raise ScenarioError(
                f"{where}: glances: {other!r} is not another object on the table; objects: {sorted(names - {obj})}"
            )
    if sum(item.glances.values()) > 1:
        raise ScenarioError(f"{where}: glances are shares of the fixations: each >= 0, together at most 1")
    return item


def _check_layout(sc: Scenario):
    from .objects import make_object
    from .world import WorldConfig

    wc = WorldConfig()
    foot = []
    for o in sc.objects:
        lo, hi = make_object(o.class_name, o.instance).local_aabb
        r = float(np.linalg.norm(np.maximum(np.abs(lo[:2]), np.abs(hi[:2]))))
        foot.append((o.name, np.array(o.xy), r))
    for d in sc.distractors:
        foot.append((d.name, np.array(d.xy), 0.05))
    for name, xy, r in foot:
        if not (wc.table_x[0] + r <= xy[0] <= wc.table_x[1] - r and wc.table_y[0] + r <= xy[1] <= wc.table_y[1] - r):
            raise ScenarioError(
                f"{sc.source}: {name!r} at {tuple(xy)} is not on the table "
                f"(x in {wc.table_x}, y in {wc.table_y}, minus the object's radius {r:.2f} m)"
            )
    radius = {name: r for name, _, r in foot}
    for t in sc.teach:
        if t.move_to is not None:
            x, y, r = t.move_to[0], t.move_to[1], radius[t.object]
            if not (wc.table_x[0] + r <= x <= wc.table_x[1] - r and wc.table_y[0] + r <= y <= wc.table_y[1] - r):
                raise ScenarioError(
                    f"{sc.source}: teach {t.object!r}: move_to {tuple(t.move_to)} is not on the table "
                    f"(x in {wc.table_x}, y in {wc.table_y}, minus its radius {r:.2f} m)"
                )
    for i in range(len(foot)):
        for j in range(i + 1, len(foot)):
            a, b = foot[i], foot[j]
            if np.linalg.norm(a[1] - b[1]) < a[2] + b[2] + MIN_SPACING:
                raise ScenarioError(
                    f"{sc.source}: {a[0]!r} and {b[0]!r} overlap or touch; keep "
                    f"{a[2] + b[2] + MIN_SPACING:.2f} m between their centres"
                )
