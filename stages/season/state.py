"""The season's state between merges: what a later merge starts from (the previous version's graph and values).

It holds what cannot be recomputed without the earlier surveys: every date's
keyframes (own poses, attached GNSS), plant centres and structure points in
its own frame, the cross-date constraints already measured, the optimised
poses (the warm start) and the plant book (ids, counter). `to_dict` gives
plain JSON types; `from_dict` reads them back exactly (float64 round-trips
through JSON's repr). Persisting it is the artefact layer's job.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from stages.season.plants import PlantTrack, TrackBook
from stages.season.posegraph import Keyframes
from stages.season.types import F64, CrossDateConstraint, DatePlants, SeasonError

FORMAT = "farmmap-season/1"


@dataclass(frozen=True, eq=False)
class SeasonState:
    """Every date merged so far, in date order (a date's slot in the graph is its position here)."""

    keyframes: tuple[Keyframes, ...] = ()
    plants: tuple[DatePlants, ...] = ()
    structure: tuple[F64 | None, ...] = ()
    constraints: tuple[CrossDateConstraint, ...] = ()
    poses: tuple[F64, ...] = ()  # optimised keyframe poses (K, 4, 4) per date, common frame
    book: TrackBook = TrackBook()
    lidar_corrections: tuple[F64 | None, ...] = ()  # per date: its lidar map's frame -> common (None: the camera's)

    def lidar_corrections_or_none(self) -> tuple[F64 | None, ...]:
        """One entry per date (None where a state from before lidar corrections were kept has none)."""
        return tuple(self.lidar_corrections) + (None,) * (len(self.keyframes) - len(self.lidar_corrections))

    @property
    def dates(self) -> tuple[str, ...]:
        return tuple(k.date for k in self.keyframes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (lists, floats with NaN for missing fixes; JSON writers emit NaN as `NaN`)."""
        L = lambda a: np.asarray(a).tolist()  # noqa: E731
        return {
            "format": FORMAT,
            "dates": [
                {"date": k.date, "t": L(k.t), "T_own": L(k.T_own), "gnss_xyz": L(k.gnss_xyz),
                 "gnss_sigma": L(k.gnss_sigma), "poses": L(p), "centres": L(pl.centres),
                 "radius_m": L(pl.radius_m), "height_m": L(pl.height_m),
                 "structure": None if s is None else L(s), "lidar_correction": None if lc is None else L(lc)}
                for k, pl, s, p, lc in zip(self.keyframes, self.plants, self.structure, self.poses,
                                           self.lidar_corrections_or_none())
            ],
            "constraints": [
                {"date_a": c.date_a, "date_b": c.date_b, "T_a_b": L(c.T_a_b), "covariance": L(c.covariance),
                 "centre_b": L(c.centre_b), "source": c.source}
                for c in self.constraints
            ],
            "plants": {"next_id": self.book.next_id,
                       "tracks": [{"plant_id": t.plant_id, "seen": [list(s) for s in t.seen], "retired": t.retired}
                                  for t in self.book.tracks]},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SeasonState:
        """The state `to_dict` wrote; SeasonError naming the key when something is missing or malformed."""
        if d.get("format") != FORMAT:
            raise SeasonError(f"season state: format {d.get('format')!r} is not {FORMAT!r}")
        A = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
        try:
            dates = d["dates"]
            kfs = tuple(Keyframes(x["date"], A(x["t"]), A(x["T_own"]).reshape(-1, 4, 4),
                                  A(x["gnss_xyz"]).reshape(-1, 3), A(x["gnss_sigma"]).reshape(-1, 3)) for x in dates)
            # a date without plants round-trips as [] (shape (0,)): give it back its (0, 2) shape
            P = lambda v: A(v) if len(v) else np.zeros((0, 2))  # noqa: E731
            plants = tuple(DatePlants(P(x["centres"]), A(x["radius_m"]), A(x["height_m"])) for x in dates)
            structure = tuple(None if x["structure"] is None else A(x["structure"]) for x in dates)
            poses = tuple(A(x["poses"]).reshape(-1, 4, 4) for x in dates)
            lidar = tuple(None if x.get("lidar_correction") is None else A(x["lidar_correction"]).reshape(4, 4)
                          for x in dates)
            cons = tuple(CrossDateConstraint(c["date_a"], c["date_b"], A(c["T_a_b"]), A(c["covariance"]),
                                             A(c["centre_b"]), c["source"]) for c in d["constraints"])
            tracks = tuple(PlantTrack(t["plant_id"], tuple((s[0], int(s[1])) for s in t["seen"]), t["retired"])
                           for t in d["plants"]["tracks"])
            book = TrackBook(tracks, int(d["plants"]["next_id"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise SeasonError(f"season state: malformed ({type(exc).__name__}: {exc})") from None
        for k, p in zip(kfs, poses):
            if p.shape != k.T_own.shape:
                raise SeasonError(f"season state: date {k.date}: {len(p)} poses for {len(k.T_own)} keyframes")
        return cls(kfs, plants, structure, cons, poses, book, lidar)
