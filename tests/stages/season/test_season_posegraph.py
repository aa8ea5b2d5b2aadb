"""The season graph: plant centres agree across dates, trajectories match truth, outliers, cheap updates, g2o."""

from __future__ import annotations

import json
from pathlib import Path

import gtsam
import numpy as np
import pytest
from season_sim import Season, make_season

from stages.season import (CrossDateConstraint, DateMap, PoseGraphConfig, RegistrationConfig, SeasonConfig, SeasonError, SeasonResult,
                           SeasonState, merge_season, write_posegraph)
from stages.season.geometry import apply, inv, kabsch_3d, pose, rot_z


def _plant_rms_cm(s: Season, corrections: dict[str, np.ndarray]) -> float:
    """RMS horizontal distance between one true plant's corrected centres on two dates (truth association)."""
    by_plant: dict[int, list[np.ndarray]] = {}
    for d, date in enumerate(s.dates):
        c = apply(corrections[date], s.maps[d].plants.centres)
        for k, p in zip(s.seen[d], c):
            by_plant.setdefault(int(k), []).append(p[:2])
    sq = [np.sum((a - b) ** 2) for ps in by_plant.values() for i, a in enumerate(ps) for b in ps[i + 1:]]
    return 100 * float(np.sqrt(np.mean(sq)))


def _trajectory_rms_cm(s: Season, t: dict[str, np.ndarray], poses: dict[str, np.ndarray]) -> dict[str, float]:
    """Per-date RMS of keyframe positions against truth after one rigid fit common to all dates."""
    P, Q = [], []
    for d, date in enumerate(s.dates):
        P.append(poses[date][:, :3, 3])
        Q.append(s.truth_T[d][np.searchsorted(s.maps[d].t, t[date]), :3, 3])
    G = kabsch_3d(np.vstack(Q), np.vstack(P), np.ones(sum(map(len, P))))
    return {date: 100 * float(np.sqrt(np.mean(np.sum((apply(G, q) - p) ** 2, axis=1))))
            for date, p, q in zip(s.dates, P, Q)}


def test_plant_centres_agree_across_dates(season: Season, merged: SeasonResult) -> None:
    assert _plant_rms_cm(season, {m.date: np.eye(4) for m in season.maps}) > 100  # unmerged: metres apart
    rms = _plant_rms_cm(season, merged.corrections)
    assert rms <= 2.0
    assert merged.report["plant_centre_consistency_rms_m"] * 100 == pytest.approx(rms, abs=0.3)


def test_trajectories_match_truth_up_to_the_common_frame(season: Season, merged: SeasonResult) -> None:
    own = {m.date: m.T_world_base[np.searchsorted(m.t, merged.keyframe_t[m.date])] for m in season.maps}
    assert max(_trajectory_rms_cm(season, merged.keyframe_t, own).values()) > 50  # each date's own bias
    rms = _trajectory_rms_cm(season, merged.keyframe_t, merged.poses)
    assert max(rms.values()) <= 5.0, rms
    assert max(merged.report["dates"][d]["nonrigid_rms_m"] for d in season.dates) < 0.01


def test_corrections_undo_each_dates_bias(season: Season, merged: SeasonResult) -> None:
    """C_d B_d is the same transform G for every date: the common frame up to one rigid motion."""
    centre = np.array([[18.0, 31.0, 0.0], [12.0, 30.0, 0.0], [24.0, 32.0, 0.0]])
    G = [apply(merged.corrections[d] @ B, centre) for d, B in zip(season.dates, season.bias)]
    assert max(np.abs(g - G[0]).max() for g in G) < 0.01


def test_keyframes_are_subsampled(season: Season, merged: SeasonResult) -> None:
    for m in season.maps:
        p = merged.poses[m.date][:, :3, 3]
        step = np.linalg.norm(np.diff(p, axis=0), axis=1)
        travelled = np.sum(np.linalg.norm(np.diff(m.T_world_base[:, :3, 3], axis=0), axis=1))
        yaw = np.unwrap(np.arctan2(m.T_world_base[:, 1, 0], m.T_world_base[:, 0, 0]))
        turned = np.sum(np.abs(np.diff(yaw)))
        assert len(p) < len(m.t) / 5
        assert np.median(step) == pytest.approx(1.0, abs=0.15) and step.max() < 1.2
        assert len(p) <= travelled / 1.0 + turned / 0.2 + 2


def test_wrong_cross_date_match_is_rejected_by_the_kernel(season: Season, merged: SeasonResult) -> None:
    """A visual match 0.4 m and 0.23 deg off between dates 1 and 4: the Cauchy kernel drops it, no kernel breaks."""
    good = next(c for c in merged.state.constraints if (c.date_a, c.date_b) == (season.dates[0], season.dates[3]))
    bad = CrossDateConstraint(good.date_a, good.date_b, good.T_a_b @ pose(rot_z(0.004), np.array([0.4, 0.0, 0.0])),
                              good.covariance, good.centre_b, "visual")
    robust = merge_season(season.maps, SeasonConfig(), constraints=[bad])
    assert _plant_rms_cm(season, robust.corrections) <= 2.0
    flagged = [c for c in robust.report["cross_date"] if c["outlier"]]
    assert len(flagged) == 1 and flagged[0]["source"] == "visual"
    plain = merge_season(season.maps, SeasonConfig(graph=PoseGraphConfig(cross_kernel="none")), constraints=[bad])
    assert _plant_rms_cm(season, plain.corrections) > 2.0


def test_refused_pairs_do_not_seed_a_wrong_guess() -> None:
    """3 m biases with a 5 m search: pairs beyond it are refused, some dates are tied only to later ones; the
    initial guess places each date from placed dates only, so the merge still agrees to 2 cm (a date-order
    initialisation put a date at its own frame and seeded LM 3 m off: 3.4 m RMS on this season)."""
    s = make_season(seed=3, bias_m=3.0)
    r = merge_season(s.maps, SeasonConfig(registration=RegistrationConfig(max_offset_m=5.0)))
    assert 0 < sum(not x.ok for _, _, x in r.registrations) < len(r.registrations)
    assert _plant_rms_cm(s, r.corrections) <= 2.0
    assert r.report["n_cross_outliers"] == 0


def test_given_constraints_alone_tie_the_dates(season: Season) -> None:
    """Registrations all refused; the given (e.g. visual) constraints 1<-3 and 2<-3 alone merge the dates."""
    maps = season.maps[:3]
    cov = np.diag([1e-8] * 3 + [1e-6] * 3)
    centre = np.array([18.0, 31.0, 0.0])
    cons = [CrossDateConstraint(season.dates[a], season.dates[2], season.bias[a] @ inv(season.bias[2]), cov,
                                apply(season.bias[2], centre[None])[0], "visual") for a in (1, 0)]
    r = merge_season(maps, SeasonConfig(registration=RegistrationConfig(min_inliers=10_000)), constraints=cons)
    assert not any(x.ok for _, _, x in r.registrations)
    sub = Season(season.plants, season.dates[:3], season.bias[:3], season.truth_T[:3], list(maps), season.seen[:3])
    assert _plant_rms_cm(sub, r.corrections) <= 2.0
    assert r.report["n_cross_outliers"] == 0


def test_adding_a_date_to_the_previous_graph_equals_merging_all(season: Season, merged: SeasonResult) -> None:
    first = merge_season(season.maps[:4], SeasonConfig())
    stored = SeasonState.from_dict(json.loads(json.dumps(first.state.to_dict())))  # as a version would keep it
    added = merge_season(season.maps[4:], SeasonConfig(), previous=stored)
    assert len(added.registrations) == 4 and len(merged.registrations) == 10  # only the new date is registered
    for d in season.dates:
        assert np.abs(added.poses[d] - merged.poses[d]).max() < 1e-4
        assert np.abs(added.corrections[d] - merged.corrections[d]).max() < 1e-5
        assert added.flags[d] == merged.flags[d]
    for a, b in zip(added.plants, merged.plants, strict=True):
        assert (a.plant_id, a.first_seen, a.last_seen, a.status, a.seen) == (b.plant_id, b.first_seen, b.last_seen,
                                                                              b.status, b.seen)
        assert np.hypot(a.x - b.x, a.y - b.y) < 1e-4
    assert added.report["lm"]["error_initial"] < merged.report["lm"]["error_initial"]  # warm start


def test_posegraph_g2o_holds_vertices_and_edges(tmp_path: Path, merged: SeasonResult) -> None:
    path = tmp_path / "posegraph.g2o"
    write_posegraph(merged, path)
    graph, values = gtsam.readG2o(str(path), True)
    n_kf = sum(len(t) for t in merged.keyframe_t.values())
    assert values.size() == n_kf
    assert graph.size() == n_kf - len(merged.keyframe_t) + len(merged.state.constraints)
    k = next(iter(merged.values.keys()))
    assert np.abs(values.atPose3(k).matrix() - merged.values.atPose3(k).matrix()).max() < 1e-3


def test_periodic_field_is_not_registered_and_falls_back_to_gnss() -> None:
    s = make_season(periodic=True, rows=2, dates=("2018-05-04", "2018-05-15", "2018-06-02"))
    r = merge_season(s.maps, SeasonConfig())
    assert r.registrations and all(not x.ok and x.reason.startswith("ambiguous") for _, _, x in r.registrations)
    assert not r.state.constraints
    assert all(v["placed_by"] == "gnss" for v in r.report["dates"].values())


def test_without_gnss_the_first_date_is_the_frame(season: Season) -> None:
    maps = [DateMap(m.date, m.t, m.T_world_base, m.plants) for m in season.maps[:3]]
    r = merge_season(maps, SeasonConfig())
    own = maps[0].T_world_base[:, :3, 3]
    assert np.abs(apply(r.corrections[season.dates[0]], own) - own).max() < 0.01  # the first date stays put
    sub = Season(season.plants, season.dates[:3], season.bias[:3], season.truth_T[:3], maps, season.seen[:3])
    assert _plant_rms_cm(sub, r.corrections) <= 2.0


def test_dates_must_be_new_and_increasing(season: Season, merged: SeasonResult) -> None:
    with pytest.raises(SeasonError, match="increasing"):
        merge_season([season.maps[1], season.maps[0]], SeasonConfig())
    with pytest.raises(SeasonError, match="increasing"):
        merge_season([season.maps[2]], SeasonConfig(), previous=merged.state)


def test_constraint_on_an_unknown_date_raises(season: Season, merged: SeasonResult) -> None:
    c = merged.state.constraints[0]
    bad = CrossDateConstraint("2019-01-01", c.date_b, c.T_a_b, c.covariance, c.centre_b, "visual")
    with pytest.raises(SeasonError, match="not in the season"):
        merge_season(season.maps[:2], SeasonConfig(), constraints=[bad])


def test_state_from_a_foreign_dict_raises() -> None:
    with pytest.raises(SeasonError, match="format"):
        SeasonState.from_dict({"format": "other"})
    with pytest.raises(SeasonError, match="malformed"):
        SeasonState.from_dict({"format": "farmmap-season/1", "dates": [{"date": "x"}]})
