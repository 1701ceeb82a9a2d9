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
from dataclasses import dataclass, field, fields

import numpy as np
import yaml
from pydantic import ValidationError

from .objects import ALL_FAMILIES, DISTRACTORS, INSTANCES_PER_CLASS
from .person import PersonConfig, TeachItem

# person.preset: ideal (the defaults: a head that never moves, exact errors) or imperfect (sim/person.py)
PERSON_PRESETS = {"ideal": PersonConfig, "imperfect": PersonConfig.imperfect}

SCENARIO_DIR = os.path.join(os.path.dirname(__file__), "scenarios")
MIN_SPACING = 0.05  # m between the footprints' edges (our choice: objects must not overlap)


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message says which entry is wrong and how to fix it."""


@dataclass
class ObjectSpec:
    name: str
    class_name: str
    instance: int
    xy: tuple
    yaw: float = 0.0


@dataclass
class DistractorSpec:
    name: str
    kind: str
    xy: tuple
    yaw: float = 0.0


@dataclass
class Scenario:
    name: str
    seed: int
    objects: list[ObjectSpec]
    distractors: list[DistractorSpec]
    teach: list[TeachItem]
    person: PersonConfig
    session: dict = field(default_factory=dict)
    heldout: dict = field(default_factory=dict)
    world: dict = field(default_factory=dict)
    source: str = ""
    faults: object = None  # sim.faults.FaultConfig: what goes wrong on purpose (None: nothing)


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


def _need(d: dict, key: str, where: str):
    if key not in d:
        raise ScenarioError(f"{where}: missing '{key}'")
    return d[key]


def _number(v, where: str, kind=float):
    """A finite number (``kind`` int or float) or a ScenarioError naming the field."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (kind is int and v != int(v)):
        raise ScenarioError(f"{where} must be {'an integer' if kind is int else 'a finite number'}, got {v!r}")
    return kind(v)


def _mapping(v, where: str) -> dict:
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ScenarioError(f"{where} must be a mapping, got {type(v).__name__}")
    return dict(v)


def _xy(v, where: str):
    try:
        xy = tuple(float(a) for a in v)
    except (TypeError, ValueError):
        raise ScenarioError(f"{where}: 'xy' must be two numbers (metres), got {v!r}") from None
    if len(xy) != 2 or not all(np.isfinite(xy)):
        raise ScenarioError(f"{where}: 'xy' must be two finite numbers (metres), got {v!r}")
    return xy


def _check_keys(d: dict, allowed: set, where: str):
    extra = set(d) - allowed
    if extra:
        raise ScenarioError(f"{where}: unknown key(s) {sorted(extra)}; allowed: {sorted(allowed)}")


def parse_scenario(data, source: str = "<dict>") -> Scenario:
    try:
        return _parse_scenario(data, source)
    except ScenarioError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as e:  # a value of the wrong kind somewhere
        raise ScenarioError(
            f"{source}: a setting has a value of the wrong kind ({type(e).__name__}: {e}); "
            "compare with sim/scenarios/quick.yaml"
        ) from None


def _parse_scenario(data, source: str) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario {source!r} must be a YAML mapping, got {type(data).__name__}")
    _check_keys(
        data,
        {"name", "seed", "objects", "distractors", "teach", "person", "session", "heldout", "world", "faults"},
        source,
    )
    world = dict(_mapping(data.get("world"), f"{source}: world"))
    preset = world.pop("preset", "ideal")
    if preset not in ("ideal", "imperfect"):
        raise ScenarioError(f"{source}: world.preset {preset!r} is not one of ['ideal', 'imperfect']")
    if preset == "imperfect":
        from .world import ROBOT_IMPERFECT

        world = ROBOT_IMPERFECT | world
    allowed_world = {"robot_urdf", "arm_dof", "ee_link", "park_q", "ready_q", "renderer", "body_eye", "body_target"}
    allowed_world |= {"markers", "joint_vmax", "joint_amax", "joint_jmax"}
    allowed_world |= {"body_extrinsic_error_m", "body_extrinsic_error_deg", "hand_eye_error_m", "hand_eye_error_deg"}
    allowed_world |= {"body_calibration", "depth_model"}
    if set(world) - allowed_world:
        raise ScenarioError(
            f"{source}: world: unknown setting(s) {sorted(set(world) - allowed_world)}; "
            f"allowed: {sorted(allowed_world)}"
        )
    if world.get("renderer", "tiny") not in ("tiny", "egl"):
        raise ScenarioError(f"{source}: world.renderer must be 'tiny' or 'egl'")
    objects, names = [], set()
    raw_objects = data.get("objects") or []
    if not isinstance(raw_objects, list) or not raw_objects:
        raise ScenarioError(f"{source}: 'objects' must be a non-empty list of objects on the table")
    for i, o in enumerate(raw_objects):
        where = f"{source}: objects[{i}]"
        if not isinstance(o, dict):
            raise ScenarioError(f"{where} must be a mapping")
        _check_keys(o, {"name", "class", "instance", "xy", "yaw"}, where)
        cls = _need(o, "class", where)
        if cls not in ALL_FAMILIES:
            raise ScenarioError(f"{where}: unknown class {cls!r}; known: {', '.join(sorted(ALL_FAMILIES))}")
        inst = _number(o.get("instance", 0), f"{where}: instance", int)
        if not 0 <= inst < INSTANCES_PER_CLASS:
            raise ScenarioError(f"{where}: instance must be 0..{INSTANCES_PER_CLASS - 1}, got {inst}")
        name = str(o.get("name", f"{cls}_{inst}"))
        if name in names:
            raise ScenarioError(f"{where}: the name {name!r} is used twice")
        names.add(name)
        objects.append(
            ObjectSpec(name, cls, inst, _xy(_need(o, "xy", where), where), _number(o.get("yaw", 0.0), f"{where}: yaw"))
        )
    distractors = []
    for i, o in enumerate(data.get("distractors") or []):
        where = f"{source}: distractors[{i}]"
        if not isinstance(o, dict):
            raise ScenarioError(f"{where} must be a mapping")
        _check_keys(o, {"name", "kind", "xy", "yaw"}, where)
        kind = _need(o, "kind", where)
        if kind not in DISTRACTORS:
            raise ScenarioError(f"{where}: unknown distractor {kind!r}; known: {', '.join(sorted(DISTRACTORS))}")
        name = str(o.get("name", kind))
        if name in names:
            raise ScenarioError(f"{where}: the name {name!r} is used twice")
        names.add(name)
        distractors.append(
            DistractorSpec(name, kind, _xy(_need(o, "xy", where), where), _number(o.get("yaw", 0.0), f"{where}: yaw"))
        )
    teach = []
    raw_teach = data.get("teach") or []
    if not isinstance(raw_teach, list) or not raw_teach:
        raise ScenarioError(f"{source}: 'teach' must list at least one object the person teaches")
    obj_names = {o.name for o in objects}
    for i, t in enumerate(raw_teach):
        where = f"{source}: teach[{i}]"
        if not isinstance(t, dict):
            raise ScenarioError(f"{where} must be a mapping")
        _check_keys(t, {"object", "name", "rejects", "silent", "glances", "move_to"}, where)
        obj = _need(t, "object", where)
        if obj not in obj_names:
            raise ScenarioError(f"{where}: object {obj!r} is not on the table; objects: {sorted(obj_names)}")
        nm = t.get("name", next(o.class_name for o in objects if o.name == obj))
        nm = [str(x) for x in nm] if isinstance(nm, list) else [str(nm)]
        glances = _mapping(t.get("glances"), f"{where}: glances")
        for other, share in glances.items():
            if other not in names or other == obj:
                raise ScenarioError(
                    f"{where}: glances: {other!r} is not another object on the table; objects: {sorted(names - {obj})}"
                )
            glances[other] = _number(share, f"{where}: glances.{other}")
        if not all(0 <= v for v in glances.values()) or sum(glances.values()) > 1:
            raise ScenarioError(f"{where}: glances are shares of the fixations: each >= 0, together at most 1")
        move_to = _xy(t["move_to"], f"{where}: move_to") if t.get("move_to") is not None else None
        teach.append(
            TeachItem(
                obj,
                nm,
                _number(t.get("rejects", 0), f"{where}: rejects", int),
                bool(t.get("silent", False)),
                glances,
                move_to,
            )
        )
    person = dict(_mapping(data.get("person"), f"{source}: person"))
    preset = person.pop("preset", "ideal")
    if preset not in PERSON_PRESETS:
        raise ScenarioError(f"{source}: person.preset {preset!r} is not one of {list(PERSON_PRESETS)}")
    pcfg = PERSON_PRESETS[preset]()
    for k, v in person.items():
        if k not in {f.name for f in fields(PersonConfig)}:
            raise ScenarioError(
                f"{source}: person: unknown setting {k!r}; known: {sorted(f.name for f in fields(PersonConfig))}"
            )
        default, where = getattr(pcfg, k), f"{source}: person.{k}"
        if isinstance(default, tuple):
            if not isinstance(v, (list, tuple)) or len(v) != len(default):
                raise ScenarioError(f"{where} must be a list of {len(default)} numbers, got {v!r}")
            v = tuple(v)  # YAML has lists where the setting is a tuple
        try:
            setattr(pcfg, k, v)  # the person's model checks the type and the range (sim/person.py)
        except ValidationError as e:
            raise ScenarioError(f"{where} = {v!r}: {'; '.join(err['msg'] for err in e.errors())}") from None
    try:
        pcfg.validate()
    except ValueError as e:
        raise ScenarioError(f"{source}: {e}") from None
    sc = Scenario(
        str(data.get("name", os.path.splitext(os.path.basename(source))[0])),
        _number(data.get("seed", 0), f"{source}: seed", int),
        objects,
        distractors,
        teach,
        pcfg,
        _mapping(data.get("session"), f"{source}: session"),
        _mapping(data.get("heldout"), f"{source}: heldout"),
        world,
        source,
    )
    if data.get("faults"):
        from .faults import FaultConfig, FaultError

        try:
            sc.faults = FaultConfig.from_dict(data["faults"], where=f"{source}: faults")
        except (FaultError, TypeError) as e:
            raise ScenarioError(str(e)) from None
    _check_layout(sc)
    return sc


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
