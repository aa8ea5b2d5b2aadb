"""stages.season.warp: a date's own frame carried into the common frame as the season graph bent its keyframes."""

from __future__ import annotations

import numpy as np

from stages.season import CrossDateConstraint, DateWarp, SeasonState, season_warps
from stages.season.geometry import apply, pose
from stages.season.posegraph import Keyframes, rigid_correction


def _rz(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _lanes() -> tuple[np.ndarray, np.ndarray]:
    """Times (K,) and keyframe poses (K, 4, 4): a serpentine of three lanes 2 m apart, 12 m long, a keyframe every
    metre at 0.25 m/s (4 s apart), heading east, west, east."""
    T = []
    for lane in range(3):
        xs = np.arange(0.0, 12.01, 1.0)
        for x in (xs if lane % 2 == 0 else xs[::-1]):
            T.append(pose(_rz(0.0 if lane % 2 == 0 else np.pi), np.array([x, 2.0 * lane, 0.0])))
    return 4.0 * np.arange(len(T)), np.array(T)


def _bent(t: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The poses moved as a drifting map is corrected: a heading and an offset that wander with time."""
    a = 0.004 * np.sin(t / 40.0)  # up to 0.23 deg
    shift = np.column_stack([0.02 * np.sin(t / 25.0), 0.03 * np.cos(t / 30.0), 0.005 * np.sin(t / 50.0)])
    return np.array([pose(_rz(ak), s) @ Tk for ak, s, Tk in zip(a, shift, T)])


def test_each_keyframe_takes_the_correction_of_its_own_time_not_its_neighbour_lanes() -> None:
    t, T_own = _lanes()
    T_opt = _bent(t, T_own)
    warp = DateWarp.of(t, T_own, T_opt)
    np.testing.assert_allclose(warp.poses(T_own, t), T_opt, atol=1e-9)  # at the graph's keyframes: its poses
    # camera keyframes between them, 1 m up and 0.4 m ahead: the bend of their time, to the mm
    tq = np.sort(np.random.default_rng(0).uniform(t[0], t[-1], 200))
    i = np.searchsorted(t, tq).clip(1, len(t) - 1)
    own = T_own[i - 1].copy()
    own[:, :3, 3] += np.einsum("nij,j->ni", own[:, :3, :3], [0.4, 0.0, 1.0])
    truth = _bent(tq, own)
    moved = warp.poses(own, tq)
    err = np.linalg.norm(moved[:, :3, 3] - truth[:, :3, 3], axis=1)
    C, _ = rigid_correction(T_own, T_opt)
    rigid_err = np.linalg.norm(apply(C, own[:, :3, 3]) - truth[:, :3, 3], axis=1)
    assert np.median(rigid_err) > 0.01 and err.max() < 0.002, (np.median(rigid_err), err.max())
    for R in moved[:, :3, :3]:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(warp.inverse_poses(moved, tq), own, atol=1e-9)


def test_a_point_moves_with_the_keyframes_that_observe_it() -> None:
    t, T_own = _lanes()
    warp = DateWarp.of(t, T_own, _bent(t, T_own))
    # a crop-row point between lanes 0 and 1, seen by two keyframes of lane 0 only, and one seen by none
    observer, point = np.array([3, 4, 20]), np.array([0, 0, 1])
    C = warp.observed(observer, point, t, 3)
    np.testing.assert_allclose(C[0], warp.at(t[[3, 4]]).mean(axis=0))
    np.testing.assert_allclose(C[1], warp.at(t[[20]])[0])
    np.testing.assert_allclose(C[2], warp.C.mean(axis=0))  # unobserved: the mean correction


def test_outside_the_keyframes_the_end_ones_hold_and_a_rigid_warp_is_its_correction() -> None:
    t, T_own = _lanes()
    warp = DateWarp.of(t, T_own, _bent(t, T_own))
    np.testing.assert_allclose(warp.at(np.array([t[0] - 10.0, t[-1] + 10.0])), warp.C[[0, -1]])
    C = pose(_rz(0.3), np.array([5.0, -2.0, 1.0]))
    C[:3, :3] *= 1.01  # a similarity (the date's scale) moves positions the same; rotations stay orthonormal
    T = T_own[:5]
    rigid = DateWarp.rigid(C)
    moved = rigid.poses(T, t[:5])
    np.testing.assert_allclose(moved[:, :3, 3], apply(C, T[:, :3, 3]), atol=1e-12)
    np.testing.assert_allclose(moved[:, :3, :3], _rz(0.3) @ T[:, :3, :3], atol=1e-12)
    kfs = tuple(Keyframes(d, t, T_own, np.full((len(t), 3), np.nan), np.full((len(t), 3), np.nan)) for d in "ab")
    tie = CrossDateConstraint("a", "b", np.eye(4), np.eye(6), np.zeros(3), "visual")
    bent = _bent(t, T_own)
    for warp_on, ties in ((False, (tie,)), (True, ())):  # warp off, or a date no other date is tied to: rigid
        warps = season_warps(SeasonState(kfs, constraints=ties, poses=(bent, bent)), warp_on, {"a": C, "b": C})
        np.testing.assert_allclose(warps["a"].at(t[:3]), np.broadcast_to(C, (3, 4, 4)))
    warps = season_warps(SeasonState(kfs, constraints=(tie,), poses=(bent, bent)), True, {"a": C, "b": C})
    np.testing.assert_allclose(warps["b"].poses(T_own, t), bent, atol=1e-9)
    # a later merge moves what the parent's warp placed to where its own warp places it
    before, after = DateWarp.of(t, T_own, _bent(t, T_own)), DateWarp.of(t, T_own, T_own)
    np.testing.assert_allclose(after.poses(before.inverse_poses(before.poses(T_own, t), t), t), T_own, atol=1e-9)
