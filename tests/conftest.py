import copy
import os

import pytest
import yaml

from sim.scenario import SCENARIO_DIR, parse_scenario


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
