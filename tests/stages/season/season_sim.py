"""A seeded synthetic season for the merge tests: rows of plants over 5 dates, each date biased like standard GNSS.

Truth: plants on rows (0.4 m spacing, placement jitter), some die, some are
replanted in the gap (seedlings), all grow; a serpentine trajectory per date.
Each date's own products are the truth moved by that date's bias B_d (about
2 m in a random direction, a small yaw, a height offset) plus noise: plant
centres 0.5 cm, poses 2 mm / 0.2 mrad, GNSS fixes 0.1 m white around the
biased truth (its reported sigma 2 m). Some alive plants are not detected on
one date (missing, not lost).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stages.season import DateGnss, DateMap, DatePlants
from stages.season.geometry import pose, rot_z

DATES = ("2018-05-04", "2018-05-15", "2018-06-02", "2018-06-15", "2018-07-08")
ORIGIN = np.array([12.0, 30.0])  # the field's corner in ENU


@dataclass
class TruePlant:
    xy: np.ndarray  # (2,)
    born: int  # first date index alive
    died: int | None  # first date index no longer alive
    r0: float


@dataclass
class Season:
    plants: list[TruePlant]
    dates: tuple[str, ...]
    bias: list[np.ndarray]  # (4, 4) per date: truth -> the date's own frame
    truth_T: list[np.ndarray]  # (K, 4, 4) per date
    maps: list[DateMap]
    seen: list[np.ndarray]  # per date: true plant index of each observed plant, in the date's order
    hidden: list[set[int]] = field(default_factory=list)  # per date: alive plants not detected


def ground_z(xy: np.ndarray) -> np.ndarray:
    return 0.02 * (xy[..., 0] - ORIGIN[0]) - 0.01 * (xy[..., 1] - ORIGIN[1])


def field_plants(rng: np.random.Generator, rows: int = 4, per_row: int = 30, spacing: float = 0.4,
                 row_gap: float = 0.75, jitter: float = 0.03) -> np.ndarray:
    """Plant centres (rows * per_row, 2) on rows along east with placement jitter."""
    x = ORIGIN[0] + np.arange(per_row) * spacing
    xy = np.array([[xi, ORIGIN[1] + r * row_gap] for r in range(rows) for xi in x])
    return xy + rng.normal(0.0, jitter, xy.shape)


def serpentine(rows: int, length: float, row_gap: float, dt: float = 0.1, speed: float = 1.0) -> tuple:
    """Times (K,) and truth base_link poses (K, 4, 4): along each inter-row lane, half circles at the headlands."""
    pts, yaws = [], []
    lanes = [ORIGIN[1] + (r - 0.5) * row_gap for r in range(rows + 1)]
    step = speed * dt
    for li, y in enumerate(lanes):
        xs = np.arange(ORIGIN[0] - 1.0, ORIGIN[0] + length + 1.0, step)
        east = li % 2 == 0
        xs = xs if east else xs[::-1]
        pts += [(x, y) for x in xs]
        yaws += [0.0 if east else np.pi] * len(xs)
        if li + 1 < len(lanes):  # headland half-turn of diameter row_gap
            cx = xs[-1]
            n = max(int(np.pi * row_gap / 2 / step), 2)
            for a in np.linspace(0, np.pi, n)[1:-1]:
                sgn = 1.0 if east else -1.0
                pts.append((cx + sgn * row_gap / 2 * np.sin(a), y + row_gap / 2 * (1 - np.cos(a))))
                yaws.append(a if east else np.pi - a)
    xy = np.array(pts)
    T = np.stack([pose(rot_z(yw), np.array([p[0], p[1], ground_z(p) + 0.3])) for p, yw in zip(xy, yaws)])
    return np.arange(len(xy)) * dt, T


def make_season(seed: int = 7, rows: int = 4, per_row: int = 30, dates: tuple[str, ...] = DATES,
                bias_m: float = 2.0, yaw_sigma: float = 0.01, centre_noise: float = 0.005,
                periodic: bool = False) -> Season:
    """The season of the module docstring; periodic=True: no jitter, no deaths (an ambiguous field)."""
    rng = np.random.default_rng(seed)
    xy = field_plants(rng, rows, per_row, jitter=0.0 if periodic else 0.03)
    n_dates = len(dates)
    plants = [TruePlant(p, 0, None, float(rng.uniform(0.05, 0.08))) for p in xy]
    if not periodic:
        for k in rng.choice(len(plants), size=max(len(plants) // 12, 2), replace=False):
            died = int(rng.integers(1, n_dates))
            plants[k].died = died
            if rng.random() < 0.6 and died < n_dates:  # replanted in the gap, a seedling
                plants.append(TruePlant(plants[k].xy + rng.normal(0, 0.01, 2), died, None, 0.025))
    length = (per_row - 1) * 0.4
    season = Season(plants, dates, [], [], [], [], [])
    for d, date in enumerate(dates):
        ang = rng.uniform(0, 2 * np.pi)
        B = pose(rot_z(rng.normal(0, yaw_sigma)), np.array([bias_m * np.cos(ang), bias_m * np.sin(ang),
                                                            rng.normal(0, 0.5)]))
        t, T = serpentine(rows, length, 0.75)
        alive = [k for k, p in enumerate(plants) if p.born <= d and (p.died is None or d < p.died)]
        hidden = set() if periodic or d == 0 else set(rng.choice(alive, size=2, replace=False).tolist())
        seen = np.array([k for k in alive if k not in hidden], dtype=np.int64)
        c = np.array([[*plants[k].xy, float(ground_z(plants[k].xy))] for k in seen])
        own_c = c @ B[:3, :3].T + B[:3, 3] + rng.normal(0, centre_noise, c.shape)
        radius = np.array([plants[k].r0 * (1 + 0.5 * (d - plants[k].born)) for k in seen])
        radius = radius + rng.normal(0, 0.003, len(seen))
        height = radius * 0.8
        own_T = B @ T
        own_T[:, :3, 3] += rng.normal(0, 0.002, (len(T), 3))
        for k in range(len(own_T)):
            own_T[k, :3, :3] = own_T[k, :3, :3] @ rot_z(rng.normal(0, 2e-4))
        g_idx = np.arange(0, len(t), 2)  # 5 Hz
        g_xyz = (T[g_idx, :3, 3] @ B[:3, :3].T + B[:3, 3]) + rng.normal(0, 0.1, (len(g_idx), 3))
        gnss = DateGnss(t[g_idx], g_xyz, np.tile([2.0, 2.0, 4.0], (len(g_idx), 1)))
        season.bias.append(B)
        season.truth_T.append(T)
        season.seen.append(seen)
        season.hidden.append(hidden)
        season.maps.append(DateMap(date, t, own_T, DatePlants(own_c, radius, height), gnss))
    return season
