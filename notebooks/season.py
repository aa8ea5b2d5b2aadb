# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The season of a published map version
#
# Growth curves per plant and per row, the plants that appeared or were lost
# since the parent version, the grid changes between the two, and the season
# merge's figures (per-date corrections, trajectory RMSE per date, the visual
# constraint). Everything is read through `pipeline.load_map`; the comparison
# uses `pipeline.store.diff_versions` (what `farmmap diff` prints).
#
# Inputs (environment variables): `FARMMAP_STORE` (default `data/maps`),
# `FARMMAP_FIELD` (`demo`), `FARMMAP_VERSION` (`latest`), `FARMMAP_FIGURES`
# (`data/figures`). Figures go to `$FARMMAP_FIGURES/season/*.png`.

# %%
import csv
import io
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from pipeline import load_map  # noqa: E402
from pipeline.notebook import notebook_inputs, save_figure  # noqa: E402
from pipeline.store import diff_versions  # noqa: E402
from pipeline.store.errors import StoreError  # noqa: E402
from stages.grid.io import grid_from_json  # noqa: E402

# inputs from FARMMAP_STORE, FARMMAP_FIELD, FARMMAP_VERSION, FARMMAP_FIGURES (pipeline/notebook.py)
version, FIGURES, STORE, FIELD = notebook_inputs("season")
ROW_GAP_M = 0.5  # plants whose cross-row positions differ by more than this start a new row

parent = None
if version.parent is not None:
    try:
        parent = load_map(STORE, FIELD, version.parent)
    except StoreError as exc:  # a parent that was garbage-collected or does not verify: compare nothing
        print(f"parent {version.parent} cannot be loaded ({exc}); no comparison")
lineage = [version]  # this version and its ancestors, newest first
while lineage[-1].parent is not None:
    try:
        lineage.append(load_map(STORE, FIELD, lineage[-1].parent))
    except StoreError:
        break
print(f"{FIELD} {version.name}: dates {version.dates}; lineage {' <- '.join(v.name for v in lineage)}")


def saved(fig, name):
    return save_figure(fig, FIGURES, name)


def plants_of(v):
    """{plant_id: row of plants.csv with numbers as floats}, or None when the version has no plants."""
    if v is None or not v.has("plants.csv"):
        return None
    out = {}
    for r in csv.DictReader(io.StringIO(v.read_text("plants.csv"))):
        out[r["plant_id"]] = {**r, **{k: float(r[k]) for k in ("x", "y", "radius_m", "height_m")}}
    return out


plants = plants_of(version)
parent_plants = plants_of(parent)
if not plants:
    print(f"{version.name} has no plants (no plants.csv: built without a lidar map): "
          "no growth curves and no plant changes; the grid and merge figures follow")
else:
    print(f"{version.name}: {len(plants)} plants")

# %% [markdown]
# ## Growth curves per plant and per row
#
# The series come from `plants.geojson`'s `growth` property ([date, radius_m,
# height_m] per date the plant was seen). A version without it falls back on
# plants.csv along its lineage (each version's measure at the plant's
# `last_seen` date). Rows are found by splitting the plants' cross-row
# coordinates at gaps over ROW_GAP_M; the row direction is that of the vectors
# from each plant to its nearest neighbour (plants are closer along a row than
# across rows).


# %%
def growth_series(v, lineage):
    """({plant_id: [(date, radius_m, height_m), ...]}, where it came from)."""
    if v.has("plants.geojson"):
        feats = v.read_json("plants.geojson").get("features", [])
        series = {f["properties"]["plant_id"]: [tuple(g) for g in f["properties"]["growth"]]
                  for f in feats if f.get("properties", {}).get("growth")}
        if series:
            return series, "plants.geojson growth"
    series = {}
    for anc in reversed(lineage):
        for pid, p in (plants_of(anc) or {}).items():
            series.setdefault(pid, {})[p["last_seen"]] = (p["radius_m"], p["height_m"])
    return {pid: [(d, *rh) for d, rh in sorted(s.items())] for pid, s in series.items()}, "plants.csv along the lineage"


def row_axis_of(v, points):
    """Unit ENU vector across the rows. Plants are closer along a row than across rows, so the vectors from each
    plant to its nearest neighbour point along the rows: their mean doubled angle gives the row direction. With
    fewer than 3 plants, the grid's row axis (across the driving direction)."""
    if len(points) >= 3:
        d = np.linalg.norm(points[:, None] - points[None], axis=2)
        np.fill_diagonal(d, np.inf)
        step = points[d.argmin(1)] - points
        a = 2 * np.arctan2(step[:, 1], step[:, 0])
        along = 0.5 * np.arctan2(np.sin(a).mean(), np.cos(a).mean())
        return np.array([-np.sin(along), np.cos(along)])
    for rel in ("grid/occupancy_30cm.json", "grid/occupancy_60cm.json"):
        if v.has(rel):
            return np.asarray(v.read_json(rel)["row_axis"], float)
    return np.array([0.0, 1.0])


def rows_of(plants, v):
    """{plant_id: row number (0 = lowest cross-row coordinate)}."""
    ids = sorted(plants)
    xy = np.array([[plants[i]["x"], plants[i]["y"]] for i in ids])
    across = xy @ row_axis_of(v, xy)
    order = np.argsort(across)
    row, out = 0, {}
    for k, j in enumerate(order):
        if k and across[j] - across[order[k - 1]] > ROW_GAP_M:
            row += 1
        out[ids[j]] = row
    return out


if plants:
    series, source = growth_series(version, lineage)
    series = {pid: s for pid, s in series.items() if pid in plants}
    row_of = rows_of(plants, version)
    n_rows = max(row_of.values()) + 1
    print(f"growth from {source}: {len(series)} plants in {n_rows} rows; "
          f"{sum(len(s) > 1 for s in series.values())} seen on more than one date")
    all_dates = sorted({d for s in series.values() for d, *_ in s})
    x_of = {d: k for k, d in enumerate(all_dates)}
    colours = plt.cm.tab10(np.arange(n_rows) % 10)

    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    for pid, s in sorted(series.items()):
        xs = [x_of[d] for d, *_ in s]
        for ax, j in zip(axes, (1, 2)):
            ax.plot(xs, [g[j] * 100 for g in s], "-o", ms=3, lw=0.8, alpha=0.6, color=colours[row_of[pid]])
    for ax, what in zip(axes, ("radius", "height")):
        ax.set_xticks(range(len(all_dates)), all_dates, rotation=30, ha="right")
        ax.set_ylabel(f"{what} (cm)")
        ax.set_title(f"{what} per plant ({len(series)} plants, coloured by row)")
        ax.grid(alpha=0.3)
    axes[1].legend(handles=[matplotlib.lines.Line2D([], [], color=colours[r], label=f"row {r + 1}") for r in range(n_rows)],
                   fontsize=8)
    fig.suptitle(f"{FIELD} {version.name}: growth per plant (from {source})")
    saved(fig, "growth_per_plant")

    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    print("row  date        plants  radius cm (mean +- sd)  height cm (mean +- sd)")
    for r in range(n_rows):
        for ax, j in zip(axes, (1, 2)):
            xs, mean, sd = [], [], []
            for d in all_dates:
                vals = [g[j] * 100 for pid, s in series.items() if row_of[pid] == r for g in s if g[0] == d]
                if vals:
                    xs.append(x_of[d])
                    mean.append(np.mean(vals))
                    sd.append(np.std(vals))
                    if j == 1:
                        hs = [g[2] * 100 for pid, s in series.items() if row_of[pid] == r for g in s if g[0] == d]
                        print(f"{r + 1:<4d} {d}  {len(vals):6d}  {np.mean(vals):7.1f} +- {np.std(vals):4.1f}"
                              f"        {np.mean(hs):7.1f} +- {np.std(hs):4.1f}")
            ax.errorbar(xs, mean, yerr=sd, fmt="-o", capsize=3, color=colours[r], label=f"row {r + 1}")
    for ax, what in zip(axes, ("radius", "height")):
        ax.set_xticks(range(len(all_dates)), all_dates, rotation=30, ha="right")
        ax.set_ylabel(f"mean {what} (cm)")
        ax.set_title(f"{what} per row (mean and sd)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{FIELD} {version.name}: growth per row")
    saved(fig, "growth_per_row")

# %% [markdown]
# ## Plants that appeared or were lost since the parent version
#
# plants.csv of the version against its parent's, matched by plant_id
# (`pipeline.store.diff_plants`, through `diff_versions`).

# %%
diff = diff_versions(parent, version) if parent is not None else None
if diff is not None:
    f = diff["files"]
    print(f"{parent.name} -> {version.name}: files added {len(f['added'])}, removed {len(f['removed'])}, "
          f"changed {len(f['changed'])}, unchanged {f['unchanged']}")
if plants:
    if parent_plants is None:
        print(f"{'no parent version' if parent is None else parent.name + ' has no plants'}: "
              f"every plant of {version.name} is new")
        added, removed = sorted(plants), []
    else:
        added, removed = diff["plants"]["added"], diff["plants"]["removed"]
        print(f"common {diff['plants']['common']}, grown {len(diff['plants']['grown'])}")
    print(f"appeared {len(added)}: {added[:20]}{' ...' if len(added) > 20 else ''}")
    print(f"lost {len(removed)}: {removed[:20]}{' ...' if len(removed) > 20 else ''}")
    fig, ax = plt.subplots(figsize=(10, 6))
    common = [p for pid, p in plants.items() if pid not in set(added)]
    for group, colour, marker, label in ((common, "0.6", "o", f"in both ({len(common)})"),
                                         ([plants[i] for i in added], "C2", "o", f"appeared ({len(added)})"),
                                         ([parent_plants[i] for i in removed] if removed else [], "C3", "x",
                                          f"lost ({len(removed)}, at the parent's position)")):
        if group:
            ax.scatter([p["x"] for p in group], [p["y"] for p in group], s=[max(p["radius_m"] * 300, 8) for p in group],
                       c=colour, marker=marker, label=label, alpha=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(fontsize=8)
    ax.set_title(f"plants of {version.name} against {parent.name if parent else 'no parent'} (sized by radius)")
    saved(fig, "plants_appeared_lost")

# %% [markdown]
# ## Grid changes between the versions
#
# Each cell size's grid of the version over its parent's, in field ENU. The
# merge moves each date's grid by its correction, so two versions' grids often
# do not share their origin and axes: diff_grid then reports them as not
# comparable cell by cell, and the figure compares them by their cells' areas.


# %%
def draw_cells(ax, grid, face, edge, label):
    r, c = np.nonzero(grid.accessible)
    corners = np.stack([np.stack([r, c], -1), np.stack([r, c + 1], -1), np.stack([r + 1, c + 1], -1),
                        np.stack([r + 1, c], -1)], 1)  # (M, 4, 2) row, col
    xy = grid.origin_xy + grid.cell_size_m * (corners[..., 1:2] * grid.col_axis + corners[..., 0:1] * grid.row_axis)
    ax.add_collection(PolyCollection(xy, facecolors=face, edgecolors=edge, linewidths=0.8, label=label))
    outline = np.array([[0, 0], [0, grid.cols], [grid.rows, grid.cols], [grid.rows, 0], [0, 0]], float)
    o = grid.origin_xy + grid.cell_size_m * (outline[:, 1:2] * grid.col_axis + outline[:, 0:1] * grid.row_axis)
    ax.plot(o[:, 0], o[:, 1], color=edge, lw=0.6, ls="--")


def grid_rel(size):
    return f"grid/occupancy_{size}cm.json"


sizes = sorted({rel.split("_")[1].removesuffix("cm.json") for rel in version.files
                if rel.startswith("grid/occupancy_") and rel.endswith(".json")}, key=int)
fig, axes = plt.subplots(1, max(len(sizes), 1), figsize=(8 * max(len(sizes), 1), 6), squeeze=False)
for ax, size in zip(axes[0], sizes or [None]):
    if size is None:
        ax.text(0.5, 0.5, f"{version.name} has no grid", ha="center", transform=ax.transAxes)
        continue
    g = grid_from_json(version.read_json(grid_rel(size)), source=grid_rel(size))
    acc = int(g.accessible.sum())
    text = f"{version.name}: {acc} accessible cells ({acc * g.cell_size_m ** 2:.2f} m2)"
    if parent is not None and parent.has(grid_rel(size)):
        gp = grid_from_json(parent.read_json(grid_rel(size)), source=grid_rel(size))
        draw_cells(ax, gp, (0.2, 0.4, 0.9, 0.35), (0.2, 0.4, 0.9, 1.0), f"{parent.name}")
        accp = int(gp.accessible.sum())
        text += f"\n{parent.name}: {accp} accessible cells ({accp * gp.cell_size_m ** 2:.2f} m2)"
        d = (diff or {}).get("grids", {}).get(f"{size}cm")  # diff_versions keys grids by the file's size, "30cm"
        if d is not None:
            text += ("\n" + (f"cell by cell: {d['cells_changed']} of {d['cells']} changed, "
                             f"+{d['became_accessible']} accessible, -{d['became_blocked']} blocked"
                             if d["comparable"] else d["reason"]))
        print(f"{size} cm: {text}".replace("\n", "; "))
    else:
        text += "\nno parent grid to compare with"
    draw_cells(ax, g, (1.0, 0.55, 0.1, 0.55), (0.8, 0.35, 0.0, 1.0), f"{version.name}")
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{size} cm grid, accessible cells\n{text}", fontsize=9)
    ax.legend(fontsize=8)
fig.suptitle(f"{FIELD}: grid of {version.name} over {parent.name if parent else 'no parent'}")
saved(fig, "grid_changes")

# %% [markdown]
# ## Season merge
#
# metrics.json `merge`: each date's correction into the common frame (the
# translation and yaw the pose graph applied), the trajectory RMSE per date
# against the survey's ground truth after one similarity over all dates, and
# the visual constraint that tied the new date to the season (relocalised
# keyframes, inliers, RMS).

# %%
metrics = version.read_json("metrics.json") if version.has("metrics.json") else {}
merge = metrics.get("merge")
fig, axes = plt.subplots(1, 3, figsize=(18, 5), gridspec_kw={"width_ratios": [2, 1, 1]})
if not merge:
    print(f"{version.name}: metrics.json has no merge block")
    for ax in axes:
        ax.text(0.5, 0.5, "no merge figures in this version", ha="center", transform=ax.transAxes)
else:
    print(json.dumps({k: v for k, v in merge.items() if k != "corrections"}, indent=1, default=str))
    corr = merge.get("corrections", {})
    cd = sorted(corr)
    ax = axes[0]
    if cd:
        keys = [("dx_m", "dx (cm)", 100.0), ("dy_m", "dy (cm)", 100.0), ("dz_m", "dz (cm)", 100.0),
                ("yaw_rad", "yaw (deg)", 180.0 / math.pi)]
        w = 0.8 / len(keys)
        for k, (key, label, scale) in enumerate(keys):
            vals = [corr[d].get(key) for d in cd]
            xs = np.arange(len(cd)) + (k - 1.5) * w
            ax.bar([x for x, v in zip(xs, vals) if v is not None], [v * scale for v in vals if v is not None], w,
                   label=label, color=f"C{k}")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xticks(range(len(cd)), [f"{d}\n({merge.get('placed_by', {}).get(d, '?')})" for d in cd])
        ax.legend(fontsize=8)
        ax.set_title("correction per date into the season frame (placed by)")
        ax.grid(axis="y", alpha=0.3)
    else:
        ax.text(0.5, 0.5, "corrections absent", ha="center", transform=ax.transAxes)
    ax = axes[1]
    rmse = merge.get("trajectory_rmse_cm") or {}
    located = {d: v.get("position_error_cm", {}).get("median") for d, v in (merge.get("localisation") or {}).items()}
    if rmse:
        rd = sorted(rmse)
        ax.bar(np.arange(len(rd)) - 0.2, [rmse[d] for d in rd], 0.4, color="C4", label="trajectory RMSE")
        for k, d in enumerate(rd):
            ax.annotate(f"{rmse[d]:.1f}", (k - 0.2, rmse[d]), ha="center", va="bottom", fontsize=8)
        med = [(k, located[d]) for k, d in enumerate(rd) if located.get(d) is not None]
        if med:  # the date's queries relocalised in the merged version (metrics merge.localisation)
            ax.bar([k + 0.2 for k, _ in med], [v for _, v in med], 0.4, color="C5", label="query error median, merged map")
        ax.legend(fontsize=8)
        ax.set_xticks(range(len(rd)), rd, rotation=30, ha="right")
        ax.set_ylabel("cm")
        ax.set_title("per date against ground truth, in the merged map")
    else:
        ax.text(0.5, 0.5, "trajectory_rmse_cm absent\n(no ground truth, or one date)", ha="center", transform=ax.transAxes)
        ax.set_title("trajectory RMSE per date")
    ax = axes[2]
    ax.axis("off")
    vis = merge.get("visual") or {}
    lines = [f"parent: {merge.get('parent')}"]
    lines += [f"visual {k}: {vis[k]:.4g}" if isinstance(vis[k], float) else f"visual {k}: {vis[k]}" for k in sorted(vis)]
    if not vis:
        lines.append("visual constraint: absent")
    for k in ("n_plants", "n_cross_outliers", "plant_centre_consistency_rms_cm"):
        lines.append(f"{k}: {merge[k]:.3g}" if isinstance(merge.get(k), float) else f"{k}: {merge.get(k, 'absent')}")
    ax.text(0, 1, "\n".join(lines), va="top", family="monospace", fontsize=9, transform=ax.transAxes)
    ax.set_title("visual constraint and plant ties")
fig.suptitle(f"{FIELD} {version.name}: season merge")
saved(fig, "merge")
