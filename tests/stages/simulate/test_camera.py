"""The camera model: distorted rays re-project onto their pixels; frames carry texture for SIFT."""

from __future__ import annotations

from pathlib import Path

import av
import cv2
import numpy as np

from sim_io import short_config
from stages.simulate.camera import camera_matrix, pixel_rays


def test_rays_go_through_the_distorted_pixels() -> None:
    cfg = short_config()
    rays = pixel_rays(cfg)  # (H*W, 3)
    uv, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), camera_matrix(cfg), np.array(cfg.camera_distortion))
    u, v = np.meshgrid(np.arange(cfg.image_width), np.arange(cfg.image_height))
    assert np.abs(uv.reshape(-1, 2) - np.stack([u.ravel(), v.ravel()], 1)).max() < 1e-3
    # and the distortion is really there: a corner ray is far from the undistorted pinhole's
    pin = np.array([(0 - 318.4) / 460.0, (0 - 243.1) / 460.0, 1.0])
    assert np.degrees(np.arccos(rays[0] @ pin / np.linalg.norm(pin))) > 2.0


def test_frames_have_texture_for_sift(season: list[Path]) -> None:
    for survey in season:
        with av.open(str(survey / "camera" / "front.mp4")) as c:
            frames = [f.to_ndarray(format="rgb24") for i, f in enumerate(c.decode(video=0)) if i in (3, 12)]
        for img in frames:
            keypoints = cv2.SIFT_create().detect(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), None)
            assert len(keypoints) > 300


def test_long_exposure_frames_are_blurred(survey: Path) -> None:
    """Frames flagged for a long exposure have less high-frequency energy than their neighbours."""
    from stages.simulate.rng import key_of, stream

    cfg = short_config()
    n = len((survey / "camera" / "front.csv").read_text().splitlines()) - 1
    blur = stream(cfg.seed, "blur", key_of("2018-05-04")).random(n) < cfg.motion_blur_fraction
    with av.open(str(survey / "camera" / "front.mp4")) as c:
        sharp = [cv2.Laplacian(cv2.cvtColor(f.to_ndarray(format="rgb24"), cv2.COLOR_RGB2GRAY), cv2.CV_64F).var()
                 for f in c.decode(video=0)]
    moving = np.arange(n) >= 4  # the platform stands still for the first second
    if np.any(blur & moving):
        assert np.median(np.array(sharp)[blur & moving]) < 0.8 * np.median(np.array(sharp)[~blur & moving])
