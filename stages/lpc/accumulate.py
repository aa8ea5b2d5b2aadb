"""The L-PC accumulated as the platform moves (seed 001 §2.3 and §3.3: the local cloud grows along the row).

A robot does not localise one sweep: it keeps the sweeps since it started in
one local frame, placed by its own odometry, and localises the growing cloud
(`localize_lpc` on the accumulated points). The frame is the first sweep's:
the answer is where the platform was at its first sweep, and every later
sweep's pose follows by the odometry.

Why the odometry is an input and not estimated here from the sweeps: a
standing spinning-lidar sweep of the demo rig holds about 2,400 points, on
rings 5-25 m out, and two sweeps 20 cm apart share almost no surface at the
L-PC's resolution (the median distance from a structure point of one to the
nearest of the other is 13 cm at the true pose). kiss-icp (its Python API,
1.3, at 5 and 10 cm voxels) and sweep-to-sweep point-to-plane ICP after FPFH +
RANSAC both left the second sweep at the first one's pose, 20 cm from the
truth: the rings of the two sweeps hold each other. Placing each sweep by its
own registration in the G-PC instead is circular: the accumulated cloud then
fits the map exactly where the first sweep did, and its error cannot fall.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Accumulated:
    """An L-PC in its first sweep's frame and the pose of each sweep in that frame."""

    points: F64  # (M, 3), the sweeps in order
    poses: F64  # (K, 4, 4) T_first_k
    counts: NDArray[np.int64]  # (K,) points each sweep added

    def sweeps(self) -> list[F64]:
        """Each sweep's points (M_k, 3) in the first one's frame."""
        return np.split(self.points, np.cumsum(self.counts)[:-1])


def accumulate_lpc(sweeps: Sequence[F64], odometry: F64) -> Accumulated:
    """The sweeps (each (M_k, 3) in the platform frame at its time, in time order) in the first one's frame, placed
    by odometry (K, 4, 4): each sweep's platform pose in the odometry frame (any origin: taken relative to the
    first)."""
    T = np.asarray(odometry, dtype=np.float64)
    if not len(sweeps):
        raise InputError("accumulate_lpc: no sweeps to accumulate")
    if T.shape != (len(sweeps), 4, 4) or not np.isfinite(T).all():
        raise InputError(f"accumulate_lpc: {len(sweeps)} sweeps need ({len(sweeps)}, 4, 4) finite odometry poses, "
                         f"got shape {T.shape}")
    poses = np.linalg.inv(T[0]) @ T
    parts: list[F64] = []
    for k, s in enumerate(sweeps):
        pts = np.asarray(s, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"accumulate_lpc: sweep {k}: expected (M, 3) points, got shape {pts.shape}")
        pts = pts[np.isfinite(pts).all(axis=1)]
        parts.append(pts @ poses[k, :3, :3].T + poses[k, :3, 3])
    return Accumulated(np.concatenate(parts), poses, np.array([len(p) for p in parts], dtype=np.int64))
