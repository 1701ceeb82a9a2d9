"""gazeteach.failures: every reason a recovery branch handles is raised somewhere, and every reason
raised is handled, falls back to a selector's next child, or deliberately ends the object."""

from __future__ import annotations

import ast
import pathlib
from dataclasses import replace

import py_trees
import pytest

from behaviours import FailureIs
from gazeteach.config import SessionConfig
from gazeteach.failures import ENDS_OBJECT, FALLS_BACK, RETRYABLE, Reason, TeachingError
from trees.redetect import create_redetect_tree
from trees.teach import create_teach_tree

ROOT = pathlib.Path(__file__).resolve().parents[1]
RAISING = ("gazeteach", "behaviours", "trees", "app")


def _trees():
    base = SessionConfig()
    cfgs = [
        base,
        replace(base, learn=replace(base.learn, mode="sequential")),
        replace(base, tree=replace(base.tree, train=False)),
        replace(base, tree=replace(base.tree, dialogue="iros23"), segment=replace(base.segment, method="gaze")),
    ]
    return [create_teach_tree(c) for c in cfgs] + [create_redetect_tree(base)]


def _conditions():
    return [n for t in _trees() for n in t.iterate() if isinstance(n, FailureIs)]


def handled() -> set[Reason]:
    """What the recovery branches of the built trees take: named, or retryable and not excluded."""
    out = set()
    for c in _conditions():
        out |= c.reasons
        if c.retryable:
            out |= {r for r in RETRYABLE if r not in c.unless}
    return out


def raised() -> dict[Reason, list[str]]:
    """Every ``Reason.X`` the code passes to a call or assigns (a failure, an error, a timeout, a
    recording step), outside the conditions that only test for it; with where."""
    out: dict[Reason, list[str]] = {}
    for pkg in RAISING:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            if p.name == "failures.py":
                continue
            tree = ast.parse(p.read_text(encoding="utf-8"))
            skip = set()
            for n in ast.walk(tree):
                if isinstance(n, ast.Call) and getattr(n.func, "id", getattr(n.func, "attr", None)) == "FailureIs":
                    skip |= {id(x) for x in ast.walk(n)}
                if isinstance(n, ast.Compare):
                    skip |= {id(x) for x in ast.walk(n)}
            for n in ast.walk(tree):
                if (
                    isinstance(n, ast.Attribute)
                    and isinstance(n.value, ast.Name)
                    and n.value.id == "Reason"
                    and id(n) not in skip
                ):
                    out.setdefault(Reason[n.attr], []).append(f"{p.relative_to(ROOT)}:{n.lineno}")
    return out


def test_every_reason_a_recovery_branch_names_is_raised_somewhere():
    named = {r for c in _conditions() for r in c.reasons | c.unless}
    assert named, "the trees have no recovery conditions: the scan is broken"
    missing = named - set(raised())
    assert not missing, f"recovery branches wait for reasons nothing raises: {sorted(missing)}"


def test_every_reason_raised_is_handled_falls_back_or_ends_the_object():
    got, h = raised(), handled()
    assert len(got) > 30, "the scan found almost no raise sites: it is broken"
    orphans = {r: got[r] for r in got if r not in h and r not in FALLS_BACK and r not in ENDS_OBJECT}
    assert not orphans, f"raised, but no branch handles them and they are not said to end the object: {orphans}"


def test_the_kinds_do_not_lie():
    h = handled()
    # a reason said to end the object or fall back must not be one a recovery branch takes
    assert not (ENDS_OBJECT & h), f"said to end the object, but a branch handles them: {sorted(ENDS_OBJECT & h)}"
    assert not (FALLS_BACK & h), f"said to fall back, but a branch handles them: {sorted(FALLS_BACK & h)}"
    assert not (ENDS_OBJECT & FALLS_BACK)
    # no member is dead: each one is raised somewhere
    dead = set(Reason) - set(raised())
    assert not dead, f"reasons nothing raises (remove them or raise them): {sorted(dead)}"


def test_a_misspelt_reason_fails_where_the_tree_is_built():
    with pytest.raises(ValueError, match="calibraton_lost"):
        FailureIs("Calibration Lost?", reasons={"calibraton_lost"})
    with pytest.raises(ValueError):
        TeachingError("no_such_reason", "x")


def test_the_error_base_carries_reason_message_and_retryable():
    from gazeteach.arc import PlanningError
    from gazeteach.segmentation import SegmentationError

    e = SegmentationError(Reason.NO_PLANE, "no table")
    assert isinstance(e, TeachingError) and e.reason is Reason.NO_PLANE and e.retryable and str(e) == "no table"
    p = PlanningError(Reason.UNREACHABLE, "too far", 0.2)
    assert not p.retryable and p.fraction == 0.2 and p.reason == "unreachable"  # a StrEnum: equal to its string


def test_a_failing_leaf_writes_the_reason_and_its_retryability():
    from behaviours.confirm import BoxConfirmed

    from fakes import leaf_blackboard, tick

    bb = leaf_blackboard(None, SessionConfig(), teach__answer=False, teach__rejected=[object()])
    leaf = BoxConfirmed("Box Confirmed?")
    leaf.setup()
    tick(leaf)
    f = bb.get("/teach/failure")
    assert leaf.status == py_trees.common.Status.FAILURE
    assert f["reason"] is Reason.REJECTED and f["retryable"] is True and "1 so far" in f["message"]


def test_the_labels_verdict_names_its_reason():
    from gazeteach.dataset import labels_verdict

    assert labels_verdict({}) == ("ok", None, "")
    assert labels_verdict({"labelled": 0})[:2] == ("fail", Reason.NO_LABELS)
    assert labels_verdict({"labelled": 10, "moved": 10, "first_moved": 0})[:2] == ("fail", Reason.OBJECT_MOVED)
    assert labels_verdict({"labelled": 10, "moved": 10, "first_moved": 3})[:2] == ("fail", Reason.OBJECT_MOVED)
    verdict, reason, text = labels_verdict({"labelled": 10, "moved": 4, "first_moved": 6})
    assert verdict == "warn" and reason is None and "from frame 6, 4 of 10" in text


def test_record_without_a_plan_fails_with_a_reason_that_ends_the_object():
    from behaviours import Record
    from gazeteach.failures import ENDS_OBJECT

    from fakes import leaf_blackboard, tick

    bb = leaf_blackboard(None, SessionConfig(), teach__plan=None, teach__estimate=None, teach__class_name=None)
    leaf = Record("Record")
    leaf.setup()
    tick(leaf)
    f = bb.get("/teach/failure")
    assert leaf.status == py_trees.common.Status.FAILURE and f["reason"] is Reason.NOT_READY
    assert Reason.NOT_READY in ENDS_OBJECT and "nothing to record" in f["message"]
