"""SIFT for relocalisation: the keyframes' features from the SfM database or re-extracted, and the query's.

Descriptors are COLMAP's: uint8, L1-root normalised (RootSIFT) and scaled by
512, as `pycolmap.FeatureExtractor` writes them and `pycolmap.Database.read_descriptors`
returns them, so query and map descriptors compare directly. Keypoints are in
COLMAP's pixel frame (centre of the first pixel at 0.5), as the reconstruction's
points2D and `pycolmap.estimate_and_refine_absolute_pose` expect.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray
from PIL import Image

from stages.reloc.errors import RelocError


def extractor(options: pycolmap.FeatureExtractionOptions) -> pycolmap.FeatureExtractor:
    """A CPU SIFT extractor (`pycolmap.FeatureExtractor.create`); build it once and reuse it per query."""
    return pycolmap.FeatureExtractor.create(options, pycolmap.Device.cpu)


def to_gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W) uint8 grayscale of an (H, W, 3) RGB or (H, W) uint8 image (`cv2.cvtColor`, ITU-R 601 luma)."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise RelocError(f"expected an (H, W, 3) or (H, W) uint8 image, got {img.dtype} {img.shape}")
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    return np.asarray(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY), dtype=np.uint8)

def extract(sift: pycolmap.FeatureExtractor, gray: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    """SIFT of an (H, W) uint8 image: keypoints xy (N, 2) in COLMAP's pixel frame, descriptors (N, 128) uint8."""
    keypoints, descriptors = sift.extract_from_uint8_array(gray)
    xy = np.array([(k.x, k.y) for k in keypoints], dtype=np.float64).reshape(-1, 2)
    return xy, np.ascontiguousarray(descriptors.data, dtype=np.uint8).reshape(-1, 128)


def read_image_gray(path: Path) -> NDArray[np.uint8]:
    """(H, W) uint8 grayscale of an image file (PIL)."""
    try:
        with Image.open(path) as im:
            return to_gray(np.asarray(im.convert("RGB"), dtype=np.uint8))
    except (OSError, ValueError) as exc:
        raise RelocError(f"{path}: cannot read keyframe image ({exc})") from None


def database_features(database_path: Path, names: Sequence[str]) -> dict[str, tuple[NDArray[np.float64], NDArray[np.uint8]]]:
    """name -> (keypoints xy (N, 2), descriptors (N, 128) uint8) of the SfM database (`pycolmap.Database`).

    Keypoint i is the reconstruction image's points2D[i] (COLMAP keeps the order).
    """
    out: dict[str, tuple[NDArray[np.float64], NDArray[np.uint8]]] = {}
    try:
        with pycolmap.Database.open(database_path) as db:
            images = {im.name: im for im in db.read_all_images()}
            for name in names:
                if name not in images:
                    raise RelocError(f"{database_path}: keyframe {name} is not in the SfM database")
                image_id = images[name].image_id
                keypoints = np.asarray(db.read_keypoints(image_id), dtype=np.float64)
                descriptors = db.read_descriptors(image_id)
                if descriptors.type != pycolmap.FeatureExtractorType.SIFT:
                    raise RelocError(f"{database_path}: keyframe {name} has {descriptors.type} features, not SIFT")
                out[name] = (keypoints[:, :2], np.ascontiguousarray(descriptors.data, dtype=np.uint8))
    except RelocError:
        raise
    except Exception as exc:  # pycolmap raises RuntimeError from its SQLite layer
        raise RelocError(f"{database_path}: cannot read the SfM database ({exc})") from None
    return out
