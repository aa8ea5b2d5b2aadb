"""The SfM stage's exception (pipeline.errors family)."""

from __future__ import annotations

from pipeline.errors import FarmmapError


class SfmError(FarmmapError):
    """SfM could not produce a model: the message says what happened and which keyframes or key it concerns.

    Raised instead of letting pycolmap fail deep inside, and instead of ever
    returning a made-up position (blank or static video, too few keyframes,
    no initial pair, no model).
    """
