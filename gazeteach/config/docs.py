"""The settings tables of docs/config.md (one per section of the session) and docs/ros.md (the ROS
parameters, ``ros``), generated from the model: each between the lines ``<!-- settings: SECTION -->``
and ``<!-- /settings -->``; the prose around them is written by hand.

    python -m gazeteach.config.docs            print the tables
    python -m gazeteach.config.docs --update   rewrite them in the docs

tests/test_docs.py fails when a doc differs from what this makes.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import typing
from dataclasses import fields, is_dataclass

from .ros import RosParams
from .session import SessionConfig

DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "docs")
DOC = os.path.join(DOCS, "config.md")
ROS = "ros"  # the ROS parameters' table: docs/ros.md, keys at the top level of the parameters file
BOUNDS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))


def _range(info) -> str:
    parts = []
    for m in info.metadata:
        for attr, sign in BOUNDS:
            v = getattr(m, attr, None)
            if v is not None:
                parts.append(f"{sign} {v:g}")
    return ", ".join(parts)


def _allowed(cls, name) -> str:
    hint = typing.get_type_hints(cls)[name]
    if getattr(hint, "__origin__", None) is typing.Literal:
        return "one of " + ", ".join(f"`{a}`" for a in typing.get_args(hint))
    return ""


def table(section: str) -> str:
    """The settings of ``section`` as a Markdown table: key, default (the value a fresh config
    holds: a camera's topics are its own), range or allowed values, and what it means (unit,
    source, what was measured)."""
    rows = ["| key | default | range | unit, source, why (and what was measured) |", "|---|---|---|---|"]
    for path, cls, name, info, default in settings(section, values=True):
        limits = _range(info) or _allowed(cls, name)
        text = (info.description or "").replace("|", "\\|")
        rows.append(f"| `{path}` | `{default!r}` | {limits} | {text} |")
    return "\n".join(rows)


def settings(section: str, values: bool = False):
    """(dotted path, its section's class, name, pydantic FieldInfo) of every setting under
    ``section``, a sub-section's after the section's own; ``values``: and its default value."""
    out, subs = [], []

    def walk(obj, path):
        cls = type(obj)
        for f in fields(cls):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                subs.append((value, f"{path}.{f.name}"))
            else:
                row = (f"{path}.{f.name}".lstrip("."), cls, f.name, cls.__pydantic_fields__[f.name])
                out.append(row + (value,) if values else row)

    if section == ROS:
        walk(RosParams(), "")
    else:
        walk(getattr(SessionConfig(), section), section)
    while subs:
        walk(*subs.pop(0))
    return out


def sections() -> list[str]:
    return [f.name for f in fields(SessionConfig)] + [ROS]


def doc_of(section: str) -> str:
    return os.path.join(DOCS, "ros.md") if section == ROS else DOC


def _block(section: str) -> re.Pattern:
    return re.compile(rf"(<!-- settings: {section} -->\n)(.*?)(<!-- /settings -->)", re.S)


def held(section: str) -> str | None:
    with open(doc_of(section), encoding="utf-8") as fh:
        m = _block(section).search(fh.read())
    return m.group(2).removesuffix("\n") if m else None


def update() -> bool:
    changed = False
    for doc in sorted({doc_of(s) for s in sections()}):
        with open(doc, encoding="utf-8") as fh:
            src = fh.read()
        new = src
        for s in (s for s in sections() if doc_of(s) == doc):
            if not _block(s).search(new):
                raise SystemExit(
                    f"{os.path.relpath(doc, os.path.dirname(DOCS))} has no table for {s!r}: put "
                    f"'<!-- settings: {s} -->' and '<!-- /settings -->' where it goes"
                )
            made = table(s)
            new = _block(s).sub(lambda m, t=made: m.group(1) + t + "\n" + m.group(3), new, count=1)
        if new != src:
            with open(doc, "w", encoding="utf-8") as fh:
                fh.write(new)
            changed = True
    return changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gazeteach.config.docs", description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="rewrite the tables in docs/config.md")
    if ap.parse_args(argv).update:
        print("updated the settings tables" if update() else "the settings tables are up to date")
        return 0
    for s in sections():
        print(f"## {s}\n\n{table(s)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
