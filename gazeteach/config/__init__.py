"""Configuration: one validated model of every setting of a teaching session, one section per
phase; each setting has a default, a range and a description with its unit and source.

Override from a YAML or TOML file (``--config FILE``), a scenario's ``session:`` block, or the
CLI (``--set record.rate_hz=4``). Unknown keys, values of the wrong type and values out of range
are errors that name the setting, not silently ignored. docs/config.md shows every setting; its
tables are generated from the model (``python -m gazeteach.config.docs --update``).
"""

from .base import (
    LABEL_METHODS,
    MODELS,
    SALIENCY_METHODS,
    ConfigError,
    LabelMethod,
    Model,
    fill,
    make,
    section,
    setting,
    setting_factory,
)
from .dialogue import GazeConfig, TreeConfig
from .label import LabelConfig
from .learning import LearnConfig, TrainConfig
from .motion import ArcConfig, RecordConfig, TrajectoryConfig
from .segment import SegmentConfig
from .session import CHOICES, RENAMED, SessionConfig, load_config

__all__ = [
    "CHOICES",
    "LABEL_METHODS",
    "SALIENCY_METHODS",
    "MODELS",
    "RENAMED",
    "ArcConfig",
    "ConfigError",
    "GazeConfig",
    "LabelConfig",
    "LabelMethod",
    "LearnConfig",
    "Model",
    "RecordConfig",
    "SegmentConfig",
    "SessionConfig",
    "TrainConfig",
    "TrajectoryConfig",
    "TreeConfig",
    "fill",
    "load_config",
    "make",
    "section",
    "setting",
    "setting_factory",
]
