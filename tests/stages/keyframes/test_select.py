"""Keyframe selection on frames with a known motion: a textured scene panned at a known speed."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.types import Frame
from stages.keyframes import KeyframesConfig, select_keyframes, sharpness

W, H = 640, 480


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    """A wide textured panorama (RGB), rich in corners."""
    rng = np.random.default_rng(7)
    base = rng.integers(0, 255, size=(H // 8, 3000 // 8, 3), dtype=np.uint8)
    img = cv2.resize(base, (3000, H), interpolation=cv2.INTER_NEAREST)
    return cv2.GaussianBlur(img, (3, 3), 0)


def pan(scene: np.ndarray, offsets_px: list[float], blurred: set[int] = frozenset(), blank: set[int] = frozenset()):
    for i, off in enumerate(offsets_px):
        m = np.float32([[1, 0, -off], [0, 1, 0]])
        img = cv2.warpAffine(scene, m, (W, H), flags=cv2.INTER_LINEAR)
        if i in blurred:
            img = cv2.blur(img, (25, 1))
        if i in blank:
            img = np.full_like(img, 90)
        yield Frame(index=i, t=i * 0.1, name=f"v.mp4:{i}", image=img)


def test_keyframes_follow_parallax(scene):
    """Panning 3 px per frame with an 18 px threshold gives a keyframe every ~6 frames."""
    cfg = KeyframesConfig(min_parallax_px=18.0)
    sel = select_keyframes(pan(scene, [3.0 * i for i in range(120)]), cfg)
    gaps = np.diff(sel.indices)
    assert sel.indices[0] == 0
    assert np.all((gaps >= 6) & (gaps <= 7)), gaps
    assert sel.rejected["low_parallax"] == 120 - len(sel.indices)
    assert np.median(sel.parallax_px[1:]) == pytest.approx(18.0, abs=3.1)


def test_standing_still_gives_no_keyframes(scene):
    offsets = [3.0 * i for i in range(20)] + [57.0] * 60 + [57.0 + 3.0 * i for i in range(1, 20)]
    sel = select_keyframes(pan(scene, offsets), KeyframesConfig(min_parallax_px=18.0))
    still = [i for i in sel.indices if 20 <= i < 80]
    assert len(still) <= 1  # at most the frame that completes the parallax before the stop


def test_blurred_and_blank_frames_are_rejected(scene):
    blurred = {10, 11, 12, 40, 41}
    blank = {60, 61}
    sel = select_keyframes(pan(scene, [3.0 * i for i in range(90)], blurred, blank), KeyframesConfig())
    assert not (set(sel.indices) & (blurred | blank))
    assert sel.rejected["blur"] == len(blurred) + len(blank)
    assert sel.n_frames == 90
    assert sum(sel.rejected.values()) + len(sel.indices) == 90


def test_turn_keeps_overlap(scene):
    """A fast pan (a turn) loses features quickly: keyframes come before overlap drops under min_overlap."""
    cfg = KeyframesConfig(min_parallax_px=500.0, min_overlap=0.6)
    sel = select_keyframes(pan(scene, [40.0 * i for i in range(40)]), cfg)
    shift_between_keyframes = 40.0 * np.diff(sel.indices)
    # the keyframe is the first frame whose tracked fraction fell under 0.6: at most one step past 40 % of the width
    assert np.all(shift_between_keyframes <= (1 - cfg.min_overlap) * W + 40.0), shift_between_keyframes
    assert len(sel.indices) >= 5


def test_sharpness_orders_blur(scene):
    g = cv2.cvtColor(scene[:, :W], cv2.COLOR_RGB2GRAY)
    assert sharpness(g) > 3 * sharpness(cv2.GaussianBlur(g, (9, 9), 3))


def test_on_keyframe_receives_each_keyframe(scene):
    got: list[int] = []
    sel = select_keyframes(pan(scene, [3.0 * i for i in range(30)]), KeyframesConfig(),
                           on_keyframe=lambda f: got.append(f.index))
    assert got == sel.indices
