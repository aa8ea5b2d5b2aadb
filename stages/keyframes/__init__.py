"""Keyframe selection from survey video: sharpness and parallax (see select.py)."""

from stages.keyframes.config import KeyframesConfig
from stages.keyframes.select import KeyframeSelection, select_keyframes, sharpness

__all__ = ["KeyframesConfig", "KeyframeSelection", "select_keyframes", "sharpness"]
