"""NMEA 0183 reader: GGA fixes, the UTC date from RMC, accuracy from GST.

Every sentence's `*hh` checksum (XOR of the bytes between `$` and `*`) is
verified; a bad or missing one is an error that names the line. Fixes of
quality 0 ("no fix") are dropped and counted. A GGA carries only the time of
day: its date is the date of the RMC of the same epoch, else of the nearest
RMC with midnight roll-over handled, else (a file without RMC) the survey
date, advanced by a day where the time of day wraps. Altitude is ellipsoidal: GGA's mean-sea-level altitude plus its geoid
separation.
"""

from __future__ import annotations

import calendar
import datetime as dt
import re
from dataclasses import dataclass
from functools import reduce
from pathlib import Path

from pipeline.survey.gnss import Fixes, valid_lat_lon
from pipeline.survey.problems import Problems

_HALF_DAY = 43200.0
_LINE_BREAK = re.compile(r"\r\n|\r|\n")  # not str.splitlines: \x0b, \x0c, \x1c-\x1e would shift the line numbers


@dataclass
class _Gga:
    line: int
    time: str
    tod: float
    lat: float
    lon: float
    alt: float


def _checksum(body: str) -> int:
    return reduce(lambda a, c: a ^ ord(c), body, 0)


def _tod(text: str) -> float:
    """hhmmss[.ss] -> seconds of the day."""
    if len(text) < 6:
        raise ValueError(f"time '{text}' is not hhmmss.ss")
    h, m, s = int(text[0:2]), int(text[2:4]), float(text[4:])
    if not (0 <= h < 24 and 0 <= m < 60 and 0 <= s < 61):
        raise ValueError(f"time '{text}' is not hhmmss.ss")
    return h * 3600.0 + m * 60.0 + s


def _degrees(value: str, hemi: str, width: int) -> float:
    """ddmm.mmmm (width 2) or dddmm.mmmm (width 3) and N/S/E/W -> signed degrees."""
    if hemi not in ("N", "S", "E", "W"):
        raise ValueError(f"hemisphere '{hemi}' is not N, S, E or W")
    deg = float(value[:width]) + float(value[width:]) / 60.0
    return -deg if hemi in ("S", "W") else deg


def _date(text: str) -> dt.date:
    if len(text) != 6:
        raise ValueError(f"date '{text}' is not ddmmyy")
    yy = int(text[4:6])
    return dt.date(2000 + yy if yy < 80 else 1900 + yy, int(text[2:4]), int(text[0:2]))


def _epoch(date: dt.date) -> float:
    return float(calendar.timegm(date.timetuple()))


def read_nmea(path: Path, problems: Problems, survey_date: dt.date | None = None) -> Fixes:
    """The GGA fixes of `path` as UTC epoch seconds; every broken sentence reported with its line."""
    fixes = Fixes(path, "nmea")
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        problems.add(path, None, f"cannot read: {exc}")
        return fixes
    ggas: list[_Gga] = []
    rmc_dates: list[tuple[int, float, dt.date]] = []  # (line, time of day, date) in file order
    rmc_by_time: dict[str, dt.date] = {}
    gst_sigma: dict[str, float] = {}
    for lineno, raw in enumerate(_LINE_BREAK.split(text), start=1):
        line = raw.strip()
        if not line:
            continue
        where = f"line {lineno}"
        if line[0] not in "$!":
            problems.add(path, where, f"not an NMEA sentence (does not start with $): {line[:40]!r}")
            continue
        body, star, given = line[1:].partition("*")
        if not star:
            problems.add(path, where, "NMEA sentence has no *checksum")
            continue
        try:
            ok = int(given[:2], 16) == _checksum(body) and len(given.strip()) == 2
        except ValueError:
            ok = False
        if not ok:
            problems.add(path, where, f"NMEA checksum error: *{given} but the sentence sums to *{_checksum(body):02X}")
            continue
        fields = body.split(",")
        kind = fields[0][-3:]
        try:
            if kind == "GGA":
                if len(fields) < 12:
                    raise ValueError(f"GGA has {len(fields)} fields, expected at least 12")
                quality = int(fields[6] or 0)
                if quality == 0 or not fields[2]:
                    fixes.dropped_no_fix += 1
                    continue
                lat, lon = _degrees(fields[2], fields[3], 2), _degrees(fields[4], fields[5], 3)
                alt = float(fields[9]) + (float(fields[11]) if fields[11] else 0.0)
                ggas.append(_Gga(lineno, fields[1], _tod(fields[1]), lat, lon, alt))
            elif kind == "RMC":
                if len(fields) < 10:
                    raise ValueError(f"RMC has {len(fields)} fields, expected at least 10")
                if fields[1] and fields[9]:
                    rmc_date = _date(fields[9])
                    rmc_dates.append((lineno, _tod(fields[1]), rmc_date))
                    rmc_by_time[fields[1]] = rmc_date
            elif kind == "GST" and len(fields) >= 8 and fields[6] and fields[7]:
                gst_sigma[fields[1]] = ((float(fields[6]) ** 2 + float(fields[7]) ** 2) / 2.0) ** 0.5
        except ValueError as exc:
            problems.add(path, where, f"bad {kind} sentence: {exc}")
    if ggas and not rmc_dates and survey_date is None:
        problems.add(path, None, "no RMC sentence gives the date of the GGA fixes")
        return fixes
    rmc_i = -1
    date: dt.date | None
    fallback, last_tod = survey_date, None
    for g in ggas:
        if last_tod is not None and g.tod < last_tod - _HALF_DAY and fallback is not None:
            try:
                fallback += dt.timedelta(days=1)  # no RMC: a GGA file passing midnight
            except OverflowError:  # survey date 9999-12-31
                problems.add(path, f"line {g.line}", f"time of day passes midnight after {fallback}, the last date there is")
                return fixes
        last_tod = g.tod
        while rmc_i + 1 < len(rmc_dates) and rmc_dates[rmc_i + 1][0] < g.line:
            rmc_i += 1
        date = rmc_by_time.get(g.time)
        if date is None and rmc_i >= 0:
            _, tod, date = rmc_dates[rmc_i]
            if g.tod < tod - _HALF_DAY:  # passed midnight since that RMC
                date += dt.timedelta(days=1)
        elif date is None and rmc_dates:
            _, tod, date = rmc_dates[0]
            if g.tod > tod + _HALF_DAY:  # before the midnight that the first RMC follows
                date -= dt.timedelta(days=1)
        elif date is None:
            date = fallback
        assert date is not None  # no RMC and no survey date returned above
        where = f"line {g.line}"
        if valid_lat_lon(path, where, g.lat, g.lon, problems):
            fixes.append(_epoch(date) + g.tod, g.lat, g.lon, g.alt, gst_sigma.get(g.time, float("nan")), where)
    return fixes
