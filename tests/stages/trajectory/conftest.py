"""Fixtures of the trajectory tests: the synthetic runs, each simulated and registered once per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # trajsim, trajruns, ouster_pcap under any pytest import mode

from trajruns import KISS, Run, run_kiss, survey_path  # noqa: E402
from trajsim import Scene, farm_scene  # noqa: E402

from stages.trajectory import TrajectoryConfig  # noqa: E402


@pytest.fixture(scope="session")
def structured_run() -> Run:
    """kiss-icp over the 30 m serpentine in a field of trellis posts, plants, trees and sheds, ground returns removed.

    Why no ground: a level 16-beam lidar at 1 km/h sees its ground rings move with it, and kiss-icp's
    point-to-point registration is pulled toward standing still (test_ground_rings_bias_kiss_icp) --
    the hard case the fusion handles. This run checks the wrapper itself (frames, times, deskew).
    """
    scene = farm_scene()
    scene.ground = False
    path = survey_path()
    cfg = TrajectoryConfig(deskew="farmmap", kiss_icp=KISS)
    return Run(path, scene, cfg, run_kiss(scene, path, cfg))


@pytest.fixture(scope="session")
def flat_run() -> Run:
    """kiss-icp over the same serpentine on flat bare ground: the degenerate hard case."""
    scene = Scene(ground=True)
    path = survey_path()
    cfg = TrajectoryConfig(deskew="farmmap", kiss_icp=KISS)
    return Run(path, scene, cfg, run_kiss(scene, path, cfg))
