"""Degenerate input never crashes inside pycolmap and never yields a position: a specific SfmError says why."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stages.sfm import SfmConfig, SfmError, reconstruct

W, H = 320, 240


def _write(folder: Path, frames: list[np.ndarray]) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for i, img in enumerate(frames):
        names.append(f"{i:06d}.png")
        cv2.imwrite(str(folder / names[-1]), img)
    return names


def _texture(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, size=(H // 6, W // 6, 3), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(small, (W, H), interpolation=cv2.INTER_NEAREST), (3, 3), 0)


CFG = SfmConfig(max_num_features=1024, num_threads=1)


def test_blank_video_is_an_error_naming_the_cause(tmp_path):
    rng = np.random.default_rng(0)
    frames = [np.full((H, W, 3), 90, np.uint8) for _ in range(6)]  # lens cap
    frames += [np.clip(rng.normal(12, 0.4, (H, W, 3)), 0, 255).astype(np.uint8) for _ in range(6)]  # night
    names = _write(tmp_path / "images", frames)
    with pytest.raises(SfmError, match=r"only 0 of 12 keyframes have >= 100 SIFT keypoints.*blank or textureless"):
        reconstruct(tmp_path / "images", names, tmp_path / "work", CFG)


def test_static_camera_has_no_initial_pair(tmp_path):
    rng = np.random.default_rng(1)
    base = _texture().astype(np.float64)
    frames = [np.clip(base + rng.normal(0, 1.0, base.shape), 0, 255).astype(np.uint8) for _ in range(8)]
    names = _write(tmp_path / "images", frames)
    with pytest.raises(SfmError, match=r"among 8 keyframes: too little (parallax|texture)"):
        reconstruct(tmp_path / "images", names, tmp_path / "work", CFG)


def test_too_few_and_badly_named_keyframes(tmp_path):
    names = _write(tmp_path / "images", [_texture(i) for i in range(3)])
    with pytest.raises(SfmError, match=r"too few keyframes for SfM: 2 < 3"):
        reconstruct(tmp_path / "images", names[:2], tmp_path / "work", CFG)
    with pytest.raises(SfmError, match="capture order"):
        reconstruct(tmp_path / "images", names[::-1], tmp_path / "work", CFG)
    with pytest.raises(SfmError, match="could not be read|cannot read"):
        reconstruct(tmp_path / "images", names + ["000099.png"], tmp_path / "work", CFG)
