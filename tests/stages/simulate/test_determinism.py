"""Same seed, same bytes (whatever the number of worker processes); another seed, another season."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np

TEXT = ["survey.yaml", "rig.yaml", "odometry.csv", "camera/calibration.yaml", "camera/front.csv",
        "gnss/receiver.nmea", "ground_truth/trajectory.csv", "ground_truth/plants.csv",
        "ground_truth/stations.csv", "ground_truth/queries.csv", "queries/images.csv", "queries/sweeps.csv"]


def first_frame(survey: Path) -> np.ndarray:
    with av.open(str(survey / "camera" / "front.mp4")) as c:
        return next(c.decode(video=0)).to_ndarray(format="rgb24")


def test_same_seed_same_bytes(survey: Path, rerun: Path) -> None:
    for rel in TEXT:
        assert (survey / rel).read_bytes() == (rerun / rel).read_bytes(), rel
    # libx264 runs with one thread: its output is a function of its input
    for rel in ["lidar/sensors.bag", "camera/front.mp4", "queries/images/S01.png", "queries/sweeps/S01.pcd"]:
        assert (survey / rel).read_bytes() == (rerun / rel).read_bytes(), rel
    assert np.array_equal(first_frame(survey), first_frame(rerun))


def test_other_seed_differs(survey: Path, other_seed: Path) -> None:
    for rel in ["gnss/receiver.nmea", "ground_truth/plants.csv", "odometry.csv", "lidar/sensors.bag"]:
        assert (survey / rel).read_bytes() != (other_seed / rel).read_bytes(), rel
    assert not np.array_equal(first_frame(survey), first_frame(other_seed))
    # the platform does not depend on the seed
    assert (survey / "rig.yaml").read_bytes() == (other_seed / "rig.yaml").read_bytes()
