"""behaviours/prompts.py: a person's words in one place. Every prompt is used; no leaf and no tree
builder speaks to the person around the table; a Tell with an unknown key fails when built."""

import ast
import pathlib
import re

import pytest

from behaviours import Tell
from behaviours.prompts import PROMPTS, say

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCES = [p for d in ("behaviours", "trees") for p in (ROOT / d).rglob("*.py") if p.name != "prompts.py"]


def test_every_prompt_is_used():
    text = "\n".join(p.read_text(encoding="utf-8") for p in SOURCES)
    unused = [k for k in PROMPTS if not re.search(rf"""["']{k}["']""", text)]
    assert not unused, f"prompts nothing says: {unused}"


def test_no_leaf_speaks_around_the_table():
    spoken = []
    for p in SOURCES:
        for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute):
                name = n.func.attr
                if (name == "tell" or name.startswith("request_")) and n.args:
                    if isinstance(n.args[0], (ast.Constant, ast.JoinedStr, ast.BinOp)):
                        spoken.append(f"{p.relative_to(ROOT)}:{n.lineno}")
    assert not spoken, f"prompts written out in a leaf (put them in behaviours/prompts.py): {spoken}"


def test_a_tell_with_an_unknown_key_fails_when_built_and_fields_fill_in():
    with pytest.raises(KeyError, match="look_agian"):
        Tell("Ask To Look Again", "look_agian")
    assert say("that_is", name="mug", score=0.91) == "that is a mug (0.91)"
    assert "{failure}" in PROMPTS["look_again"]
