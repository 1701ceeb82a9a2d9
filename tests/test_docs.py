"""The docs that list things stay complete: every setting is in docs/config.md, every benchmark
in bench/README.md, and the README keeps to its budget."""

import dataclasses
import os
import re

from bench import BENCHMARKS
from gazeteach.config import SessionConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _read(*path):
    with open(os.path.join(ROOT, *path)) as fh:
        return fh.read()


def test_every_setting_is_documented_and_nothing_else():
    doc = _read("docs", "config.md")
    from gazeteach.config import docs

    listed = set(re.findall(r"^\| `(\w+(?:\.\w+)+)` \|", doc, re.M))
    fields = {path for sec in dataclasses.fields(SessionConfig) for path, *_ in docs.settings(sec.name)}
    assert fields - listed == set(), "settings missing from docs/config.md"
    assert listed - fields == set(), "docs/config.md lists settings that do not exist"


def test_the_settings_tables_are_the_model():
    from gazeteach.config import docs

    for s in docs.sections():
        assert docs.held(s) == docs.table(s), (
            f"docs/config.md's {s} table is stale: run python -m gazeteach.config.docs --update"
        )


def test_every_benchmark_has_a_row_and_a_section():
    doc = _read("bench", "README.md")
    for name in BENCHMARKS:
        assert re.search(rf"^\| {name} \|", doc, re.M) and f"\n## {name}\n" in doc, name
        assert os.path.exists(os.path.join(ROOT, "bench", f"{name}.py"))


def test_the_readme_stays_short():
    assert len(_read("README.md").splitlines()) <= 150
