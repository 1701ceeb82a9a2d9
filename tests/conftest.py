import copy
import os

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


@pytest.fixture
def world():
    from sim.world import SimWorld
    w = SimWorld()
    yield w
    w.close()
