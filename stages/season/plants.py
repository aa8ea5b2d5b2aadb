"""Plants across dates: stable ids by gated assignment on corrected centres, growth series, new/missing/replaced.

A plant's centre does not move as it grows (ARCHITECTURE.md "Hard cases"), so
once every date is in the common frame a date's plants are matched to the
season's plants by the Hungarian method (scipy linear_sum_assignment) on the
horizontal distance to each plant's mean centre, gated by max_match_m and
solved per connected component of the gated pairs (fields of thousands of
plants stay cheap). A match whose radius shrank below min_radius_ratio of the
plant's last radius is a seedling replanted in a dead plant's spot: the old
plant is retired and the seedling gets a new id. Ids are never reused: the
counter only grows and retired plants are kept.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stages.season.config import TrackConfig
from stages.season.types import F64

I64 = NDArray[np.int64]


@dataclass(frozen=True)
class PlantTrack:
    """One plant of the season: where it was seen (date, index in that date's plants) and when it was retired."""

    plant_id: str
    seen: tuple[tuple[str, int], ...]
    retired: str | None = None  # the date a replanted seedling took its spot


@dataclass(frozen=True)
class TrackBook:
    """Every plant of the season so far and the next id number (ids are never reused)."""

    tracks: tuple[PlantTrack, ...] = ()
    next_id: int = 1


@dataclass(frozen=True)
class DatePlantFlags:
    """What a date did to the season's plants."""

    date: str
    ids: tuple[str, ...]  # the id of each of the date's plants, in the date's order
    new: tuple[str, ...]  # first seen on this date
    missing: tuple[str, ...]  # seen before, not retired, not seen on this date
    replaced: tuple[str, ...]  # retired on this date: a seedling was found in their spot


@dataclass(frozen=True)
class SeasonPlant:
    """A plant of the merged map (MAP_FORMAT.md plants.csv columns) with its growth series."""

    plant_id: str
    x: float  # mean corrected centre over the dates seen, common frame
    y: float
    z: float
    radius_m: float  # on the last date seen
    height_m: float
    first_seen: str
    last_seen: str
    status: str  # on the season's latest date: "seen", "new", "missing" or "replaced"
    growth: tuple[tuple[str, float, float], ...]  # (date, radius_m, height_m) per date seen
    seen: tuple[tuple[str, int], ...]  # (date, index in that date's plants)


def track_positions(tracks: Sequence[PlantTrack], corrected: Mapping[str, F64]) -> F64:
    """Mean corrected centre (T, 3) of each track over the dates it was seen."""
    if not tracks:
        return np.zeros((0, 3))
    return np.array([np.mean([corrected[d][i] for d, i in tr.seen], axis=0) for tr in tracks])


def _gated_assignment(a: F64, b: F64, gate: float, allowed: Callable[[I64, I64], np.ndarray] | None = None,
                      ) -> list[tuple[int, int]]:
    """Minimum-cost pairs (i of a, j of b) with distance <= gate, Hungarian per connected component."""
    if not len(a) or not len(b):
        return []
    sdm = cKDTree(a).sparse_distance_matrix(cKDTree(b), gate, output_type="ndarray")
    i, j, d = sdm["i"], sdm["j"], sdm["v"]
    if allowed is not None:
        keep = allowed(i, j)
        i, j, d = i[keep], j[keep], d[keep]
    if not len(i):
        return []
    n = len(a) + len(b)
    adj = coo_matrix((np.ones(len(i)), (i, len(a) + j)), shape=(n, n))
    _, comp = connected_components(adj, directed=False)
    out: list[tuple[int, int]] = []
    for c in np.unique(comp[i]):
        sel = comp[i] == c
        ri, ci = np.unique(i[sel]), np.unique(j[sel])
        cost = np.full((len(ri), len(ci)), 1e6)
        cost[np.searchsorted(ri, i[sel]), np.searchsorted(ci, j[sel])] = d[sel]
        rr, cc = linear_sum_assignment(cost)
        out += [(int(ri[r]), int(ci[k])) for r, k in zip(rr, cc) if cost[r, k] < 1e6]
    return out


def assign_date(book: TrackBook, date: str, corrected: Mapping[str, F64], radius: Mapping[str, F64],
                cfg: TrackConfig) -> TrackBook:
    """The book with `date`'s plants (corrected (N, 3), radius (N,), both keyed by date) given ids."""
    centres, r_new = corrected[date], radius[date]
    active = [k for k, tr in enumerate(book.tracks) if tr.retired is None]
    tracks = list(book.tracks)
    pos = track_positions([tracks[k] for k in active], corrected)[:, :2]
    last_r = np.array([radius[tracks[k].seen[-1][0]][tracks[k].seen[-1][1]] for k in active])
    pairs: list[tuple[int, int]] = []
    if active and len(centres):
        def grown(i: I64, j: I64) -> np.ndarray:
            return r_new[i] >= cfg.min_radius_ratio * last_r[j]

        pairs = _gated_assignment(centres[:, :2], pos, cfg.max_match_m, grown)
    matched_new = {i for i, _ in pairs}
    matched_trk = {j for _, j in pairs}
    for i, j in pairs:
        k = active[j]
        tracks[k] = replace(tracks[k], seen=tracks[k].seen + ((date, i),))
    # a seedling in the gate of a plant it could not be matched to (shrunk): a replant, the old plant is retired
    rest_new = [i for i in range(len(centres)) if i not in matched_new]
    rest_trk = [j for j in range(len(active)) if j not in matched_trk]
    if rest_new and rest_trk:
        for i, j in _gated_assignment(centres[rest_new, :2], pos[rest_trk], cfg.max_match_m):
            k = active[rest_trk[j]]
            if r_new[rest_new[i]] < cfg.min_radius_ratio * last_r[rest_trk[j]]:
                tracks[k] = replace(tracks[k], retired=date)
    n = book.next_id
    for i in rest_new:
        tracks.append(PlantTrack(f"{cfg.id_prefix}{n:04d}", ((date, i),)))
        n += 1
    return TrackBook(tuple(tracks), n)


def date_flags(book: TrackBook, date: str, n_plants: int) -> DatePlantFlags:
    """The flags of one date, derived from the book (dates are ISO strings, so they order as text)."""
    ids = [""] * n_plants
    new, missing, replaced = [], [], []
    for tr in book.tracks:
        dates = [d for d, _ in tr.seen]
        for d, i in tr.seen:
            if d == date:
                ids[i] = tr.plant_id
        if dates[0] == date:
            new.append(tr.plant_id)
        elif dates[0] < date and date not in dates and (tr.retired is None or tr.retired > date):
            missing.append(tr.plant_id)
        if tr.retired == date:
            replaced.append(tr.plant_id)
    return DatePlantFlags(date, tuple(ids), tuple(new), tuple(missing), tuple(replaced))


def season_plants(book: TrackBook, corrected: Mapping[str, F64], radius: Mapping[str, F64],
                  height: Mapping[str, F64], latest: str) -> tuple[SeasonPlant, ...]:
    """Every plant of the season (retired ones included, status says) at its mean corrected centre."""
    pos = track_positions(book.tracks, corrected)
    out = []
    for tr, p in zip(book.tracks, pos):
        growth = tuple((d, float(radius[d][i]), float(height[d][i])) for d, i in tr.seen)
        first, last = tr.seen[0][0], tr.seen[-1][0]
        status = ("replaced" if tr.retired is not None else "new" if first == latest
                  else "seen" if last == latest else "missing")
        out.append(SeasonPlant(tr.plant_id, float(p[0]), float(p[1]), float(p[2]), growth[-1][1], growth[-1][2],
                               first, last, status, growth, tr.seen))
    return tuple(out)


def centre_consistency_rms(book: TrackBook, corrected: Mapping[str, F64]) -> float:
    """RMS horizontal distance between one plant's corrected centres on two dates, over every plant and date pair."""
    sq: list[float] = []
    for tr in book.tracks:
        c = np.array([corrected[d][i][:2] for d, i in tr.seen])
        for a in range(len(c)):
            sq += list(np.sum((c[a + 1:] - c[a]) ** 2, axis=1))
    return float(np.sqrt(np.mean(sq))) if sq else float("nan")
