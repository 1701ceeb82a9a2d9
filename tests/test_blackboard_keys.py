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
ARGS = {"Tell": ("look_again",)}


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


def test_no_layer_writes_a_key_out_as_a_string():
    """Every blackboard key is named by its constant in gazeteach/keys.py (a typo there is a
    NameError; as a string it is a new, silent key)."""
    import ast
    import pathlib

    from gazeteach import keys

    root = pathlib.Path(__file__).resolve().parents[1]
    prefixes = tuple({k.split("/")[1] for k in keys.ALL})
    found = []
    for pkg in ("behaviours", "trees", "app", "gazeteach", "bench"):
        for p in (root / pkg).rglob("*.py"):
            if p.name == "keys.py" and p.parent.name == "gazeteach":
                continue
            for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value.startswith("/"):
                    if n.value.split("/")[1] in prefixes and "\n" not in n.value and " " not in n.value:
                        found.append(f"{p.relative_to(root)}:{n.lineno} {n.value}")
    assert len(keys.ALL) > 30 and "/teach/failure" in keys.ALL
    assert not found, f"blackboard keys written out as strings (use gazeteach.keys): {found}"


def test_begin_object_clears_every_key_of_the_dialogue():
    from behaviours import BeginObject
    from gazeteach import keys
    from gazeteach.config import SessionConfig

    from fakes import leaf_blackboard, tick

    stale = {k[1:].replace("/", "__"): "stale" for k in keys.DIALOGUE + (keys.TEACH_RECORD,)}
    bb = leaf_blackboard(None, SessionConfig(), session__results=[{"index": 0}], **stale)
    leaf = BeginObject("Begin Object")
    leaf.setup()
    tick(leaf)
    left = {k: bb.get(k) for k in keys.DIALOGUE if bb.get(k) not in (None, [])}
    assert not left, f"Begin Object left these set: {left}"
    assert bb.get(keys.TEACH_RECORD)["index"] == 1 and bb.get(keys.TEACH_REJECTED) == []
