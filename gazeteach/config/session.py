"""The session's configuration: one section per phase, the layers that override the defaults
(a scenario's ``session:`` block, a YAML or TOML file, ``--set``), and the checks across sections."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Literal, get_args, get_type_hints

from .base import ConfigError, fill
from .dialogue import GazeConfig, TreeConfig
from .label import LabelConfig
from .learning import LearnConfig, TrainConfig
from .motion import ArcConfig, RecordConfig, TrajectoryConfig
from .segment import SegmentConfig

# settings that were renamed: an old file fails with the new name
RENAMED = {
    "tree.move_attempts": "tree.move_retries",  # it counts retries of Locate, as record.motion_retries
    # the segment section's name prefixes became its sub-sections
    **{
        f"segment.split_{k}": f"segment.split.{k}"
        for k in ("adjacent", "chroma_delta", "cell_m", "min_peak_m", "upper_m", "saddle_ratio")
    },
    **{
        f"segment.proposal_{k}": f"segment.proposal.{k}"
        for k in ("map_height_m", "mode", "choices", "dedup_iou", "gaze_top_m", "max_object_m")
    },
    **{
        f"segment.gaze_box_{k}": f"segment.gaze_box.{k}"
        for k in ("iqr_scale", "min_points", "min_extent_m", "max_m", "below_table_m")
    },
    "segment.gaze_table_z_m": "segment.gaze_box.table_z_m",
    # ... and the label section's
    **{
        f"label.register_{k}": f"label.register.{k}"
        for k in ("wrist", "views", "margin_m", "above_table_m", "min_shift_m", "max_shift_m", "min_matched")
    },
    **{f"label.saliency_{k}": f"label.saliency.{k}" for k in ("map_width", "sigma_frac", "k", "graph", "bins")},
    # one name had two meanings: the segmented box's footprint, the label's cloud
    "segment.complete_hidden_side": "segment.complete_footprint",
    "label.complete_hidden_side": "label.mirror_cloud",
}
# settings that are no more: an old file fails with why
REMOVED = {
    f"{s}.top_band_m": "the top band is one constant of both phases, gazeteach.segmentation.TOP_BAND_M (1 cm)"
    for s in ("segment", "label")
}


@dataclass
class SessionConfig:
    tree: TreeConfig = field(default_factory=TreeConfig)
    gaze: GazeConfig = field(default_factory=GazeConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    arc: ArcConfig = field(default_factory=ArcConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    label: LabelConfig = field(default_factory=LabelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    learn: LearnConfig = field(default_factory=LearnConfig)

    def __post_init__(self):
        self.check("config")

    def check(self, where: str = "config") -> "SessionConfig":
        """The checks across settings (each setting's own range is its section's): a built
        config, a ``replace`` of one, and the session after all its layers pass them."""
        s, t = self.segment, self.train
        lo, hi = s.workspace_min, s.workspace_max
        if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi)):
            raise ConfigError(
                f"{where}: segment.workspace_min {lo} must be below segment.workspace_max {hi} on x, y and z"
            )
        if self.label.register.min_shift_m >= self.label.register.max_shift_m:
            raise ConfigError(
                f"{where}: label.register.min_shift_m ({self.label.register.min_shift_m}) must be below "
                f"label.register.max_shift_m ({self.label.register.max_shift_m})"
            )
        if not all(0 < x < 1 for x in t.lr_steps) or list(t.lr_steps) != sorted(t.lr_steps):
            raise ConfigError(f"{where}: train.lr_steps {t.lr_steps} must be rising fractions of the epochs in (0, 1)")
        for name in ("fallback_elevations_deg", "extra_rings_deg"):
            if not all(0 < x <= 90 for x in getattr(self.arc, name)):
                raise ConfigError(f"{where}: arc.{name} {getattr(self.arc, name)}: elevations in (0, 90] deg")
        if self.tree.dialogue == "iros23" and s.method not in ("gaze", "auto"):
            raise ConfigError(
                f"{where}: tree.dialogue iros23 boxes the object from the gaze's hit points, and segment.method is "
                f"{s.method!r}; set segment.method gaze or auto (or tree.dialogue hri23)"
            )
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    def copy(self) -> "SessionConfig":
        """An independent copy that remembers which settings were given explicitly."""
        import copy

        return copy.deepcopy(self)

    def update(self, overrides: dict, where: str = "config") -> "SessionConfig":
        """Set what ``overrides`` names ({section: {key: value}}), each value checked; the settings
        it names count as given explicitly (``defaults`` leaves them alone)."""
        return self._apply(overrides, where, keep_explicit=False)

    def defaults(self, overrides: dict, where: str = "config") -> "SessionConfig":
        """A lower layer under what was given explicitly: a scenario's ``session:`` block applies to
        every setting that no config file, manifest or ``--set`` named (the command line wins over a
        scenario's file, which wins over the defaults: DESIGN.md, docs/config.md)."""
        return self._apply(overrides, where, keep_explicit=True)

    @property
    def explicit(self) -> set:
        """(section, key) of every setting given by ``update`` (a file, the manifest, --set)."""
        return self.__dict__.setdefault("_explicit", set())

    def _apply(self, overrides: dict, where: str, keep_explicit: bool) -> "SessionConfig":
        if not isinstance(overrides or {}, dict):
            raise ConfigError(f"{where}: the settings must be a mapping of sections, got {type(overrides).__name__}")
        for section, values in (overrides or {}).items():
            if section not in {f.name for f in fields(self)}:
                raise ConfigError(f"{where}: unknown section {section!r}; sections: {[f.name for f in fields(self)]}")
            self._apply_section(getattr(self, section), section, values, where, keep_explicit)
        return self

    def _apply_section(self, sub, path: str, values, where: str, keep_explicit: bool):
        """Set ``values`` in section ``sub`` (at ``path``: ``segment``), into its sub-sections too. A
        setting given explicitly is remembered as (section, the rest of its path)."""

        def choose(key: str) -> bool:
            given = tuple(key.split(".", 1))
            if keep_explicit:
                return given not in self.explicit
            self.explicit.add(given)
            return True

        fill(sub, values, where, path, renamed=RENAMED, removed=REMOVED, choose=choose)

    def set_from_strings(self, items: list[str]) -> "SessionConfig":
        for item in items or []:
            if "=" not in item or "." not in item.split("=", 1)[0]:
                raise ConfigError(f"--set {item!r}: use section.key=value, e.g. record.rate_hz=4")
            key, val = item.split("=", 1)
            try:
                v = json.loads(val)
            except json.JSONDecodeError:
                v = val
            *path, k = key.split(".")  # segment.proposal.mode=fast: {segment: {proposal: {mode: "fast"}}}
            nested = {k: v}
            for part in reversed(path):
                nested = {part: nested}
            self.update(nested, where="--set")
        return self


def _choices() -> dict:
    """section.key (section.sub.key) -> the allowed values, from the fields' Literal types."""
    out = {}

    def walk(cls, path):
        for name, hint in get_type_hints(cls).items():
            if getattr(hint, "__origin__", None) is Literal:
                out[f"{path}.{name}"] = get_args(hint)
            elif is_dataclass(hint):
                walk(hint, f"{path}.{name}")

    for f in fields(SessionConfig):
        walk(f.default_factory, f.name)
    return out


CHOICES = _choices()


def load_config(path: str | None = None) -> SessionConfig:
    cfg = SessionConfig()
    if path:
        if not os.path.exists(path):
            raise ConfigError(f"config file {path!r} does not exist")
        with open(path, "rb") as fh:
            raw = fh.read()
        if path.endswith(".toml"):
            import tomllib

            data = tomllib.loads(raw.decode())
        else:
            import yaml

            data = yaml.safe_load(raw) or {}
        cfg.update(data, where=path)
    return cfg
