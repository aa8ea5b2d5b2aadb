"""The metric scale of a trajectory measured by the crispness of the lidar map it builds.

Why: with a camera map, the lidar trajectory is anchored on its keyframes
(fusion.camera_anchor), and the camera map's metric scale is the wheel
odometry's: 0.1-1.1 % off on the demo season (lidar trajectory against the
truth, Sim3 fit: 0.9887, 0.9895, 0.9992, 0.9976, 1.0093). kiss-icp's travel
cannot fix it there: on a flat field its registration is degenerate along the
rows (fusion.camera_scale_from_lidar: 4.3, refused). Lidar ranges are metric,
though, and a plant is seen by the spinning lidar from up to 12 m behind to
12 m ahead: placed by a trajectory scaled by s about any centre c, the point
seen from base_link position p lands at x + (s - 1) (p - c), so the plant is
smeared along the travel by |s - 1| times the span it was seen over (1 % of
24 m: 24 cm). The right scale is the one at which the map is crispest.

How: a subsample of every sweep's and scan's points (ground.sample_points) is
placed by the trajectory; points at least `structure_height_m` above the soil
(a low percentile per `soil_cell_m` cell) are kept (the soil and the beds run
along the travel and hardly blur); for a trial scale s each is moved to
x + (s - 1) (p - c), linear in s, and the occupied `voxel_m` voxels are
counted (two grid offsets averaged). The count is searched over
1 +- max_change at `coarse_step`, then at `fine_step` around its minimum, and a
parabola through the three lowest neighbours gives the scale. A curve flatter
than `min_contrast` at 1 % from the minimum (bare soil, no plants or posts)
leaves the scale alone, as does a minimum on the edge of the search.

Measured on the demo season's cached trajectories: 2018-05-04's minimum lies
at 1.0110 where the truth says 1 / 0.98868 = 1.0114 (the count rises 12 % at
1.0), 2018-07-08's at 0.9912 for 0.9908. Range noise biases it a little: in the
test scene (1 cm noise, 8 m lanes) the truth comes out 0.9989, noise-free
1.0000; the smear that noise hides near the minimum leaves the curve flat there.
The lanes (crisp_lanes, on the finished trajectory): the smear above is along
the travel, so the first search measures the along-track scale. Two more
errors of the camera map survive the lane registration (its 4 m chunks agree to
+-2 cm across on young plants) and the structure refinement (which compares
places at short range only), and each leaves its own smear:
- the lanes' spacing: 2018-05-04's lanes 1 and 3 (4 m apart) 17 mm too close
  against the truth. A row seen from the lanes on both sides is doubled by that
  fraction of the lane spacing. Searched as the scale of the positions'
  component across the lanes (`lane_axis`: perpendicular to the
  distance-weighted mean direction of travel) about the centre: 1.0031 found,
  the lanes then 7 mm too close;
- a bend: the heading turning steadily along every lane (2018-05-04: 0.017
  deg/m, shared by all three lanes) with the positions following it is an
  isometric bend of the map, consistent at short range; but a plant seen from
  12 m ahead with a heading 0.2 deg off lands 2 cm from where the pass beside
  it put it. Searched as the curvature (rad/m) added along the lanes: the
  heading turned by bend * s and the position moved bend * s**2 / 2 across, at
  the distance s along the lanes. 2018-05-04: -4.0e-4 rad/m found, heading
  error 0.150 -> 0.087 deg RMS, position 10.2 -> 7.9 mm RMS.
Both need the finished trajectory: on the first fusion (no lane closures, no
structure refinement) the rows are too blurred (the across curve: 1.9 %
contrast, its minimum at 1.000). A single lane gives no lever across: a flat
curve, and that scale is left alone. These are the lowest modes of the map's
deformation; on a field whose lanes are much longer than the lidar's reach, a
bend that changes along the lanes needs more of them (not done).
Cost: one pass over the sweeps (points_per_sweep per sweep, 32 bytes a point)
and about 60 unique counts of the structure points per search.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.types import Rig, Sweep
from stages.trajectory.config import ScaleConfig
from stages.trajectory.ground import cells_by_height, sample_points
from stages.trajectory.pushbroom import TimedPoses
from stages.trajectory.se3 import pose2

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ScaleEstimate:
    """The scale to apply to the trajectory's positions (about any centre), or None when the map cannot tell.

    across: the further scale of the positions' component along `across_axis` (horizontal, perpendicular to the
    lanes), on top of `scale`; bend: the curvature (rad/m) to add along the lanes, the heading turned by
    bend * s and the position moved bend * s**2 / 2 along across_axis at the distance s along the lanes from the
    centre (an isometric bend of the map about the vertical). Each None when not measured or the map cannot tell.
    """

    scale: float | None
    report: dict[str, Any] = field(default_factory=dict)
    across: float | None = None
    across_axis: tuple[float, float] | None = None
    bend: float | None = None

    def linear_map(self) -> F64:
        """(3, 3) map of positions about the centre: scale, then `across` along across_axis (identity if unknown)."""
        M = np.eye(3) * (1.0 if self.scale is None else self.scale)
        if self.across is not None and self.across_axis is not None:
            u = np.array([*self.across_axis, 0.0])
            M = (np.eye(3) + (self.across - 1.0) * np.outer(u, u)) @ M
        return M

    def applied(self, T_world_base: F64, centre: F64) -> F64:
        """Poses (N, 4, 4) with their positions mapped about centre (3,) by linear_map(), then bent by `bend`."""
        out = np.array(T_world_base, dtype=np.float64, copy=True)
        out[:, :3, 3] = centre + (out[:, :3, 3] - centre) @ self.linear_map().T
        if self.bend is not None and self.across_axis is not None:
            u = np.asarray(self.across_axis, np.float64)
            s = (out[:, :2, 3] - centre[:2]) @ _along(u)
            out[:, :2, 3] += np.outer(0.5 * self.bend * s * s, u)
            zero = np.zeros_like(s)
            out[:, :3, :3] = pose2(zero, zero, self.bend * s)[:, :3, :3] @ out[:, :3, :3]
        return out


def _along(across_axis: F64) -> F64:
    """The horizontal unit vector along the lanes whose left (z cross it) is across_axis."""
    return np.array([across_axis[1], -across_axis[0]])


def lane_axis(xy: F64) -> F64:
    """Horizontal unit vector (2,) across the lanes of a path xy (N, 2): perpendicular to the mean direction of
    travel, a lane and its return counted alike (the mean of the doubled heading angle, weighted by distance)."""
    d = np.diff(np.asarray(xy, np.float64), axis=0)
    length = np.linalg.norm(d, axis=1)
    z = np.sum(length * np.exp(2j * np.arctan2(d[:, 1], d[:, 0])))
    along = 0.5 * np.angle(z) if abs(z) > 0 else 0.0
    return np.array([-np.sin(along), np.cos(along)])


def structure_mask(xyz: F64, cell_m: float, percentile: float, height_m: float) -> NDArray[np.bool_]:
    """Points (N, 3) at least height_m above their cell's soil (the `percentile` of the cell's heights).

    The cells are grouped by ground.cells_by_height."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=bool)
    order, starts, counts = cells_by_height(xyz, cell_m)
    soil = np.empty(len(xyz))
    soil[order] = np.repeat(xyz[order[starts + (counts * percentile / 100.0).astype(np.int64)], 2], counts)
    return xyz[:, 2] - soil >= height_m


def occupancy(x: F64, offset: F64, scale: float, voxel_m: float) -> float:
    """Occupied voxels of the points x + (scale - 1) offset (N, 3), averaged over two grid offsets (half a voxel).

    The distinct voxel keys are counted on their sorted order (np.sort, then the steps between neighbours): with
    numpy 2.4, np.unique took 0.72 s for 423,000 points where this takes 0.10 s, the same count. A date's scale
    searches count about 330 times (2018-05-15: 32 s and 74 s of its 257 s trajectory)."""
    y = (x + (scale - 1.0) * offset) / voxel_m
    n = 0
    for shift in (0.0, 0.5):
        v = np.floor(y + shift).astype(np.int64)
        v -= v.min(axis=0)
        span = v.max(axis=0) + 1
        keys = np.sort((v[:, 0] * span[1] + v[:, 1]) * span[2] + v[:, 2])
        n += int(np.count_nonzero(np.diff(keys))) + 1 if keys.size else 0
    return n / 2.0


def _parabola_min(s: F64, f: F64) -> float:
    """Vertex of the parabola through three equally spaced samples (s (3,), f (3,)), within their span."""
    den = f[0] - 2 * f[1] + f[2]
    if den <= 0:
        return float(s[1])
    return float(np.clip(s[1] + 0.5 * (s[1] - s[0]) * (f[0] - f[2]) / den, s[0], s[2]))


def _crispest(occupancy_of: Callable[[float], float], config: ScaleConfig, max_change: float,
              report: dict[str, Any]) -> tuple[float | None, str]:
    """The scale of least occupancy in 1 +- max_change (coarse, fine, parabola), or None and the reason."""
    coarse = 1.0 + np.arange(-max_change, max_change + config.coarse_step / 2, config.coarse_step)
    f_coarse = np.array([occupancy_of(s) for s in coarse])
    report["coarse"] = [[round(float(s), 5), float(f)] for s, f in zip(coarse, f_coarse)]
    k = int(np.argmin(f_coarse))
    if k in (0, len(coarse) - 1):
        return None, f"crispest at the edge of the search ({coarse[k]:.4f})"
    fine = coarse[k] + np.arange(-config.coarse_step, config.coarse_step + config.fine_step / 2, config.fine_step)
    f_fine = np.array([occupancy_of(s) for s in fine])
    j = int(np.clip(np.argmin(f_fine), 1, len(fine) - 2))
    best = _parabola_min(fine[j - 1:j + 2], f_fine[j - 1:j + 2])
    f_best = occupancy_of(best)
    away = [occupancy_of(best + d) for d in (-0.01, 0.01)]
    contrast = float(min(away) / f_best - 1.0)
    report.update(contrast=round(contrast, 4), occupancy_min=f_best)
    if contrast < config.min_contrast:
        return None, (f"occupancy 1 % away only {contrast * 100:.1f} % above the minimum "
                      f"(min_contrast {config.min_contrast * 100:.1f} %)")
    return best, ""


def _structure_points(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: ScaleConfig, seed: int,
                      report: dict[str, Any]) -> tuple[F64, F64]:
    """Structure points x (N, 3) placed by the trajectory and the base_link positions p (N, 3) they were seen from."""
    t, v32, p32, counts = sample_points(sweeps, trajectory, rig, min_range_m=config.min_range_m,
                                        max_range_m=config.max_range_m, max_base_height_m=config.max_base_height_m,
                                        points_per_sweep=config.points_per_sweep, points_per_scan=config.points_per_scan,
                                        rng=np.random.default_rng(seed))
    report.update(counts)
    p = p32.astype(np.float64)
    x = p + v32.astype(np.float64)
    del t, v32, p32
    keep = structure_mask(x, config.soil_cell_m, config.soil_percentile, config.structure_height_m) if len(x) else \
        np.zeros(0, bool)
    report["n_structure"] = int(keep.sum())
    return x[keep], p[keep]


def crisp_scale(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: ScaleConfig,
                max_change: float, seed: int = 0) -> ScaleEstimate:
    """The scale s (about any centre) at which the trajectory's lidar map is crispest, searched in 1 +- max_change.

    sweeps: time-ordered Sweeps of any lidar of the rig. The estimate is None, with the reason in the report, when
    there is too little structure, the occupancy curve is too flat, or its minimum is on the edge of the search.
    """
    started = time.perf_counter()
    report: dict[str, Any] = {"max_change": max_change}
    x, p = _structure_points(sweeps, trajectory, rig, config, seed, report)

    def done(scale: float | None, reason: str = "") -> ScaleEstimate:
        report.update(applied=scale is not None, scale=scale, elapsed_s=round(time.perf_counter() - started, 3))
        if reason:
            report["reason"] = reason
        return ScaleEstimate(scale, report)

    if len(x) < config.min_structure_points:
        return done(None, f"{len(x)} structure points (min_structure_points {config.min_structure_points})")
    offset = p - p.mean(axis=0)
    del p
    return done(*_crispest(lambda s: occupancy(x, offset, s, config.voxel_m), config, max_change, report))


def crisp_lanes(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: ScaleConfig, max_change: float,
                centre: F64, seed: int = 0) -> ScaleEstimate:
    """What the lanes' spacing and straightness must change for the trajectory's lidar map to be crispest, about
    centre (3,): the scale k of the positions' component across the lanes (lane_axis; config.across), searched in
    1 +- max_change, then, on the map so stretched, the bend (config.bend; curvature in rad/m, searched in
    +- max_change / config.bend_length_m), config.lanes_rounds times over. ScaleEstimate(1.0, report, k, axis,
    bend); each None (its reasons in report["across"] / report["bend"]) when no round could tell, e.g. a single
    lane across."""
    started = time.perf_counter()
    axis = lane_axis(np.asarray(trajectory.T_world_base)[:, :2, 3])
    report: dict[str, Any] = {"max_change": max_change, "axis": [round(float(v), 6) for v in axis],
                              "centre": [round(float(v), 4) for v in centre]}
    x, p = _structure_points(sweeps, trajectory, rig, config, seed, report)
    found: dict[str, float | None] = {"across": None, "bend": None}

    def done() -> ScaleEstimate:
        report["elapsed_s"] = round(time.perf_counter() - started, 3)
        ok = found["across"] is not None or found["bend"] is not None
        return ScaleEstimate(1.0, report, found["across"], (float(axis[0]), float(axis[1])) if ok else None,
                             found["bend"])

    if len(x) < config.min_structure_points:
        report["reason"] = f"{len(x)} structure points (min_structure_points {config.min_structure_points})"
        return done()
    x, p = x - centre, p - centre
    modes = [m for m, on in (("across", config.across), ("bend", config.bend)) if on]
    for mode in modes * config.lanes_rounds:  # each searched on the map the others corrected: they share some smear
        offset = np.zeros_like(p)
        if mode == "across":  # x + (k - 1) offset: the component across scaled by k
            offset[:, :2] = np.outer(p[:, :2] @ axis, axis)
        else:  # x + (s - 1) offset = the bend (s - 1) / L: heading turned, position moved across
            L = config.bend_length_m
            along = p[:, :2] @ _along(axis)
            v = x[:, :2] - p[:, :2]
            offset[:, :2] = (np.outer(0.5 * along * along, axis) + along[:, None] * np.column_stack([-v[:, 1], v[:, 0]])) / L
        sub: dict[str, Any] = {}
        best, why = _crispest(lambda s: occupancy(x, offset, s, config.voxel_m), config, max_change, sub)
        step = None if best is None else (best if mode == "across" else (best - 1.0) / config.bend_length_m)
        if step is not None:  # the rounds compose: scales multiply, curvatures add
            before = found[mode]
            found[mode] = step if before is None else (before * step if mode == "across" else before + step)
        sub.update(step=step, **({"reason": why} if why else {}))
        report.setdefault(mode, {"rounds": []})["rounds"].append(sub)
        report[mode].update(applied=found[mode] is not None, value=found[mode])
        if best is not None:
            x = x + (best - 1.0) * offset  # the next mode is searched on the map so corrected
            if mode == "across":
                p[:, :2] += (best - 1.0) * offset[:, :2]
    return done()
