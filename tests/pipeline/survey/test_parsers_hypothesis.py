"""Property-based tests (hypothesis) of the survey's text parsers (issue 6, "Hardening").

NMEA, GPX, the CSV tables (track.csv, odometry, ground truth, frame and sweep
listings) and the YAML files (survey.yaml, rig.yaml, calibration.yaml) are fed
arbitrary text and bytes and structured mutations of valid files. The
properties:

- no input makes a reader raise anything but the project's own error: with a
  collecting sink a reader returns, with a raising sink it raises
  `SurveyInvalid` and nothing else, and the two sinks agree (a reader raises
  exactly when it would have reported a problem);
- every problem is one line that names the file it is about;
- valid inputs still parse: a generated GGA (or GPX track point, or CSV row)
  reads back its values (lat/lon within 1e-7 deg).

Every test is derandomized and bounded, so CI is reproducible and quick.
"""

from __future__ import annotations

import calendar
import datetime as dt
import string
from collections.abc import Callable
from functools import reduce
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.errors import FarmmapError
from pipeline.survey.gnss import read_track_csv
from pipeline.survey.gpx import read_gpx
from pipeline.survey.model import read_calibration, read_rig, read_survey_meta
from pipeline.survey.nmea import read_nmea
from pipeline.survey.problems import Problem, Problems, RaisingProblems, SurveyInvalid
from pipeline.survey.tables import read_table
from pipeline.survey.truth import read_ground_truth, read_odometry
from json_paths import json_paths  # tests/support

FAST = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
QUICK = settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

Reader = Callable[[Problems], object]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder per module; every example overwrites its own file names in it."""
    return tmp_path_factory.mktemp("hypothesis-parsers")


def check_problems(problems: list[Problem], names: Path) -> None:
    """Every problem is one line and names `names` (a file, or the folder its files are in)."""
    for p in problems:
        text = str(p)
        assert "\n" not in text and "\r" not in text, f"problem is not one line: {text!r}"
        assert p.file == names or names in p.file.parents, f"problem names {p.file}, not {names}: {text!r}"
        assert text.startswith(str(p.file)), text


def check_reader(read: Reader, names: Path) -> list[Problem]:
    """Run `read` with both sinks; only the project's error may leave it, and the sinks agree."""
    collected = Problems(max_per_file=10_000)
    read(collected)  # anything escaping here is a crash: validation would see it only through its guard
    found = collected.result()
    check_problems(found, names)
    try:
        read(RaisingProblems())
    except SurveyInvalid as exc:
        assert found, f"the raising sink raised {exc} but the collecting sink found no problem"
        check_problems(exc.problems, names)
        assert str(names) in str(exc)
    else:
        assert not found, f"the collecting sink found {found[:3]} but the raising sink did not raise"
    return found


# --- shared strategies ----------------------------------------------------------------

# Values that break naive parsers: empty, NaN, infinities, overflowing floats and ints, text.
WEIRD_NUMBERS = st.sampled_from(
    ["", " ", "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e400", "-1e400", "1e-400", "0x1A", "1_000", "+-1",
     "9" * 30, "-" + "9" * 30, "9" * 5000, "1" * 200_000, "1.2.3", "١٢٣", "１２", "\x00", "\ufeff1", "e", ".", "-"]
)
NUMBERS = st.one_of(
    st.integers(min_value=-(2**80), max_value=2**80).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    WEIRD_NUMBERS,
)
CELL_TEXT = st.text(alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters="\n\r"), max_size=12)


def _mutate_chars(text: str, data: st.DataObject) -> str:
    """One character-level mutation: flip, insert, delete or truncate."""
    if not text:
        return data.draw(st.text(max_size=20))
    i = data.draw(st.integers(0, len(text) - 1))
    op = data.draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
    c = data.draw(st.characters(blacklist_categories=["Cs"]))
    if op == "flip":
        return text[:i] + c + text[i + 1:]
    if op == "insert":
        return text[:i] + c + text[i:]
    if op == "delete":
        return text[:i] + text[i + 1:]
    return text[:i]


# --- NMEA -----------------------------------------------------------------------------


def nmea(body: str) -> str:
    return f"${body}*{reduce(lambda a, c: a ^ ord(c), body, 0):02X}"


def _ddmm(value: float, width: int) -> str:
    v = abs(value)
    d = int(v)
    return f"{d:0{width}d}{(v - d) * 60:011.8f}"  # 1e-8 minutes: ~2e-10 deg


@st.composite
def gga_epochs(draw: st.DrawFn) -> list[tuple[int, float, float, float, float]]:
    """(time of day in centiseconds, lat, lon, MSL altitude, geoid separation) of increasing epochs."""
    n = draw(st.integers(1, 8))
    tods = sorted(draw(st.sets(st.integers(0, 86_399_99), min_size=n, max_size=n)))
    out = []
    for tod in tods:
        lat = draw(st.floats(-89.999, 89.999))
        lon = draw(st.floats(-179.999, 179.999))
        msl = draw(st.floats(-400.0, 9000.0))
        sep = draw(st.floats(-100.0, 100.0))
        out.append((tod, lat, lon, round(msl, 3), round(sep, 3)))
    return out


def _hms(tod_cs: int) -> str:
    s, cs = divmod(tod_cs, 100)
    return f"{s // 3600:02d}{s // 60 % 60:02d}{s % 60:02d}.{cs:02d}"


def gga_line(tod: int, lat: float, lon: float, msl: float, sep: float, quality: int = 1) -> str:
    ns, ew = ("N" if lat >= 0 else "S"), ("E" if lon >= 0 else "W")
    return nmea(f"GPGGA,{_hms(tod)},{_ddmm(lat, 2)},{ns},{_ddmm(lon, 3)},{ew},{quality},12,0.8,{msl:.3f},M,{sep:.3f},M,,")


def rmc_line(tod: int, lat: float, lon: float, date: dt.date) -> str:
    ns, ew = ("N" if lat >= 0 else "S"), ("E" if lon >= 0 else "W")
    return nmea(f"GPRMC,{_hms(tod)},A,{_ddmm(lat, 2)},{ns},{_ddmm(lon, 3)},{ew},0.4,0.0,{date:%d%m%y},,,A")


def gst_line(tod: int) -> str:
    return nmea(f"GPGST,{_hms(tod)},0.9,0.6,0.4,0.0,0.5,0.5,1.0")


RMC_DATES = st.dates(min_value=dt.date(1980, 1, 1), max_value=dt.date(2079, 12, 31))


@FAST
@given(epochs=gga_epochs(), date=RMC_DATES, with_rmc=st.booleans(), crlf=st.booleans())
def test_valid_gga_round_trips(scratch: Path, epochs: list[tuple[int, float, float, float, float]], date: dt.date,
                               with_rmc: bool, crlf: bool) -> None:
    lines = []
    for tod, lat, lon, msl, sep in epochs:
        lines.append(gga_line(tod, lat, lon, msl, sep))
        if with_rmc:
            lines.append(rmc_line(tod, lat, lon, date))
        lines.append(gst_line(tod))
    path = scratch / "valid.nmea"
    path.write_text(("\r\n" if crlf else "\n").join(lines) + "\n", newline="")
    sink = Problems()
    fixes = read_nmea(path, sink, None if with_rmc else date)
    assert sink.result() == []
    assert len(fixes) == len(epochs)
    day = calendar.timegm(date.timetuple())
    for k, (tod, lat, lon, msl, sep) in enumerate(epochs):
        assert abs(fixes.lat[k] - lat) < 1e-7 and abs(fixes.lon[k] - lon) < 1e-7
        assert fixes.alt[k] == pytest.approx(msl + sep, abs=1e-6)
        assert fixes.t[k] == pytest.approx(day + tod / 100.0, abs=1e-6)
        assert fixes.h_acc_m[k] == pytest.approx(0.5)


def _valid_nmea_lines(epochs: list[tuple[int, float, float, float, float]], date: dt.date) -> list[str]:
    lines = []
    for tod, lat, lon, msl, sep in epochs:
        lines += [gga_line(tod, lat, lon, msl, sep), rmc_line(tod, lat, lon, date), gst_line(tod)]
    return lines


def _mutate_nmea_line(line: str, data: st.DataObject) -> str:
    op = data.draw(st.sampled_from(["chars", "checksum", "field", "drop-field", "add-field", "no-star", "kind"]))
    if op == "chars":
        return _mutate_chars(line, data)
    body = line[1:].partition("*")[0]
    if op == "checksum":
        return f"${body}*{data.draw(st.text(string.hexdigits + 'xyz ', max_size=4))}"
    if op == "no-star":
        return f"${body}"
    fields = body.split(",")
    i = data.draw(st.integers(0, len(fields) - 1))
    if op == "field":  # a bad value under a correct checksum, so that it reaches the field parsing
        fields[i] = data.draw(st.one_of(NUMBERS, st.sampled_from(["X", "n", "s", "E", "W"]), CELL_TEXT.map(lambda s: s.replace(",", "").replace("*", ""))))
    elif op == "drop-field":
        del fields[i:data.draw(st.integers(i, len(fields)))]
    elif op == "add-field":
        fields.insert(i, data.draw(NUMBERS))
    else:
        fields[0] = data.draw(st.sampled_from(["GPGGA", "GNGGA", "GGA", "GPRMC", "RMC", "GPGST", "GST", "", "GPGSV"]))
    return nmea(",".join(fields))


@FAST
@given(epochs=gga_epochs(), date=RMC_DATES, survey_date=st.one_of(st.none(), st.dates()), data=st.data())
@example(epochs=[(0, 1.0, 2.0, 0.0, 0.0)], date=dt.date(2024, 6, 1), survey_date=None, data=None).via("huge field")
def test_mutated_nmea_never_crashes(scratch: Path, epochs: list[tuple[int, float, float, float, float]], date: dt.date,
                                    survey_date: dt.date | None, data: st.DataObject | None) -> None:
    lines = _valid_nmea_lines(epochs, date)
    if data is None:  # the explicit example: a 200 000-digit latitude under a good checksum
        lines[0] = nmea(lines[0][1:].partition("*")[0].replace(",0100.", ",01" + "9" * 200_000 + "."))
    else:
        for _ in range(data.draw(st.integers(1, 4))):
            k = data.draw(st.integers(0, len(lines) - 1))
            op = data.draw(st.sampled_from(["mutate", "mutate", "mutate", "delete", "duplicate", "garbage", "swap"]))
            if op == "mutate":
                lines[k] = _mutate_nmea_line(lines[k], data)
            elif op == "delete" and len(lines) > 1:
                del lines[k]
            elif op == "duplicate":
                lines.insert(k, lines[k])
            elif op == "garbage":
                lines.insert(k, data.draw(st.text(max_size=60)))
            elif op == "swap":
                j = data.draw(st.integers(0, len(lines) - 1))
                lines[k], lines[j] = lines[j], lines[k]
    path = scratch / "mutated.nmea"
    path.write_bytes("\n".join(lines).encode("utf-8", "surrogatepass"))
    check_reader(lambda sink: read_nmea(path, sink, survey_date), path)


@FAST
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(lambda s: s.encode("utf-8", "surrogatepass"))),
       survey_date=st.one_of(st.none(), st.dates()))
def test_arbitrary_bytes_as_nmea(scratch: Path, raw: bytes, survey_date: dt.date | None) -> None:
    path = scratch / "random.nmea"
    path.write_bytes(raw)
    check_reader(lambda sink: read_nmea(path, sink, survey_date), path)


@QUICK
@given(epochs=gga_epochs(), survey_date=st.dates())
@example(epochs=[(86_000_00, 1.0, 2.0, 0.0, 0.0), (100, 1.0, 2.0, 0.0, 0.0)], survey_date=dt.date.max)
def test_gga_without_rmc_past_midnight(scratch: Path, epochs: list[tuple[int, float, float, float, float]],
                                       survey_date: dt.date) -> None:
    """GGA only, times of day wrapping past midnight: the date advances; the last date (9999-12-31) cannot."""
    lines = [gga_line(*e) for e in epochs] + [gga_line(*e) for e in epochs]  # the second pass is the next day
    path = scratch / "wrap.nmea"
    path.write_text("\n".join(lines) + "\n")
    found = check_reader(lambda sink: read_nmea(path, sink, survey_date), path)
    if survey_date < dt.date.max - dt.timedelta(days=2):
        assert found == []


@QUICK
@given(epochs=gga_epochs(), date=RMC_DATES, noise=st.text(max_size=30), data=st.data())
@example(epochs=[(0, 1.0, 2.0, 0.0, 0.0)], date=dt.date(2024, 6, 1), noise="GPGGA\x0c,1", data=None).via("form feed")
@example(epochs=[(0, 1.0, 2.0, 0.0, 0.0)], date=dt.date(2024, 6, 1), noise="\x1c\x1d\x1e\x0b", data=None).via("separators")
def test_nmea_problem_names_the_line_an_editor_shows(scratch: Path, epochs: list[tuple[int, float, float, float, float]],
                                                     date: dt.date, noise: str, data: st.DataObject | None) -> None:
    """A bad checksum on line k is reported as line k, whatever junk a line before it holds."""
    lines = _valid_nmea_lines(epochs, date)
    noise = noise.replace("\n", "").replace("\r", "")
    k = data.draw(st.integers(0, len(lines) - 1)) if data is not None else len(lines) - 1
    body = lines[k][1:].partition("*")[0]
    good = reduce(lambda a, c: a ^ ord(c), body, 0)
    lines[k] = f"${body}*{(good ^ 0x5A):02X}"
    lines.insert(0, "$" + noise if noise else "$")  # a broken line 1 (no checksum)
    path = scratch / "lines.nmea"
    path.write_bytes("\n".join(lines).encode("utf-8", "surrogatepass"))
    sink = Problems(max_per_file=10_000)
    read_nmea(path, sink, None)
    checksum_lines = [p.where for p in sink.result() if "checksum error" in p.message and p.where != "line 1"]
    assert checksum_lines == [f"line {k + 2}"]


# --- GPX ------------------------------------------------------------------------------

GPX_HEAD = '<?xml version="1.0" encoding="UTF-8"?>\n<gpx version="1.1" creator="t" xmlns="http://www.topografix.com/GPX/1/1">\n<trk><trkseg>\n'
GPX_TAIL = "</trkseg></trk>\n</gpx>\n"
GPX_TIMES = st.datetimes(min_value=dt.datetime(1970, 1, 2), max_value=dt.datetime(2100, 1, 1), timezones=st.just(dt.timezone.utc))


@st.composite
def gpx_points(draw: st.DrawFn) -> list[tuple[dt.datetime, float, float, float]]:
    n = draw(st.integers(1, 6))
    return [(draw(GPX_TIMES), draw(st.floats(-90, 90)), draw(st.floats(-180, 180)), draw(st.floats(-500, 9000))) for _ in range(n)]


def gpx_point(t: dt.datetime, lat: float, lon: float, ele: float) -> str:
    return f'<trkpt lat="{lat!r}" lon="{lon!r}"><ele>{ele!r}</ele><time>{t.isoformat().replace("+00:00", "Z")}</time></trkpt>\n'


@FAST
@given(points=gpx_points())
def test_valid_gpx_round_trips(scratch: Path, points: list[tuple[dt.datetime, float, float, float]]) -> None:
    path = scratch / "valid.gpx"
    path.write_text(GPX_HEAD + "".join(gpx_point(*p) for p in points) + GPX_TAIL)
    sink = Problems()
    fixes = read_gpx(path, sink)
    assert sink.result() == []
    assert len(fixes) == len(points)
    for k, (t, lat, lon, ele) in enumerate(points):
        assert abs(fixes.lat[k] - lat) < 1e-7 and abs(fixes.lon[k] - lon) < 1e-7
        assert fixes.alt[k] == ele and fixes.t[k] == pytest.approx(t.timestamp(), abs=1e-6)


ATTR_NAMES = st.sampled_from(["lat", "lon", "ele", "time", "x", "xmlns", "xmlns:g", "g:lat"])
XML_TEXT = st.text(alphabet=st.characters(blacklist_categories=["Cs", "Cc"]), max_size=20).map(
    lambda s: s.replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;"))
TIME_TEXT = st.one_of(
    st.datetimes(timezones=st.one_of(st.none(), st.timezones(), st.just(dt.timezone(dt.timedelta(hours=-23))))).map(dt.datetime.isoformat),
    st.sampled_from(["0001-01-01T00:00:00+01:00", "9999-12-31T23:59:59-01:00", "2024-02-30T00:00:00Z", "2024-06-01", "T12:00", "now"]),
    XML_TEXT,
)


@st.composite
def mutated_gpx(draw: st.DrawFn) -> str:
    pts = []
    for t, lat, lon, ele in draw(gpx_points()):
        attrs = {"lat": repr(lat), "lon": repr(lon)}
        for _ in range(draw(st.integers(0, 2))):
            name = draw(ATTR_NAMES)
            attrs[name] = draw(st.one_of(NUMBERS.filter(lambda s: "\x00" not in s and len(s) < 1000), XML_TEXT))
        for gone in draw(st.sets(st.sampled_from(["lat", "lon"]))):
            attrs.pop(gone, None)
        children = []
        if draw(st.booleans()):
            children.append(f"<ele>{draw(st.one_of(st.just(repr(ele)), NUMBERS.filter(lambda s: chr(0) not in s and len(s) < 1000), XML_TEXT))}</ele>")
        if draw(st.integers(0, 3)):
            children.append(f"<time>{draw(TIME_TEXT) if draw(st.booleans()) else t.isoformat()}</time>")
        if draw(st.booleans()):
            children.append(f"<{draw(st.sampled_from(['trkpt', 'ele', 'time', 'extensions', 'g:time']))}/>")
        attr_text = " ".join(f'{k}="{v}"' for k, v in attrs.items())
        pts.append(f"<trkpt {attr_text}>{''.join(draw(st.permutations(children)))}</trkpt>\n")
    text = GPX_HEAD + "".join(pts) + GPX_TAIL
    cut = draw(st.one_of(st.none(), st.integers(0, len(text))))
    if cut is not None:
        text = text[:cut]  # truncated XML
    if draw(st.booleans()):
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.text(max_size=5)) + text[i:]
    return text


@FAST
@given(text=mutated_gpx())
@example(text=GPX_HEAD + '<trkpt lat="1" lon="2"><time>0001-01-01T00:00:00+01:00</time></trkpt>' + GPX_TAIL)
@example(text=GPX_HEAD + '<trkpt lat="1" lon="2"><time>9999-12-31T23:59:59-01:00</time></trkpt>' + GPX_TAIL)
def test_mutated_gpx_never_crashes(scratch: Path, text: str) -> None:
    path = scratch / "mutated.gpx"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    check_reader(lambda sink: read_gpx(path, sink), path)


@FAST
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(lambda s: s.encode("utf-8", "surrogatepass"))))
@example(raw=b'<?xml version="1.0" encoding="x-unknown"?><gpx/>')
@example(raw=b"<gpx><trk><trkseg><trkpt lat='1' lon='2'>")
def test_arbitrary_bytes_as_gpx(scratch: Path, raw: bytes) -> None:
    path = scratch / "random.gpx"
    path.write_bytes(raw)
    check_reader(lambda sink: read_gpx(path, sink), path)


# --- CSV tables -----------------------------------------------------------------------

# (file name, header of the valid file, row of cell strategies, reader)
FLOAT_CELL = st.floats(allow_nan=False, allow_infinity=False).map(repr)
INT_CELL = st.integers(-(2**40), 2**40).map(str)
NAME_CELL = st.text(alphabet=string.ascii_letters + string.digits + "_-.", min_size=1, max_size=8)


def _table_reader(required: dict[str, Any], optional: dict[str, Any] | None = None) -> Callable[[Path, Problems], object]:
    return lambda path, sink: read_table(path, required, sink, optional)


CSV_KINDS: dict[str, tuple[str, list[st.SearchStrategy[str]], Callable[[Path, Problems], object]]] = {
    "track.csv": ("t,lat,lon,alt,h_acc_m", [FLOAT_CELL, st.floats(-90, 90).map(repr), st.floats(-180, 180).map(repr), FLOAT_CELL,
                                            st.floats(0, 100).map(repr)], read_track_csv),
    "odometry.csv": ("t,x,y,yaw_rad", [FLOAT_CELL] * 4, read_odometry),
    "run.csv": ("frame,t", [INT_CELL, FLOAT_CELL], _table_reader({"frame": "int", "t": "float"})),
    "frames.csv": ("file,t", [NAME_CELL, FLOAT_CELL], _table_reader({"file": "str", "t": "float"})),
    "sweeps.csv": ("t,file,sensor", [FLOAT_CELL, NAME_CELL, NAME_CELL], _table_reader({"t": "float", "file": "str"}, {"sensor": "str"})),
}


@st.composite
def csv_file(draw: st.DrawFn, mutate: bool) -> tuple[str, str, list[list[str]]]:
    kind = draw(st.sampled_from(sorted(CSV_KINDS)))
    header_text, cells, _ = CSV_KINDS[kind]
    header = header_text.split(",")
    rows = [[draw(c) for c in cells] for _ in range(draw(st.integers(0, 6)))]
    if mutate:
        for _ in range(draw(st.integers(1, 4))):
            op = draw(st.sampled_from(["missing-column", "extra-column", "cell", "cell", "row-length", "quote", "header-cell"]))
            if op == "missing-column" and header:
                j = draw(st.integers(0, len(header) - 1))
                del header[j]
                if draw(st.booleans()):
                    for r in rows:
                        del r[j:j + 1]
            elif op == "extra-column":
                header.append(draw(st.one_of(st.sampled_from(header_text.split(",")), NAME_CELL, st.just(""))))
                if draw(st.booleans()):
                    for r in rows:
                        r.append(draw(NUMBERS))
            elif op == "cell" and rows and rows[0]:
                r = draw(st.sampled_from(rows))
                if r:
                    r[draw(st.integers(0, len(r) - 1))] = draw(st.one_of(NUMBERS, CELL_TEXT))
            elif op == "row-length" and rows:
                r = draw(st.sampled_from(rows))
                if draw(st.booleans()):
                    r.extend(draw(st.lists(NUMBERS, max_size=2)))
                elif r:
                    r.pop()
            elif op == "quote" and rows:
                r = draw(st.sampled_from(rows))
                if r:
                    r[0] = '"' + r[0]
            elif op == "header-cell" and header:
                header[draw(st.integers(0, len(header) - 1))] = draw(CELL_TEXT)
    return kind, ",".join(header), rows


@FAST
@given(spec=csv_file(mutate=False), bom=st.booleans(), crlf=st.booleans())
def test_valid_csv_round_trips(scratch: Path, spec: tuple[str, str, list[list[str]]], bom: bool, crlf: bool) -> None:
    kind, header, rows = spec
    path = scratch / kind
    nl = "\r\n" if crlf else "\n"
    path.write_text(("\ufeff" if bom else "") + nl.join([header] + [",".join(r) for r in rows]) + nl, newline="")
    if kind in ("track.csv", "odometry.csv"):  # ordered or checked tables: only the generic table is compared here
        check_reader(lambda sink: CSV_KINDS[kind][2](path, sink), path)
        return
    sink = Problems()
    table = CSV_KINDS[kind][2](path, sink)
    assert sink.result() == [] and table is not None
    assert list(table.lines) == list(range(2, len(rows) + 2))  # type: ignore[attr-defined]
    for j, name in enumerate(header.split(",")):
        column = {**table.floats, **table.ints, **table.strs}[name]  # type: ignore[attr-defined]
        for i, r in enumerate(rows):
            expected: object = {"frame": int, "t": float}.get(name, str)(r[j])
            assert column[i] == expected


@FAST
@given(spec=csv_file(mutate=True), bom=st.booleans(), data=st.data())
@example(spec=("run.csv", "frame,t", [["99999999999999999999", "1.0"]]), bom=False, data=None).via("int64 overflow")
@example(spec=("frames.csv", "file,t", [["a" * 200_000, "1.0"]]), bom=False, data=None).via("csv field limit")
def test_mutated_csv_never_crashes(scratch: Path, spec: tuple[str, str, list[list[str]]], bom: bool, data: st.DataObject | None) -> None:
    kind, header, rows = spec
    text = ("\ufeff" if bom else "") + "\n".join([header] + [",".join(r) for r in rows]) + "\n"
    if data is not None and data.draw(st.booleans()):
        text = _mutate_chars(text, data)
    path = scratch / kind
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    check_reader(lambda sink: CSV_KINDS[kind][2](path, sink), path)


@FAST
@given(kind=st.sampled_from(sorted(CSV_KINDS)),
       raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass"))))
def test_arbitrary_bytes_as_csv(scratch: Path, kind: str, raw: bytes) -> None:
    path = scratch / kind
    path.write_bytes(raw)
    check_reader(lambda sink: CSV_KINDS[kind][2](path, sink), path)


CSV_FREE_TEXT = st.text(alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters='\n\r,"'), min_size=1, max_size=10)


@QUICK
@given(names=st.lists(CSV_FREE_TEXT.filter(str.strip), min_size=1, max_size=6), data=st.data())
@example(names=["a\u2028b", "c", "d"], data=None).via("unicode line separator in a cell")
@example(names=["a\x0cb", "c\x85", "d"], data=None).via("form feed and NEL in a cell")
def test_csv_problem_names_the_line_an_editor_shows(scratch: Path, names: list[str], data: st.DataObject | None) -> None:
    """A bad cell on row k is reported as line k + 1 (the header is line 1), whatever text the cells before hold."""
    k = data.draw(st.integers(0, len(names) - 1)) if data is not None else len(names) - 1
    rows = [f"{n},{'bad' if i == k else float(i)!r}" for i, n in enumerate(names)]
    path = scratch / "frames.csv"
    path.write_bytes("\n".join(["file,t", *rows]).encode("utf-8", "surrogatepass") + b"\n")
    sink = Problems(max_per_file=10_000)
    read_table(path, {"file": "str", "t": "float"}, sink)
    assert [p.where for p in sink.result()] == [f"line {k + 2}"]


@QUICK
@given(data=st.data())
def test_mutated_ground_truth_never_crashes(scratch: Path, data: st.DataObject) -> None:
    folder = scratch / "ground_truth"
    folder.mkdir(exist_ok=True)
    pose = [FLOAT_CELL] * 3 + [st.floats(-1, 1).map(repr)] * 4
    files = {
        "trajectory.csv": ("t,x,y,z,qw,qx,qy,qz", [FLOAT_CELL] + pose),
        "plants.csv": ("plant_id,x,y,radius_m,height_m,species", [NAME_CELL, FLOAT_CELL, FLOAT_CELL, st.floats(0, 2).map(repr), st.floats(0, 3).map(repr), NAME_CELL]),
        "stations.csv": ("name,x,y,heading_deg", [NAME_CELL] + [FLOAT_CELL] * 3),
        "queries.csv": ("file,x,y,z,qw,qx,qy,qz", [NAME_CELL] + pose),
    }
    for name, (header, cells) in files.items():
        rows = [",".join(data.draw(c) for c in cells) for _ in range(data.draw(st.integers(0, 4)))]
        text = "\n".join([header] + rows) + "\n"
        for _ in range(data.draw(st.integers(0, 3))):
            text = _mutate_chars(text, data)
        (folder / name).write_bytes(text.encode("utf-8", "surrogatepass"))
    check_reader(lambda sink: read_ground_truth(folder, sink, 1e-3), folder)


# --- YAML -----------------------------------------------------------------------------

YAML_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10**30), max_value=10**30), st.sampled_from([10**400, -(10**400)]),
    st.floats(), st.text(max_size=10), st.dates(), st.datetimes(),
)
YAML_VALUES = st.recursive(YAML_SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=10), st.dictionaries(st.one_of(st.text(max_size=8), st.integers(), st.none()), inner, max_size=4)),
    max_leaves=12)
# Raw text that YAML's resolvers turn into surprises: impossible dates, tags, anchors, tabs.
YAML_FRAGMENTS = st.sampled_from(
    ["2024-13-45", "2024-02-30", "2024-06-01 25:61:00", "!!python/object:os.system", "!!binary ===", "!!float x", "!!int x",
     "!!timestamp nope", "&a [*a]", "*nope", "\t", "{", "[", "? [a]\n: 1", "%YAML:1.0", "!!opencv-matrix", ".inf", ".nan",
     "0x_", "1" * 400, "1e400", "~", "---\n---", "... ", "'", '"\\x"', "<<: 1", "<<: *a"]
)


def survey_yaml_data() -> dict[str, Any]:
    return {"field": "test-field", "date": dt.date(2024, 6, 1), "platform": "p", "notes": "n",
            "camera": {"time_offset_s": 0.25}, "lidar": {"topics": ["/a", "/b"]}}


def rig_yaml_data() -> dict[str, Any]:
    return {"sensors": {"camera": {"frame": "camera", "translation": [0.4, 0.0, 1.2], "rpy_deg": [-90, 0, -90]},
                        "lidar": {"frame": "lidar", "topic": "/l", "translation": [0.0, 0.0, 1.5], "quaternion": [1.0, 0.0, 0.0, 0.0]}}}


def calibration_data() -> dict[str, Any]:
    return {"image_width": 640, "image_height": 480, "camera_matrix": [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
            "distortion_coefficients": [0.01, -0.02, 0.0, 0.0, 0.001]}


YAML_KINDS: dict[str, tuple[Callable[[], dict[str, Any]], Callable[[Path, Problems], object]]] = {
    "survey.yaml": (survey_yaml_data, read_survey_meta),
    "rig.yaml": (rig_yaml_data, read_rig),
    "calibration.yaml": (calibration_data, read_calibration),
}




@st.composite
def mutated_yaml(draw: st.DrawFn) -> tuple[str, str]:
    kind = draw(st.sampled_from(sorted(YAML_KINDS)))
    data = YAML_KINDS[kind][0]()
    for _ in range(draw(st.integers(1, 3))):
        target = draw(st.sampled_from(json_paths(data)))
        if not target:
            continue
        parent = data
        for step in target[:-1]:
            parent = parent[step]
        op = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if op == "replace":
            parent[target[-1]] = draw(YAML_VALUES)
        elif op == "delete":
            del parent[target[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(YAML_VALUES)
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=draw(st.booleans()))
    if draw(st.booleans()):  # splice in raw YAML text the dumper would never write
        lines = text.splitlines()
        i = draw(st.integers(0, len(lines)))
        lines.insert(i, draw(st.one_of(YAML_FRAGMENTS, YAML_FRAGMENTS.map(lambda f: "key: " + f), YAML_FRAGMENTS.map(lambda f: "  - " + f))))
        text = "\n".join(lines) + "\n"
    return kind, text


@FAST
@given(spec=mutated_yaml())
@example(spec=("survey.yaml", "field: test-field\ndate: 2024-13-45\n")).via("impossible date")
@example(spec=("calibration.yaml", "image_width: .inf\nimage_height: 480\ncamera_matrix: [1]\ndistortion_coefficients: [0,0,0,0]\n")).via("infinite width")
@example(spec=("calibration.yaml", f"image_width: 640\nimage_height: 480\ncamera_matrix: [{'9' * 400}]\ndistortion_coefficients: [0,0,0,0]\n")).via("huge int")
@example(spec=("rig.yaml", "[" * 600)).via("deep nesting")
def test_mutated_yaml_never_crashes(scratch: Path, spec: tuple[str, str]) -> None:
    kind, text = spec
    path = scratch / kind
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    check_reader(lambda sink: YAML_KINDS[kind][1](path, sink), path)


@FAST
@given(kind=st.sampled_from(sorted(YAML_KINDS)),
       raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass")),
                     st.lists(YAML_FRAGMENTS, max_size=4).map(lambda f: "\n".join(f).encode())))
@example(kind="calibration.yaml", raw=b"%YAML:1.0\n---\nimage_width: [\n")
@example(kind="calibration.yaml", raw=b"%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1, 2]\n")
def test_arbitrary_bytes_as_yaml(scratch: Path, kind: str, raw: bytes) -> None:
    path = scratch / kind
    path.write_bytes(raw)
    check_reader(lambda sink: YAML_KINDS[kind][1](path, sink), path)


@pytest.mark.parametrize("kind", sorted(YAML_KINDS))
def test_valid_yaml_still_parses(scratch: Path, kind: str) -> None:
    path = scratch / kind
    path.write_text(yaml.safe_dump(YAML_KINDS[kind][0](), sort_keys=False))
    sink = Problems()
    assert YAML_KINDS[kind][1](path, sink) is not None
    assert sink.result() == []


def test_project_errors_only() -> None:
    """The sinks raise the project's error, a FarmmapError the CLI prints as exit 2."""
    assert issubclass(SurveyInvalid, FarmmapError)
