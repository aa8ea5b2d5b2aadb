"""Typed inputs and results of the seasonal merge, and its error.

A date enters the merge as a DateMap: its own products in its own field-ENU
frame (each date is georegistered with its own GNSS bias), i.e. the keyed
trajectory, the GNSS fixes, the plant centres and optional static structure
points. Everything is validated here, so the maths can trust shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError

F64 = NDArray[np.float64]


class SeasonError(InputError):
    """Bad input to the seasonal merge (shapes, dates, unknown dates in a constraint)."""


def as_points(a: object, what: str) -> F64:
    """Points (N, 3) from (N, 2) or (N, 3) input, z = 0 for 2-D; raises SeasonError on shape or non-finite values."""
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise SeasonError(f"season: {what} must be (N, 2) or (N, 3), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise SeasonError(f"season: {what} holds non-finite values")
    return p if p.shape[1] == 3 else np.column_stack([p, np.zeros(len(p))])


@dataclass(frozen=True, eq=False)
class DatePlants:
    """One date's plants in that date's own frame: centre, radius, height (stages.plants.Plant fields)."""

    centres: F64  # (N, 2) or (N, 3) x, y[, z_ground]
    radius_m: F64  # (N,)
    height_m: F64  # (N,)

    def __post_init__(self) -> None:
        c = np.asarray(self.centres, dtype=np.float64)
        as_points(c, "plant centres")
        for name in ("radius_m", "height_m"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (len(c),) or not np.all(np.isfinite(v)):
                raise SeasonError(f"season: plants {name} must be finite ({len(c)},), got shape {v.shape}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "centres", c)

    @property
    def has_z(self) -> bool:
        return bool(self.centres.shape[1] == 3)

    def __len__(self) -> int:
        return int(self.centres.shape[0])


@dataclass(frozen=True, eq=False)
class DateGnss:
    """GNSS fixes of a date in field ENU with their 1-sigma per axis (e.g. stages.trajectory GnssEnu)."""

    t: F64  # (N,)
    xyz: F64  # (N, 3)
    sigma: F64  # (N, 3)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64)
        xyz, sigma = np.asarray(self.xyz, dtype=np.float64), np.asarray(self.sigma, dtype=np.float64)
        if t.ndim != 1 or xyz.shape != (len(t), 3) or sigma.shape != (len(t), 3):
            raise SeasonError(f"season: GNSS needs t (N,), xyz (N, 3), sigma (N, 3); got {t.shape}, {xyz.shape}, "
                              f"{sigma.shape}")
        if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(t)) and np.all(sigma > 0)):
            raise SeasonError("season: GNSS fixes must be finite with positive sigmas")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "xyz", xyz)
        object.__setattr__(self, "sigma", sigma)


@dataclass(frozen=True, eq=False)
class DateMap:
    """What the merge needs of one date, all in the date's own field-ENU frame."""

    date: str  # ISO date, e.g. "2018-05-04"; dates enter the season in increasing order
    t: F64  # (K,) trajectory times, increasing
    T_world_base: F64  # (K, 4, 4) the date's own base_link poses (fused trajectory or SfM keyframes)
    plants: DatePlants
    gnss: DateGnss | None = None
    structure: F64 | None = None  # (S, 2|3) static structure points (posts, shed corners), or None
    scale: float = 1.0  # the factor the camera map's frame (T_world_base) was scaled by (scaled_date_map)
    lidar_xyz: F64 | None = None  # (K, 3) the lidar trajectory's base_link at times t, in the lidar map's frame
    # (NaN where it has no pose), or None without a lidar map: what places the lidar map (merge._lidar_corrections)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64)
        T = np.asarray(self.T_world_base, dtype=np.float64)
        if t.ndim != 1 or len(t) < 2 or T.shape != (len(t), 4, 4):
            raise SeasonError(f"season: date {self.date}: trajectory needs t (K,), K >= 2, and T (K, 4, 4); got "
                              f"{t.shape}, {T.shape}")
        if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(T)):
            raise SeasonError(f"season: date {self.date}: trajectory times must increase and poses be finite")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "T_world_base", T)
        if self.structure is not None:
            object.__setattr__(self, "structure", np.asarray(self.structure, dtype=np.float64))
            as_points(self.structure, f"date {self.date}: structure points")
        if self.lidar_xyz is not None:
            xyz = np.asarray(self.lidar_xyz, dtype=np.float64)
            if xyz.shape != (len(t), 3):
                raise SeasonError(f"season: date {self.date}: lidar_xyz needs shape ({len(t)}, 3), got {xyz.shape}")
            object.__setattr__(self, "lidar_xyz", xyz)


@dataclass(frozen=True, eq=False)
class CrossDateConstraint:
    """A measured rigid transform between two dates' own frames (a registration, or visual keyframe matches).

    T_a_b maps date b's own coordinates into date a's; the covariance (6, 6), gtsam Pose3 tangent order
    [rotation, translation], is that of a right perturbation applied at centre_b, axes of b's frame:
    T_a_b @ Trans(centre_b) @ Exp(xi) @ Trans(-centre_b).
    """

    date_a: str
    date_b: str
    T_a_b: F64  # (4, 4)
    covariance: F64  # (6, 6)
    centre_b: F64  # (3,)
    source: str = "plants"


@dataclass(frozen=True, eq=False)
class Registration:
    """Result of registering a new date's centres to a reference: a transform, or a refusal with its reason."""

    ok: bool
    reason: str  # "" when ok, else why it was refused
    T_ref_new: F64 | None  # (4, 4) new -> reference, None when refused (never a guess)
    n_inliers: int  # of the best alignment found, refused or not
    inlier_fraction: float  # n_inliers / min(N_ref, N_new)
    rms_m: float  # RMS horizontal distance of the inlier pairs
    runner_up_inliers: int  # inliers of the best alignment distinct from the chosen one
    confidence: float  # 1 - runner-up score / best score: 0 ambiguous, 1 unique
    pairs: NDArray[np.int64]  # (n_inliers, 2) plant index in the reference, in the new date
    covariance: F64 | None  # (6, 6) gtsam [rot, trans] at centre_new
    centre_new: F64 | None  # (3,) centroid of the inliers in the new date's frame

    def constraint(self, date_ref: str, date_new: str, source: str = "plants") -> CrossDateConstraint:
        """The cross-date factor this registration measures; SeasonError when it was refused."""
        if not self.ok or self.T_ref_new is None or self.covariance is None or self.centre_new is None:
            raise SeasonError(f"season: registration {date_new} -> {date_ref} was refused ({self.reason})")
        return CrossDateConstraint(date_ref, date_new, self.T_ref_new, self.covariance, self.centre_new, source)


def scaled_date_map(dm: DateMap, scale: float) -> DateMap:
    """The date with its camera map's frame (trajectory positions) scaled by `scale` about the origin, to the
    season's scale (the visual fit's). The lidar map (plant centres, structure) keeps its frame, which is metric
    (the lidar trajectory measures its scale: stages.trajectory.scale), and the merge places it by its own
    registrations or its own trajectory (lidar_xyz; stages.season.merge._lidar_corrections). GNSS fixes measure
    the world, not the map: kept."""
    if scale == 1.0:
        return dm
    T = np.array(dm.T_world_base, dtype=np.float64, copy=True)
    T[:, :3, 3] *= scale
    return DateMap(dm.date, dm.t, T, dm.plants, dm.gnss, dm.structure, scale * dm.scale, dm.lidar_xyz)
