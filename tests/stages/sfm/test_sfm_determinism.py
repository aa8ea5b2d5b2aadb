"""One survey, one camera map: the default SfM config runs pycolmap on one thread (SfmConfig.deterministic).

With two threads, extraction numbered the images in the order they finished (two neighbouring keyframes of the
quick preset's survey swapped ids between two runs), and the camera maps differed. Matching and mapping are checked
file by file by the cluster test (tests/cluster), which runs this default twice."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pycolmap

from stages.sfm import SfmConfig
from stages.sfm.features import extract


def _images(folder: Path, n: int) -> list[str]:
    """n textured 320 x 240 images, each with its own number of blobs, so that their SIFT takes different times."""
    rng = np.random.default_rng(5)
    folder.mkdir(parents=True)
    names = []
    for k in range(n):
        img = cv2.GaussianBlur((rng.random((240, 320)) * 255).astype(np.uint8), (0, 0), 1.0 + 2.0 * (k % 3))
        for _ in range(20 + 40 * (k % 4)):
            cv2.circle(img, (int(rng.integers(0, 320)), int(rng.integers(0, 240))), int(rng.integers(2, 12)),
                       int(rng.integers(0, 255)), -1)
        names.append(f"{k:06d}.png")
        cv2.imwrite(str(folder / names[-1]), img)
    return names


def _read(db_path: Path) -> dict[int, tuple[str, bytes]]:
    with pycolmap.Database.open(db_path) as db:
        return {im.image_id: (im.name, db.read_keypoints(im.image_id).tobytes()) for im in db.read_all_images()}


def test_the_default_extraction_numbers_the_images_in_order_and_repeats_itself(tmp_path: Path) -> None:
    config = SfmConfig()
    assert config.deterministic and config.threads == 1 and config.num_threads > 1
    names = _images(tmp_path / "images", 16)
    runs = []
    for k in range(2):
        extract(tmp_path / f"db{k}.db", tmp_path / "images", names, config)
        runs.append(_read(tmp_path / f"db{k}.db"))
    assert [runs[0][i][0] for i in sorted(runs[0])] == names  # ids follow the keyframes' order
    assert runs[0] == runs[1]
    assert SfmConfig(deterministic=False).threads == config.num_threads
