"""Table IV evaluation on a synthetic map with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.checks import camera_failures
from stages.evaluate import (QueryOutcome, base_from_camera, error_summary_cm, evaluate_queries, map_alignment,
                             position_errors_cm)
from stages.evaluate.config import EvaluateConfig
from stages.grid import GridConfig, build_mesh_map

# camera 0.4 m ahead of base_link, 1 m up, looking forward (optical z = base x), pitched 0
R_BASE_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_BASE_CAM = np.eye(4)
T_BASE_CAM[:3, :3], T_BASE_CAM[:3, 3] = R_BASE_CAM, [0.4, 0.0, 1.0]


def base_pose(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [x, y, 0.0]
    return T


@pytest.fixture(scope="module")
def lanes():
    """Three 10 m lanes driven east, west, east at y = 0, 1.5, 3 (base_link), keyframes every 0.25 m."""
    poses = []
    for k, y in enumerate([0.07, 1.57, 3.07]):  # off the cell boundaries (a point on one is a coin toss)
        xs = np.arange(0.05, 10.0, 0.25)
        yaw = 0.0 if k % 2 == 0 else np.pi
        for x in xs if k % 2 == 0 else xs[::-1]:
            poses.append(base_pose(x, y, yaw))
    T_base = np.array(poses)
    T_cam = T_base @ T_BASE_CAM
    mesh = build_mesh_map(T_cam[:, :3, 3], T_cam[:, :3, :3], np.arange(len(T_cam), dtype=float), GridConfig(),
                          [0.3, 0.6], T_base[:, :3, 3])
    return T_base, T_cam, {g.key: g for g in mesh.grids.values()}


def test_base_from_camera_inverts_the_mount(lanes):
    T_base, T_cam, _ = lanes
    assert np.allclose(base_from_camera(T_cam, T_BASE_CAM), T_base)


def test_exact_answers_score_perfectly_even_with_a_georef_offset(lanes):
    T_base, T_cam, grids = lanes
    offset = np.array([1.7, -0.9, 0.0])  # the truth sits 1.9 m off the map (a GNSS bias)
    truth = T_base[:, :3, 3] + offset
    truth_to_map, report = map_alignment(T_base[:, :3, 3], truth)
    assert report["keyframe_rmse_cm"] == pytest.approx(0.0, abs=1e-6)
    assert report["georef_offset_m"] == pytest.approx(np.linalg.norm(offset), abs=1e-6)
    queries = []
    for i in range(5, len(T_base), 17):
        true = T_base[i].copy()
        true[:3, 3] += offset
        queries.append(QueryOutcome(f"q{i}", T_cam[i], true))
    cells = evaluate_queries(queries, grids, truth_to_map, T_BASE_CAM)
    for key in ("0.3", "0.6"):
        assert cells[key]["success_rate"] == 1.0
        assert cells[key]["rmse_cm"] == 0.0
        assert cells[key]["orientation_accuracy"] == 1.0
    assert camera_failures({"registered_fraction": 1.0, "cells": cells}, EvaluateConfig()) == []


def test_failures_and_shifted_answers_are_counted(lanes):
    T_base, T_cam, grids = lanes
    truth_to_map, _ = map_alignment(T_base[:, :3, 3], T_base[:, :3, 3])
    shifted = T_cam[10].copy()
    shifted[:3, 3] += [0.6, 0.0, 0.0]  # two 30 cm cells east, one 60 cm cell
    queries = [QueryOutcome("ok", T_cam[3], T_base[3]), QueryOutcome("lost", None, T_base[20]),
               QueryOutcome("shifted", shifted, T_base[10])]
    cells = evaluate_queries(queries, grids, truth_to_map, T_BASE_CAM)
    assert cells["0.3"]["success_rate"] == pytest.approx(1 / 3)
    assert cells["0.3"]["localised"] == 2
    # Eq. (1) over the two localised queries: one exact, one 2 cells off -> sqrt((0 + (2*30)^2) / 2)
    assert cells["0.3"]["rmse_cm"] == pytest.approx(np.sqrt(60.0**2 / 2))
    failures = camera_failures({"registered_fraction": 0.5, "cells": cells}, EvaluateConfig())
    assert any("registered_fraction" in f for f in failures)
    assert any("success_rate at 0.3" in f for f in failures)
    assert any("rmse_cm at 0.3" in f for f in failures)


def test_position_errors_are_base_link_distances_in_the_map_frame(lanes):
    T_base, T_cam, _ = lanes
    offset = np.array([1.7, -0.9, 0.0])
    truth_to_map, _ = map_alignment(T_base[:, :3, 3], T_base[:, :3, 3] + offset)
    shifted = T_cam[10].copy()
    shifted[:3, 3] += [0.03, -0.04, 0.2]  # 5 cm horizontally (the height does not count)
    moved = lambda T: np.vstack([np.column_stack([T[:3, :3], T[:3, 3] + offset]), [0, 0, 0, 1]])  # noqa: E731
    queries = [QueryOutcome("exact", T_cam[3], moved(T_base[3])), QueryOutcome("lost", None, moved(T_base[20])),
               QueryOutcome("shifted", shifted, moved(T_base[10]))]
    errors = position_errors_cm(queries, truth_to_map, T_BASE_CAM)
    assert errors[0] == pytest.approx(0.0, abs=1e-6) and np.isnan(errors[1]) and errors[2] == pytest.approx(5.0)
    summary = error_summary_cm(errors)
    assert summary["median"] == pytest.approx(2.5) and summary["max"] == pytest.approx(5.0)
    assert error_summary_cm(np.array([np.nan])) == {}


def test_season_rmse_shows_a_date_left_off_by_its_gnss_bias():
    from stages.evaluate import season_rmse_cm

    rng = np.random.default_rng(0)
    truth = {d: rng.uniform(0, 10, (40, 3)) for d in ("a", "b")}
    merged = {d: p + [5.0, 2.0, 0.0] for d, p in truth.items()}  # one common offset: aligned away
    assert max(season_rmse_cm(merged, truth).values()) < 1e-6
    apart = {"a": truth["a"], "b": truth["b"] + [1.5, 0.0, 0.0]}  # date b keeps its own 1.5 m bias
    rmse = season_rmse_cm(apart, truth)
    assert rmse["a"] > 50 and rmse["b"] > 50
    assert season_rmse_cm({}, truth) == {}


def test_local_frame_follows_the_maps_bend_and_global_frame_does_not(lanes):
    """The map's third lane is bent (its y drifts 0 -> 6 cm along 10 m, as the demo date's last row does). Queries
    localised consistently with that map are exact in the map's own (local) frame, and 2-6 cm off in the global one."""
    from stages.evaluate import LocalTruthToMap

    T_base, T_cam, _ = lanes
    truth = T_base[:, :3, 3]
    bend = np.where(truth[:, 1] > 3.0, 0.006 * truth[:, 0], 0.0)  # (K,) metres
    bent_base = T_base.copy()
    bent_base[:, 1, 3] += bend
    bent_cam = bent_base @ T_BASE_CAM
    mesh = build_mesh_map(bent_cam[:, :3, 3], bent_cam[:, :3, :3], np.arange(len(bent_cam), dtype=float),
                          GridConfig(), [0.3, 0.6], bent_base[:, :3, 3])
    grids = {g.key: g for g in mesh.grids.values()}
    global_to_map, report = map_alignment(bent_base[:, :3, 3], truth)
    assert report["keyframe_rmse_cm"] > 1.0
    local_to_map = LocalTruthToMap(global_to_map, truth, bent_base[:, :3, 3], sigma_m=0.5)
    third = [i for i in range(len(truth)) if truth[i, 1] > 3.0 and truth[i, 0] > 4.0][::3]  # where the bend is large
    queries = [QueryOutcome(f"q{i}", bent_cam[i], T_base[i]) for i in third]
    local = position_errors_cm(queries, local_to_map, T_BASE_CAM)
    far = position_errors_cm(queries, global_to_map, T_BASE_CAM)
    assert np.max(local) < 0.3  # the Gaussian mean of a linear bend: a few mm at most
    assert np.median(far) > 2.0
    assert evaluate_queries(queries, grids, local_to_map, T_BASE_CAM)["0.3"]["success_rate"] == 1.0
    # no keyframe within 3 sigma: no correction, the global fit alone
    assert np.allclose(local_to_map.apply(np.array([50.0, 50.0, 0.0])), global_to_map.apply(np.array([50.0, 50.0, 0.0])))


def test_a_heading_on_the_border_of_two_directions_counts_either(lanes):
    """A true heading 0.06 deg past the border of two directions (22.5 deg from the column axis) and an estimate
    0.16 deg off it, on the other side: with direction_tie_deg 0.5 either direction is the query's; with 0 the
    estimate is wrong; an estimate a whole direction off is wrong either way."""
    T_base, T_cam, grids = lanes
    truth_to_map, _ = map_alignment(T_base[:, :3, 3], T_base[:, :3, 3])
    axis = np.degrees(np.arctan2(grids["0.3"].col_axis[1], grids["0.3"].col_axis[0]))

    def at(yaw_deg: float) -> np.ndarray:
        return base_pose(5.05, 1.57, np.radians(axis + yaw_deg))

    true = at(22.56)
    queries = [QueryOutcome("border", at(22.40) @ T_BASE_CAM, true), QueryOutcome("off", at(67.5) @ T_BASE_CAM, true)]
    tied = evaluate_queries(queries, grids, truth_to_map, T_BASE_CAM, direction_tie_deg=0.5)["0.3"]
    strict = evaluate_queries(queries, grids, truth_to_map, T_BASE_CAM)["0.3"]
    assert tied["orientation_accuracy"] == pytest.approx(0.5) and tied["direction_ties"] == 2
    assert strict["orientation_accuracy"] == 0.0 and strict["direction_ties"] == 0


def test_a_position_on_a_cell_border_counts_either_cell(lanes):
    """A truth 0.2 mm from a cell border of both grids (col 10 of the 30 cm grid is col 5 of the 60 cm one) and
    an answer 2 mm off across it, as 2018-05-15 S17: with cell_tie_mm 1 either cell is the query's; with 0 it
    is a miss at both sizes."""
    T_base, T_cam, grids = lanes
    truth_to_map, _ = map_alignment(T_base[:, :3, 3], T_base[:, :3, 3])
    g = grids["0.3"]

    def at(col: float) -> np.ndarray:
        x, y = g.origin_xy + g.cell_size_m * (5.5 * g.row_axis + col * g.col_axis)
        return base_pose(x, y, np.arctan2(g.col_axis[1], g.col_axis[0]))

    queries = [QueryOutcome("border", at(10 - 0.0018 / 0.3) @ T_BASE_CAM, at(10 + 0.0002 / 0.3))]
    tied = evaluate_queries(queries, grids, truth_to_map, T_BASE_CAM, cell_tie_mm=1.0)
    strict = evaluate_queries(queries, grids, truth_to_map, T_BASE_CAM)
    for key in ("0.3", "0.6"):
        assert tied[key]["success_rate"] == 1.0 and tied[key]["rmse_cm"] == 0.0 and tied[key]["cell_ties"] == 1
        assert strict[key]["success_rate"] == 0.0 and strict[key]["cell_ties"] == 0
