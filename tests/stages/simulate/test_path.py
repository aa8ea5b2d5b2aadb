"""The serpentine: lanes between the rows, smooth U-turns that land in the next lane, 2-3 minutes a date."""

from __future__ import annotations

import numpy as np

from stages.simulate.config import SimulateConfig
from stages.simulate.field import Terrain
from stages.simulate.path import DS, drive, serpentine


def test_serpentine_lanes_and_turns() -> None:
    cfg = SimulateConfig()
    path = serpentine(cfg)
    lay = cfg.layout
    x_b = lay.row_start_x_m + lay.row_length_m + cfg.lane_overrun_m
    straight = path.kappa == 0
    lanes = np.unique(np.round(path.y[straight], 3))
    assert list(lanes) == [2.0, 4.0, 6.0]  # half-way between the rows at y = 1, 3, 5, 7
    assert abs(path.x[-1] - x_b) < 0.01 and abs(path.yaw[-1]) < 1e-9  # ends east, heading east
    assert np.max(np.abs(np.diff(path.kappa))) < 1.2 * DS / cfg.turn_ramp_m  # curvature ramps: no yaw-rate step
    assert 0.9 < 1 / np.max(np.abs(path.kappa)) < 1.1  # ~1 m turn radius


def test_default_date_drives_two_to_three_minutes() -> None:
    cfg = SimulateConfig()
    traj = drive(cfg, serpentine(cfg), Terrain(cfg), 0)
    assert 120.0 < traj.duration < 180.0
    assert traj.s[-1] == serpentine(cfg).s[-1] or abs(traj.s[-1] - serpentine(cfg).s[-1]) < 1e-6
