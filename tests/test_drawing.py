"""trees/drawing.py: the drawings the docs hold are the trees that are built."""

import py_trees
import pytest

from behaviours import ClockTimeout, Recovery
from trees.drawing import HOLDERS, _body, draw, drawings, held


@pytest.mark.parametrize("path,name", [(p, n) for p, names in HOLDERS.items() for n in names])
def test_the_docs_hold_the_tree_that_is_built(path, name):
    got = held(path, name)
    assert got is not None, f"{path} lost its drawing {name!r}: run python -m trees.drawing --update"
    assert got == _body(path, drawings()[name]), (
        f"{path}'s drawing {name!r} is not the built tree: run python -m trees.drawing --update"
    )


def test_a_drawing_shows_kinds_names_and_leaf_families():
    S = py_trees.behaviours.Success
    inner = py_trees.composites.Sequence("Inner", memory=True, children=[S("A"), S("B")])
    timeout = ClockTimeout("Wait Timeout", S("Wait"), 5.0, "move_timeout", "m")
    rec = Recovery(
        "Until Done", py_trees.composites.Selector("Try", memory=True, children=[inner, timeout]), S("Fix"), retries=1
    )
    assert draw(rec).splitlines() == [
        'Recovery "Until Done"',
        '├─ Selector "Try"',
        '│  ├─ Sequence "Inner" ─ A, B',
        '│  └─ Timeout "Wait Timeout" ─ Wait',
        "└─ Fix",
    ]
    assert draw(rec, fold=("Try",)).splitlines()[1] == '├─ Selector "Try" ─ Sequence "Inner", Timeout "Wait Timeout"'
