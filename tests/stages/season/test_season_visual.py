"""Cross-date constraints from relocalised keyframes (stages.season.visual), alone and in the season graph."""

from __future__ import annotations

import json

import numpy as np

from stages.season import DateGnss, DateMap, DatePlants, SeasonConfig, SeasonState, merge_season, visual_constraint
from stages.season.config import VisualConfig
from stages.season.geometry import inv


def _T(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def _serpentine(n: int = 60) -> np.ndarray:
    s = np.linspace(0, 3, n)
    return np.column_stack([np.where(np.floor(s) % 2 == 0, (s % 1) * 10, 10 - (s % 1) * 10), 2.0 * np.floor(s), np.full(n, 1.0)])


def _poses(xyz: np.ndarray, yaw: float = 0.3) -> np.ndarray:
    """Camera poses (N, 4, 4) at xyz looking along heading yaw, tilted 27 deg down (the demo rig)."""
    tilt = np.radians(27.0)
    R_base_cam = np.array([[0, -np.sin(tilt), np.cos(tilt)], [-1, 0, 0], [0, -np.cos(tilt), -np.sin(tilt)]])
    T = np.tile(_T(yaw, (0.0, 0.0, 0.0)), (len(xyz), 1, 1))
    T[:, :3, :3] = T[:, :3, :3] @ R_base_cam
    T[:, :3, 3] = xyz
    return T


def _moved(T_a_b: np.ndarray, T: np.ndarray, rng: np.random.Generator, sigma_m: float = 0.01,
           sigma_deg: float = 0.1) -> np.ndarray:
    """Poses T (N, 4, 4) moved by T_a_b, with relocalisation noise in position and orientation."""
    out = T_a_b @ T
    out[:, :3, 3] += rng.normal(0, sigma_m, (len(T), 3))
    for k in range(len(T)):
        a = np.radians(rng.normal(0, sigma_deg, 3))
        Rx = np.array([[1, 0, 0], [0, np.cos(a[0]), -np.sin(a[0])], [0, np.sin(a[0]), np.cos(a[0])]])
        Ry = np.array([[np.cos(a[1]), 0, np.sin(a[1])], [0, 1, 0], [-np.sin(a[1]), 0, np.cos(a[1])]])
        out[k, :3, :3] = _T(a[2], (0, 0, 0))[:3, :3] @ Ry @ Rx @ out[k, :3, :3]
    return out


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1.0) / 2.0, -1.0, 1.0))))


def test_recovers_the_transform_through_outliers_and_refuses_bad_scale():
    rng = np.random.default_rng(1)
    own = _poses(_serpentine())
    T_prev_new = _T(0.02, (2.1, -1.4, 0.05))  # new date's frame -> the previous map's (its GNSS biases differ)
    T_prev_ref = _T(-0.01, (0.3, 0.2, 0.0))  # the reference date's own frame -> the previous map (its correction)
    prev = _moved(T_prev_new, own, rng)
    prev[[5, 40], :3, 3] += [1.0, -0.8, 0.0]  # two wrong relocalisations
    c, report = visual_constraint(own, prev, T_prev_ref, "2018-05-04", "2018-05-15", VisualConfig())
    assert c is not None and report["ok"] and report["inliers"] == len(own) - 2
    want = inv(T_prev_ref) @ T_prev_new
    assert np.abs(c.T_a_b[:3, 3] - want[:3, 3]).max() < 0.01
    assert abs(np.arctan2(c.T_a_b[1, 0], c.T_a_b[0, 0]) - np.arctan2(want[1, 0], want[0, 0])) < 1e-3
    assert c.source == "visual" and (c.date_a, c.date_b) == ("2018-05-04", "2018-05-15")
    assert np.all(np.linalg.eigvalsh(c.covariance) > 0)
    assert report["rotation_rms_deg"] < 0.5
    scaled = prev.copy()
    scaled[:, :3, 3] *= 1.1
    c, report = visual_constraint(own, scaled, T_prev_ref, "a", "b", VisualConfig())
    assert c is None and "scale" in report["reason"]
    c, report = visual_constraint(own[:4], prev[:4], T_prev_ref, "a", "b", VisualConfig())
    assert c is None and "min_pairs" in report["reason"]


def test_a_survey_along_one_row_gets_its_roll_from_the_orientations():
    """Collinear camera centres leave the rotation about the row free; each keyframe's orientation fixes it, so
    base_link (1 m below the camera) lands where it belongs and not 13 cm to the side (a 7.5 deg roll)."""
    rng = np.random.default_rng(3)
    along = np.linspace(0.0, 6.0, 36)
    yaw = 0.4
    own = _poses(np.column_stack([along * np.cos(yaw), along * np.sin(yaw), np.full(36, 1.0)]), yaw)
    roll = np.radians(3.0)  # the true transform turns about the row as well
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T_prev_new = _T(0.05, (1.2, -0.7, 0.1))
    T_prev_new[:3, :3] = T_prev_new[:3, :3] @ (np.eye(3) + np.sin(roll) * K + (1 - np.cos(roll)) * K @ K)
    prev = _moved(T_prev_new, own, rng, sigma_m=0.003)
    c, report = visual_constraint(own, prev, np.eye(4), "a", "b", VisualConfig())
    assert c is not None and report["ok"]
    assert _angle_deg(c.T_a_b[:3, :3], T_prev_new[:3, :3]) < 0.1
    base_below = np.array([0.0, 0.0, -1.0, 1.0])  # a point 1 m below the first camera, in the new date's frame
    p = own[0] @ np.array([0.0, 0.0, 0.0, 1.0]) + base_below - np.array([0, 0, 0, 1.0])
    assert np.linalg.norm((c.T_a_b @ p)[:3] - (T_prev_new @ p)[:3]) < 0.01


def test_a_visual_constraint_ties_two_dates_without_plants():
    """Two dates with 2 m GNSS biases of their own and no plants: the visual constraint puts them in one frame."""
    rng = np.random.default_rng(2)
    own = _serpentine(80)
    cams = _poses(own)
    t = np.arange(len(own), dtype=float)
    biases = {"2018-05-04": np.array([1.5, -1.0, 0.0]), "2018-05-15": np.array([-1.2, 1.6, 0.0])}
    dates = []
    for date, b in biases.items():  # each date's own frame = truth + its bias (its georegistration)
        T = np.tile(np.eye(4), (len(own), 1, 1))
        T[:, :3, 3] = own + b
        fixes = own + rng.normal(0, 0.5, own.shape)  # GNSS scattered about the truth
        dates.append(DateMap(date, t, T, DatePlants(np.zeros((0, 2)), np.zeros(0), np.zeros(0)),
                             DateGnss(t, fixes, np.full(own.shape, 0.5))))
    config = SeasonConfig()
    first = merge_season(dates[:1], config)
    C1 = first.corrections["2018-05-04"]
    # the new date's keyframes relocalised in the first version's map: truth + bias_1, then date 1's correction
    shifted = {d: cams.copy() for d in biases}
    for d, b in biases.items():
        shifted[d][:, :3, 3] += b
    prev = _moved(C1, shifted["2018-05-04"], rng)
    c, _ = visual_constraint(shifted["2018-05-15"], prev, C1, "2018-05-04", "2018-05-15", config.visual)
    assert c is not None
    stored = SeasonState.from_dict(json.loads(json.dumps(first.state.to_dict())))  # as season.json keeps it
    second = merge_season(dates[1:], config, previous=stored, constraints=[c])
    p1 = second.poses["2018-05-04"][:, :3, 3]
    p2 = second.poses["2018-05-15"][:, :3, 3]
    assert np.sqrt(np.mean(np.sum((p1 - p2) ** 2, axis=1))) < 0.03  # the same places, one frame (was 3.7 m apart)
    assert second.report["cross_date"][0]["source"] == "visual"


def test_a_visual_constraint_guides_the_plant_registration_beyond_its_yaw_search():
    """Two dates whose own frames differ by 0.15 rad of yaw (more than registration.max_yaw_rad searches): alone
    the plant registration is refused; the visual constraint, 3 cm off, is its initial guess and it then ties the
    plants to the centres' own noise."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from season_sim import make_season

    season = make_season(seed=11, dates=("2018-05-04", "2018-05-15"), yaw_sigma=0.0)
    B0, B1 = season.bias
    turn = _T(0.15, (0.0, 0.0, 0.0))
    B1 = turn @ B1
    m1 = season.maps[1]
    c1 = m1.plants.centres @ turn[:3, :3].T
    T1 = turn @ m1.T_world_base
    g1 = m1.gnss.xyz @ turn[:3, :3].T
    moved = DateMap(m1.date, m1.t, T1, DatePlants(c1, m1.plants.radius_m, m1.plants.height_m),
                    DateGnss(m1.gnss.t, g1, m1.gnss.sigma))
    config = SeasonConfig()
    assert config.registration.max_yaw_rad < 0.15
    first = merge_season(season.maps[:1], config)
    alone = merge_season([moved], config, previous=first.state)
    assert not alone.registrations[0][2].ok
    T_0_1 = B0 @ inv(B1)  # date 1's own frame -> date 0's, the truth
    off = T_0_1.copy()
    off[:3, 3] += [0.03, -0.02, 0.0]
    visual = visual_constraint(_poses(np.zeros((8, 3)) + np.arange(8)[:, None] * [1.0, 0.3, 0.0]),
                               T_0_1 @ _poses(np.zeros((8, 3)) + np.arange(8)[:, None] * [1.0, 0.3, 0.0]),
                               np.eye(4), "2018-05-04", "2018-05-15", config.visual)[0]
    assert visual is not None
    visual = type(visual)(visual.date_a, visual.date_b, off, visual.covariance, visual.centre_b, visual.source)
    guided = merge_season([moved], config, previous=first.state, constraints=[visual])
    reg = guided.registrations[0][2]
    assert reg.ok, reg.reason
    # centre noise 0.5 cm per axis and date: 1.0 cm RMS between two dates; the 3 cm off guess does not remain
    assert guided.report["plant_centre_consistency_rms_m"] < 0.015
    assert alone.report["plant_centre_consistency_rms_m"] > 0.3 or not np.isfinite(alone.report["plant_centre_consistency_rms_m"])


def test_a_date_off_the_seasons_scale_is_taken_at_it():
    """The new date's camera map is 1.2 % too large (its own GNSS georegistration), its lidar map is not: the visual
    fit measures the scale, the camera map enters the merge scaled by it (scaled_date_map) and lands on the first
    date's; the plants, placed by their own registration, keep their ids and agree with the first date's."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from season_sim import make_season

    from stages.season.types import scaled_date_map

    season = make_season(seed=12, dates=("2018-05-04", "2018-05-15"), yaw_sigma=0.0, rows=4, per_row=40)
    m1 = season.maps[1]
    big = 1.012
    T1 = m1.T_world_base.copy()
    T1[:, :3, 3] *= big  # the camera map's frame; the plants stay in the lidar map's
    stretched = DateMap(m1.date, m1.t, T1, m1.plants, m1.gnss)
    config = SeasonConfig()
    first = merge_season(season.maps[:1], config)
    rng = np.random.default_rng(5)
    B0, B1 = season.bias
    cams = _poses(season.truth_T[1][::10, :3, 3] + [0.0, 0.0, 1.0])  # the keyframes' true camera poses
    own = B1 @ cams
    own[:, :3, 3] *= big  # as the stretched camera map has them
    prev = _moved(first.corrections["2018-05-04"] @ B0, cams, rng, sigma_m=0.005)  # relocalised in the first map
    c, report = visual_constraint(own, prev, first.corrections["2018-05-04"], "2018-05-04", "2018-05-15", config.visual)
    assert c is not None and abs(report["scale"] * big - 1.0) < 0.002
    scaled = merge_season([scaled_date_map(stretched, report["scale"])], config, previous=first.state, constraints=[c])
    assert scaled.registrations[0][2].ok
    assert scaled.report["plant_centre_consistency_rms_m"] < 0.015  # the centres' own noise: 1.0 cm
    twice = sum(len(t.seen) == 2 for t in scaled.state.book.tracks)
    assert twice >= 0.9 * len(m1.plants.centres)  # the plants keep their ids
    # the camera map in the common frame: the keyframes on the first date's (truth up to the first date's bias)
    C0, C1 = scaled.corrections["2018-05-04"], scaled.corrections["2018-05-15"] @ np.diag([report["scale"]] * 3 + [1.0])
    mine = (T1[:, :3, 3] @ C1[:3, :3].T + C1[:3, 3])
    want = (B0 @ season.truth_T[1])[:, :3, 3] @ C0[:3, :3].T + C0[:3, 3]
    assert np.sqrt(np.mean(np.sum((mine - want) ** 2, axis=1))) < 0.02
    # without the rescaling the camera map's ends lie centimetres off
    rigid = merge_season([stretched], config, previous=first.state, constraints=[c])
    C0r, C1r = rigid.corrections["2018-05-04"], rigid.corrections["2018-05-15"]
    off = (T1[:, :3, 3] @ C1r[:3, :3].T + C1r[:3, 3])
    want_r = (B0 @ season.truth_T[1])[:, :3, 3] @ C0r[:3, :3].T + C0r[:3, 3]
    assert np.sqrt(np.mean(np.sum((off - want_r) ** 2, axis=1))) > 0.04


def test_a_date_with_its_lidar_trajectory_puts_its_lidar_map_where_its_camera_map_lies():
    """As above, the new date's camera map is 1.2 % too large and its lidar map metric, but its plant centres are
    1.5 cm off across the rows (a lean its lidar map did not take out): placed by the plant registration, its lidar
    map lands centimetres off where the season puts the date's camera map; placed by its lidar trajectory
    (DateMap.lidar_xyz, the fused trajectory at the keyframe times), on it."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from season_sim import make_season

    from stages.season.types import DatePlants, scaled_date_map

    season = make_season(seed=12, dates=("2018-05-04", "2018-05-15"), yaw_sigma=0.0, rows=4, per_row=40)
    m1 = season.maps[1]
    big = 1.012
    T1 = m1.T_world_base.copy()
    T1[:, :3, 3] *= big  # the camera map's frame
    leaning = DatePlants(m1.plants.centres + [0.0, 0.015, 0.0], m1.plants.radius_m, m1.plants.height_m)
    config = SeasonConfig()
    first = merge_season(season.maps[:1], config)
    rng = np.random.default_rng(5)
    B0, B1 = season.bias
    cams = _poses(season.truth_T[1][::10, :3, 3] + [0.0, 0.0, 1.0])
    own = B1 @ cams
    own[:, :3, 3] *= big
    prev = _moved(first.corrections["2018-05-04"] @ B0, cams, rng, sigma_m=0.005)
    c, report = visual_constraint(own, prev, first.corrections["2018-05-04"], "2018-05-04", "2018-05-15", config.visual)
    assert c is not None
    lidar_xyz = m1.T_world_base[:, :3, 3]  # the lidar map's trajectory (its frame, metric), at the keyframe times

    def off_cm(lidar_given: bool) -> float:
        dm = DateMap(m1.date, m1.t, T1, leaning, m1.gnss, lidar_xyz=lidar_xyz if lidar_given else None)
        merged = merge_season([scaled_date_map(dm, report["scale"])], config, previous=first.state, constraints=[c])
        C1, L = merged.corrections["2018-05-15"], merged.lidar_corrections["2018-05-15"]
        C1 = C1 @ np.diag([report["scale"]] * 3 + [1.0])  # from the camera map's own frame, as T1 has it
        want = T1[:, :3, 3] @ C1[:3, :3].T + C1[:3, 3]  # where the season puts the date's camera map
        return float(np.sqrt(np.mean(np.sum((lidar_xyz @ L[:3, :3].T + L[:3, 3] - want) ** 2, axis=1)))) * 100

    by_plants, by_trajectory = off_cm(False), off_cm(True)
    print(f"\nthe lidar map off the season: by its plants {by_plants:.2f} cm, by its trajectory {by_trajectory:.2f} cm")
    assert by_plants > 0.5  # measured 0.74 cm: the plants' 1.5 cm, less what the camera map is off itself
    assert by_trajectory < 0.3  # measured 0.13 cm: the camera map's bend in the season against a rigid fit


def test_ties_along_the_survey_hold_the_dates_together_where_one_tie_at_the_centre_does_not():
    """The second date's own frame turned by 0.5 deg about a far point against the first's (its own GNSS heading)
    and its fixes 0.5 m noisy: one rigid tie enters the graph at the keyframes' centre and the rest of the date
    hangs on its odometry and GNSS; one tie per relocalised keyframe (visual_constraints, per_keyframe) holds it
    along the whole survey."""
    from stages.season import visual_constraints

    rng = np.random.default_rng(4)
    own = _serpentine(80)
    cams = _poses(own)
    t = np.arange(len(own), dtype=float)
    frames = {"2018-05-04": _T(0.0, (1.5, -1.0, 0.0)), "2018-05-15": _T(np.radians(0.5), (-1.2, 1.6, 0.0))}
    dates, shifted = [], {}
    for date, F in frames.items():
        T = F @ np.tile(np.eye(4), (len(own), 1, 1))
        T[:, :3, 3] = own @ F[:3, :3].T + F[:3, 3]
        fixes = own + rng.normal(0, 0.5, own.shape)
        dates.append(DateMap(date, t, T, DatePlants(np.zeros((0, 2)), np.zeros(0), np.zeros(0)),
                             DateGnss(t, fixes, np.full(own.shape, 0.5))))
        shifted[date] = F @ cams
    gaps = {}
    for per_keyframe in (False, True):
        config = SeasonConfig()
        config = config.model_copy(update={"visual": config.visual.model_copy(update={"per_keyframe": per_keyframe})})
        first = merge_season(dates[:1], config)
        C1 = first.corrections["2018-05-04"]
        prev = _moved(C1, shifted["2018-05-04"], np.random.default_rng(6), sigma_m=0.003, sigma_deg=0.05)
        cons, report = visual_constraints(shifted["2018-05-15"], prev, C1, "2018-05-04", "2018-05-15", config.visual)
        assert len(cons) == (len(own) if per_keyframe else 1) and report["ok"]
        second = merge_season(dates[1:], config, previous=first.state, constraints=cons)
        p1, p2 = second.poses["2018-05-04"][:, :3, 3], second.poses["2018-05-15"][:, :3, 3]
        gaps[per_keyframe] = float(np.max(np.linalg.norm(p1 - p2, axis=1)))
    print(f"\nlargest gap between the dates' keyframes: one tie {gaps[False] * 100:.2f} cm, "
          f"per keyframe {gaps[True] * 100:.2f} cm")
    assert gaps[True] < 0.01 and gaps[True] < gaps[False] / 2
