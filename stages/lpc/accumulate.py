"""The L-PC accumulated as the platform moves (seed 001 §2.3 and §3.3: the local cloud grows along the row).

A robot does not localise one sweep: it keeps the sweeps since it started in
one local frame and localises the growing cloud. Here each sweep is placed in
that frame (the first sweep's) by tracking it in the G-PC: the first sweep
from the guess (gated RANSAC, then ICP), every later one by ICP alone from the
constant-velocity prediction of the sweeps before, each verified as
`localize_lpc` verifies. The accumulated cloud is then localised as a whole.

Why the map and not odometry between the sweeps: a standing spinning-lidar
sweep of the demo rig holds about 2,400 points, on rings 5-25 m out, and two
sweeps 20 cm apart share almost no surface at the L-PC's resolution (the
median distance from a structure point of one to the nearest of the other is
13 cm at the true pose). kiss-icp (its Python API, 1.3, at 5 and 10 cm
voxels) and sweep-to-sweep point-to-plane ICP with FPFH + RANSAC both left
the second sweep at the first one's pose, 20 cm from the truth: the rings of
the two sweeps hold each other. The query sequences carry no wheel odometry
(SURVEY_FORMAT.md's queries/ hold sweeps and, in ground_truth/, poses), and
against the dense G-PC one sweep is registered to a few mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.lpc.config import LpcConfig
from stages.lpc.localize import GpcLike, LpcResult, localize_lpc

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Accumulated:
    """An L-PC in its first sweep's frame and the pose of each sweep in that frame."""

    points: F64  # (M, 3), the sweeps in order
    poses: F64  # (K, 4, 4) T_first_k; NaN for a sweep left out
    counts: NDArray[np.int64]  # (K,) points each sweep added (0: left out)
    first: LpcResult  # the first sweep's own localisation (from the guess)

    @property
    def T_map_first(self) -> F64 | None:
        """(4, 4) the first sweep's pose in the G-PC, None when it did not verify."""
        return self.first.T_map_local if self.first.ok else None


def accumulate_lpc(sweeps: Sequence[F64], gpc: GpcLike, initial_guess: F64 | None, config: LpcConfig) -> Accumulated:
    """The sweeps (each (M_k, 3) in the platform frame at its time, in time order) in the first one's frame.

    Each sweep is tracked in the G-PC: the first from initial_guess (None: global registration), each later one
    by ICP alone from the constant-velocity prediction of the ones before. A sweep that does not verify is left
    out (its pose is NaN); when the first does not, the L-PC is that sweep alone."""
    if not sweeps:
        raise InputError("accumulate_lpc: no sweeps to accumulate")
    parts: list[F64] = []
    for k, s in enumerate(sweeps):
        pts = np.asarray(s, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"accumulate_lpc: sweep {k}: expected (M, 3) points, got shape {pts.shape}")
        parts.append(pts[np.isfinite(pts).all(axis=1)])
    T_map = np.full((len(parts), 4, 4), np.nan)
    first = localize_lpc(parts[0], gpc, initial_guess, config)
    if first.ok:
        T_map[0] = first.T_map_local
        last = [0]
        for k in range(1, len(parts)):
            a = last[-2] if len(last) >= 2 else last[-1]
            b = last[-1]
            step = np.linalg.inv(T_map[a]) @ T_map[b]  # constant velocity per sweep (none before the second)
            n = (k - b) / max(b - a, 1)
            predicted = T_map[b] @ _power(step, n)
            res = localize_lpc(parts[k], gpc, predicted, config, tracked=True)
            if res.ok:
                T_map[k] = res.T_map_local
                last.append(k)
    used = np.flatnonzero(np.isfinite(T_map[:, 0, 0]))
    poses = np.full_like(T_map, np.nan)
    poses[0] = np.eye(4)
    if len(used):
        poses[used] = np.linalg.inv(T_map[0]) @ T_map[used]
    keep = used if len(used) else np.array([0])
    points = np.concatenate([parts[k] @ poses[k, :3, :3].T + poses[k, :3, 3] for k in keep])
    counts = np.zeros(len(parts), dtype=np.int64)
    counts[keep] = [len(parts[k]) for k in keep]
    return Accumulated(points, poses, counts, first)


def _power(T: F64, n: float) -> F64:
    """T (4, 4) applied n times (n >= 0, fractional: the rotation angle and translation scaled; small steps)."""
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(T[:3, :3]).as_rotvec() * n).as_matrix()
    out[:3, 3] = T[:3, 3] * n
    return out
