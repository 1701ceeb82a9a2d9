"""ROS 2 message types for the conversions: rosbags' Jazzy typestore, or rclpy's classes.

The conversions in ``convert`` build messages through a *flavour*, so one function serves both:
- ``RosbagsFlavour``: rosbags' pure-Python Jazzy types (no ROS install; tests, session bags);
- ``RclpyFlavour``: the generated classes of a sourced ROS 2 install (the live backend).

rosbags' Jazzy store has no vision_msgs; its definitions (vision_msgs 4.x, the version Jazzy ships)
are registered below so Detection3D can be serialised and written to bags.
"""

from __future__ import annotations

import array
import importlib
from functools import lru_cache

import numpy as np

# vision_msgs 4.x (ROS 2 Humble..Jazzy): field order matters for CDR.
VISION_MSGS = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
    "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
    "vision_msgs/BoundingBox3D bbox\nstring id\n",
}


@lru_cache(maxsize=1)
def jazzy_typestore():
    """rosbags' ROS 2 Jazzy typestore with vision_msgs registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


class RosbagsFlavour:
    """Messages as rosbags dataclasses (every field must be given; arrays are numpy)."""

    name = "rosbags"

    def __init__(self, typestore=None):
        self.ts = typestore or jazzy_typestore()

    def new(self, typename: str, **fields):
        return self.ts.types[typename](**fields)

    def u8(self, data) -> np.ndarray:
        return np.frombuffer(memoryview(np.ascontiguousarray(data)).cast("B"), np.uint8).copy()

    def f64seq(self, values) -> np.ndarray:
        return np.asarray(values, np.float64).reshape(-1).copy()

    def f64fixed(self, values) -> np.ndarray:
        return np.asarray(values, np.float64).reshape(-1).copy()

    def serialize(self, msg) -> bytes:
        return bytes(self.ts.serialize_cdr(msg, msg.__msgtype__))

    def deserialize(self, raw: bytes, typename: str):
        return self.ts.deserialize_cdr(raw, typename)


class RclpyFlavour:
    """Messages as the classes of a sourced ROS 2 install (``sensor_msgs.msg.Image``, ...).

    rosidl's Python classes accept numpy arrays for fixed-size arrays but only array.array or
    sequences for unbounded ones, hence the separate helpers."""

    name = "rclpy"

    def new(self, typename: str, **fields):
        pkg, kind, cls = typename.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)(**fields)

    def u8(self, data):
        return array.array("B", memoryview(np.ascontiguousarray(data)).cast("B"))

    def f64seq(self, values):
        return array.array("d", np.asarray(values, np.float64).reshape(-1).tolist())

    def f64fixed(self, values) -> np.ndarray:
        return np.asarray(values, np.float64).reshape(-1).copy()


def as_bytes(data) -> memoryview:
    """A message's uint8[] field (numpy from rosbags, array.array or bytes from rclpy) as bytes."""
    if isinstance(data, np.ndarray):
        return memoryview(np.ascontiguousarray(data, np.uint8))
    return memoryview(data).cast("B")
