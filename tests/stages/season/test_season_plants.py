"""Plants across dates: ids stable, never reused; new, missing and replaced plants flagged as the truth says."""

from __future__ import annotations

import numpy as np
from season_sim import Season

from stages.season import SeasonResult, TrackBook, TrackConfig
from stages.season.plants import assign_date, date_flags


def _id_of(s: Season, merged: SeasonResult) -> dict[int, set[str]]:
    out: dict[int, set[str]] = {}
    for d, date in enumerate(s.dates):
        for k, pid in zip(s.seen[d], merged.flags[date].ids):
            out.setdefault(int(k), set()).add(pid)
    return out


def test_every_plant_keeps_one_id(season: Season, merged: SeasonResult) -> None:
    ids = _id_of(season, merged)
    assert all(len(v) == 1 for v in ids.values())  # a true plant has one id on every date it was seen
    flat = [next(iter(v)) for v in ids.values()]
    assert len(set(flat)) == len(flat)  # and no two true plants share one
    assert sorted(flat) == sorted(p.plant_id for p in merged.plants)


def test_new_missing_and_replaced_follow_the_truth(season: Season, merged: SeasonResult) -> None:
    ids = {k: next(iter(v)) for k, v in _id_of(season, merged).items()}
    replant_of = {}  # dead plant -> the seedling put in its spot
    for j, p in enumerate(season.plants):
        if p.born > 0:
            replant_of[min((k for k, q in enumerate(season.plants) if q.died == p.born),
                           key=lambda k: np.linalg.norm(season.plants[k].xy - p.xy))] = j
    seen_before: set[int] = set()
    n_replaced = 0
    for d, date in enumerate(season.dates):
        f = merged.flags[date]
        seen = set(season.seen[d].tolist())
        new = {k for k in seen if k not in seen_before}
        replaced = {k for k, j in replant_of.items() if season.plants[j].born == d}
        retired = {k for k, j in replant_of.items() if season.plants[j].born <= d}
        missing = {k for k in seen_before - seen if k not in retired}
        assert set(f.new) == {ids[k] for k in new}
        assert set(f.replaced) == {ids[k] for k in replaced}
        assert set(f.missing) == {ids[k] for k in missing}
        n_replaced += len(replaced)
        seen_before |= seen
    assert n_replaced >= 2 and sum(len(h) for h in season.hidden) >= 4  # the season has both cases to test


def test_first_last_seen_and_growth(season: Season, merged: SeasonResult) -> None:
    ids = {k: next(iter(v)) for k, v in _id_of(season, merged).items()}
    by_id = {p.plant_id: p for p in merged.plants}
    for k, pid in ids.items():
        dates = [date for d, date in enumerate(season.dates) if k in set(season.seen[d].tolist())]
        p = by_id[pid]
        assert (p.first_seen, p.last_seen) == (dates[0], dates[-1])
        assert [g[0] for g in p.growth] == dates
        r = [g[1] for g in p.growth]
        assert all(b > a for a, b in zip(r, r[1:]))  # every plant grows between two dates
        assert p.radius_m == r[-1]
    latest = season.dates[-1]
    assert {p.status for p in merged.plants} == {"seen", "new", "missing", "replaced"}
    assert all((p.status == "seen") == (p.last_seen == latest and p.first_seen < latest) for p in merged.plants)


def test_merged_centres_sit_on_the_truth(season: Season, merged: SeasonResult) -> None:
    """Each plant's merged centre matches the truth to 1 cm RMS after one rigid fit (the common frame)."""
    ids = {next(iter(v)): k for k, v in _id_of(season, merged).items()}
    xy = np.array([[p.x, p.y] for p in merged.plants])
    truth = np.array([season.plants[ids[p.plant_id]].xy for p in merged.plants])
    a, b = truth - truth.mean(0), xy - xy.mean(0)
    yaw = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    assert np.sqrt(np.mean(np.sum((a @ R.T - b) ** 2, axis=1))) < 0.01


def test_ids_are_never_reused() -> None:
    """A seedling in a retired plant's spot, and later another: each gets a fresh number."""
    cfg = TrackConfig()
    xy = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [0.8, 0.0, 0.0]])
    corrected = {"d1": xy, "d2": xy + 0.005, "d3": xy[:2] + 0.003, "d4": xy + 0.004}
    radius = {"d1": np.full(3, 0.10), "d2": np.array([0.15, 0.15, 0.03]), "d3": np.array([0.20, 0.20]),
              "d4": np.array([0.25, 0.25, 0.012])}
    book = TrackBook()
    for d in corrected:
        book = assign_date(book, d, corrected, radius, cfg)
    assert date_flags(book, "d1", 3).ids == ("p0001", "p0002", "p0003")
    f2 = date_flags(book, "d2", 3)
    assert f2.ids == ("p0001", "p0002", "p0004") and f2.replaced == ("p0003",) and f2.new == ("p0004",)
    assert date_flags(book, "d3", 2).missing == ("p0004",)
    f4 = date_flags(book, "d4", 3)
    assert f4.ids == ("p0001", "p0002", "p0005") and f4.replaced == ("p0004",)
    assert book.next_id == 6 and len({t.plant_id for t in book.tracks}) == 5


def test_a_plant_beyond_the_gate_is_new_and_a_near_one_is_kept() -> None:
    cfg = TrackConfig(max_match_m=0.05)
    corrected = {"d1": np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
                 "d2": np.array([[0.04, 0.0, 0.0], [1.06, 0.0, 0.0]])}
    radius = {"d1": np.array([0.1, 0.1]), "d2": np.array([0.09, 0.12])}
    book = assign_date(assign_date(TrackBook(), "d1", corrected, radius, cfg), "d2", corrected, radius, cfg)
    f = date_flags(book, "d2", 2)
    assert f.ids == ("p0001", "p0003") and f.new == ("p0003",) and f.missing == ("p0002",) and not f.replaced
