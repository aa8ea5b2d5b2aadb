"""Cross-date constraints from relocalised keyframes (stages.season.visual), alone and in the season graph."""

from __future__ import annotations

import json

import numpy as np

from stages.season import DateGnss, DateMap, DatePlants, SeasonConfig, SeasonState, merge_season, visual_constraint
from stages.season.config import VisualConfig
from stages.season.geometry import inv


def _T(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def _serpentine(n: int = 60) -> np.ndarray:
    s = np.linspace(0, 3, n)
    return np.column_stack([np.where(np.floor(s) % 2 == 0, (s % 1) * 10, 10 - (s % 1) * 10), 2.0 * np.floor(s), np.full(n, 1.0)])


def test_recovers_the_transform_through_outliers_and_refuses_bad_scale():
    rng = np.random.default_rng(1)
    own = _serpentine()
    T_prev_new = _T(0.02, (2.1, -1.4, 0.05))  # new date's frame -> the previous map's (its GNSS biases differ)
    T_prev_ref = _T(-0.01, (0.3, 0.2, 0.0))  # the reference date's own frame -> the previous map (its correction)
    prev = own @ T_prev_new[:3, :3].T + T_prev_new[:3, 3] + rng.normal(0, 0.01, own.shape)
    prev[[5, 40]] += [1.0, -0.8, 0.0]  # two wrong relocalisations
    c, report = visual_constraint(own, prev, T_prev_ref, "2018-05-04", "2018-05-15", VisualConfig())
    assert c is not None and report["ok"] and report["inliers"] == len(own) - 2
    want = inv(T_prev_ref) @ T_prev_new
    assert np.abs(c.T_a_b[:3, 3] - want[:3, 3]).max() < 0.01
    assert abs(np.arctan2(c.T_a_b[1, 0], c.T_a_b[0, 0]) - np.arctan2(want[1, 0], want[0, 0])) < 1e-3
    assert c.source == "visual" and (c.date_a, c.date_b) == ("2018-05-04", "2018-05-15")
    assert np.all(np.linalg.eigvalsh(c.covariance) > 0)
    c, report = visual_constraint(own, 1.1 * prev, T_prev_ref, "a", "b", VisualConfig())
    assert c is None and "scale" in report["reason"]
    c, report = visual_constraint(own[:4], prev[:4], T_prev_ref, "a", "b", VisualConfig())
    assert c is None and "min_pairs" in report["reason"]


def test_a_visual_constraint_ties_two_dates_without_plants():
    """Two dates with 2 m GNSS biases of their own and no plants: the visual constraint puts them in one frame."""
    rng = np.random.default_rng(2)
    own = _serpentine(80)
    t = np.arange(len(own), dtype=float)
    biases = {"2018-05-04": np.array([1.5, -1.0, 0.0]), "2018-05-15": np.array([-1.2, 1.6, 0.0])}
    dates = []
    for date, b in biases.items():  # each date's own frame = truth + its bias (its georegistration)
        T = np.tile(np.eye(4), (len(own), 1, 1))
        T[:, :3, 3] = own + b
        fixes = own + rng.normal(0, 0.5, own.shape)  # GNSS scattered about the truth
        dates.append(DateMap(date, t, T, DatePlants(np.zeros((0, 2)), np.zeros(0), np.zeros(0)),
                             DateGnss(t, fixes, np.full(own.shape, 0.5))))
    config = SeasonConfig()
    first = merge_season(dates[:1], config)
    C1 = first.corrections["2018-05-04"]
    # the new date's keyframes relocalised in the first version's map: truth + bias_1, then date 1's correction
    prev = (own + biases["2018-05-04"]) @ C1[:3, :3].T + C1[:3, 3] + rng.normal(0, 0.01, own.shape)
    c, _ = visual_constraint(own + biases["2018-05-15"], prev, C1, "2018-05-04", "2018-05-15", config.visual)
    assert c is not None
    stored = SeasonState.from_dict(json.loads(json.dumps(first.state.to_dict())))  # as season.json keeps it
    second = merge_season(dates[1:], config, previous=stored, constraints=[c])
    p1 = second.poses["2018-05-04"][:, :3, 3]
    p2 = second.poses["2018-05-15"][:, :3, 3]
    assert np.sqrt(np.mean(np.sum((p1 - p2) ** 2, axis=1))) < 0.03  # the same places, one frame (was 3.7 m apart)
    assert second.report["cross_date"][0]["source"] == "visual"
