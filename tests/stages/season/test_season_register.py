"""Cross-date registration of plant centres: known biases recovered, ambiguity refused, bad input rejected."""

from __future__ import annotations

import numpy as np
import pytest
from season_sim import Season, make_season

from stages.season import RegistrationConfig, SeasonError, register_centres
from stages.season.geometry import apply, inv, pose, rot_z

CFG = RegistrationConfig()
POSTS = np.array([[11.3, 29.2, 0.0], [17.9, 31.8, 0.0], [21.1, 29.0, 0.0], [14.4, 32.2, 0.0]])


def _truth(s: Season, a: int, b: int) -> np.ndarray:
    return s.bias[a] @ inv(s.bias[b])  # date b's own frame -> date a's


def _err_mm(T: np.ndarray | None, truth: np.ndarray, pts: np.ndarray) -> float:
    assert T is not None
    d = apply(T, pts)[:, :2] - apply(truth, pts)[:, :2]
    return 1000 * float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


@pytest.mark.parametrize("b", [1, 2, 3, 4])
def test_bias_beyond_plant_spacing_is_recovered(season: Season, b: int) -> None:
    truth = _truth(season, 0, b)
    assert np.linalg.norm(truth[:2, 3]) > 0.5  # the offset exceeds the plant spacing: identity + NN would fail
    ref, new = season.maps[0].plants.centres, season.maps[b].plants.centres
    common = len(set(season.seen[0]) & set(season.seen[b]))
    r = register_centres(ref, new, CFG)
    assert r.ok, r.reason
    assert _err_mm(r.T_ref_new, truth, new) < 3.0
    assert r.n_inliers >= 0.9 * common and r.rms_m < 0.015 and r.confidence > 0.5
    true_pairs = {(int(np.flatnonzero(season.seen[0] == k)[0]), j) for j, k in enumerate(season.seen[b])
                  if k in set(season.seen[0])}
    assert sum((int(i), int(j)) in true_pairs for i, j in r.pairs) >= 0.95 * r.n_inliers


def test_covariance_bounds_the_error(season: Season) -> None:
    """The fit's error at the inliers' centroid lies within 4 sigma on every observed axis (yaw, x, y, z)."""
    r = register_centres(season.maps[1].plants.centres, season.maps[3].plants.centres, CFG)
    assert r.ok and r.covariance is not None and r.centre_new is not None and r.T_ref_new is not None
    c = pose(np.eye(3), r.centre_new)
    E = inv(c) @ inv(_truth(season, 1, 3)) @ r.T_ref_new @ c  # error as a perturbation at the centroid
    err = np.array([np.arctan2(E[1, 0], E[0, 0]), E[0, 3], E[1, 3], E[2, 3]])
    sig = np.sqrt(np.diag(r.covariance))[[2, 3, 4, 5]]
    assert np.all(np.abs(err) < 4 * sig), (err, sig)
    assert sig.max() < 0.005


def test_2d_centres_leave_height_to_others(season: Season) -> None:
    r = register_centres(season.maps[0].plants.centres[:, :2], season.maps[2].plants.centres[:, :2], CFG)
    assert r.ok
    assert _err_mm(r.T_ref_new, _truth(season, 0, 2), season.maps[2].plants.centres) < 3.0
    assert r.covariance is not None
    sig = np.sqrt(np.diag(r.covariance))
    assert sig[5] == pytest.approx(CFG.unobserved_sigma_m, rel=1e-6)
    assert sig[0] == pytest.approx(CFG.unobserved_sigma_rad, rel=1e-6)


@pytest.mark.parametrize("rows", [1, 3])
def test_periodic_rows_are_refused(rows: int) -> None:
    s = make_season(periodic=True, rows=rows)
    r = register_centres(s.maps[0].plants.centres[:, :2], s.maps[1].plants.centres[:, :2], CFG)
    assert not r.ok and r.T_ref_new is None and r.covariance is None
    assert r.reason.startswith("ambiguous") and r.confidence < 0.1


@pytest.mark.parametrize("rows", [1, 3])
def test_static_structure_decides_a_periodic_row(rows: int) -> None:
    s = make_season(periodic=True, rows=rows)
    new = s.maps[1].plants.centres[:, :2]
    r = register_centres(s.maps[0].plants.centres[:, :2], new, CFG,
                         ref_structure=apply(s.bias[0], POSTS)[:, :2], new_structure=apply(s.bias[1], POSTS)[:, :2])
    assert r.ok, r.reason
    assert _err_mm(r.T_ref_new, _truth(s, 0, 1), s.maps[1].plants.centres) < 3.0


def test_unrelated_fields_are_refused() -> None:
    a, b = make_season(seed=1), make_season(seed=2)
    r = register_centres(a.maps[0].plants.centres, b.maps[0].plants.centres, CFG)
    assert not r.ok and r.T_ref_new is None
    assert "inliers" in r.reason


def test_too_few_plants_are_refused(season: Season) -> None:
    r = register_centres(season.maps[0].plants.centres[:4], season.maps[1].plants.centres, CFG)
    assert not r.ok and r.reason.startswith("too few plant centres")


def test_offset_beyond_the_search_needs_the_initial_guess(season: Season) -> None:
    """A new date 12 m off (beyond max_offset_m) is not found from identity, and is from a guess 1 m off."""
    shift = pose(rot_z(0.01), np.array([12.0, -4.0, 0.0]))
    new = apply(shift, season.maps[1].plants.centres)
    truth = _truth(season, 0, 1) @ inv(shift)
    assert not register_centres(season.maps[0].plants.centres, new, CFG).ok
    guess = inv(pose(np.eye(3), np.array([11.0, -3.5, 0.0])))
    r = register_centres(season.maps[0].plants.centres, new, CFG, initial=guess)
    assert r.ok, r.reason
    assert _err_mm(r.T_ref_new, truth, new) < 3.0


@pytest.mark.parametrize("bad", [np.zeros((10, 4)), np.full((10, 2), np.nan), np.zeros(10)])
def test_bad_centres_raise(bad: np.ndarray) -> None:
    with pytest.raises(SeasonError, match="season:"):
        register_centres(bad, np.zeros((10, 2)), CFG)


def test_bad_initial_guess_raises(season: Season) -> None:
    with pytest.raises(SeasonError, match="initial guess"):
        register_centres(season.maps[0].plants.centres, season.maps[1].plants.centres, CFG, initial=np.eye(3))
