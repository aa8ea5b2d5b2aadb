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
# # Accuracy of a published map version
#
# Seed 000's Table IV (localisation success, RMSE of Eq. (1), maximum error and
# orientation accuracy, per cell size and per date) and seed 001's plant and
# L-PC figures, for any published version, beside the papers' own figures.
# Everything is read from the version through `pipeline.load_map`; a figure
# the version does not hold is shown as absent, never as zero.
#
# Inputs (environment variables): `FARMMAP_STORE` (default `data/maps`),
# `FARMMAP_FIELD` (`demo`), `FARMMAP_VERSION` (`latest`), `FARMMAP_FIGURES`
# (`data/figures`). Figures go to `$FARMMAP_FIGURES/accuracy/*.png`.

# %%
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.notebook import notebook_inputs, save_figure  # noqa: E402
from stages.grid.io import grid_from_json  # noqa: E402

# inputs from FARMMAP_STORE, FARMMAP_FIELD, FARMMAP_VERSION, FARMMAP_FIGURES (pipeline/notebook.py)
version, FIGURES, STORE, FIELD = notebook_inputs("accuracy")

metrics = version.read_json("metrics.json") if version.has("metrics.json") else {}
per_date = metrics.get("dates", {})
dates = sorted(per_date) or version.dates
print(f"{FIELD} {version.name} (parent {version.parent}), dates {version.dates}")
if not version.has("metrics.json"):
    print("this version has no metrics.json: every figure below is absent")


def saved(fig, name):
    return save_figure(fig, FIGURES, name)


def fmt(value, scale=1.0, unit="", digits=1):
    """A figure for a table; None (absent in the version) prints as 'absent'."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "absent"
    return f"{value * scale:.{digits}f}{unit}"


def table(header, rows):
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths))  # noqa: E731
    print(line(header))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print(line(r))


# %% [markdown]
# ## Table IV (seed 000): localisation on the mesh grid
#
# Success is the fraction of query images localised into their true cell, RMSE
# is Eq. (1) over the cells (0 when every query lands in its cell), the maximum
# error is the largest metric position error of a query, orientation is the
# fraction whose 8-direction heading is right. The paper's row is seed 000's
# Table IV (its 60 cm maximum error is not given there: absent).

# %%
PAPER_000 = {  # seed 000, Table IV
    "0.3": {"success_rate": 0.847, "rmse_cm": 19.5, "max_error_cm": 36.9, "orientation_accuracy": 1.0},
    "0.6": {"success_rate": 0.893, "rmse_cm": 0.0, "max_error_cm": None, "orientation_accuracy": 1.0},
}
SIZES = ("0.3", "0.6")


def cells_of_date(d):
    return per_date.get(d, {}).get("camera", {}).get("cells", {})


rows = []
for size in SIZES:
    p = PAPER_000[size]
    rows.append(["seed 000 (paper)", f"{round(float(size) * 100)} cm", fmt(p["success_rate"], 100, " %"),
                 fmt(p["rmse_cm"], unit=" cm"), fmt(p["max_error_cm"], unit=" cm"),
                 fmt(p["orientation_accuracy"], 100, " %"), "", ""])
    for d in dates:
        c = cells_of_date(d).get(size, {})
        rows.append([f"{version.name} {d}", f"{round(float(size) * 100)} cm", fmt(c.get("success_rate"), 100, " %"),
                     fmt(c.get("rmse_cm"), unit=" cm"), fmt(c.get("max_error_cm"), unit=" cm"),
                     fmt(c.get("orientation_accuracy"), 100, " %"), c.get("queries", "absent"), c.get("localised", "absent")])
table(["source", "cell", "success", "RMSE Eq.(1)", "max error", "orientation", "queries", "localised"], rows)

# %%
QUANTITIES = [("success_rate", "localisation success (%)", 100.0), ("rmse_cm", "RMSE Eq. (1) (cm)", 1.0),
              ("max_error_cm", "maximum error (cm)", 1.0), ("orientation_accuracy", "orientation accuracy (%)", 100.0)]
fig, axes = plt.subplots(1, 4, figsize=(18, 4.5))
labels = ["paper"] + dates
for ax, (key, title, scale) in zip(axes, QUANTITIES):
    width = 0.8 / len(SIZES)
    for k, size in enumerate(SIZES):
        values = [PAPER_000[size][key]] + [cells_of_date(d).get(size, {}).get(key) for d in dates]
        xs = np.arange(len(labels)) + (k - (len(SIZES) - 1) / 2) * width
        for x, v in zip(xs, values):
            if v is None:  # absent: a mark, not a zero-height bar
                ax.text(x, 0, "absent", rotation=90, ha="center", va="bottom", fontsize=8, color="grey")
            else:
                ax.bar(x, v * scale, width, color=f"C{k}", label=f"{round(float(size) * 100)} cm" if x == xs[0] else None)
    ax.set_xticks(np.arange(len(labels)), labels, rotation=30, ha="right")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
axes[0].legend()
fig.suptitle(f"Table IV (seed 000) beside {FIELD} {version.name}: first group the paper, then each date")
saved(fig, "table_iv")

# %% [markdown]
# ## Plants and L-PC (seed 001)
#
# Seed 001 reports a 98.6 % clustering incidence (the fraction of plants found:
# the version's `plant_recall`), 97.3 % keypoint matching and an L-PC
# localisation error of 4-13 mm (the version's `lpc_error_median_mm` and
# `lpc_error_max_mm`). farmmap does not record a keypoint matching rate, so that
# column is absent for every version. Dates without a lidar map show absent.

# %%
PAPER_001 = {"plant_recall": 0.986, "keypoint_matching": 0.973, "lpc_error_min_mm": 4.0, "lpc_error_max_mm": 13.0}
LIDAR_KEYS = ["plant_precision", "plant_recall", "plant_f1", "centre_error_median_cm", "radius_error_median_cm",
              "height_error_median_cm", "lpc_error_median_mm", "lpc_error_max_mm"]
lidar = {d: per_date.get(d, {}).get("lidar") for d in dates}
if not any(lidar.values()):
    print(f"{version.name} has no lidar metrics on any date (built without --lidar): seed 001's figures stand alone")
rows = [["seed 001 (paper)", fmt(PAPER_001["plant_recall"], 100, " %"), fmt(PAPER_001["keypoint_matching"], 100, " %"),
         "absent", "absent", "absent", "absent", "absent", "4-13 mm"]]
for d in dates:
    m = lidar[d] or {}
    lpc = "absent" if "lpc_error_median_mm" not in m else (
        f"median {m['lpc_error_median_mm']:.1f} mm, max {m.get('lpc_error_max_mm', float('nan')):.1f} mm")
    rows.append([f"{version.name} {d}", fmt(m.get("plant_recall"), 100, " %"), "absent",
                 fmt(m.get("plant_precision"), 100, " %"), fmt(m.get("plant_f1"), 100, " %"),
                 fmt(m.get("centre_error_median_cm"), unit=" cm", digits=2), fmt(m.get("radius_error_median_cm"), unit=" cm", digits=2),
                 fmt(m.get("height_error_median_cm"), unit=" cm", digits=2), lpc])
table(["source", "incidence (recall)", "keypoint matching", "precision", "F1", "centre err", "radius err", "height err",
       "L-PC error"], rows)

# %%
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.5))
groups = ["plant_recall", "plant_precision", "plant_f1"]
width = 0.8 / (len(dates) + 1)
for k, name in enumerate(["paper"] + dates):
    for g, key in enumerate(groups):
        x = g + (k - len(dates) / 2) * width
        v = PAPER_001["plant_recall"] if (name == "paper" and key == "plant_recall") else (
            None if name == "paper" else (lidar[name] or {}).get(key))
        if v is None:
            ax1.text(x, 0, "absent", rotation=90, ha="center", va="bottom", fontsize=7, color="grey")
        else:
            ax1.bar(x, v * 100, width, color=f"C{k}")
ax1.legend(handles=[matplotlib.patches.Patch(color=f"C{k}", label=n) for k, n in enumerate(["seed 001 (paper)"] + dates)],
           fontsize=8)
ax1.set_xticks(range(len(groups)), ["incidence / recall", "precision", "F1"])
ax1.set_ylim(0, 105)
ax1.set_xlim(-0.6, len(groups) - 0.4)
ax1.set_ylabel("%")
ax1.set_title("plant detection (seed 001: 98.6 % incidence)")
ax2.axhspan(PAPER_001["lpc_error_min_mm"], PAPER_001["lpc_error_max_mm"], color="grey", alpha=0.25, label="seed 001: 4-13 mm")
for k, d in enumerate(dates):
    m = lidar[d] or {}
    if "lpc_error_median_mm" in m:
        ax2.errorbar(k, m["lpc_error_median_mm"], yerr=[[0], [max(m.get("lpc_error_max_mm", m["lpc_error_median_mm"]) - m["lpc_error_median_mm"], 0)]],
                     fmt="o", color="C1", capsize=4, label="median (bar to max)" if k == 0 else None)
    else:
        ax2.text(k, PAPER_001["lpc_error_max_mm"] / 2, "absent", ha="center", color="grey")
ax2.set_xticks(range(len(dates)), dates, rotation=30, ha="right")
ax2.set_xlim(-0.7, max(len(dates) - 0.3, 0.7))
ax2.set_ylim(bottom=0)
ax2.set_ylabel("L-PC localisation error (mm)")
ax2.set_title("L-PC localisation (keypoint matching: not recorded by farmmap)")
ax2.legend(fontsize=8)
fig.suptitle(f"seed 001 figures beside {FIELD} {version.name}")
saved(fig, "seed001_plants_lpc")

# %% [markdown]
# ## Localisation errors over the grid
#
# metrics.json keeps each date's query errors (`camera.query_errors_cm`, one
# per query, null when the query did not localise) but not where the queries
# were taken, so the errors cannot be placed on their cells. Each row of this
# figure shows the date's grid (its accessible cells, from
# `dates/<date>/grid/` when the version keeps it, else the version's grid) and,
# beside it, the errors per query against half a cell (a query within half a
# cell of its true position can still land in the wrong cell near a border,
# but one further off cannot land in its own).


# %%
def grid_of(d, size="30"):
    for rel in (f"dates/{d}/grid/occupancy_{size}cm.json", f"grid/occupancy_{size}cm.json"):
        if version.has(rel):
            return grid_from_json(version.read_json(rel), source=rel), rel
    return None, None


def draw_grid(ax, grid):
    """The cells as quads in field ENU: accessible green, the rest light grey."""
    from matplotlib.collections import PolyCollection

    r, c = np.meshgrid(np.arange(grid.rows), np.arange(grid.cols), indexing="ij")
    corners = np.stack([np.stack([r, c], -1), np.stack([r, c + 1], -1), np.stack([r + 1, c + 1], -1), np.stack([r + 1, c], -1)], 2)
    xy = grid.origin_xy + grid.cell_size_m * (corners[..., 1:2] * grid.col_axis + corners[..., 0:1] * grid.row_axis)
    colours = np.where(grid.accessible.reshape(-1, 1), [[0.3, 0.7, 0.3, 1.0]], [[0.9, 0.9, 0.9, 1.0]])
    ax.add_collection(PolyCollection(xy.reshape(-1, 4, 2), facecolors=colours, edgecolors="white", linewidths=0.3))
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def errors_of(d):
    raw = per_date.get(d, {}).get("camera", {}).get("query_errors_cm")
    return None if raw is None else [None if e is None or (isinstance(e, float) and math.isnan(e)) else float(e) for e in raw]


fig, axes = plt.subplots(max(len(dates), 1), 2, figsize=(14, 4 * max(len(dates), 1)), squeeze=False,
                         gridspec_kw={"width_ratios": [2, 1]})
for (ax_g, ax_e), d in zip(axes, dates or [None]):
    grid, rel = grid_of(d) if d else (None, None)
    if grid is None:
        ax_g.text(0.5, 0.5, "no grid in this version", ha="center", transform=ax_g.transAxes)
    else:
        draw_grid(ax_g, grid)
        ax_g.set_title(f"{d}: {rel}, {int(grid.accessible.sum())} of {grid.rows * grid.cols} cells accessible")
    errs = errors_of(d) if d else None
    if errs is None:
        ax_e.text(0.5, 0.5, "query errors absent", ha="center", transform=ax_e.transAxes)
    else:
        for i, e in enumerate(errs):
            if e is None:
                ax_e.text(i, 0, "not localised", rotation=90, ha="center", va="bottom", fontsize=8, color="C3")
            else:
                ax_e.bar(i, e, 0.6, color="C0" if e <= 15 else ("C1" if e <= 30 else "C3"))
                ax_e.annotate(f"{e:.2f}", (i, e), ha="center", va="bottom", fontsize=8)
        ax_e.set_xticks(range(len(errs)), [f"q{i + 1}" for i in range(len(errs))])
        ax_e.set_ylabel("position error (cm)")
        ax_e.set_title(f"{d}: {len(errs)} queries (positions not recorded)\n"
                       "blue: within half a 30 cm cell, orange: of a 60 cm cell, red: beyond", fontsize=9)
fig.suptitle(f"{FIELD} {version.name}: grid and localisation errors per date")
fig.tight_layout()
saved(fig, "error_maps")

# %% [markdown]
# ## CDF of the localisation error, per date
#
# Queries that did not localise count in the denominator: the curve of a date
# with failures stops below 1.

# %%
fig, ax = plt.subplots(figsize=(8, 5))
drawn = 0
for k, d in enumerate(dates):
    errs = errors_of(d)
    if not errs:
        print(f"{d}: no query errors in this version")
        continue
    ok = np.sort([e for e in errs if e is not None])
    if ok.size:
        frac = np.arange(1, ok.size + 1) / len(errs)
        ax.step(np.concatenate([[0.0], ok]), np.concatenate([[0.0], frac]), where="post", color=f"C{k}",
                label=f"{d}: {ok.size}/{len(errs)} localised, median {np.median(ok):.2f} cm")
        drawn += 1
    print(f"{d}: errors (cm) {['failed' if e is None else round(e, 2) for e in errs]}")
if not drawn:
    ax.text(0.5, 0.5, "no localisation errors in this version", ha="center", transform=ax.transAxes)
ax.set_ylim(0, 1.02)
ax.set_xlabel("localisation error (cm)")
ax.set_ylabel("fraction of queries")
ax.set_title(f"{FIELD} {version.name}: CDF of the query localisation error per date")
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
saved(fig, "error_cdf")
