"""The camera benchmark's growth surveys hold the same mix of lanes and U-turns at 1x, 2x and 4x."""

from __future__ import annotations

import numpy as np

from bench.camera import GROWTH_LAYOUT, growth_lengths_s
from pipeline.config import load_config
from stages.simulate.field import Terrain
from stages.simulate.path import drive, serpentine
from stages.simulate.rng import key_of


def test_growth_cuts_end_as_the_robot_leaves_its_kth_uturn():
    cfg = load_config(overrides=GROWTH_LAYOUT)
    sim, lay = cfg.simulate, cfg.simulate.layout
    cuts = growth_lengths_s(cfg, (1, 2, 4))
    traj = drive(sim, serpentine(sim), Terrain(sim), key_of(sim.dates[0].isoformat()))
    p, _ = traj.at(np.array(cuts))
    x_west, x_east = lay.row_start_x_m - sim.lane_overrun_m, lay.row_start_x_m + lay.row_length_m + sim.lane_overrun_m
    for k, (x, y) in zip((1, 2, 4), p[:, :2]):
        # at the start of lane k+1: its y, at the end it enters from (east after an odd number of turns)
        assert abs(y - (lay.first_row_y_m + (k + 0.5) * lay.row_spacing_m)) < 0.02
        assert abs(x - (x_east if k % 2 else x_west)) < 0.02
    turned = [np.sum(np.abs(np.diff(traj.ypr[traj.t <= c, 0]))) for c in cuts]  # total heading change
    assert np.allclose(turned, [np.pi * k for k in (1, 2, 4)], atol=0.02)  # k U-turns, all finished
    # the same period every time: 2x and 4x are twice and four times 1x, less the still start
    still = sim.start_still_s
    assert np.allclose(np.array(cuts[1:]) - still, [2 * (cuts[0] - still), 4 * (cuts[0] - still)], rtol=0.03)
