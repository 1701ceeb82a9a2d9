"""Parameters of the ROS 2 backend: topic names, frames, QoS and timeouts, from one YAML file.

``gazeteach teach --backend ros --params FILE``; the shipped defaults are
``gazeteach/ros/params/gazeteach.yaml``. The keys, their ranges and descriptions are the config
model's ``gazeteach.config.ros`` (docs/config.md, table ``ros``): strict types, ranges from the
physics, unknown keys refused with the key's name, checks across keys in ``RosParams.check``.

The file may be a plain mapping, or a ROS 2 parameters file (``gazeteach: {ros__parameters: {...}}``)
so that the same file also works with ``ros2 run ... --ros-args --params-file``. A key given for a
camera or a QoS profile changes that key only; the others keep their defaults.
"""

from __future__ import annotations

import os
from dataclasses import asdict

from gazeteach.config import fill
from gazeteach.config.ros import CameraTopics, ParamsError, QoS, RosParams

__all__ = ["DEFAULT_FILE", "CameraTopics", "ParamsError", "QoS", "RosParams", "load_params", "params_to_dict"]

DEFAULT_FILE = os.path.join(os.path.dirname(__file__), "params", "gazeteach.yaml")


def load_params(path: str | None = None) -> RosParams:
    """The parameters in ``path`` over the defaults (no file: the defaults)."""
    if path is None:
        return RosParams().check("defaults")
    if not os.path.isfile(path):
        raise ParamsError(f"parameters file {path} does not exist; start from {DEFAULT_FILE}")
    import yaml

    try:
        with open(path) as f:
            data = yaml.safe_load(f) or {}
    except yaml.YAMLError as e:
        raise ParamsError(f"{path}: not valid YAML: {e}") from None
    if isinstance(data, dict) and len(data) == 1:  # ROS 2 params file: {node: {ros__parameters: {...}}}
        ((node, inner),) = data.items()
        if isinstance(inner, dict) and set(inner) == {"ros__parameters"}:
            data = inner["ros__parameters"]
    where = os.path.basename(path)
    return fill(RosParams(), data, where, error=ParamsError).check(where)


def params_to_dict(p: RosParams) -> dict:
    return asdict(p)
