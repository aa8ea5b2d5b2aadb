"""GPX 1.1 reader: `<trkpt lat lon>` with `<ele>` and `<time>` (required), streamed with expat.

expat (the standard library's parser) gives the line of every track point, so
a point without `<time>` is reported where it is. Namespaces are ignored: GPX
1.0 files and files that prefix the GPX namespace read the same.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from xml.parsers import expat

from pipeline.survey.gnss import Fixes, valid_lat_lon
from pipeline.survey.problems import Problems


def _local(name: str) -> str:
    return name.rsplit(" ", 1)[-1].rsplit(":", 1)[-1]


def _utc_seconds(text: str) -> float:
    value = dt.datetime.fromisoformat(text.strip())
    if value.tzinfo is None:  # GPX times are UTC by the schema
        value = value.replace(tzinfo=dt.timezone.utc)
    return value.timestamp()


def read_gpx(path: Path, problems: Problems) -> Fixes:
    """Every `trkpt` of every `trk`/`trkseg` of `path`, in file order."""
    fixes = Fixes(path, "gpx")
    parser = expat.ParserCreate(namespace_separator=" ")
    state: dict[str, object] = {}
    text: list[str] = []
    points = 0

    def start(name: str, attrs: dict[str, str]) -> None:
        nonlocal points
        tag = _local(name)
        if tag == "trkpt":
            points += 1
            state.clear()
            state["line"] = parser.CurrentLineNumber
            state["lat"], state["lon"] = attrs.get("lat"), attrs.get("lon")
        text.clear()

    def chars(data: str) -> None:
        text.append(data)

    def end(name: str) -> None:
        tag = _local(name)
        if "line" not in state:
            return
        if tag in ("ele", "time"):
            state[tag] = "".join(text)
        elif tag == "trkpt":
            _point(path, state, fixes, problems)
            state.clear()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    try:
        with path.open("rb") as f:
            parser.ParseFile(f)
    except expat.ExpatError as exc:
        problems.add(path, f"line {exc.lineno}", f"unreadable GPX (XML): {expat.ErrorString(exc.code)}")
    except LookupError as exc:  # <?xml encoding="..."?> names an encoding Python does not know
        problems.add(path, "line 1", f"unreadable GPX (XML): {exc}")
    except OSError as exc:
        problems.add(path, None, f"cannot read: {exc}")
        return fixes
    if points == 0:
        problems.add(path, None, "GPX has no <trkpt> track points")
    return fixes


def _point(path: Path, state: dict[str, object], fixes: Fixes, problems: Problems) -> None:
    where = f"line {state['line']}"
    try:
        lat, lon = float(str(state["lat"])), float(str(state["lon"]))
    except (TypeError, ValueError):
        problems.add(path, where, f"trkpt lat={state['lat']!r} lon={state['lon']!r} are not numbers")
        return
    if not valid_lat_lon(path, where, lat, lon, problems):
        return
    if "time" not in state:
        problems.add(path, where, "trkpt has no <time>: GPX track points need a time")
        return
    try:
        t = _utc_seconds(str(state["time"]))
    except ValueError:
        problems.add(path, where, f"trkpt <time> {state['time']!r} is not an ISO 8601 time")
        return
    try:
        alt = float(str(state["ele"])) if "ele" in state else float("nan")
    except ValueError:
        problems.add(path, where, f"trkpt <ele> {state['ele']!r} is not a number")
        return
    fixes.append(t, lat, lon, alt, float("nan"), where)
