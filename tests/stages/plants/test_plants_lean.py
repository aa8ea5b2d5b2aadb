"""The lean of a plant's centre towards the lane it was seen from, measured on the plants seen from both sides and
taken out of those seen from one (stages.plants.detect.view_lean), on dome plants seen from three lanes."""

from __future__ import annotations

import numpy as np
import pytest

from stages.gpc import view_sectors
from stages.plants import PlantsConfig
from stages.plants.detect import axis_lean, revolution_axis, side_masks, upper_centre, view_lean

ROWS, LANES = (1.0, 3.0, 5.0, 7.0), (2.0, 4.0, 6.0)  # the demo field's: the outer rows have one lane beside them


def dome_rows(grazing: float, yaw: float, seed: int = 3, reach: tuple[float, float] = (0.0, 3.5)
              ) -> tuple[list, list, np.ndarray, np.ndarray]:
    """Dome plants (R 15-22 cm, 20-28 cm tall) every 0.5 m along four rows, seen by a sensor 1.45 m up every 0.25 m
    along three lanes at a distance within `reach` (m). A surface point is seen from a sensor position when the cosine between its
    normal and the view exceeds `grazing` (0: every front-facing point; more: the returns at grazing incidence
    are lost, as behind a plant's own leaves). The field turned by `yaw`. Points (M, 3), sector bits, truth, n."""
    rng = np.random.default_rng(seed)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    sensors = np.array([[x, y, 1.45] for y in LANES for x in np.arange(-1.0, 7.01, 0.25)]) @ rot.T
    pts, sides, truth = [], [], []
    for row in ROWS:
        for x0 in np.arange(1.0, 5.01, 0.5):
            centre = (rot @ np.array([x0, row + rng.normal(0, 0.02), 0.0]))[:2]
            r, h = rng.uniform(0.15, 0.22), rng.uniform(0.2, 0.28)
            g = np.arange(-r, r + 1e-9, 0.01)
            x, y = (a.ravel() for a in np.meshgrid(g, g))
            inside = (x**2 + y**2) / r**2 < 0.98
            x, y = x[inside], y[inside]
            z = h * np.sqrt(1 - (x**2 + y**2) / r**2)
            p = np.c_[x + centre[0], y + centre[1], z]
            normal = np.c_[x / r**2, y / r**2, z / h**2]
            normal /= np.linalg.norm(normal, axis=1, keepdims=True)
            to_sensor = sensors[None] - p[:, None]
            dist = np.linalg.norm(to_sensor, axis=2)
            unit = to_sensor / dist[..., None]
            seen = (np.einsum("mkj,mj->mk", unit, normal) > grazing) & (dist >= reach[0]) & (dist < reach[1])
            keep = seen.any(axis=1)
            bits = np.zeros(int(keep.sum()), np.uint16)
            for k in range(len(sensors)):
                sk = seen[keep, k]
                bits[sk] |= view_sectors(unit[keep][sk, k])
            pts.append(p[keep])
            sides.append(bits)
            truth.append(centre)
    return pts, sides, np.array(truth), np.array([-s, c])


def _row_means(centres: np.ndarray, truth: np.ndarray, n: np.ndarray) -> np.ndarray:
    return ((centres - truth) @ n).reshape(len(ROWS), -1).mean(axis=1)  # mean across-row error per row (m)


@pytest.mark.parametrize("yaw", [0.0, 0.15])
def test_the_outer_rows_lean_to_their_lane_and_the_two_sided_rows_measure_it(yaw: float) -> None:
    pts, sides, truth, n = dome_rows(grazing=0.3, yaw=yaw)
    upper = np.array([upper_centre(p, 0.5) for p in pts])
    moved, report = view_lean(pts, sides, upper, PlantsConfig())
    before, after = _row_means(upper, truth, n), _row_means(moved, truth, n)
    print(f"\nyaw {yaw}: row lean before {np.round(before * 1000, 2)} mm, after {np.round(after * 1000, 2)} mm; {report}")
    assert before[0] > 0.005 and before[-1] < -0.005  # row 1 seen from +y (lane 2), row 4 from -y (lane 6)
    assert report["n_two_sided"] == 18 and report["n_one_sided"] == 18 and report["lean_cm"] > 0.5 and report["applied"]
    assert np.abs(after).max() < 0.002


def test_no_lean_no_correction() -> None:
    """Every front-facing point seen: the upper part stands clear of the far side, and nothing should move."""
    pts, sides, truth, n = dome_rows(grazing=0.0, yaw=0.0)
    upper = np.array([upper_centre(p, 0.5) for p in pts])
    moved, report = view_lean(pts, sides, upper, PlantsConfig())
    assert abs(report["lean_cm"]) < 0.1
    assert np.abs(_row_means(moved, truth, n)).max() <= np.abs(_row_means(upper, truth, n)).max() + 1e-4


def test_a_lean_away_from_the_viewer_is_not_corrected() -> None:
    """The sides swapped (each sector mirrored across the row): the two-sided plants show a lean away from the
    side that saw them, which occlusion does not make; the centres are left as they are."""
    pts, sides, truth, n = dome_rows(grazing=0.3, yaw=0.0)
    mirrored = []
    for bits in sides:
        out = np.zeros_like(bits)
        for k in range(16):
            out |= np.where(bits & (1 << k), 1 << (15 - k), 0).astype(np.uint16)
        mirrored.append(out)
    upper = np.array([upper_centre(p, 0.5) for p in pts])
    moved, report = view_lean(pts, mirrored, upper, PlantsConfig())
    assert report["lean_cm"] < 0 and not report["applied"]
    np.testing.assert_array_equal(moved, upper)


def test_too_few_two_sided_plants_leave_the_centres() -> None:
    pts, sides, truth, n = dome_rows(grazing=0.3, yaw=0.0)
    one_sided = [i for i in range(len(pts)) if i < 9 or i >= 27]  # the outer rows alone
    upper = np.array([upper_centre(pts[i], 0.5) for i in one_sided])
    moved, report = view_lean([pts[i] for i in one_sided], [sides[i] for i in one_sided], upper, PlantsConfig())
    assert report["lean_cm"] is None and report["n_two_sided"] == 0
    np.testing.assert_array_equal(moved, upper)


def test_side_masks_leave_out_the_sectors_the_row_axis_cuts() -> None:
    plus, minus = side_masks(np.array([0.0, 1.0]))  # rows along x: sectors 0-7 look from +y, 8-15 from -y
    assert plus == 0x00FF and minus == 0xFF00
    a = np.deg2rad(10.0)
    plus, minus = side_masks(np.array([-np.sin(a), np.cos(a)]))  # rows at 10 deg: sectors 0 and 8 are cut
    assert plus & 1 == 0 and minus & (1 << 8) == 0 and bin(plus).count("1") == 7 and bin(minus).count("1") == 7
    assert plus & minus == 0


def test_seen_only_from_afar_each_row_leans_and_the_shape_measures_it() -> None:
    """The demo rig's 3-D lidar alone: the plants seen only from 4 m or more, each row from the lanes on one side
    (rows 1 and 2 from +y, rows 3 and 4 from -y: the pattern 2018-06-15 and 07-08 showed, 0.3-1.4 cm). Each
    plant's axis of revolution does not lean, and axis_lean takes each row's lean out. (On the demo season those
    rows' view sectors measured no lean, and view_lean left them; here the domes' sides still show one.)"""
    pts, _, truth, n = dome_rows(grazing=0.3, yaw=0.15, reach=(4.0, 7.0))
    upper = np.array([upper_centre(p, 0.5) for p in pts])
    before = _row_means(upper, truth, n)
    moved, report = axis_lean(pts, upper, PlantsConfig())
    after = _row_means(moved, truth, n)
    print(f"\nrow lean before {np.round(before * 1000, 2)} mm, after {np.round(after * 1000, 2)} mm; {report}")
    assert before[0] > 0.005 and before[1] > 0.005 and before[2] < -0.005 and before[3] < -0.005
    assert np.abs(after).max() < 0.001
    assert len(report["row_lean_cm"]) == 4 and report["row_lean_cm"][0] > 0.5 and report["row_lean_cm"][3] < -0.5
    err_before = np.median(np.linalg.norm(upper - truth, axis=1))
    err_after = np.median(np.linalg.norm(moved - truth, axis=1))
    assert err_after < err_before / 4


def test_the_axis_of_revolution_does_not_lean_towards_the_viewer() -> None:
    """One dome seen from one side only (its near half): the upper centre leans towards the viewer, the axis stays
    on the truth; and from any start within a few cm the fit ends at the same axis."""
    pts, _, truth, n = dome_rows(grazing=0.3, yaw=0.0, reach=(3.0, 6.0))
    p, t = pts[0], truth[0]  # row 1, seen from +y only
    upper = upper_centre(p, 0.5)
    assert (upper - t) @ n > 0.005
    for start in (upper, upper + [0.03, 0.0], upper - [0.0, 0.03]):
        axis = revolution_axis(p, start, PlantsConfig().axis_quantile)
        assert np.linalg.norm(axis - t) < 0.002
