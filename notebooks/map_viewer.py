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
# # Map viewer: G-PC, plants and routes in 3-D
#
# The version's general point cloud (gpc.ply, when it has one), its plants
# (plants.csv: a cylinder of the plant's radius and height at its centre) and
# the shortest routes between its destinations (destinations.json on the
# finest grid, `stages.grid.shortest_route`), rendered by pyvista off screen
# and saved as PNG. A version without a G-PC shows the grid's cells instead
# (accessible green, the rest grey). Each destination is labelled at the cell
# its routes start from, with its (row, col); where the field's configured
# point lies off that cell (off a grid that does not reach it), the point is
# drawn in grey and joined to the cell. Everything is read through
# `pipeline.load_map`.
#
# Inputs (environment variables): `FARMMAP_STORE` (default `data/maps`),
# `FARMMAP_FIELD` (`demo`), `FARMMAP_VERSION` (`latest`), `FARMMAP_FIGURES`
# (`data/figures`). Figures go to `$FARMMAP_FIGURES/map_viewer/*.png`.

# %%
import csv
import io
import itertools
import os

import numpy as np

# Headless: without a display VTK would try X first ("bad X server connection"); ask for EGL, as
# stages/gpc/io.py does. Must be set before pyvista (VTK) is imported.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
import pyvista as pv  # noqa: E402

from pipeline.notebook import notebook_inputs  # noqa: E402
from stages.grid import shortest_route  # noqa: E402
from stages.grid.grid import cell_centres  # noqa: E402
from stages.grid.io import grid_from_json  # noqa: E402

pv.OFF_SCREEN = True
# inputs from FARMMAP_STORE, FARMMAP_FIELD, FARMMAP_VERSION, FARMMAP_FIGURES (pipeline/notebook.py)
version, FIGURES, STORE, FIELD = notebook_inputs("map_viewer")
WINDOW = [1600, 1000]
ROUTE_COLOURS = ["#1f77b4", "#ff7f0e", "#9467bd", "#d62728", "#17becf", "#8c564b", "#e377c2", "#bcbd22"]
ROUTE_LIFT_M = 0.05  # routes and cells drawn this far above the ground so the cloud does not hide them

print(f"{FIELD} {version.name}: dates {version.dates}")

# %% [markdown]
# ## What the version holds

# %%
grid_rels = sorted((r for r in version.files if r.startswith("grid/occupancy_") and r.endswith("cm.json")),
                   key=lambda r: int(r.split("_")[1].removesuffix("cm.json")))
grid = grid_from_json(version.read_json(grid_rels[0]), source=grid_rels[0]) if grid_rels else None  # the finest
cloud = pv.read(str(version.local_path("gpc.ply"))) if version.has("gpc.ply") else None
plants = ([{**r, **{k: float(r[k]) for k in ("x", "y", "radius_m", "height_m")}}
           for r in csv.DictReader(io.StringIO(version.read_text("plants.csv")))] if version.has("plants.csv") else [])
table = version.read_json("destinations.json").get(grid.key, {}) if grid is not None and version.has("destinations.json") else {}
print(f"grid: {grid_rels[0] + f' ({grid.rows} x {grid.cols} cells, {int(grid.accessible.sum())} accessible)' if grid else 'none'}")
print(f"G-PC: {f'{cloud.n_points} points' if cloud is not None else 'none (the grid is drawn instead)'}")
print(f"plants: {len(plants) if plants else 'none'}")
print(f"destinations on the {grid.key if grid else '-'} m grid: {sorted(table) or 'none'}")

# %% [markdown]
# ## Ground height
#
# Plants and routes sit on the ground: with a G-PC, the 10th percentile of the
# heights of its points within 0.5 m (the nearest point's height where none is
# that close); without one, the field ENU plane z = 0.

# %%
if cloud is not None and cloud.n_points:
    from scipy.spatial import cKDTree

    _pts = np.asarray(cloud.points)
    _tree = cKDTree(_pts[:, :2])

    def ground_z(xy):
        xy = np.atleast_2d(xy)
        out = np.empty(len(xy))
        for k, p in enumerate(xy):
            near = _tree.query_ball_point(p, 0.5)
            out[k] = np.percentile(_pts[near, 2], 10) if near else _pts[_tree.query(p)[1], 2]
        return out
else:
    def ground_z(xy):
        return np.zeros(len(np.atleast_2d(xy)))

# %% [markdown]
# ## Routes between the destinations

# %%
routes = []
for a, b in itertools.combinations(sorted(table), 2):
    ra, rb = (int(table[a]["row"]), int(table[a]["col"])), (int(table[b]["row"]), int(table[b]["col"]))
    route = shortest_route(grid, ra, rb)
    if route.ok:
        routes.append((a, b, route))
        print(f"{a} -> {b}: {len(route.cells)} cells, {route.length_m:.2f} m"
              + (" (both in the same cell)" if len(route.cells) == 1 else ""))
    else:
        print(f"{a} -> {b}: no route ({route.reason})")


# %%
def grid_mesh(grid, only_accessible, z_of):
    """The cells as quads (PolyData) at the ground height of their centres, with an 'accessible' cell array."""
    rr, cc = np.nonzero(grid.accessible) if only_accessible else np.indices((grid.rows, grid.cols)).reshape(2, -1)
    corners = np.stack([np.stack([rr, cc], -1), np.stack([rr, cc + 1], -1), np.stack([rr + 1, cc + 1], -1),
                        np.stack([rr + 1, cc], -1)], 1)  # (M, 4, 2) row, col
    xy = grid.origin_xy + grid.cell_size_m * (corners[..., 1:2] * grid.col_axis + corners[..., 0:1] * grid.row_axis)
    z = z_of(cell_centres(grid, np.stack([rr, cc], -1))) + ROUTE_LIFT_M / 2
    pts = np.concatenate([xy, np.repeat(z[:, None, None], 4, 1)], 2).reshape(-1, 3)
    faces = np.hstack([np.full((len(rr), 1), 4), np.arange(4 * len(rr)).reshape(-1, 4)]).ravel()
    mesh = pv.PolyData(pts, faces)
    mesh.cell_data["accessible"] = grid.accessible[rr, cc].astype(np.uint8)
    return mesh


def build_scene(plotter):
    plotter.set_background("white")
    if cloud is not None:
        rgb = "RGB" if "RGB" in cloud.array_names else None
        plotter.add_points(cloud, scalars=rgb, rgb=rgb is not None, color=None if rgb else "tan", point_size=2.0)
        if grid is not None and grid.accessible.any():
            plotter.add_mesh(grid_mesh(grid, True, ground_z), color="limegreen", opacity=0.45, show_edges=False)
    elif grid is not None:
        plotter.add_mesh(grid_mesh(grid, False, ground_z), scalars="accessible", cmap=["lightgrey", "limegreen"],
                         show_edges=True, edge_color="white", show_scalar_bar=False)
    for p in plants:
        z0 = float(ground_z([p["x"], p["y"]])[0])
        h = max(p["height_m"], 0.01)
        plotter.add_mesh(pv.Cylinder(center=(p["x"], p["y"], z0 + h / 2), direction=(0, 0, 1),
                                     radius=max(p["radius_m"], 0.01), height=h, resolution=24),
                         color="forestgreen", opacity=0.8)
    drawn = 0
    for k, (a, b, route) in enumerate(routes):
        if len(route.cells) < 2:  # both destinations snap to one cell: nothing to draw
            continue
        xy = cell_centres(grid, np.asarray(route.cells))
        pts = np.column_stack([xy, ground_z(xy) + ROUTE_LIFT_M + 0.01 * k])
        plotter.add_mesh(pv.lines_from_points(pts).tube(radius=grid.cell_size_m / 8),
                         color=ROUTE_COLOURS[k % len(ROUTE_COLOURS)], label=f"{a} - {b} ({route.length_m:.1f} m)")
        drawn += 1
    if table:  # each destination at the cell the routes start from; its configured point, if elsewhere, in grey
        names = sorted(table)
        asked = np.array([[table[n]["x"], table[n]["y"]] for n in names], float)
        snapped = cell_centres(grid, np.array([[int(table[n]["row"]), int(table[n]["col"])] for n in names]))
        at = np.column_stack([snapped, ground_z(snapped) + 2 * ROUTE_LIFT_M])
        cells = {}  # destinations that snap to one cell share one label
        for n, p in zip(names, at):
            cells.setdefault((int(table[n]["row"]), int(table[n]["col"])), (p, []))[1].append(n)
        plotter.add_point_labels(np.array([p for p, _ in cells.values()]),
                                 [f"{', '.join(ns)} {rc}" for rc, (_, ns) in cells.items()], point_size=14,
                                 point_color="red", font_size=18, shape_opacity=0.6, always_visible=True)
        far = np.linalg.norm(asked - snapped, axis=1) > grid.cell_size_m
        if far.any():
            pa = np.column_stack([asked[far], ground_z(asked[far]) + 2 * ROUTE_LIFT_M])
            plotter.add_points(pa, color="grey", point_size=10, render_points_as_spheres=True)
            for p, q in zip(pa, at[far]):
                plotter.add_mesh(pv.Line(p, q), color="grey", line_width=1)
    if drawn:
        plotter.add_legend(bcolor="white", face="line", loc="lower left", size=(0.4, 0.05 * (drawn + 1)))
    what = "G-PC" if cloud is not None else "grid cells"
    plotter.add_text(f"{FIELD} {version.name}: {what}, {len(plants)} plants, {len(routes)} routes", font_size=12,
                     color="black")


def render(name, view):
    plotter = pv.Plotter(off_screen=True, window_size=WINDOW)
    try:
        build_scene(plotter)
        if view == "top":
            plotter.view_xy()
        else:
            plotter.view_isometric()
        plotter.reset_camera()
        plotter.camera.zoom(1.3)
        path = FIGURES / f"{name}.png"
        plotter.screenshot(str(path))
    finally:
        plotter.close()
    print("saved", path)
    return path


# %% [markdown]
# ## Oblique and top views

# %%
render("map_oblique", "oblique")
render("map_top", "top")
