"""The CSV tables of a survey: one strict reader that names the line of every bad value.

Tables are small text files (timestamps, odometry, ground truth), so they are
read whole with the standard `csv` module. Line numbers are 1-based and count
the header, so "line 2" is the first row, as an editor shows it.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from pipeline.survey.problems import Problems

ColumnType = Literal["float", "int", "str"]
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_LINE_BREAK = re.compile(r"\r\n|\r|\n")  # the lines an editor shows; str.splitlines also breaks at \x0c, \x85, \u2028, ...


@dataclass
class Table:
    """The good rows of a CSV file, column by column."""

    path: Path
    lines: NDArray[np.int64]  # (N,) csv line of each row
    floats: dict[str, NDArray[np.float64]] = field(default_factory=dict)  # name -> (N,)
    ints: dict[str, NDArray[np.int64]] = field(default_factory=dict)  # name -> (N,)
    strs: dict[str, list[str | None]] = field(default_factory=dict)  # name -> N values (None: column absent)
    bad_rows: int = 0

    def __len__(self) -> int:
        return int(self.lines.shape[0])

    def has(self, column: str) -> bool:
        return column in self.floats or column in self.ints or column in self.strs

    def where(self, i: int) -> str:
        return f"line {int(self.lines[i])}"


def _spec_text(required: dict[str, ColumnType], optional: dict[str, ColumnType]) -> str:
    text = ",".join(required)
    for name in optional:
        text += f"[,{name}]"
    return text


def read_table(
    path: Path,
    required: dict[str, ColumnType],
    problems: Problems,
    optional: dict[str, ColumnType] | None = None,
) -> Table | None:
    """Read `path`; None when it cannot be read or its header is wrong (reported)."""
    optional = optional or {}
    expected = _spec_text(required, optional)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        problems.add(path, None, f"missing file (expected a CSV with header {expected})")
        return None
    except (OSError, UnicodeDecodeError) as exc:
        problems.add(path, None, f"cannot read CSV: {exc}")
        return None
    reader = csv.reader(_LINE_BREAK.split(text))
    rows: list[list[str]] = []
    try:
        rows.extend(reader)
    except csv.Error as exc:  # e.g. a cell over the csv module's field size limit
        problems.add(path, f"line {reader.line_num}", f"unreadable CSV: {exc}")
        return None
    if not rows or not [c for c in rows[0] if c.strip()]:
        problems.add(path, "line 1", f"empty file, expected header {expected}")
        return None
    header = [c.strip() for c in rows[0]]
    columns = {**required, **optional}
    header_ok = True
    for name in header:
        if name not in columns:
            problems.add(path, "line 1", f"unknown column '{name}' (expected {expected})")
            header_ok = False
    for name in required:
        if name not in header:
            problems.add(path, "line 1", f"missing column '{name}' (expected {expected})")
            header_ok = False
    if len(set(header)) != len(header):
        problems.add(path, "line 1", f"repeated column in header {','.join(header)}")
        header_ok = False
    if not header_ok:
        return None

    index = {name: header.index(name) for name in header}
    values: dict[str, list[object]] = {name: [] for name in columns}
    lines: list[int] = []
    bad = 0
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            problems.add(path, f"line {lineno}", f"{len(row)} values, the header has {len(header)}")
            bad += 1
            continue
        parsed: dict[str, object] = {}
        for name, kind in columns.items():
            if name not in index:
                parsed[name] = None
                continue
            raw = row[index[name]].strip()
            if kind == "str" and not raw and name in optional:
                parsed[name] = None
                continue
            value = _parse(raw, kind)
            if value is None:
                what = "an empty value" if not raw else f"'{raw}' is not a valid {kind}"
                problems.add(path, f"line {lineno}", f"column '{name}': {what}")
                break
            parsed[name] = value
        else:
            for name, value in parsed.items():
                values[name].append(value)
            lines.append(lineno)
            continue
        bad += 1

    table = Table(path=path, lines=np.asarray(lines, dtype=np.int64), bad_rows=bad)
    for name, kind in columns.items():
        if name not in index:
            if kind == "str":
                table.strs[name] = [None] * len(lines)
            continue
        if kind == "float":
            table.floats[name] = np.asarray(values[name], dtype=np.float64)
        elif kind == "int":
            table.ints[name] = np.asarray(values[name], dtype=np.int64)
        else:
            table.strs[name] = [None if v is None else str(v) for v in values[name]]
    return table


def _parse(raw: str, kind: ColumnType) -> object | None:
    if kind == "str":
        return raw if raw else None
    if kind == "int":
        try:
            number = int(raw)
        except ValueError:
            return None
        return number if _INT64_MIN <= number <= _INT64_MAX else None  # the table holds int64 columns
    try:
        value = float(raw)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def check_increasing(table: Table, column: str, problems: Problems, after: float | None = None) -> bool:
    """Report every row whose `column` is not strictly after the row before; True if none."""
    t = table.floats[column]
    ok = True
    if after is not None and len(t) and not t[0] > after:
        problems.add(table.path, table.where(0), f"{column}={float(t[0])!r} is not after the previous file's last {after!r}")
        ok = False
    for i in np.flatnonzero(np.diff(t) <= 0) + 1:
        problems.add(
            table.path,
            table.where(int(i)),
            f"{column}={float(t[i])!r} is not after {float(t[i - 1])!r} of {table.where(int(i) - 1)}: out of order",
        )
        ok = False
    return ok


def resolve_listed(media_dir: Path, csv_dir: Path, name: str) -> Path:
    """Where a file named in a CSV lives: beside the media (frames/x.jpg) or relative to the CSV."""
    first = media_dir / name
    if first.exists():
        return first
    second = csv_dir / name
    return second if second.exists() else first
