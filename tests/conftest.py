"""Shared fixtures and hooks: scenarios with changes, a world, and for every test that builds a
session: it is marked slow, it is closed at the end (no PyBullet world leaks from a failed test),
and a failure shows its tree with statuses."""

import copy
import os

# Under pytest-xdist (make test: two workers on two cores) each worker computes on one core: torch's
# and OpenMP's pools of two threads each in two processes at once would fight for the cores. Set
# before torch or open3d is imported (their pools read it once); the `threads` fixture below sets
# torch's own count too. A figure a test asserts must not hang on this: thresholds leave room for it.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import py_trees
import pytest
import yaml

from sim.scenario import SCENARIO_DIR, parse_scenario


class StopAfter:
    """A halted Train leaf for train_detector's ``job``: cancels at the check after ``steps``
    training steps."""

    def __init__(self, steps):
        self.steps, self.n, self.progress, self.status = steps, 0, 0, ""

    def check(self):
        self.n += 1
        if self.n > self.steps:
            raise KeyboardInterrupt("halted")


def scenario_from(name: str, **changes):
    """A shipped scenario with top-level keys replaced (dicts merged one level deep)."""
    with open(os.path.join(SCENARIO_DIR, f"{name}.yaml")) as fh:
        data = yaml.safe_load(fh)
    data = copy.deepcopy(data)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k] = {**data[k], **v}
        else:
            data[k] = v
    return parse_scenario(data, source=f"{name}+changes")


@pytest.fixture(autouse=True, scope="session")
def threads():
    """One fixture for torch's thread count, the learner process's included: one per xdist worker, the
    machine's two otherwise."""
    import torch

    from gazeteach import learner

    one = bool(os.environ.get("PYTEST_XDIST_WORKER"))
    torch.set_num_threads(1 if one else 2)
    init = learner.Learner.__init__
    if one:  # the learner's process too (learn.threads is 2 by default): a worker has one core

        def one_thread(self, threads=1, **k):
            init(self, threads=1, **k)

        learner.Learner.__init__ = one_thread
    yield
    learner.Learner.__init__ = init


@pytest.fixture
def world():
    from sim.world import SimWorld

    w = SimWorld()
    yield w
    w.close()


@pytest.fixture(autouse=True)
def sessions(request, monkeypatch):
    """Every session a test builds: closed after the test (unless finish_session did); a test that
    builds one must be marked slow (``pytest -m "not slow"`` is the quick run)."""
    from app import session

    built = []
    init = session.SessionHandle.__init__

    def tracked(self, *a, **k):
        if request.node.get_closest_marker("slow") is None:
            pytest.fail(f"{request.node.name} runs a whole session: mark it @pytest.mark.slow", pytrace=False)
        init(self, *a, **k)
        built.append(self)

    monkeypatch.setattr(session.SessionHandle, "__init__", tracked)
    request.node.stash[SESSIONS] = built
    yield built
    for h in built:
        if not h.closed:
            try:
                h.loop.halt()
                h.loop.close()
            finally:
                h.closed = True
                h.backend.close()


SESSIONS = pytest.StashKey[list]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """On a failed test that built a session: its tree as text, with each node's status."""
    report = yield
    if report.failed and call.when == "call":
        for k, h in enumerate(item.stash.get(SESSIONS, [])):
            txt = py_trees.display.unicode_tree(h.tree.root, show_status=True)
            report.sections.append((f"tree of session {k + 1} at tick {h.loop.ticks}", txt))
    return report


def pytest_collection_modifyitems(config, items):
    """Whole sessions first, the resume cases (one xdist group on one worker) first of all: the two
    workers then take the short tests last and end together, instead of one waiting for the other's
    late sessions (make test: 649 s of pytest in a fresh clone with collection order, 2026-12-22)."""

    def key(item):
        group = item.get_closest_marker("xdist_group")
        if group is not None and group.args and group.args[0] == "resume":
            return 0
        return 1 if item.get_closest_marker("slow") is not None else 2

    items.sort(key=key)
