"""The relocalisation stage's exception (pipeline.errors family)."""

from __future__ import annotations

from pipeline.errors import InputError


class RelocError(InputError):
    """A relocalisation input is unusable: a bad image array, an unreadable index folder or SfM database, a map
    without registered keyframes. The message names the file or the argument.

    A query that simply cannot be localised is not an error: it is a RelocResult with ok False and a reason.
    """
