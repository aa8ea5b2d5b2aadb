"""Plants on a noisy soil band, with clutter: small synthetic G-PCs with known answers.

The soil is a band of Gaussian range noise (sigma NOISE_M, optionally in the layers a voxel grid makes of
a thick surface) over a ground model that is its lower envelope (as SMRF's DEM is), with only the lower
half of the band labelled ground: the upper half is non-ground soil, a few cm above the ground model, as
high as a young plant's lower leaves. Plants are domes (upper half-ellipsoids) sampled on their surface;
the soil under a canopy is occluded.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.types import GtPlant
from stages.gpc import Gpc, GroundModel
from stages.plants import PlantsConfig, detect_plants, evaluate_plants, match_plants
from stages.plants.detect import soil_model

NOISE_M = 0.015  # soil band sigma
DEM_BELOW_M = 0.02  # the ground model lies this far under the true soil surface
SPACING_M = 0.015  # soil sample spacing
MATCH_RADIUS_M = 0.1
AREA = (0.0, 4.0, 0.0, 3.0)  # x0, x1, y0, y1


def _dome(rng: np.random.Generator, x: float, y: float, r: float, h: float, density: float = 40_000.0) -> np.ndarray:
    m = int(2 * np.pi * r * max(r, h) * density)
    w = rng.normal(size=(m, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    w[:, 2] = np.abs(w[:, 2])
    return np.column_stack([x + r * w[:, 0], y + r * w[:, 1], h * w[:, 2]])


def _post(x: float, y: float, half: float = 0.04, height: float = 1.4, step: float = 0.01) -> np.ndarray:
    """Points on the four sides of a square marker post."""
    s = np.arange(-half, half + 1e-9, step)
    z = np.arange(0.0, height, step)
    sides = []
    for a in s:
        for sx, sy in ((a, -half), (a, half), (-half, a), (half, a)):
            sides.append(np.column_stack([np.full(len(z), x + sx), np.full(len(z), y + sy), z]))
    return np.concatenate(sides)


def _scene(
    plants: list[tuple[float, float, float, float]],
    seed: int = 0,
    posts: tuple[tuple[float, float], ...] = (),
    bump: tuple[float, float, float, float] | None = None,
    layers_m: float = 0.0,
) -> tuple[Gpc, list[GtPlant]]:
    """G-PC of a flat field with dome plants (x, y, R, h), marker posts and a soil bump (x, y, sigma, height)
    that the ground model follows only half way."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = AREA
    gx, gy = np.meshgrid(np.arange(x0, x1, SPACING_M), np.arange(y0, y1, SPACING_M))
    soil = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-SPACING_M / 2, SPACING_M / 2, (gx.size, 2))

    def relief(xy: np.ndarray) -> np.ndarray:
        if bump is None:
            return np.zeros(len(xy))
        bx, by, bs, bh = bump
        return bh * np.exp(-((xy[:, 0] - bx) ** 2 + (xy[:, 1] - by) ** 2) / (2 * bs * bs))

    for x, y, r, _ in plants:  # the soil under a canopy is occluded
        soil = soil[np.hypot(soil[:, 0] - x, soil[:, 1] - y) > r]
    z = relief(soil) + rng.normal(0.0, NOISE_M, len(soil))
    if layers_m > 0:  # the layers a voxel grid makes of a thick surface
        z = np.round(z / layers_m) * layers_m + rng.normal(0.0, 0.002, len(z))
    parts = [np.column_stack([soil, z])]
    ground = [z - relief(soil) < 0.0]  # the lower half of the band is labelled ground
    truth = []
    for i, (x, y, r, h) in enumerate(plants):
        p = _dome(rng, x, y, r, h)
        p += rng.normal(0.0, 0.003, p.shape)
        parts.append(p)
        ground.append(np.zeros(len(p), bool))
        truth.append(GtPlant(f"t{i:02d}", x, y, r, h, "dome"))
    for x, y in posts:
        p = _post(x, y)
        parts.append(p)
        ground.append(np.zeros(len(p), bool))
    pts = np.concatenate(parts)
    cell = 0.05
    cx, cy = np.meshgrid(np.arange(x0 - 1, x1 + 1, cell) + cell / 2, np.arange(y0 - 1, y1 + 1, cell) + cell / 2)
    dem = 0.5 * relief(np.column_stack([cx.ravel(), cy.ravel()])).reshape(cx.shape) - DEM_BELOW_M
    model = GroundModel(np.array([x0 - 1, y0 - 1]), cell, dem, np.zeros_like(dem))
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    return Gpc(pts, normals, np.concatenate(ground), model), truth


YOUNG = [(0.6 + 0.5 * k, 1.0 + 1.0 * (k % 2), 0.05 + 0.005 * (k % 3), 0.075 + 0.005 * (k % 2)) for k in range(6)]


@pytest.mark.parametrize("layers_m", [0.0, 0.0235])
def test_soil_model_recovers_the_soil_surface_and_its_noise(layers_m: float) -> None:
    gpc, _ = _scene([], layers_m=layers_m)
    hag = gpc.points[:, 2] - gpc.ground_height_at(gpc.points[:, :2])
    soil = soil_model(gpc.points[:, :2], hag, 0.5, 2.5)
    level = soil.at(gpc.points[:, :2])
    sigma = soil.sigma_at(gpc.points[:, :2])
    assert abs(float(np.median(level)) - DEM_BELOW_M) < 0.003  # the soil surface, not the ground model under it
    # layered, the lower-half spread is one layer down: at most the layer spacing (a conservative sigma)
    assert NOISE_M - 0.004 < float(np.median(sigma)) < max(NOISE_M, layers_m) + 0.003


@pytest.mark.parametrize("layers_m", [0.0, 0.0235])
def test_young_plants_in_a_thick_soil_band(layers_m: float) -> None:
    gpc, truth = _scene(YOUNG, layers_m=layers_m)
    report: dict[str, object] = {}
    plants = detect_plants(gpc, PlantsConfig(), report)
    m = evaluate_plants(plants, truth, MATCH_RADIUS_M)
    print(f"\n{report}\n{m}")
    assert m["plant_f1"] == 1.0  # every plant, and no patch of the soil band's upper half
    assert m["centre_error_median_cm"] <= 1.0
    assert m["radius_error_median_cm"] <= 2.0
    assert m["height_error_median_cm"] <= 2.0  # above the soil, not above the ground model 2 cm under it


def test_the_old_fixed_threshold_finds_the_soil_band_instead() -> None:
    """Without the soil model (a fixed 3 cm over the ground model, the former rule) the band's upper half
    chains into soil 'plants'."""
    gpc, truth = _scene(YOUNG)
    plants = detect_plants(gpc, PlantsConfig(noise_sigmas=0.0, soil_cell_m=1000.0, grow_max_m=0.0))
    assert len(plants) > len(truth) or evaluate_plants(plants, truth, MATCH_RADIUS_M)["plant_f1"] < 0.9


def test_touching_plants_in_a_noisy_band_come_out_separate() -> None:
    pairs = [(1.0, 1.5, 0.12, 0.15), (1.235, 1.5, 0.12, 0.17), (2.5, 1.5, 0.10, 0.12), (2.69, 1.52, 0.10, 0.14)]
    gpc, truth = _scene(pairs, seed=3)
    plants = detect_plants(gpc, PlantsConfig())
    m = evaluate_plants(plants, truth, MATCH_RADIUS_M)
    assert m["plant_f1"] == 1.0
    matched = {j for _, j, _ in match_plants(plants, truth, MATCH_RADIUS_M)}
    assert matched == set(range(len(truth)))
    assert m["radius_error_max_cm"] < 2.5


def test_a_marker_post_and_a_soil_bump_are_not_plants() -> None:
    posts = ((3.5, 0.4), (0.3, 2.6))
    bump = (2.0, 2.2, 0.25, 0.08)  # an 8 cm swell of the soil, half of which the ground model misses
    gpc, truth = _scene(YOUNG[:3], seed=5, posts=posts, bump=bump)
    report: dict[str, object] = {}
    plants = detect_plants(gpc, PlantsConfig(), report)
    m = evaluate_plants(plants, truth, MATCH_RADIUS_M)
    print(f"\n{report}\n{m}")
    xy = np.array([[p.x, p.y] for p in plants])
    for x, y in posts:
        assert np.all(np.hypot(xy[:, 0] - x, xy[:, 1] - y) > 0.3)
    assert np.all(np.hypot(xy[:, 0] - bump[0], xy[:, 1] - bump[1]) > 0.5)
    assert m["plant_f1"] == 1.0
    assert report["n_slender_dropped"] >= len(posts)


def test_a_tall_post_is_dropped_by_height_alone() -> None:
    gpc, _ = _scene([], posts=((2.0, 1.5),))
    report: dict[str, object] = {}
    assert detect_plants(gpc, PlantsConfig(max_height_to_radius=100.0), report) == []
    assert report["n_slender_dropped"] == 1


def _voxel_centroids(p: np.ndarray, voxel: float) -> np.ndarray:
    """What the G-PC's voxel grid keeps of a cloud (N, 3): open3d's voxel_down_sample, as the gpc step runs it."""
    import open3d as o3d

    return np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).voxel_down_sample(voxel).points)


def test_the_radius_is_measured_to_the_outline_of_a_voxelised_plant() -> None:
    """A voxel grid keeps each voxel's centroid, so the outermost points of a plant lie inside its outline: R
    grown by half the voxel (radius_voxel_fraction) comes back to the truth; without it R comes out short."""
    voxel = 0.0235
    gpc, truth = _scene(YOUNG, seed=7)
    plant = ~gpc.is_ground & (np.abs(gpc.points[:, 2]) > 0.03)
    for x, y, r, _ in YOUNG:  # each dome's points (the soil band's upper half kept as it is)
        plant |= np.hypot(gpc.points[:, 0] - x, gpc.points[:, 1] - y) <= r + 0.01
    plant &= ~gpc.is_ground
    pts = np.concatenate([gpc.points[~plant], _voxel_centroids(gpc.points[plant], voxel)])
    ground = np.concatenate([gpc.is_ground[~plant], np.zeros(len(pts) - int((~plant).sum()), bool)])
    cloud = Gpc(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), ground, gpc.ground)

    def radius_errors(voxel_m: float) -> np.ndarray:
        plants = detect_plants(cloud, PlantsConfig(), voxel_m=voxel_m)
        pairs = match_plants(plants, truth, MATCH_RADIUS_M)
        assert len(pairs) == len(truth)
        return np.array([plants[i].radius_m - truth[j].radius_m for i, j, _ in pairs])

    raw, grown = radius_errors(0.0), radius_errors(voxel)
    print(f"\nsigned R error (cm): raw {raw.mean() * 100:+.2f}, grown {grown.mean() * 100:+.2f}")
    assert raw.mean() < -0.004  # short by a good part of a voxel
    assert abs(grown.mean()) < abs(raw.mean()) and np.median(np.abs(grown)) < np.median(np.abs(raw))
    assert np.allclose(grown - raw, 0.5 * voxel)


def test_a_young_plant_seen_only_at_its_top_is_a_plant() -> None:
    """One lidar kind alone can see a young plant 1 m from its path only at its top: a few points within 1 cm of
    the stem, 6-7 cm up, slender by max_height_to_radius. Below slender_min_height_m that test does not apply
    (posts stand tall: 1.4 m marker posts are still dropped, test above), nor does a 2 cm floor on R."""
    rng = np.random.default_rng(11)
    gpc, _ = _scene([], seed=11)
    tops = []
    truth = []
    for k, (x, y) in enumerate(((1.0, 1.0), (2.0, 1.0), (3.0, 2.0))):
        a = rng.uniform(0, 2 * np.pi, 14)
        rr = 0.012 * np.sqrt(rng.uniform(0.2, 1, 14))
        tops.append(np.column_stack([x + rr * np.cos(a), y + rr * np.sin(a), rng.uniform(0.05, 0.065, 14)]))
        truth.append(GtPlant(f"t{k}", x, y, 0.043, 0.065, "bean"))
    pts = np.concatenate([gpc.points, *tops])
    ground = np.concatenate([gpc.is_ground, np.zeros(sum(len(t) for t in tops), bool)])
    cloud = Gpc(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), ground, gpc.ground)
    found = evaluate_plants(detect_plants(cloud, PlantsConfig()), truth, MATCH_RADIUS_M)
    assert found["plant_f1"] == 1.0
    old = PlantsConfig(slender_min_height_m=0.0, min_radius_m=0.02)  # the rules before: every one dropped
    assert detect_plants(cloud, old) == []
