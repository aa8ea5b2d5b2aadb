"""Helpers of the SfM tests: synthetic reconstructions with known poses, and the real-data folder."""

from __future__ import annotations

import zlib  # noqa: F401  (before pycolmap: stages/sfm/__init__.py says why)
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from stages.sfm.sim3 import Similarity

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"


def real_data(name: str) -> Path:
    """A folder of /work/shared/data, or skip the test saying which is absent."""
    path = (DATA / name).resolve()
    if not path.is_dir():
        pytest.skip(f"real data {path} is absent (shared/data not mounted)")
    return path


def camera_axes(heading: np.ndarray, pitch_deg: float = -10.0) -> np.ndarray:
    """Camera-to-ENU rotation (3, 3) of a level camera looking along `heading`, pitched down a little."""
    h = heading / np.linalg.norm(heading)
    right = np.cross(h, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(h, right)
    R = np.column_stack([right, down, h])  # OpenCV: x right, y down, z forward
    pitch = pycolmap.Rotation3d(right * np.radians(pitch_deg)).matrix()
    return pitch @ R


def model_from_enu(centres_enu: np.ndarray, R_enu_cam: np.ndarray, T_model_to_enu: Similarity) -> pycolmap.Reconstruction:
    """A reconstruction (no points) whose cameras are the ENU cameras moved into a model frame by T^-1."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera.create_from_model_name(1, "PINHOLE", 500.0, 640, 480))
    Rinv = T_model_to_enu.R.T
    for i, (c, R) in enumerate(zip(centres_enu, R_enu_cam)):
        c_model = Rinv @ (c - T_model_to_enu.t) / T_model_to_enu.scale
        R_world_cam = Rinv @ R
        R_cw = R_world_cam.T
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R_cw), -R_cw @ c_model)
        rec.add_image_with_trivial_frame(pycolmap.Image(name=f"{i:06d}.png", camera_id=1, image_id=i + 1), pose)
    return rec


def centres_by_name(rec: pycolmap.Reconstruction) -> dict[str, np.ndarray]:
    return {rec.image(i).name: np.asarray(rec.image(i).projection_center()) for i in rec.reg_image_ids()}


@pytest.fixture
def T_true() -> Similarity:
    return Similarity(0.37, pycolmap.Rotation3d(np.array([0.3, -1.1, 0.6])).matrix(), np.array([12.0, -7.0, 1.5]))


def video_keyframes(video: Path, folder: Path, step: int, limit: int | None = None) -> dict[str, float]:
    """Every `step`-th frame of a video as PNG keyframes (PyAV decode): name -> time (s)."""
    import av
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    with av.open(str(video)) as container:
        for i, frame in enumerate(container.decode(video=0)):
            if i % step:
                continue
            name = f"{i:06d}.png"
            cv2.imwrite(str(folder / name), frame.to_ndarray(format="bgr24"))
            times[name] = float(frame.time)
            if limit is not None and len(times) >= limit:
                break
    return times


# SIFT on the base octave (no 2x upsampling) with a lower peak threshold: ~5x faster
# extraction on 848x480 video with the same registration and residuals on the walk.
FAST_SIFT = {"sift": {"first_octave": 0, "peak_threshold": 0.004}}
