"""SfM inputs and outputs in the caller's folders (MAP_FORMAT.md: sfm/ and keyframes.csv).

- `read_keyframes`: the keyframes folder of stages.keyframes (images/ + keyframes.csv: image,frame,t,...).
- `write_model`: `pycolmap.Reconstruction.write` (binary). pycolmap 4.2.1 writes
  cameras.bin, images.bin, points3D.bin, rigs.bin and frames.bin, the sfm/ layout.
- `keyframe_poses` / `keyframe_rows`: camera-to-world poses of the registered
  keyframes (field ENU once georegistered) for keyframes.csv
  (image,t,date,x,y,z,qw,qx,qy,qz, quaternion scalar first).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap
from numpy.typing import NDArray

from stages.sfm.errors import SfmError

MODEL_FILES = ("cameras.bin", "images.bin", "points3D.bin", "rigs.bin", "frames.bin")
KEYFRAMES_CSV_HEADER = ("image", "t", "date", "x", "y", "z", "qw", "qx", "qy", "qz")


@dataclass(frozen=True)
class Keyframes:
    """Keyframe images of one survey, in capture order."""

    image_dir: Path
    names: list[str]
    times: dict[str, float]  # name -> survey time (s)


@dataclass(frozen=True, eq=False)
class KeyframePose:
    """A registered keyframe's camera-to-world pose (OpenCV camera: z forward, x right, y down)."""

    name: str
    R_world_cam: NDArray[np.float64]  # (3, 3)
    centre: NDArray[np.float64]  # (3,)


def read_keyframes(folder: Path) -> Keyframes:
    """The keyframes folder written by the keyframes step: images/*.png and keyframes.csv (image,frame,t,...)."""
    path = folder / "keyframes.csv"
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise SfmError(f"{path}: no keyframes.csv") from None
    try:
        times = {row["image"]: float(row["t"]) for row in rows}
    except (KeyError, ValueError) as exc:
        raise SfmError(f"{path}: needs columns image and t ({exc})") from None
    image_dir = folder / "images"
    missing = [n for n in times if not (image_dir / n).is_file()]
    if missing:
        raise SfmError(f"{image_dir}: {len(missing)} keyframe images listed in keyframes.csv are missing (e.g. {missing[0]})")
    return Keyframes(image_dir, sorted(times), times)


def write_model(reconstruction: pycolmap.Reconstruction, folder: Path) -> list[Path]:
    """Write the COLMAP binary model into `folder` (created); returns the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    reconstruction.write(folder)
    written = [folder / f for f in MODEL_FILES if (folder / f).is_file()]
    if len(written) != len(MODEL_FILES):
        raise SfmError(f"{folder}: pycolmap wrote {[p.name for p in written]}, expected {list(MODEL_FILES)}")
    return written


def keyframe_poses(reconstruction: pycolmap.Reconstruction) -> list[KeyframePose]:
    """Camera-to-world rotation and centre of every registered keyframe, by name."""
    poses = []
    for image_id in reconstruction.reg_image_ids():
        image = reconstruction.image(image_id)
        world_from_cam = image.cam_from_world().inverse()
        poses.append(KeyframePose(image.name, np.asarray(world_from_cam.rotation.matrix(), dtype=np.float64),
                                  np.asarray(world_from_cam.translation, dtype=np.float64).reshape(3)))
    return sorted(poses, key=lambda p: p.name)


def keyframe_rows(reconstruction: pycolmap.Reconstruction, times: Mapping[str, float],
                  date: str) -> list[tuple[object, ...]]:
    """keyframes.csv rows (KEYFRAMES_CSV_HEADER) of the registered keyframes; quaternion [qw, qx, qy, qz]."""
    rows: list[tuple[object, ...]] = []
    for pose in keyframe_poses(reconstruction):
        x, y, z, w = pycolmap.Rotation3d(pose.R_world_cam).quat  # pycolmap: [x, y, z, w]
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        c = pose.centre
        rows.append((pose.name, f"{times.get(pose.name, float('nan')):.6f}", date,
                     f"{c[0]:.4f}", f"{c[1]:.4f}", f"{c[2]:.4f}", f"{w:.8f}", f"{x:.8f}", f"{y:.8f}", f"{z:.8f}"))
    return rows
