"""The detector's errors: each says what was wrong and what to do."""

from __future__ import annotations

from ..failures import TeachingError


class DatasetError(ValueError):
    """A dataset that cannot be trained on or evaluated; the message names the file and the fix."""


class WeightsError(ValueError):
    """A weights file that does not fit the model."""


class TrainingError(TeachingError):
    """Training stopped (``Reason.TRAIN_OUT_OF_MEMORY``; ``Reason.TRAIN_ERROR``: diverged, or a
    checkpoint of another run); the checkpoints written so far are kept."""
