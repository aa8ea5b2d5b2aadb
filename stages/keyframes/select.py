"""Keyframe selection by sharpness and parallax (seed 000 §III.A-B keeps only keyframes).

Seed 000 builds its mesh grid from the keyframes that ORB-SLAM2 keeps. Offline we
choose them ourselves, in one streaming pass over the video:

- sharpness is the variance of the Laplacian; a frame is blurred when it falls
  below a fraction of the median of the recent frames (motion blur comes in
  bursts, so a relative test adapts to scene texture and light), or below an
  absolute floor (blank frames, lens cap);
- parallax is the median displacement of Shi-Tomasi corners tracked with
  pyramidal Lucas-Kanade from the previous keyframe, frame to frame. A frame
  becomes a keyframe when that displacement passes `min_parallax_px`, or when
  the tracked fraction is about to drop under `min_overlap` (turns), so that
  consecutive keyframes always overlap for matching. A robot standing still
  gives no parallax and so no redundant keyframes.

Only the previous frame and the current keyframe's corners are kept in memory.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.types import Frame
from stages.keyframes.config import KeyframesConfig

REJECT_REASONS = ("blur", "textureless", "low_parallax")


@dataclass
class KeyframeSelection:
    """The keyframes of one video and why the other frames were left out."""

    indices: list[int] = field(default_factory=list)  # frame indices of the keyframes, increasing
    times: list[float] = field(default_factory=list)  # their timestamps (s, survey clock)
    names: list[str] = field(default_factory=list)  # their frame names
    sharpness: list[float] = field(default_factory=list)  # variance of the Laplacian of each keyframe
    parallax_px: list[float] = field(default_factory=list)  # median displacement to the previous keyframe
    n_frames: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r: 0 for r in REJECT_REASONS})

    def report(self) -> dict[str, object]:
        """Counts for report.json and Dagster metadata."""
        return {
            "frames": self.n_frames,
            "keyframes": len(self.indices),
            "rejected": dict(self.rejected),
            "keyframe_fraction": round(len(self.indices) / self.n_frames, 4) if self.n_frames else 0.0,
            "median_parallax_px": float(np.median(self.parallax_px[1:])) if len(self.parallax_px) > 1 else None,
        }


def sharpness(gray: NDArray[np.uint8]) -> float:
    """Variance of the Laplacian of a grey image (H, W)."""
    return float(cv2.Laplacian(gray, cv2.CV_32F).var())


def _gray(image_rgb: NDArray[np.uint8], width: int) -> tuple[NDArray[np.uint8], float]:
    h, w = image_rgb.shape[:2]
    scale = min(1.0, width / w)
    gray = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY)
    if scale < 1.0:
        gray = cv2.resize(gray, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    return gray, scale


def select_keyframes(frames: Iterable[Frame], config: KeyframesConfig,
                     on_keyframe: Callable[[Frame], None] | None = None) -> KeyframeSelection:
    """Choose keyframes from a stream of frames (one pass, constant memory).

    The decision on a frame is final when it is seen, so `on_keyframe` receives each
    keyframe at once (the caller persists it) and the video is decoded only once.
    """
    sel = KeyframeSelection()
    recent: deque[float] = deque(maxlen=config.blur_window)
    lk = dict(winSize=(21, 21), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    prev_gray: NDArray[np.uint8] | None = None
    key_pts: NDArray[np.float32] | None = None  # (K, 2) corners at the keyframe
    cur_pts: NDArray[np.float32] | None = None  # (K, 2) the same corners tracked to prev_gray
    alive: NDArray[np.bool_] | None = None
    n_key_features = 0
    last_key_t = -np.inf
    for frame in frames:
        sel.n_frames += 1
        gray, scale = _gray(frame.image, config.analysis_width_px)
        s = sharpness(gray)
        median = float(np.median(recent)) if recent else s
        recent.append(s)
        if s < config.min_sharpness or s < config.blur_ratio * median:
            sel.rejected["blur"] += 1
            continue
        px_per_640 = scale * frame.image.shape[1] / 640.0  # analysis px per px of a 640 px wide frame
        parallax = 0.0
        overlap = 1.0
        if key_pts is not None and prev_gray is not None and alive is not None and cur_pts is not None:
            idx = np.flatnonzero(alive)
            if idx.size:
                nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, cur_pts[idx].reshape(-1, 1, 2), None, **lk)
                ok = status.reshape(-1).astype(bool)
                cur_pts[idx[ok]] = nxt.reshape(-1, 2)[ok]
                alive[idx[~ok]] = False
            tracked = np.flatnonzero(alive)
            overlap = tracked.size / max(n_key_features, 1)
            if tracked.size:
                parallax = float(np.median(np.linalg.norm(cur_pts[tracked] - key_pts[tracked], axis=1))) / px_per_640
            prev_gray = gray
            gap_due = config.max_gap_s is not None and frame.t - last_key_t >= config.max_gap_s
            if parallax < config.min_parallax_px and overlap >= config.min_overlap and not gap_due:
                sel.rejected["low_parallax"] += 1
                continue
        corners = cv2.goodFeaturesToTrack(gray, config.max_features, 0.01, 7)
        if corners is None or len(corners) < config.min_features:
            sel.rejected["textureless"] += 1
            prev_gray = gray if key_pts is not None else None
            continue
        key_pts = corners.reshape(-1, 2).astype(np.float32)
        cur_pts = key_pts.copy()
        alive = np.ones(len(key_pts), dtype=bool)
        n_key_features = len(key_pts)
        prev_gray = gray
        last_key_t = frame.t
        sel.indices.append(frame.index)
        sel.times.append(frame.t)
        sel.names.append(frame.name)
        sel.sharpness.append(s)
        sel.parallax_px.append(parallax)
        if on_keyframe is not None:
            on_keyframe(frame)
    return sel
