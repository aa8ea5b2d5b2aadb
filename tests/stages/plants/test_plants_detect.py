"""Plants of the synthetic field: 60 plants in 4 rows, 16 touching pairs, sampled from one side per row."""

from __future__ import annotations

from typing import Any

import farm_field as ff
import numpy as np
import pytest
from scipy.spatial import cKDTree

from stages.gpc import Gpc
from stages.plants import Plant, PlantsConfig, detect_plants, evaluate_plants, match_plants

MATCH_RADIUS_M = 0.10


_CACHE: dict[str, tuple[tuple[Plant, ...], dict[str, Any]]] = {}


def _detect(gpc: Gpc, **kw: object) -> tuple[Plant, ...]:
    return _detect_report(gpc, **kw)[0]


def _detect_report(gpc: Gpc, **kw: object) -> tuple[tuple[Plant, ...], dict[str, Any]]:
    """detect_plants once per distinct config (the G-PC fixture is one per session)."""
    config = PlantsConfig(**kw)  # type: ignore[arg-type]
    key = config.model_dump_json()
    if key not in _CACHE:
        report: dict[str, Any] = {}
        _CACHE[key] = (tuple(detect_plants(gpc, config, report)), report)
    return _CACHE[key]


def test_detects_every_plant_with_touching_pairs_separate(gpc: Gpc, field: ff.Field) -> None:
    plants, report = _detect_report(gpc)
    m = evaluate_plants(plants, field.truth, MATCH_RADIUS_M)
    print(f"\n{report}\n" + ", ".join(f"{k} {v:.4g}" for k, v in m.items()))
    assert m["plant_f1"] >= 0.995
    assert m["centre_error_median_cm"] <= 1.0
    assert m["radius_error_median_cm"] <= 2.0
    assert m["height_error_median_cm"] <= 2.0
    pairs = {j: i for i, j, _ in match_plants(plants, field.truth, MATCH_RADIUS_M)}
    for a, b in field.touching:  # each touching plant has its own detection
        assert a in pairs and b in pairs and pairs[a] != pairs[b]
    assert report["n_groups_split"] >= len(field.touching) // 2


def test_circle_centre_is_unbiased_where_the_centroid_leans_to_the_sensor(gpc: Gpc, field: ff.Field) -> None:
    across = np.array([-np.sin(np.radians(ff.YAW_DEG)), np.cos(np.radians(ff.YAW_DEG))])  # sensors on the -across side
    lines = []
    lean: dict[str, float] = {}
    errors: dict[str, float] = {}
    for method in ("circle", "centroid", "top", "upper"):
        plants = _detect(gpc, centre_method=method)
        pairs = match_plants(plants, field.truth, MATCH_RADIUS_M)
        off = np.array([[plants[i].x - field.truth[j].x, plants[i].y - field.truth[j].y] for i, j, _ in pairs])
        lean[method] = float(np.mean(off @ across)) * 100
        errors[method] = float(np.median(np.linalg.norm(off, axis=1))) * 100
        lines.append(f"{method:8s}: median centre error {errors[method]:.2f} cm, mean lean across {lean[method]:+.2f} cm")
    print("\n" + "\n".join(lines))
    assert lean["centroid"] < -1.0  # the denser near side pulls the centroid towards the sensor
    assert abs(lean["circle"]) < 0.3
    assert errors["circle"] < errors["centroid"] / 3
    assert abs(lean["upper"]) < abs(lean["centroid"]) / 2  # the upper part is seen from above, less from the side


def test_without_view_sectors_the_rows_lean_is_measured_from_the_shape(gpc: Gpc, field: ff.Field) -> None:
    """The test field's G-PC keeps no view sectors, so view_lean measures nothing; each row, sampled from one
    side, leans towards its sensor, and the plants' axes of revolution (axis_lean) take most of it out (measured:
    median 0.95 -> 0.37 cm, mean lean -0.85 -> +0.47 cm: on the cones and ellipsoids the quadratic profile
    overshoots)."""
    across = np.array([-np.sin(np.radians(ff.YAW_DEG)), np.cos(np.radians(ff.YAW_DEG))])
    out = {}
    for fallback in (False, True):
        plants, report = _detect_report(gpc, axis_fallback=fallback)
        pairs = match_plants(plants, field.truth, MATCH_RADIUS_M)
        off = np.array([[plants[i].x - field.truth[j].x, plants[i].y - field.truth[j].y] for i, j, _ in pairs])
        out[fallback] = (float(np.median(np.linalg.norm(off, axis=1))) * 100, float(np.mean(off @ across)) * 100,
                         report["lean"])
    print(f"\nwithout: median {out[False][0]:.2f} cm, lean {out[False][1]:+.2f} cm; with: median {out[True][0]:.2f} "
          f"cm, lean {out[True][1]:+.2f} cm; {out[True][2]}")
    assert not out[False][2]["applied"] and "axis" not in out[False][2]
    assert len(out[True][2]["axis"]["row_lean_cm"]) == ff.N_ROWS
    assert out[False][1] < -0.5 and abs(out[True][1]) < 0.6 * abs(out[False][1])  # towards the sensors, then less
    assert out[True][0] < 0.6 * out[False][0]


def test_power_split_beats_the_seeds_kmeans_on_touching_plants(gpc: Gpc, field: ff.Field) -> None:
    out = {}
    for method in ("power", "kmeans"):
        m = evaluate_plants(list(_detect(gpc, split_method=method)), field.truth, MATCH_RADIUS_M)
        out[method] = m
        print(f"\n{method}: f1 {m['plant_f1']:.3f}, centre max {m['centre_error_max_cm']:.2f} cm,"
              f" radius max {m['radius_error_max_cm']:.2f} cm, height max {m['height_error_max_cm']:.2f} cm")
    assert out["power"]["radius_error_max_cm"] < out["kmeans"]["radius_error_max_cm"]


def test_cone_envelope(gpc: Gpc, field: ff.Field, survey: ff.Pass) -> None:
    plants = _detect(gpc)
    _, nearest = cKDTree(survey.points).query(gpc.points)
    kind = survey.kind[nearest]
    checked = 0
    for i, j, _ in match_plants(plants, field.truth, MATCH_RADIUS_M):
        spec, cone = field.plants[j], plants[i].cone
        assert 0.0 <= cone.base_radius_m <= cone.top_radius_m == plants[i].radius_m
        if spec.shape != "cone":  # domes and ellipsoids are widest low down: the cylinder itself
            assert abs(cone.base_radius_m - spec.radius) < 0.01 and cone.inclination_deg < 2.5
            continue
        own = gpc.points[kind == j]
        side = (own[:, 2] - plants[i].z_ground) / plants[i].height_m < 0.6
        if side.sum() < 40:  # the side under the overhang was not seen: the envelope stays the cylinder
            assert cone.base_radius_m == cone.top_radius_m
            continue
        # the cone's side line extended from the canopy bottom down to the ground
        expected = spec.base_radius - (spec.radius - spec.base_radius) * spec.lift / spec.shape_height
        assert abs(cone.base_radius_m - expected) < 0.02, (j, cone, expected)
        assert cone.apex_depth_m > 0
        checked += 1
    assert checked >= 4


def test_row_order_and_ids(gpc: Gpc, field: ff.Field) -> None:
    plants = _detect(gpc)
    assert [p.plant_id for p in plants] == [f"p{k:04d}" for k in range(1, len(plants) + 1)]
    assert sorted({p.row for p in plants}) == [0, 1, 2, 3]
    along = np.array([np.cos(np.radians(ff.YAW_DEG)), np.sin(np.radians(ff.YAW_DEG))])
    for row in range(4):
        s = [np.dot([p.x, p.y], along) for p in plants if p.row == row]
        assert np.all(np.diff(s) > 0) and len(s) == ff.PLANTS_PER_ROW
    # the truth is generated row by row along u: the same order
    pairs = sorted(match_plants(list(plants), field.truth, MATCH_RADIUS_M))
    assert [j for _, j, _ in pairs] == list(range(len(field.truth)))


def test_no_points_no_plants(gpc: Gpc) -> None:
    bare = Gpc(gpc.points, gpc.normals, np.ones(len(gpc), dtype=bool), gpc.ground)
    report: dict[str, object] = {}
    assert detect_plants(bare, PlantsConfig(), report) == []
    assert report["n_plants"] == 0


def test_plants_far_from_the_surveyed_path_are_dropped(gpc: Gpc, field: ff.Field) -> None:
    """A path beside the first row only: the plants of the rows beyond max_path_distance_m are not the map's."""
    everything = _detect(gpc)
    ys = np.array([[p.x, p.y] for p in everything]) @ np.array([-np.sin(np.radians(ff.YAW_DEG)), np.cos(np.radians(ff.YAW_DEG))])
    along = np.array([np.cos(np.radians(ff.YAW_DEG)), np.sin(np.radians(ff.YAW_DEG))])
    first = np.array([[p.x, p.y] for p, y in zip(everything, ys) if abs(y - ys.min()) < 0.3])
    across = np.array([-along[1], along[0]])
    # a line 25 cm outside the first row: the rows lie 0.25, 1.25, 2.25 and 3.25 m from it, none on a border
    line_y = float(first.mean(0) @ across) - 0.25
    path = first.mean(0) - 0.25 * across + np.linspace(-20, 20, 400)[:, None] * along[None, :]
    report: dict[str, Any] = {}
    near = detect_plants(gpc, PlantsConfig(max_path_distance_m=0.5), report, path_xy=path)
    assert len(near) == len(first) and report["n_far_dropped"] == len(everything) - len(first) > 0, report
    within = sum(abs(y - line_y) <= 3.0 for y in ys)  # the default 3 m, across the rows from the line
    assert within == 3 * ff.PLANTS_PER_ROW
    assert len(detect_plants(gpc, PlantsConfig(), {}, path_xy=path)) == within


def _disc(rng: np.random.Generator, cx: float, cy: float, r: float, n: int = 300) -> np.ndarray:
    a, d = rng.uniform(0, 2 * np.pi, n), r * np.sqrt(rng.uniform(0, 1, n))
    return np.column_stack([cx + d * np.cos(a), cy + d * np.sin(a), rng.uniform(0.02, 0.08, n)])


def _plant(p: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """One detected plant (centre, R, points) of points p (M, 3), measured with the default config."""
    from stages.plants.detect import _measure

    config = PlantsConfig()
    c, r = _measure(p[:, :2], p[:, 2], config.centre_method, config.trim_points, config.trim_m)
    return c, r, p


def test_a_split_off_lobe_is_merged_back_and_touching_plants_are_not() -> None:
    from stages.plants.detect import _merge_nested

    rng = np.random.default_rng(3)
    config = PlantsConfig()

    lobe = [_plant(_disc(rng, 0.0, 0.0, 0.05)), _plant(_disc(rng, 0.03, 0.0, 0.02, 80))]  # its centre inside the plant
    merged, n = _merge_nested(lobe, config)
    assert n == 1 and len(merged) == 1 and len(merged[0][2]) == 380 and merged[0][1] == pytest.approx(0.05, abs=0.005)
    touching = [_plant(_disc(rng, 0.0, 0.0, 0.045)), _plant(_disc(rng, 0.09, 0.0, 0.045))]  # outlines meet
    kept, n = _merge_nested(touching, config)
    assert n == 0 and len(kept) == 2


def test_a_lobe_cut_off_a_large_plant_is_merged_at_a_fraction_of_the_row_spacing() -> None:
    """2018-06-15: a 22 cm plant came out as 17 cm + 6 cm parts 17.8 cm apart (the lobe's centre just outside the
    rest's circle), at a 45 cm spacing; plants of the row that touch (radius 23 cm, 45 cm apart) stay apart."""
    from stages.plants.detect import _merge_nested

    rng = np.random.default_rng(5)
    config = PlantsConfig()

    row = [_plant(_disc(rng, 0.45 * k, 0.0, 0.23)) for k in range(6)]  # touching: outlines overlap by 1 cm
    lobed = [*row, _plant(_disc(rng, 0.45 * 6, 0.0, 0.17)), _plant(_disc(rng, 0.45 * 6 + 0.178, 0.0, 0.06, 80))]
    merged, n = _merge_nested(lobed, config)
    assert n == 1 and len(merged) == 7 and len(merged[-1][2]) == 380
    kept, n = _merge_nested(lobed, config.model_copy(update={"merge_spacing_fraction": 0.0,
                                                             "merge_lobe_radius_fraction": 0.0}))
    assert n == 0 and len(kept) == 8  # the rule of nested circles alone keeps the lobe apart
    kept, n = _merge_nested(row, config)
    assert n == 0 and len(kept) == 6


def test_a_small_lobe_overlapping_a_large_plant_joins_it_and_a_smaller_touching_plant_does_not() -> None:
    """2018-07-08 with the 3-D lidar alone: a lobe of 29 points, R 8.7 cm, 31 cm from a plant whose R came out at
    28 cm (34 cm true): its centre outside that circle and beyond the spacing rule (0.5 x 0.6 m). It overlaps the
    plant and is under 0.4 of its R, so it joins it; a plant of R 15 cm touching the next one (outlines overlapping
    by 1 cm) is over 0.4 of its R and stays."""
    from stages.plants.detect import _merge_nested

    rng = np.random.default_rng(7)
    config = PlantsConfig()

    row = [_plant(_disc(rng, 0.6 * k, 0.0, 0.28)) for k in range(6)]
    lobe = _plant(_disc(rng, 0.6 * 2 + 0.03, 0.31, 0.087, 29))
    merged, n = _merge_nested([*row, lobe], config)
    assert n == 1 and len(merged) == 6 and len(merged[2][2]) == 329
    kept, n = _merge_nested([*row, lobe], config.model_copy(update={"merge_lobe_radius_fraction": 0.0}))
    assert n == 0 and len(kept) == 7  # the nested and spacing rules alone leave it apart
    smaller = _plant(_disc(rng, 0.6 * 5 + 0.42, 0.0, 0.15))
    kept, n = _merge_nested([*row, smaller], config)
    assert n == 0 and len(kept) == 7


def _dome(rng: np.random.Generator, cx: float, r: float, h: float, shoot: tuple[float, float] | None = None,
          density: float = 4000.0) -> np.ndarray:
    """A plant's points (M, 3) at `density` per m^2 over its disc: a dome of height h over the soil at 3 cm, or,
    with a shoot (distance from the centre, height), a flat top of height h with a taller shoot there."""
    n = int(density * np.pi * r * r)
    a, d = rng.uniform(0, 2 * np.pi, n), r * np.sqrt(rng.uniform(0, 1, n))
    x, y = cx + d * np.cos(a), d * np.sin(a)
    if shoot is None:
        return np.column_stack([x, y, 0.03 + h * np.sqrt(np.clip(1 - (d / r) ** 2, 0, 1))])
    at, tall = shoot
    return np.column_stack([x, y, 0.03 + h + tall * np.exp(-((x - cx) ** 2 + (y - at) ** 2) / (2 * 0.05**2))])


def _split_and_merged(xyz: np.ndarray, config: PlantsConfig) -> tuple[int, list[tuple[np.ndarray, float]]]:
    """How many parts _split_group cuts one group into, and the plants (centre, R) after _merge_nested."""
    from stages.plants.detect import _merge_nested, _split_group

    parts = _split_group(xyz, config, xyz[:, 2] - 0.03)  # height over the soil
    found = [_plant(xyz[i]) for i in parts]  # the configs differ only in the seeds, not in how a part is measured
    merged, _ = _merge_nested(found, config)
    return len(parts), sorted(((c, r) for c, r, _ in merged), key=lambda cr: float(cr[0][0]))


def test_a_plant_between_two_it_overlaps_is_seeded_on_its_top() -> None:
    """2018-07-08: three plants of a row, R 22, 28 and 35 cm, the last two overlapping by 20 cm, came out as two.
    The footprint's inscribed radius only rises from the middle plant toward the larger one, so it has no peak of
    its own; its top does. Without the height seeds the test finds two plants."""
    rng = np.random.default_rng(11)
    trio = [(0.0, 0.22, 0.28), (0.47, 0.28, 0.30), (0.90, 0.35, 0.31)]  # centre x, R, height: 0.47 + 0.28 - 0.20
    xyz = np.concatenate([_dome(rng, c, r, h) for c, r, h in trio])
    n, plants = _split_and_merged(xyz, PlantsConfig())
    assert n == 3 and len(plants) == 3
    for (c, r), (cx, rt, _) in zip(plants, trio):
        assert np.hypot(c[0] - cx, c[1]) < 0.02 and abs(r - rt) < 0.02
    n, plants = _split_and_merged(xyz, PlantsConfig(height_seed_spacing_m=0.0))
    assert n == 2 and len(plants) == 2  # the footprint's peaks alone


def test_a_tall_shoot_at_a_plants_edge_seeds_a_part_that_merges_back() -> None:
    """A shoot 27 cm from the centre of a flat-topped plant of R 35 cm is a height maximum beyond
    height_seed_spacing_m: it seeds a part, whose centre lies inside the plant's circle, so the nested merge joins
    them into one plant."""
    rng = np.random.default_rng(12)
    xyz = _dome(rng, 0.0, 0.35, 0.30, shoot=(0.27, 0.15))
    n, plants = _split_and_merged(xyz, PlantsConfig())
    assert n == 2 and len(plants) == 1
    assert np.hypot(*plants[0][0]) < 0.02 and abs(plants[0][1] - 0.35) < 0.01


def test_balanced_centres_need_the_path_on_both_sides_and_an_evenly_seen_row() -> None:
    """centre_method 'balanced' takes the centroid only where the surveyed path passes on both sides of a plant and
    its row is not seen clearly more from one side; a lane on one side, no path, or a row whose plants show only
    one half keep the enclosing circle's centre."""
    from stages.plants.detect import evenly_seen, seen_from_both_sides

    centres = np.array([[x, 0.0] for x in np.arange(0.0, 3.0, 0.5)])
    lane = lambda y: np.column_stack([np.arange(-3.0, 6.0, 0.1), np.full(90, y)])  # noqa: E731
    assert seen_from_both_sides(centres, np.vstack([lane(-0.5), lane(0.5)]), 2.0, 0.3).all()
    assert not seen_from_both_sides(centres, lane(-0.5), 2.0, 0.3).any()
    assert not seen_from_both_sides(centres, None, 2.0, 0.3).any()
    rng = np.random.default_rng(0)
    disc = rng.uniform(-0.1, 0.1, (400, 2))
    disc = disc[np.linalg.norm(disc, axis=1) < 0.1]
    both = [(c, 0.1, np.column_stack([c + disc, np.full(len(disc), 0.2)])) for c in centres]
    half = [(c, 0.1, np.column_stack([c + disc[disc[:, 1] < 0], np.full(int((disc[:, 1] < 0).sum()), 0.2)]))
            for c in centres]
    assert evenly_seen(both, 0.3, 0.1, 5).all()
    assert not evenly_seen(half, 0.3, 0.1, 5).any()
    assert not evenly_seen(both[:4], 0.3, 0.1, 5).any()  # too few plants in the row to tell


def test_upper_centre_follows_the_stem_of_the_simulators_cabbages() -> None:
    """The simulator's cabbages on the last demo date (a head wrapped by inner leaves, outer leaves of random reach
    drooping to the soil), their surface sampled twice as densely on the sensor's side and on a 1 cm voxel grid, as
    a G-PC holds them: the mean xy of the upper half lies nearer the stem than the enclosing circle's centre (moved
    by the longest leaves) and the centroid (leaned by the sampling)."""
    import datetime as dt

    from stages.plants.detect import upper_centre
    from stages.plants.geometry import trimmed_enclosing_circle
    from stages.simulate.config import SimulateConfig
    from stages.simulate.plants import plant_mesh, population

    config, date, rng = SimulateConfig(), dt.date(2018, 7, 8), np.random.default_rng(0)
    errors: dict[str, list[float]] = {"upper": [], "circle": [], "centroid": []}
    for plant in population(config):
        if plant.species != "cabbage" or not plant.present_on(date):
            continue
        mesh = plant_mesh(plant, date, 0.0, config.seed)
        tri = mesh.vertices[mesh.triangles]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        k = rng.choice(len(tri), 30000, p=area / area.sum())
        u, v = rng.random((2, len(k)))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        pts = tri[k, 0] + u[:, None] * (tri[k, 1] - tri[k, 0]) + v[:, None] * (tri[k, 2] - tri[k, 0])
        pts = pts[(pts[:, 2] > 0.03) & (rng.random(len(pts)) < np.where(pts[:, 1] < plant.y, 1.0, 0.5))]
        pts = (np.unique(np.floor(pts / 0.01), axis=0) + 0.5) * 0.01
        truth = np.array([plant.x, plant.y])
        for name, c in (("upper", upper_centre(pts, 0.5)), ("circle", trimmed_enclosing_circle(pts[:, :2], 8, 0.0)[0]),
                        ("centroid", pts[:, :2].mean(axis=0))):
            errors[name].append(float(np.linalg.norm(c - truth)) * 100)
    med = {name: float(np.median(e)) for name, e in errors.items()}
    print("\nmedian centre error (cm):", {k: round(v, 2) for k, v in med.items()}, "over", len(errors["upper"]))
    assert len(errors["upper"]) >= 30
    assert med["upper"] < 0.9 * min(med["circle"], med["centroid"]) and med["upper"] < 1.0


def test_a_detection_off_the_crop_rows_is_dropped() -> None:
    """2018-06-15: the soil band's top on a lane, 1 m from either row, was the map's one false plant. Two rows of
    ten plants keep every plant; a lone detection between them is no crop row and goes; with min_row_plants 0, or
    without two full rows, nothing goes."""
    from stages.plants.detect import _in_rows

    rows = [(np.array([0.45 * k, y]), k) for y in (0.0, 2.0) for k in range(10)]
    lone = (np.array([5.2, 1.0]), -1)
    kept, n = _in_rows([*rows, lone], PlantsConfig())
    assert n == 1 and len(kept) == 20 and all(k[1] >= 0 for k in kept)
    kept, n = _in_rows([*rows, lone], PlantsConfig(min_row_plants=0))
    assert n == 0 and len(kept) == 21
    kept, n = _in_rows([*rows[:10], lone, (np.array([0.0, 2.0]), -2)], PlantsConfig())
    assert n == 0 and len(kept) == 12  # one full row: nothing to tell a row from


def test_a_leaf_fragment_whose_points_touch_a_plant_joins_it_though_the_circles_do_not_overlap() -> None:
    """2018-06-15 with the 3-D lidar alone: a fragment of 11 points, R 1.2 cm, 2.5 cm outside the circle of the plant
    it hangs from (R 22.5 cm, measured short), its points 5 cm from the plant's. merge_lobe_contact_m joins it; a
    plant as small whose points stay 15 cm away does not join."""
    from stages.plants.detect import _merge_nested

    rng = np.random.default_rng(9)
    config = PlantsConfig()

    row = [_plant(_disc(rng, 0.5 * k, 0.0, 0.225)) for k in range(6)]
    bridge = np.array([[1.0, 0.25, 0.05]])  # the host's outermost leaf point, on its circle's edge
    host = _plant(np.vstack([row[2][2], bridge]))
    fragment = _plant(_disc(rng, 1.0, 0.30, 0.012, 11))  # its points ~5 cm from the bridge, its circle 1-3 cm out
    assert np.hypot(*(fragment[0] - host[0])) > fragment[1] + host[1]
    merged, n = _merge_nested([*row[:2], host, *row[3:], fragment], config)
    assert n == 1 and len(merged) == 6
    kept, n = _merge_nested([*row[:2], host, *row[3:], fragment], config.model_copy(update={"merge_lobe_contact_m": 0.0}))
    assert n == 0 and len(kept) == 7
    apart = _plant(_disc(rng, 1.0, 0.42, 0.012, 11))  # 15 cm beyond the host's points
    kept, n = _merge_nested([*row[:2], host, *row[3:], apart], config)
    assert n == 0 and len(kept) == 7
