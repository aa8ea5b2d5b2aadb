"""Procedural albedo evaluated at ray hit points (vectorised, anti-aliased).

The soil must carry enough texture for SIFT at 640x480 from a camera ~1 m up
looking forward-down (the feature-based SLAM of seed 000 §II needs it), and
the same texture on every date so that maps of different dates can be matched.
Multi-octave value noise gives the soil's tone, tine marks give darker lines
along the rows, and cell-scattered stones give bright and dark blobs. Each
octave and each small detail fades to its mean once a pixel's footprint on the
ground is larger than half its wavelength, as a mip-map would: distant ground
does not shimmer from frame to frame.

Value noise reads lattice values from seeded tables through cv2.remap
(C++: bicubic for the large octaves, bilinear for the fine ones, BORDER_WRAP
for periodic tables), far cheaper than hashing every corner in numpy; each
octave has its own table, so the octaves never repeat together over a field.
Stones are one per lattice cell at most, read with a nearest look-up.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from stages.simulate.rng import stream

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
TABLE = 1024  # lattice table side: the finest octave repeats every 11 m, the others far beyond the field
# stone layers (cell m, density, r min m, r max m): clods, stones, a few larger stones
STONE_LAYERS = ((0.035, 0.5, 0.004, 0.011), (0.11, 0.38, 0.007, 0.026), (0.41, 0.15, 0.025, 0.07))
SOIL_OCTAVES = ((1.6, 0.24), (0.45, 0.20), (0.11, 0.22), (0.03, 0.18), (0.011, 0.14))  # (wavelength m, amplitude)


def _fade(footprint: F32, wavelength: float) -> F32:
    """1 while a pixel is under a quarter wavelength, 0 beyond half a wavelength."""
    return np.clip(2.0 - (4.0 / wavelength) * footprint, 0.0, 1.0)


def _lattice(g: F32) -> F32:
    """Lattice coordinates folded into one table period when they would overflow remap's 16-bit cells."""
    return np.mod(g, np.float32(TABLE)) if np.abs(g).max(initial=0.0) > 30000 else g


def _remap(table: NDArray, gx: F32, gy: F32, interp: int, border: int = cv2.BORDER_WRAP,
           value: float = 0.0) -> NDArray:
    """Sample `table` (H, W[, C]) at float lattice coordinates (N,) with cv2.remap (C++, SIMD).

    remap wants 2-D maps narrower than 32767, so the points are laid out in
    rows of 1024; BORDER_WRAP makes every table periodic.
    """
    n = len(gx)
    rows = max(-(-n // 1024), 1)
    if n == rows * 1024:  # a whole frame (640x480 = 300 rows): no copy
        mx, my = np.ascontiguousarray(gx, np.float32), np.ascontiguousarray(gy, np.float32)
    else:
        mx, my = np.zeros(rows * 1024, np.float32), np.zeros(rows * 1024, np.float32)
        mx[:n], my[:n] = gx, gy
    out = cv2.remap(table, mx.reshape(rows, 1024), my.reshape(rows, 1024), interp,
                    borderMode=border, borderValue=value)
    return out.reshape(rows * 1024, *table.shape[2:])[:n]


class ValueNoise:
    """Seeded lattice tables; `value_noise` is smooth noise in [-1, 1] (bicubic, or bilinear when fine)."""

    def __init__(self, seed: int, name: str, tables: int) -> None:
        rng = stream(seed, name)
        self.tables = [rng.uniform(-1.0, 1.0, (TABLE, TABLE)).astype(np.float32) for _ in range(tables)]
        # python floats: a numpy float64 scalar would promote the float32 coordinate arrays
        self.offsets = [(float(a), float(b)) for a, b in rng.uniform(0, TABLE, (tables, 2))]  # decorrelate lattices

    def value_noise(self, x: F32, y: F32, wavelength: float, table: int, cubic: bool | None = None) -> F32:
        """Noise at points (N,) (any shape) with lattice spacing `wavelength` metres, from table `table`."""
        shape = np.shape(x)
        ox, oy = self.offsets[table]
        gx = np.ravel(x).astype(np.float32) * np.float32(1.0 / wavelength) + np.float32(ox)
        gy = np.ravel(y).astype(np.float32) * np.float32(1.0 / wavelength) + np.float32(oy)
        # bicubic keeps the large octaves free of the bilinear lattice's creases; fine ones need no more
        interp = cv2.INTER_CUBIC if (wavelength >= 0.1 if cubic is None else cubic) else cv2.INTER_LINEAR
        return _remap(self.tables[table], _lattice(gx), _lattice(gy), interp).reshape(shape)


class Textures(ValueNoise):
    """The albedo functions of every procedural material, over seeded tables."""

    def __init__(self, seed: int) -> None:
        super().__init__(seed, "texture", len(SOIL_OCTAVES) + 1)
        rng = stream(seed, "stones")
        # per layer and lattice cell: (centre x, centre y, radius or 0 if no stone, brightness) (T, T, 4)
        self.stones = []
        for cell, density, rmin, rmax in STONE_LAYERS:
            rec = rng.random((TABLE, TABLE, 4), np.float32)
            margin = 1.05 * rmax / cell  # each stone stays inside its cell: no neighbour look-ups
            rec[..., :2] = margin + (1 - 2 * margin) * rec[..., :2]
            present = rng.random((TABLE, TABLE), np.float32) < density
            rec[..., 2] = np.where(present, (rmin + (rmax - rmin) * rec[..., 2]) / cell, 0.0)
            self.stones.append(rec)
        self.stone_offsets = [(float(a), float(b)) for a, b in rng.uniform(0, TABLE, (len(STONE_LAYERS), 2))]

    def _stones(self, x: F32, y: F32, footprint: F32, layer: int) -> tuple[F32, F32]:
        """(coverage in [0, 1], brightness in [0, 1]) (N,) of one layer of round stones (or clods).

        One nearest look-up returns the record of the cell holding each point;
        the edge is blurred over one pixel footprint and stones smaller than a
        pixel fade by their area (a box filter): no shimmer far away.
        """
        cell = STONE_LAYERS[layer][0]
        ox, oy = self.stone_offsets[layer]
        gx = _lattice(x.astype(np.float32) * np.float32(1.0 / cell) + np.float32(ox))
        gy = _lattice(y.astype(np.float32) * np.float32(1.0 / cell) + np.float32(oy))
        cx, cy = np.floor(gx), np.floor(gy)
        rec = _remap(self.stones[layer], cx, cy, cv2.INTER_NEAREST)  # (N, 4), at the cell's integer corner
        dx = gx - cx - rec[:, 0]
        dy = gy - cy - rec[:, 1]
        r = rec[:, 2]
        fp = footprint * np.float32(1.0 / cell)  # in cell units
        d = np.sqrt(dx * dx + dy * dy)
        cover = np.clip((r - d) / np.maximum(fp, np.float32(0.002 / cell)) + 0.5, 0.0, 1.0)
        cover *= np.minimum(np.float32(1.0), np.float32(2.5) * r * r / (fp * fp + np.float32(1e-9)))
        relief = 1.0 + 0.3 * np.clip(dx / (r + np.float32(1e-6)), -1.0, 1.0)  # lit on the sunward (+x) side
        return cover, rec[:, 3] * relief

    def soil(self, x: F32, y: F32, footprint: F32, field_box: tuple[float, float, float, float],
             ditch: F32, moisture: float, row: int = 0) -> F32:
        """Soil albedo, planar (3, N), at ground points; `ditch` (N,) in [0, 1] marks the ditch floor.

        Composed per channel on contiguous (N,) arrays: (N, 3) temporaries cost. When the points are
        an image's pixels (rows of `row` > 0), a fine detail is evaluated only from the first row where some
        pixel is small enough to show it: the ground recedes upwards, the rows above get nothing from it.
        """
        f32 = np.float32
        n_pts = len(x)

        def rows_from(limit: float) -> slice:
            if row <= 0:
                return slice(0, n_pts)
            need = footprint < f32(limit)
            return slice((int(np.argmax(need)) // row) * row if need.any() else n_pts, n_pts)

        tone = np.ones(n_pts, np.float32)
        coarse = self.value_noise(x, y, SOIL_OCTAVES[0][0], 0)
        tone += f32(SOIL_OCTAVES[0][1]) * _fade(footprint, SOIL_OCTAVES[0][0]) * coarse
        for k, (wl, amp) in enumerate(SOIL_OCTAVES[1:], start=1):
            sl = rows_from(wl / 2)  # _fade is 0 beyond half a wavelength
            if sl.start < n_pts:
                tone[sl] += (f32(amp) * _fade(footprint[sl], wl)) * self.value_noise(x[sl], y[sl], wl, k)
        # tine marks along the rows, broken and wobbly, only inside the cultivated rectangle
        x0, x1, y0, y1 = field_box
        period, width = 0.22, 0.012
        sl = rows_from(2 * width)
        xs, ys, cs = x[sl], y[sl], coarse[sl]
        inside = (xs > x0) & (xs < x1) & (ys > y0) & (ys < y1)
        dist = np.abs(np.mod((ys + f32(0.04) * cs) * f32(1 / period), f32(1.0)) - f32(0.5)) * f32(period / width)
        bump = np.maximum(1.0 - dist * dist, 0.0)
        lines = bump * bump * _fade(footprint[sl], 4 * width) * np.clip(0.3 + cs, 0, 1)
        tone[sl] *= np.where(inside, 1.0 - 0.25 * lines, 1.0)
        tone *= f32(moisture)
        # clods: lumps of the same soil, lit or in their own shade (a clod 15x smaller than a pixel is gone)
        sl = rows_from(15 * STONE_LAYERS[0][3])
        cover, bright = self._stones(x[sl], y[sl], footprint[sl], 0)
        tone[sl] *= 1.0 + cover * np.where(bright > 0.5, f32(0.45), f32(-0.4))
        # stones: grey, pale or dark, drawn over the soil (`keep` is the soil left visible)
        keep = np.ones(n_pts, np.float32)
        grey = np.zeros(n_pts, np.float32)
        for layer, pale_frac in ((1, 0.35), (2, 0.5)):
            sl = rows_from(15 * STONE_LAYERS[layer][3])
            cover, bright = self._stones(x[sl], y[sl], footprint[sl], layer)
            g = np.where(bright > f32(1 - pale_frac), 0.45 + 0.3 * bright, 0.12 + 0.12 * bright)
            grey[sl] = grey[sl] * (1.0 - cover) + cover * g
            keep[sl] *= 1.0 - cover
        wet = 1.0 - ditch  # the ditch is wet and weedy: darker, greener
        soil = tone * keep
        red = f32(0.03) * coarse  # redder and greyer patches of soil
        out = np.empty((3, n_pts), np.float32)
        out[0] = (0.39 + red) * soil * (wet + 0.55 * ditch) + 1.04 * grey
        out[1] = (0.29 + f32(0.3) * red) * soil * (wet + 0.75 * ditch) + grey
        out[2] = (0.19 - f32(0.3) * red) * soil * (wet + 0.50 * ditch) + 0.92 * grey
        return out

    def wall(self, p: F64, footprint: F32) -> F32:
        """Shed walls (N, 3): vertical boards with gaps and grain, weathered red."""
        u, z = p[:, 0] + p[:, 1], p[:, 2]
        t = len(SOIL_OCTAVES)
        board = np.floor(u / 0.14)
        var = self.value_noise(board + 0.5, np.full_like(board, 0.5), 1.0, t)
        gap = (np.mod(u / 0.14, 1.0) < 0.07) * _fade(footprint, 0.04)
        grain = self.value_noise(u * 6.0, z, 0.25, t) * _fade(footprint, 0.04)
        base = np.array([0.42, 0.11, 0.08], np.float32) * (1.0 + 0.15 * var + 0.12 * grain)[:, None]
        dirt = np.clip(0.6 - z / 0.8, 0.0, 1.0)[:, None] * np.array([-0.08, 0.02, 0.03])  # splashed soil
        return (base * (1.0 - 0.7 * gap)[:, None] + dirt).astype(np.float32)

    def roof(self, p: F64, footprint: F64) -> F32:
        """Corrugated grey metal roof (N, 3)."""
        ribs = 0.5 + 0.5 * np.cos(2 * np.pi * p[:, 0] / 0.08) * _fade(footprint, 0.08)
        rust = 0.5 + 0.5 * self.value_noise(p[:, 0], p[:, 1], 0.6, 3)
        g = 0.42 + 0.12 * ribs
        return np.stack([g + 0.08 * rust, g + 0.02 * rust, g - 0.04 * rust], 1).astype(np.float32)

    def post(self, p: F64) -> F32:
        """Marker posts (N, 3): orange and white bands every 0.2 m."""
        band = np.mod(np.floor(p[:, 2] / 0.2), 2.0)[:, None]
        return (band * np.array([0.75, 0.72, 0.68]) + (1 - band) * np.array([0.80, 0.30, 0.05])).astype(np.float32)

    def leaf(self, p: F64, base: F32, footprint: F64) -> F32:
        """Leaf mottling (N, 3) over each triangle's albedo."""
        n = self.value_noise(p[:, 0] + 0.7 * p[:, 2], p[:, 1] - 0.7 * p[:, 2], 0.03, 2)
        return (base * (1.0 + 0.22 * n * _fade(footprint, 0.03))[:, None]).astype(np.float32)
