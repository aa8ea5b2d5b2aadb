"""A date's own frame -> the common frame, bent as the season graph bent it (issue 5: one consistent map).

The merge solves one Pose3 per keyframe of every date (posegraph.py); the
rigid correction of a date (posegraph.rigid_correction) is only the best rigid
fit of its optimised keyframes. What the rigid fit leaves is how the date's
camera map bends against the others: on the two-date demo season (2018-05-04,
2018-07-08) the two maps disagree by 18.8 mm median and 56 mm max at their
visual ties after the rigid corrections, and a 2018-05-04 query answered from
2018-07-08's keyframes came out up to 6.6 cm off where 2018-05-04's own map
puts it.

DateWarp is the graph keyframes' corrections C_k = T_opt_k T_own_k^-1 against
time, linear between keyframes (clamped at the ends): a camera keyframe takes
the correction at its own time, and a 3-D point of the camera map the mean of
its observers' (the keyframes that see it), which is how the SfM placed it.
By time and not by place: a crop row between two lanes is seen from both, and
a blend over the lanes' nearest keyframes moved the points one lane sees by the
other lane's correction (2.5 cm at the end of 2018-07-08, where the two lanes'
corrections differ most). A date no other date is tied to moves rigidly
(DateWarp.rigid, season_warps): alone, only its GNSS noise bends it. With the
warp, the two-date season's 2018-05-04 queries (21 of 22 answered from
2018-07-08's keyframes) came out 0.19 cm median and 0.46 cm max off (1.1 /
6.6 cm rigid; 30 cm cells 1.0 against 0.955), 2018-07-08's own 0.12 / 0.20 cm
(0.10 / 0.23).
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from stages.season.geometry import apply
from stages.season.types import F64, CrossDateConstraint

if TYPE_CHECKING:
    from stages.season.state import SeasonState


@dataclass(frozen=True, eq=False)
class DateWarp:
    """Own frame -> common frame of one date: corrections C (K, 4, 4) at keyframe times t (K,), increasing."""

    t: F64
    C: F64

    @classmethod
    def of(cls, t: F64, T_own: F64, T_opt: F64) -> DateWarp:
        """The warp of keyframes at times t (K,), poses T_own (K, 4, 4) in the own frame, optimised to T_opt."""
        T_own, T_opt = np.asarray(T_own, dtype=np.float64), np.asarray(T_opt, dtype=np.float64)
        return cls(np.asarray(t, dtype=np.float64).copy(), T_opt @ np.linalg.inv(T_own))

    @classmethod
    def rigid(cls, C: F64) -> DateWarp:
        """The rigid (or similarity) correction C (4, 4) at every time."""
        return cls(np.zeros(1), np.asarray(C, dtype=np.float64)[None].copy())

    def at(self, t: F64) -> F64:
        """The correction (N, 4, 4) at times t (N,): linear between the keyframes, the end ones outside them."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        if len(self.t) == 1:
            return np.broadcast_to(self.C[0], (len(t), 4, 4)).copy()
        flat = self.C.reshape(len(self.C), 16)
        return np.column_stack([np.interp(t, self.t, flat[:, j]) for j in range(16)]).reshape(-1, 4, 4)

    def poses(self, T: F64, t: F64) -> F64:
        """Own-frame poses T (N, 4, 4) taken at times t (N,) in the common frame (rotations kept orthonormal)."""
        return _applied(self.at(t), T)

    def inverse_poses(self, T: F64, t: F64) -> F64:
        """Common-frame poses T (N, 4, 4) taken at times t (N,) back in the own frame (inverse of poses)."""
        return _applied(np.linalg.inv(self.at(t)), T)

    def observed(self, observer: np.ndarray, point: np.ndarray, t: F64, n_points: int) -> F64:
        """The correction (n_points, 4, 4) of each point: the mean of its observers' corrections. observer (M,)
        and point (M,) pair the keyframes (indices into t, their times) with the points they see; a point no
        keyframe sees takes the mean correction."""
        C = self.at(t).reshape(-1, 16)[np.asarray(observer, dtype=np.int64)]
        point = np.asarray(point, dtype=np.int64)
        total = np.zeros((n_points, 16))
        np.add.at(total, point, C)
        count = np.bincount(point, minlength=n_points).astype(np.float64)
        mean = self.C.reshape(-1, 16).mean(axis=0)
        out = np.where(count[:, None] > 0, total / np.maximum(count, 1.0)[:, None], mean)
        return out.reshape(-1, 4, 4)


def _applied(A: F64, T: F64) -> F64:
    """Poses T (N, 4, 4) moved by the transforms A (N, 4, 4): positions by A, rotations by A's nearest rotation."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    out = T.copy()
    out[:, :3, 3] = apply(A, T[:, :3, 3])
    U, _, Vt = np.linalg.svd(A[:, :3, :3])  # a similarity's scale divided out, a blend's skew projected away
    D = np.ones((len(A), 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    out[:, :3, :3] = ((U * D[:, None, :]) @ Vt) @ T[:, :3, :3]
    return out


def warped_dates(constraints: Iterable[CrossDateConstraint], warp: bool) -> set[str]:
    """The dates the graph bends (warp on, and a cross-date constraint ties the date); the others move rigidly."""
    return {d for c in constraints for d in (c.date_a, c.date_b)} if warp else set()


def season_warps(state: SeasonState, warp: bool, rigid: dict[str, F64]) -> dict[str, DateWarp]:
    """Each date's warp from the state's keyframes (times, own poses) and optimised poses. A date no cross-date
    constraint of the state ties, and every date when warp is False, takes its rigid correction (rigid[date]):
    alone, what bends it in the graph is its own GNSS, whose noise would only bend a map that is right."""
    bent = warped_dates(state.constraints, warp)
    return {kf.date: DateWarp.of(kf.t, kf.T_own, T) if kf.date in bent else DateWarp.rigid(rigid[kf.date])
            for kf, T in zip(state.keyframes, state.poses)}
