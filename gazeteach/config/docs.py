"""docs/config.md's tables, generated from the model: one table per section, between the lines
``<!-- settings: SECTION -->`` and ``<!-- /settings -->``; the prose around them is written by hand.

    python -m gazeteach.config.docs            print the tables
    python -m gazeteach.config.docs --update   rewrite them in docs/config.md

tests/test_docs.py fails when docs/config.md differs from what this makes.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import typing
from dataclasses import fields, is_dataclass

from pydantic_core import PydanticUndefined

from .session import SessionConfig

DOC = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "docs", "config.md")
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
    """The settings of ``section`` as a Markdown table: key, default, range or allowed values, and
    what it means (unit, source, what was measured)."""
    rows = ["| key | default | range | unit, source, why (and what was measured) |", "|---|---|---|---|"]
    for path, cls, name, info in settings(section):
        default = info.default if info.default is not PydanticUndefined else None
        limits = _range(info) or _allowed(cls, name)
        text = (info.description or "").replace("|", "\\|")
        rows.append(f"| `{path}` | `{default!r}` | {limits} | {text} |")
    return "\n".join(rows)


def settings(section: str):
    """(dotted path, its section's class, name, pydantic FieldInfo) of every setting under
    ``section``, a sub-section's after the section's own."""
    out, subs = [], []

    def walk(obj, path):
        cls = type(obj)
        for f in fields(cls):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                subs.append((value, f"{path}.{f.name}"))
            else:
                out.append((f"{path}.{f.name}", cls, f.name, cls.__pydantic_fields__[f.name]))

    walk(getattr(SessionConfig(), section), section)
    while subs:
        walk(*subs.pop(0))
    return out


def sections() -> list[str]:
    return [f.name for f in fields(SessionConfig)]


def _block(section: str) -> re.Pattern:
    return re.compile(rf"(<!-- settings: {section} -->\n)(.*?)(<!-- /settings -->)", re.S)


def held(section: str) -> str | None:
    with open(DOC, encoding="utf-8") as fh:
        m = _block(section).search(fh.read())
    return m.group(2).removesuffix("\n") if m else None


def update() -> bool:
    with open(DOC, encoding="utf-8") as fh:
        src = fh.read()
    new = src
    for s in sections():
        if not _block(s).search(new):
            raise SystemExit(
                f"docs/config.md has no table for {s!r}: put '<!-- settings: {s} -->' and "
                "'<!-- /settings -->' where it goes"
            )
        made = table(s)
        new = _block(s).sub(lambda m, t=made: m.group(1) + t + "\n" + m.group(3), new, count=1)
    if new != src:
        with open(DOC, "w", encoding="utf-8") as fh:
            fh.write(new)
    return new != src


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gazeteach.config.docs", description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="rewrite the tables in docs/config.md")
    if ap.parse_args(argv).update:
        print("updated docs/config.md" if update() else "docs/config.md is up to date")
        return 0
    for s in sections():
        print(f"## {s}\n\n{table(s)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
