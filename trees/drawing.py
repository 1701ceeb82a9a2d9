"""The trees drawn from the trees: one function renders a built tree as text, and the README,
ARCHITECTURE.md and trees/teach.py's docstring hold its output (tests/test_drawing.py fails when
one of them differs from the tree that is built).

    python -m trees.drawing            print the drawings
    python -m trees.drawing --update   rewrite them where the docs hold them

The rules, so that a drawing stays short enough to read beside the dashboard:
- a composite or decorator is ``Kind "Name"``, a leaf its name;
- a node whose children are all leaves is one line: ``Kind "Name" ─ A, B`` (a decorator's one
  leaf likewise), and so is a node the drawing is asked to fold (its children by kind and name);
- children are indented under their parent with box-drawing lines, in tick order.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from dataclasses import replace

import py_trees

from gazeteach.config import SessionConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# py_trees' own composites and decorators, and ours (behaviours/idioms.py), by the word the
# drawing shows; anything else that has children is shown by its class name
KINDS = {
    "Sequence": "Sequence",
    "Selector": "Selector",
    "Parallel": "Parallel",
    "Repeat": "Repeat",
    "Retry": "Retry",
    "Recovery": "Recovery",
    "ClockTimeout": "Timeout",
    "Timeout": "Timeout",
    "EternalGuard": "EternalGuard",
    "Inverter": "Inverter",
}


def _is_leaf(node) -> bool:
    return not node.children


def _label(node) -> str:
    if _is_leaf(node):
        return node.name
    return f'{KINDS.get(type(node).__name__, type(node).__name__)} "{node.name}"'


def _one_line(node, fold) -> bool:
    return bool(node.children) and (node.name in fold or all(_is_leaf(c) for c in node.children))


def _line(node, fold) -> str:
    if _one_line(node, fold):
        return f"{_label(node)} ─ " + ", ".join(_label(c) for c in node.children)
    return _label(node)


def draw(root, fold=()) -> str:
    """The tree under ``root`` as text (module docstring), one node or one leaf family a line;
    the nodes named in ``fold`` on one line with their children."""
    lines = [_line(root, fold)]

    def walk(node, prefix: str):
        if not node.children or _one_line(node, fold):
            return
        kids = node.children
        for k, c in enumerate(kids):
            last = k == len(kids) - 1
            lines.append(prefix + ("└─ " if last else "├─ ") + _line(c, fold))
            walk(c, prefix + ("   " if last else "│  "))

    walk(root, "")
    return "\n".join(lines)


# the README's drawing of the default tree, short enough for its page: these branches on one line
SHORT = ("Until Confirmed", "Name Object", "Move It Closer", "Until Recorded")


def drawings() -> dict[str, str]:
    """Every drawing the docs hold, by name (``HOLDERS``)."""
    trees = variants()
    out = {k: draw(t) for k, t in trees.items()}
    out["teach-short"] = draw(trees["teach"], fold=SHORT)
    return out


def variants() -> dict[str, py_trees.behaviour.Behaviour]:
    """The trees a session can build, by name: the teaching dialogue (HRI'23, learning beside it:
    the default), the same with Train in the dialogue, the IROS'23 dialogue, and redetection."""
    from .redetect import create_redetect_tree
    from .teach import create_teach_tree

    base = SessionConfig()
    return {
        "teach": create_teach_tree(base),
        "teach-sequential": create_teach_tree(replace(base, learn=replace(base.learn, mode="sequential"))),
        "teach-iros23": create_teach_tree(
            replace(base, tree=replace(base.tree, dialogue="iros23"), segment=replace(base.segment, method="gaze"))
        ),
        "redetect": create_redetect_tree(base),
    }


# where each drawing is held: file -> the drawings it holds, each between the lines
# ``<!-- tree: NAME -->`` and ``<!-- /tree -->`` in Markdown, or ``[tree: NAME]`` and ``[/tree]``
# in a docstring (indented four spaces there)
HOLDERS = {
    "README.md": ("teach-short",),
    "ARCHITECTURE.md": ("teach", "teach-iros23"),
    "trees/teach.py": ("teach",),
    "trees/redetect.py": ("redetect",),
}


def _block(path: str, name: str) -> tuple[str, str]:
    if path.endswith(".md"):
        return f"<!-- tree: {name} -->\n```\n", "```\n<!-- /tree -->"
    return f"    [tree: {name}]\n", "    [/tree]"


def _body(path: str, text: str) -> str:
    if path.endswith(".md"):
        return text + "\n"
    return "".join("    " + line + "\n" for line in text.splitlines())


def held(path: str, name: str) -> str | None:
    """The drawing ``name`` as ``path`` holds it now (None: it holds none)."""
    with open(os.path.join(ROOT, path), encoding="utf-8") as fh:
        src = fh.read()
    start, end = _block(path, name)
    m = re.search(re.escape(start) + r"(.*?)" + re.escape(end), src, re.S)
    return m.group(1) if m else None


def update(drawings: dict[str, str]) -> list[str]:
    """Rewrite every held drawing; returns the files changed. A file that lost its markers is an
    error (say where to put them), not a drawing silently dropped."""
    changed = []
    for path, names in HOLDERS.items():
        full = os.path.join(ROOT, path)
        with open(full, encoding="utf-8") as fh:
            src = fh.read()
        new = src
        for name in names:
            start, end = _block(path, name)
            pat = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
            if not pat.search(new):
                raise SystemExit(
                    f"{path} holds no drawing {name!r}: put the lines {start.strip()!r} and {end!r} where it goes"
                )
            block = start + _body(path, drawings[name]) + end
            new = pat.sub(lambda _m, b=block: b, new, count=1)
        if new != src:
            with open(full, "w", encoding="utf-8") as fh:
                fh.write(new)
            changed.append(path)
    return changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m trees.drawing", description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="rewrite the drawings in the docs and docstrings")
    args = ap.parse_args(argv)
    made = drawings()
    if args.update:
        for path in update(made):
            print(f"updated {path}")
        return 0
    for k, text in made.items():
        print(f"# {k}\n{text}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
