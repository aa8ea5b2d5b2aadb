"""Localisation error as the L-PC grows (seed 001 §3.3, Fig. 10: error against L-PC length).

The seed reads the row from one end, accumulating the L-PC, and localises at
seven stations 1.5 m apart: the error falls from about 12-13 mm on the first
metre to about 5 mm. `lpc_growth_curve` replays that: sweeps already in the
local (odometry) frame are accumulated one by one and the growing L-PC is
localised after each addition (or at the given counts); the first localisation
uses `initial_guess` (None: global registration), each later one tracks from
the last verified answer, as the platform would.
"""

from __future__ import annotations

import math

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.lpc.config import LpcConfig
from stages.lpc.localize import GpcLike, LpcMap, localize_lpc, pose_error


@dataclass(frozen=True)
class GrowthStep:
    """The L-PC after `n_sweeps` sweeps and its localisation error."""

    n_sweeps: int
    n_points: int
    length_cm: float  # extent of the L-PC along the direction of travel
    ok: bool
    translation_error_mm: float
    rotation_error_deg: float
    fitness: float
    reason: str
    T_map_local: NDArray[np.float64]  # (4, 4) the answer (not trusted when ok is False)


def _length_m(parts: Sequence[NDArray[np.float64]]) -> float:
    """Length (m) of the L-PC along the direction of travel: its extent along the line from the first sweep's
    centroid to the last one's (the local x axis, forward at the start, while they are within 5 cm)."""
    xy = np.concatenate(parts)[:, :2]
    travel = parts[-1][:, :2].mean(axis=0) - parts[0][:, :2].mean(axis=0)
    axis = travel / np.linalg.norm(travel) if np.linalg.norm(travel) > 0.05 else np.array([1.0, 0.0])
    proj = xy @ axis
    return float(proj.max() - proj.min())


def lpc_growth_curve(
    sweeps: Sequence[NDArray[np.float64]],
    true_poses: NDArray[np.float64] | Sequence[NDArray[np.float64]],
    gpc: GpcLike | LpcMap,
    config: LpcConfig,
    initial_guess: NDArray[np.float64] | None = None,
    at: Sequence[int] | None = None,
) -> list[GrowthStep]:
    """Error of the L-PC of the first n sweeps (each (M_i, 3), local frame) against the true T_map_local, for each n
    of `at` (increasing; None: after every sweep).

    true_poses: one (4, 4) for all steps (a drift-free local frame) or one per
    sweep (the truth of the L-PC accumulated up to that sweep). The first
    localisation starts from initial_guess; each later one, once one verified
    on structure, runs ICP alone from the last such answer (tracked), and from
    initial_guess again when that does not verify (lost, or tracking a wrong
    answer). An answer verified on the ground alone (too few structure points)
    is reported but not tracked: the ground fixes height and tilt, not where
    along and across it lies, and ICP from there keeps that error (2018-05-04
    S15: 38.7 mm off at one sweep, still 35.2 mm at eight; 8 mm from the guess).
    """
    truth = np.asarray(true_poses, dtype=np.float64)
    truth = np.broadcast_to(truth, (len(sweeps), 4, 4)) if truth.ndim == 2 else truth
    if truth.shape != (len(sweeps), 4, 4):
        raise InputError(f"lpc_growth_curve: {len(sweeps)} sweeps but true poses of shape {truth.shape}")
    counts = list(range(1, len(sweeps) + 1)) if at is None else list(at)
    if any(not 1 <= n <= len(sweeps) for n in counts) or sorted(set(counts)) != counts:
        raise InputError(f"lpc_growth_curve: at {counts} must rise within 1 .. {len(sweeps)}")
    parts = [np.asarray(s, dtype=np.float64) for s in sweeps]
    steps: list[GrowthStep] = []
    guess, tracked = initial_guess, False
    for n in counts:
        local = np.concatenate(parts[:n])
        res = localize_lpc(local, gpc, guess, config, tracked=tracked)
        if tracked and not res.ok:
            res = localize_lpc(local, gpc, initial_guess, config)
        dt_mm, dr_deg = pose_error(res.T_map_local, truth[n - 1])
        steps.append(GrowthStep(n, len(local), _length_m(parts[:n]) * 100, res.ok, dt_mm, dr_deg, res.fitness,
                                res.reason, res.T_map_local))
        if res.ok and not math.isnan(res.structure_fitness):  # verified on structure: a seed worth tracking
            guess, tracked = res.T_map_local, True
    return steps


def write_growth_figure(curves: Sequence[Sequence[tuple[float, float]]], path: Path, title: str = "") -> None:
    """PNG of the localisation error as the L-PC grows (seed 001 Fig. 10): one grey line per query, each a
    sequence of (distance travelled cm, error_mm), and the median at each step in black."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    for c in curves:
        if c:
            ax.plot(*np.array(c).T, color="0.7", lw=0.8, marker=".", ms=3)
    steps = max((len(c) for c in curves), default=0)
    med = [np.median([c[k] for c in curves if len(c) > k], axis=0) for k in range(steps)]
    if med:
        ax.plot(*np.array(med).T, color="k", lw=2, marker="o", label="median")
        ax.legend()
    ax.axhline(5.0, color="tab:green", ls="--", lw=1)
    ax.axhline(13.0, color="tab:red", ls="--", lw=1)
    ax.set_xlabel("distance travelled while accumulating (cm)")
    ax.set_ylabel("localisation error (mm)")
    ax.set_title(title or "L-PC localisation error against its length")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
