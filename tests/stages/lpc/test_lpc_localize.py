"""L-PC localisation on the synthetic field with known poses (seed 001 §3.3: 4-13 mm; Fig. 10).

The L-PC is a second, independent lidar pass over the field (new sampling,
new noise), with the plants swayed by a breeze, cut to the swath of a
platform (2.5 m of row, three rows) and moved into a local frame by a known
T_map_local: 0.5 m and 5 deg from where the map has it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import farm_field as ff
import numpy as np
import pytest

from lpc_pose import level_pose as _pose

from pipeline.errors import InputError
from stages.gpc import Gpc
from stages.lpc import LpcConfig, localize_lpc, lpc_growth_curve, pose_error, prepare_map

ALONG = np.array([math.cos(math.radians(ff.YAW_DEG)), math.sin(math.radians(ff.YAW_DEG)), 0.0])
ACROSS = np.array([-ALONG[1], ALONG[0], 0.0])


@lru_cache(maxsize=2)
def _second_pass(wind_m: float) -> ff.Pass:
    return ff.windy(ff.sample_pass(ff.make_field(), seed=23), ff.make_field(), wind_m, seed=3)


def _swath(p: ff.Pass, u0: float, length: float) -> np.ndarray:
    uv = ff.to_uv(p.points[:, :2])
    keep = (uv[:, 0] >= u0) & (uv[:, 0] < u0 + length) & (uv[:, 1] > -0.5) & (uv[:, 1] < 2.5) & (p.kind != ff.OUTLIER)
    return p.points[keep]


def _case(rng: np.random.Generator, wind_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(L-PC (M, 3) in its local frame, true T_map_local): the platform at the swath start, heading along the row
    + 5 deg, its odometry origin 0.5 m from the truth."""
    u0 = float(rng.uniform(0.5, 5.0))
    cut = _swath(_second_pass(wind_m), u0, 2.5)
    start = np.r_[ff.to_enu(np.array([[u0, 1.0]]))[0], 0.9]
    heading = math.atan2(ALONG[1], ALONG[0])
    yaw = math.degrees(heading) + float(rng.choice([-5.0, 5.0]))
    direction = rng.uniform(0, 2 * np.pi)
    T = _pose(yaw, start + 0.5 * np.array([math.cos(direction), math.sin(direction), 0.0]))
    Ti = np.linalg.inv(T)
    return cut @ Ti[:3, :3].T + Ti[:3, 3], T


def test_pose_error_known_values() -> None:
    T = _pose(30.0, np.array([1.0, 2.0, 3.0]))
    dt, dr = pose_error(_pose(32.0, np.array([1.003, 2.004, 3.0])), T)
    assert dt == pytest.approx(5.0) and dr == pytest.approx(2.0)


def test_known_pose_recovered_to_millimetres(gpc: Gpc) -> None:
    rng = np.random.default_rng(5)
    config = LpcConfig()
    errors: dict[str, list[float]] = {"global": [], "guess": []}
    for trial in range(3):
        local, T = _case(rng, wind_m=0.005)
        gnss = T @ _pose(3.0, np.array([0.2, -0.15, 0.05]))  # a GNSS/odometry guess 25 cm, 3 deg off
        for name, guess in (("global", None), ("guess", gnss)):
            res = localize_lpc(local, gpc, guess, config)
            dt, dr = pose_error(res.T_map_local, T)
            print(f"\ntrial {trial} {name:6s}: ok {res.ok} {dt:5.2f} mm {dr:.3f} deg fitness {res.fitness:.3f}"
                  f" structure {res.structure_fitness:.3f} rmse {res.inlier_rmse * 1000:.1f} mm {res.reason}", end="")
            assert res.ok, res.reason
            errors[name].append(dt)
    every = np.array(errors["global"] + errors["guess"])
    print(f"\nL-PC translation error: median {np.median(every):.2f} mm, max {every.max():.2f} mm")
    assert np.median(every) <= 5.0 and every.max() <= 13.0


def test_a_prepared_map_localises_as_the_bare_gpc_does(gpc: Gpc) -> None:
    """prepare_map computes the map's keypoints and FPFH once for many queries. The answers match the bare
    G-PC's to the ICP's noise, with or without a guess. A tracked query (ICP and verification alone) gives the same
    answer exactly. A wrong-row guess is still refused, and a config whose features differ is a clear error."""
    config = LpcConfig()
    prepared = prepare_map(gpc, config)
    rng = np.random.default_rng(5)
    for trial in range(2):
        local, T = _case(rng, wind_m=0.005)
        gnss = T @ _pose(3.0, np.array([0.2, -0.15, 0.05]))
        for guess in (None, gnss):
            bare, fast = localize_lpc(local, gpc, guess, config), localize_lpc(local, prepared, guess, config)
            between = pose_error(bare.T_map_local, fast.T_map_local)[0]
            print(f"\ntrial {trial} guess {guess is not None}: bare {pose_error(bare.T_map_local, T)[0]:.2f} mm, "
                  f"prepared {pose_error(fast.T_map_local, T)[0]:.2f} mm, {between:.2f} mm apart", end="")
            assert bare.ok and fast.ok and fast.report["prepared_map"] and not bare.report["prepared_map"]
            assert pose_error(fast.T_map_local, T)[0] <= 13.0 and between <= 5.0
        a = localize_lpc(local, gpc, fast.T_map_local, config, tracked=True)
        b = localize_lpc(local, prepared, fast.T_map_local, config, tracked=True)
        assert np.allclose(a.T_map_local, b.T_map_local, atol=1e-9) and a.fitness == b.fitness
    wrong = T.copy()
    wrong[:3, 3] += ff.ROW_SPACING * ACROSS
    assert not localize_lpc(local, prepared, wrong, config).ok
    with pytest.raises(InputError, match=r"prepared with .* prepare it again"):
        localize_lpc(local, prepared, gnss, config.model_copy(update={"feature_voxel_m": 0.1}))


def test_wrong_row_guess_is_rejected(gpc: Gpc) -> None:
    local, T = _case(np.random.default_rng(9), wind_m=0.005)
    config = LpcConfig()
    wrong = T.copy()
    wrong[:3, 3] += ff.ROW_SPACING * ACROSS  # GNSS put the platform in the neighbouring furrow
    res = localize_lpc(local, gpc, wrong, config)
    dt, _ = pose_error(res.T_map_local, T)
    print(f"\nwrong-row guess: ok {res.ok}, {dt:.0f} mm from the truth, reason: {res.reason}")
    assert not res.ok and res.reason
    assert "structure fitness" in res.reason or "gate" in res.reason
    near = T.copy()
    near[:3, 3] += 0.5 * config.gate_radius_m * ACROSS  # within the gate: found
    res = localize_lpc(local, gpc, near, config)
    assert res.ok and pose_error(res.T_map_local, T)[0] <= 13.0


def test_error_against_lpc_length(gpc: Gpc) -> None:
    """Fig. 10: the L-PC grows by 0.4 m sweeps along the row, in a wind swaying plant tops by 1 cm."""
    p = _second_pass(0.01)
    u0 = 1.0
    T = _pose(ff.YAW_DEG + 5.0, np.r_[ff.to_enu(np.array([[u0, 1.0]]))[0], 0.9])
    Ti = np.linalg.inv(T)
    sweeps = [_swath(p, u0 + 0.4 * k, 0.4) @ Ti[:3, :3].T + Ti[:3, 3] for k in range(6)]
    guess = T @ _pose(3.0, np.array([0.15, -0.2, 0.0]))
    steps = lpc_growth_curve(sweeps, T, gpc, LpcConfig(), initial_guess=guess)
    print("\nL-PC length (cm)  error (mm)  rotation (deg)  ok")
    for s in steps:
        print(f"  {s.length_cm:8.0f}  {s.translation_error_mm:10.2f}  {s.rotation_error_deg:14.3f}  {s.ok}")
    assert all(s.ok for s in steps)
    assert all(s.translation_error_mm <= 13.0 for s in steps)  # the seed's 4-13 mm
    assert steps[-1].length_cm > steps[0].length_cm + 150
    some = lpc_growth_curve(sweeps, T, gpc, LpcConfig(), initial_guess=guess, at=[2, 6])  # only at these counts
    assert [s.n_sweeps for s in some] == [2, 6] and all(s.ok and s.translation_error_mm <= 13.0 for s in some)
    with pytest.raises(InputError, match=r"at \[6, 2\] must rise within 1 .. 6"):
        lpc_growth_curve(sweeps, T, gpc, LpcConfig(), initial_guess=guess, at=[6, 2])


def test_lpc_beyond_max_range_is_a_clear_error(gpc: Gpc) -> None:
    """Points beyond lpc.max_range_m of the local origin are left out; none left: one line naming the key."""
    far = np.column_stack([np.full(50, 20.0), np.linspace(-1, 1, 50), np.zeros(50)])
    with pytest.raises(InputError, match=r"lpc.max_range_m = 12.0 m"):
        localize_lpc(far, gpc, np.eye(4), LpcConfig())


def test_a_few_structure_points_still_test_the_place(gpc: Gpc) -> None:
    """Between structure_test_min_points and min_structure_points structure points (a bare stretch with a few
    small plants) the answer counts as verified on the ground alone, but its structure points are still tested:
    the soil fits anywhere along the row, the plants fit only in their place (2018-05-04 S02: one sweep, 31
    structure points, an answer 505 mm off with 3 % of them fitting)."""
    from scipy.spatial import cKDTree

    from stages.lpc.localize import _checks, _verify

    config = LpcConfig()
    local, T = _case(np.random.default_rng(9), wind_m=0.005)
    in_map = local @ T[:3, :3].T + T[:3, 3]
    structure = np.flatnonzero(in_map[:, 2] - gpc.ground_height_at(in_map[:, :2]) > config.structure_height_m)
    keep = np.ones(len(local), bool)
    keep[np.random.default_rng(1).permutation(structure)[60:]] = False  # 60 structure points left
    sparse = local[keep]
    tree = cKDTree(gpc.points)
    fit, rmse, s_fit, n_s = _verify(sparse, T, tree, gpc.normals, gpc, config)
    print(f"\nat the truth: {n_s} structure points, structure fitness {s_fit:.2f}, fitness {fit:.2f}")
    assert config.structure_test_min_points <= n_s < config.min_structure_points
    assert s_fit >= 0.8 and not _checks(T, T, fit, rmse, s_fit, config)
    off = T.copy()
    off[:3, 3] += 0.2 * ACROSS  # within the gate, on the soil beside the plants
    fit_off, rmse_off, s_off, _ = _verify(sparse, off, tree, gpc.normals, gpc, config)
    print(f"20 cm across: structure fitness {s_off:.2f}, fitness {fit_off:.2f}")
    assert s_off < config.min_structure_fitness
    assert any("structure fitness" in r for r in _checks(off, T, fit_off, rmse_off, s_off, config))
    res = localize_lpc(sparse, gpc, T @ _pose(1.0, np.array([0.05, 0.03, 0.0])), config)
    assert res.ok and "ground alone" in res.reason and math.isnan(res.structure_fitness)
    assert res.report["structure_fitness_tested"] >= config.min_structure_fitness
