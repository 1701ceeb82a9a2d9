"""What every section of the configuration is made of: a validated dataclass (pydantic) whose
fields each carry a default, a range from the physics and a description with the source.

- ``extra="forbid"``: an unknown setting is an error, not silently ignored;
- strict types: a boolean is ``true`` or ``false`` (not "yes", not 1), an integer is not a float
  and not a string; a float takes an integer;
- ``validate_assignment``: a value set later (a config file, ``--set``) is checked as one at
  construction is, and ``dataclasses.replace`` checks the new copy;
- the range (``gt``, ``ge``, ``lt``, ``le``) and the description of each field are what
  docs/config.md shows (generated: gazeteach/config/docs.py).

Not frozen: a session's layers (defaults, scenario, file, command line) are applied in place,
each setting checked as it is set.
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass
from types import UnionType
from typing import Any, Literal, Union, get_args, get_origin

from pydantic import ConfigDict, Field, ValidationError
from pydantic.dataclasses import dataclass

# the allowed values of the settings that name a method
LabelMethod = Literal["projection", "ga-gbvs", "dga-gbvs"]
Model = Literal[
    "fasterrcnn_lite0",
    "fasterrcnn_lite0_x2",
    "fcos_lite0",
    "tiny",
    "ssdlite320",
    "fasterrcnn_mobilenet_320",
    "fasterrcnn_mobilenet",
    "fasterrcnn_resnet50",
    "fcos_resnet50",
    "retinanet_resnet50",
    "ssd300_vgg16",
]
LABEL_METHODS, MODELS = get_args(LabelMethod), get_args(Model)
SALIENCY_METHODS = tuple(m for m in LABEL_METHODS if m != "projection")  # the labels made from a saliency map

# allow_inf_nan=False: NaN and infinity are refused (a NaN timeout never ends, an infinite radius is no arc)
SECTION = ConfigDict(extra="forbid", strict=True, validate_assignment=True, allow_inf_nan=False)


class ConfigError(ValueError):
    """A setting that cannot be used; the message names where it came from, the setting and why."""


def section(cls):
    """A configuration section: a pydantic dataclass with the checks above."""
    return dataclass(config=SECTION)(cls)


def setting(default, doc: str, **bounds) -> Any:
    """One setting: its ``default``, what it means with its unit and source (``doc``), and its
    range (``gt``, ``ge``, ``lt``, ``le``: the physics, e.g. a timeout above 0 s)."""
    return Field(default=default, description=doc, **bounds)


def setting_factory(factory, doc: str) -> Any:
    """A setting whose default is made fresh for each instance (a camera's spec)."""
    return Field(default_factory=factory, description=doc)


def fill(
    section_obj, values, where: str, path: str = "", *, renamed=None, removed=None, choose=None, error=ConfigError
):
    """Set ``values`` (a mapping; a sub-section's values nested under its name) in ``section_obj``,
    each checked as it is set, and return it. ``where`` names the source (a file, ``--set``) and
    ``path`` the section (``segment``; "" for a top-level model); ``renamed`` maps old dotted names
    to new ones, so an old file fails with the new name, and ``removed`` the settings that are no more
    to why; ``choose(key)`` may say False to leave a
    setting alone (a lower layer under one given explicitly). Every error is ``error`` and names
    the setting."""
    if not isinstance(values, dict):
        raise error(f"{where}: {path or 'the settings'} must be a mapping, got {type(values).__name__}")
    names = [f.name for f in fields(section_obj)]
    for k, v in values.items():
        key = f"{path}.{k}" if path else str(k)
        if renamed and key in renamed:
            raise error(f"{where}: {key} is now {renamed[key]}; rename it there")
        if removed and key in removed:
            raise error(f"{where}: {key} is no longer a setting ({removed[key]}); remove it")
        if k not in names:
            raise error(f"{where}: unknown setting {key}; known: {', '.join(names)}")
        current = getattr(section_obj, k)
        if is_dataclass(current):
            fill(current, v, where, key, renamed=renamed, removed=removed, choose=choose, error=error)
            continue
        v = _as_hint(v, type(section_obj).__pydantic_fields__[k].annotation)  # YAML's lists for tuples
        if choose is not None and not choose(key):
            continue
        try:
            setattr(section_obj, k, v)
        except ValidationError as e:
            why = "; ".join(err["msg"] for err in e.errors())
            raise error(f"{where}: {key} = {v!r}: {why}") from None
    return section_obj


def make(cls, values, where: str, path: str = "", *, error=ConfigError):
    """A new ``cls`` (a section, or any pydantic dataclass) from ``values``: the fields it names,
    the defaults for the rest, a field without a default required; each checked, every error an
    ``error`` that names the field (``path.field``)."""
    if not isinstance(values, dict):
        raise error(f"{where}: {path or 'the entry'} must be a mapping, got {type(values).__name__}")
    known = cls.__pydantic_fields__
    unknown = [str(k) for k in values if k not in known]
    if unknown:
        at = f"{where}: {path}" if path else where
        raise error(f"{at}: unknown setting(s) {', '.join(unknown)}; known: {', '.join(known)}")
    kw = {}
    for k, v in values.items():
        hint = known[k].annotation
        if is_dataclass(hint) and isinstance(v, dict):
            kw[k] = make(hint, v, where, f"{path}.{k}" if path else k, error=error)
            continue
        kw[k] = _as_hint(v, hint)
    try:
        return cls(**kw)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(p) for p in (path, *err["loc"]) if p != "")
        doc = known[err["loc"][0]].description if err["loc"] and err["loc"][0] in known else None
        why = f" ({doc})" if doc else ""
        if err["type"] == "missing":
            raise error(f"{where}: {key} is missing{why}") from None
        raise error(f"{where}: {key} = {err['input']!r}: {err['msg']}{why}") from None


def _as_hint(v, hint):
    """``v`` with YAML's and JSON's lists made tuples where ``hint`` holds tuples, at any depth (a
    list of windows [start, end])."""
    if get_origin(hint) in (Union, UnionType):
        seq = [a for a in get_args(hint) if a in (tuple, list) or get_origin(a) in (tuple, list)]
        return _as_hint(v, seq[0]) if seq and isinstance(v, list) else v
    if not isinstance(v, list):
        return v
    args = [a for a in get_args(hint) if a is not Ellipsis] or [Any]
    items = [_as_hint(x, args[min(i, len(args) - 1)]) for i, x in enumerate(v)]
    return tuple(items) if (get_origin(hint) or hint) is tuple else items
