"""Every leaf's docstring lists the blackboard keys it uses beyond the common ones, and its
registrations say the same, with honest access: a key it changes is registered WRITE; only
Finish Object writes /session/results."""

import inspect
import re
import sys

import py_trees
import pytest

import behaviours
import behaviours.detect
from behaviours.common import COMMON_READS, COMMON_WRITES, Leaf

LEAVES = sorted(
    {c for c in vars(behaviours).values() if inspect.isclass(c) and issubclass(c, Leaf) and c is not Leaf}
    | {behaviours.detect.Detect, behaviours.detect.Name},
    key=lambda c: c.__name__,
)
ARGS = {"Tell": ("hello",)}


def documented(cls) -> tuple[set, set]:
    """Keys on the docstring's ``Reads:`` / ``Writes:`` lines (class docstring, else its module's)."""
    doc = cls.__doc__ or ""
    if "Reads:" not in doc and "Writes:" not in doc:
        doc = sys.modules[cls.__module__].__doc__ or ""
    found = {}
    for which in ("Reads", "Writes"):
        m = re.search(which + r":(.*?)(?:\n\s*\n|(?:Reads|Writes):|$)", doc, re.S)
        found[which] = set(re.findall(r"/[a-z_]+/[a-z_]+", m.group(1))) if m else set()
    return found["Reads"], found["Writes"]


@pytest.mark.parametrize("cls", LEAVES, ids=lambda c: c.__name__)
def test_leaf_docstring_lists_the_keys_it_registers(cls):
    py_trees.blackboard.Blackboard.clear()
    leaf = cls("x", *ARGS.get(cls.__name__, ()))
    reads, writes = documented(cls)
    extra = {"/teach/record"} if cls.PHASE else set()
    assert leaf.bb.write == set(COMMON_WRITES) | set(cls.WRITES) | extra
    assert (
        leaf.bb.read
        == (set(COMMON_READS) | set(cls.READS) | ({"/session/results"} if cls.PHASE else set())) - leaf.bb.write
    )
    assert writes == set(cls.WRITES) | (extra & writes), f"{cls.__name__}: documented writes {writes}"
    assert reads == set(cls.READS) - {"/session/store"}, f"{cls.__name__}: documented reads {reads}"


def test_session_results_has_one_writer_in_the_tree():
    from gazeteach.config import SessionConfig
    from trees.teach import create_teach_tree

    py_trees.blackboard.Blackboard.clear()
    root = create_teach_tree(SessionConfig())
    writers = [n.name for n in root.iterate() for c in n.blackboards if "/session/results" in c.write]
    assert writers == ["Finish Object"]
