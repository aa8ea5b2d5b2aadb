"""report.html of a map version (MAP_FORMAT.md): the figures people look at, in one self-contained file.

Three figures (matplotlib, Agg, embedded as PNG data URIs so the file opens
anywhere, offline):
- the occupancy grid in field ENU with the shortest routes between every pair of
  destinations (seed 000 Fig. 10 style), drawn on the finest grid;
- the plants at their centres, sized by radius and coloured by growth (height
  gained since first seen; the height itself when the version has one date);
- the localisation error of every query, per date, and its CDF.
Then the figures of metrics.json as tables. The inputs are typed data; the
publish step reads them from the staged version.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from stages.grid import OccupancyGrid, cell_centres


@dataclass(frozen=True)
class PlantGrowth:
    """One plant's track: its id, centre (field ENU) and (date, radius_m, height_m) per date seen, oldest first."""

    plant_id: str
    x: float
    y: float
    series: tuple[tuple[str, float, float], ...]

    @property
    def growth_m(self) -> float:
        """Height gained from its first to its last date (its height when seen once)."""
        return self.series[-1][2] - self.series[0][2] if len(self.series) > 1 else self.series[-1][2]


@dataclass(frozen=True)
class ReportInputs:
    title: str
    grid: OccupancyGrid | None = None
    destinations: Mapping[str, tuple[int, int]] = field(default_factory=dict)  # name -> (row, col) on `grid`
    routes: Sequence[tuple[str, str, Sequence[tuple[int, int]]]] = ()  # (from, to, cells)
    plants: Sequence[PlantGrowth] = ()
    query_errors_cm: Mapping[str, Sequence[float]] = field(default_factory=dict)  # date -> error per query (NaN: lost)
    metrics: Mapping[str, object] = field(default_factory=dict)


def _png(fig) -> str:  # noqa: ANN001 - a matplotlib Figure
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _grid_figure(grid: OccupancyGrid, destinations: Mapping[str, tuple[int, int]],
                 routes: Sequence[tuple[str, str, Sequence[tuple[int, int]]]]) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    rc = np.argwhere(np.ones((grid.rows, grid.cols), dtype=bool))
    xy = cell_centres(grid, rc)
    acc = grid.accessible[rc[:, 0], rc[:, 1]]
    ax.scatter(xy[~acc, 0], xy[~acc, 1], s=3, c="0.25", marker="s", linewidths=0, label="not accessible")
    ax.scatter(xy[acc, 0], xy[acc, 1], s=6, c="#7fbf7f", marker="s", linewidths=0, label="accessible")
    for a, b, cells in routes:
        p = cell_centres(grid, np.asarray(cells, dtype=np.int64).reshape(-1, 2))
        ax.plot(p[:, 0], p[:, 1], lw=1.5, label=f"{a} -> {b}")
    for name, (r, c) in destinations.items():
        p = cell_centres(grid, np.array([[r, c]]))[0]
        ax.plot(*p, "k*", ms=9)
        ax.annotate(name, p, textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"occupancy grid {grid.cell_size_m:g} m and shortest routes")
    ax.legend(fontsize=7, loc="best")
    return _png(fig)


def _plants_figure(plants: Sequence[PlantGrowth]) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    x, y = np.array([p.x for p in plants]), np.array([p.y for p in plants])
    g = np.array([p.growth_m for p in plants]) * 100.0
    r = np.array([p.series[-1][1] for p in plants])
    sc = ax.scatter(x, y, s=np.clip((r * 100.0) ** 2 / 4.0, 4, 400), c=g, cmap="viridis", edgecolors="k", linewidths=0.3)
    several = any(len(p.series) > 1 for p in plants)
    fig.colorbar(sc, ax=ax, label="height gained (cm)" if several else "height (cm)")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{len(plants)} plants, sized by radius, coloured by growth")
    return _png(fig)


def _errors_figure(errors: Mapping[str, Sequence[float]]) -> str:
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
    for date, e in sorted(errors.items()):
        e = np.asarray(e, dtype=np.float64)
        ax1.plot(np.arange(1, len(e) + 1), e, "o-", ms=3, label=date)
        ok = np.sort(e[np.isfinite(e)])
        if ok.size:
            ax2.step(ok, np.arange(1, ok.size + 1) / e.size, where="post", label=date)
    ax1.set_xlabel("query")
    ax1.set_ylabel("localisation error (cm)")
    ax1.set_title("error per query (gaps: not localised)")
    ax2.set_xlabel("localisation error (cm)")
    ax2.set_ylabel("fraction of queries")
    ax2.set_ylim(0, 1.02)
    ax2.set_title("CDF")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _png(fig)


def _table(rows: Mapping[str, object], prefix: str = "") -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for k, v in rows.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.extend(_table(v, name + "."))
        elif isinstance(v, float):
            out.append((name, f"{v:.4g}"))
        elif isinstance(v, (int, str, bool)) or v is None:
            out.append((name, str(v)))
    return out


def render_report(inputs: ReportInputs) -> str:
    """The report as one HTML string; a figure whose data is missing is left out with a line saying so."""
    import matplotlib

    matplotlib.use("Agg")
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(inputs.title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}td{padding:0 1em}"
             "img{max-width:100%}</style></head><body>", f"<h1>{html.escape(inputs.title)}</h1>"]

    def figure(heading: str, uri: str | None, missing: str) -> None:
        parts.append(f"<h2>{html.escape(heading)}</h2>")
        parts.append(f"<img alt='{html.escape(heading)}' src='{uri}'>" if uri else f"<p>{html.escape(missing)}</p>")

    figure("Grid and routes", _grid_figure(inputs.grid, inputs.destinations, inputs.routes) if inputs.grid else None,
           "no occupancy grid in this version")
    figure("Plants", _plants_figure(inputs.plants) if inputs.plants else None, "no plants in this version")
    has_errors = any(len(e) for e in inputs.query_errors_cm.values())
    figure("Localisation errors", _errors_figure(inputs.query_errors_cm) if has_errors else None,
           "no queries with ground truth in this version")
    parts.append("<h2>Figures (metrics.json)</h2><table>")
    parts.extend(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in _table(inputs.metrics))
    parts.append("</table></body></html>")
    return "\n".join(parts)


def figure_count(report_html: str) -> int:
    """How many figures a rendered report embeds (for checks and tests)."""
    return report_html.count("src='data:image/png;base64,")


__all__ = ["PlantGrowth", "ReportInputs", "figure_count", "render_report"]
