"""EXIF GPS of an image-folder camera as a GNSS source (Pillow's GPS IFD, tag 0x8825).

Used when a survey has no gnss/ folder. The time of each fix is the image's
time from frames.csv (offset applied), not the EXIF GPS time stamp: the
frames.csv clock is the survey clock. Images without GPS tags are skipped and
counted; `GPSHPositioningError` (metres), where given, is the accuracy.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.survey.gnss import Fixes, valid_lat_lon
from pipeline.survey.problems import Problems

GPS_IFD = 0x8825
_LAT_REF, _LAT, _LON_REF, _LON, _ALT_REF, _ALT, _H_ERROR = 1, 2, 3, 4, 5, 6, 31


def _dms(value: object) -> float:
    d, m, s = (float(v) for v in value)  # type: ignore[attr-defined]
    return d + m / 60.0 + s / 3600.0


def _text(value: object) -> str:
    if isinstance(value, bytes):
        value = value.decode("ascii", errors="replace")
    return str(value).strip("\x00 ").upper()


def read_exif_gnss(images: list[tuple[Path, float]], problems: Problems) -> Fixes:
    """Fixes from the EXIF GPS of `images` ((path, t) in frames.csv order)."""
    from PIL import Image

    fixes = Fixes(images[0][0].parent if images else Path("."), "exif")
    for i, (path, t) in enumerate(images):
        if not path.is_file():
            continue  # reported by the camera reader
        try:
            with Image.open(path) as im:
                gps = dict(im.getexif().get_ifd(GPS_IFD))
        except (OSError, ValueError) as exc:
            problems.add(path, f"frame {i}", f"cannot read EXIF: {exc}")
            continue
        if _LAT not in gps or _LON not in gps:
            fixes.dropped_no_fix += 1
            continue
        try:
            lat = _dms(gps[_LAT]) * (-1.0 if _text(gps.get(_LAT_REF, "N")) == "S" else 1.0)
            lon = _dms(gps[_LON]) * (-1.0 if _text(gps.get(_LON_REF, "E")) == "W" else 1.0)
            alt = float(gps[_ALT]) if _ALT in gps else float("nan")
            ref = gps.get(_ALT_REF, 0)
            if (ref[0] if isinstance(ref, bytes) and ref else ref) == 1:  # 1: below sea level
                alt = -alt
            h_acc = float(gps[_H_ERROR]) if _H_ERROR in gps else float("nan")
        except (TypeError, ValueError, ZeroDivisionError) as exc:
            problems.add(path, f"frame {i}", f"bad EXIF GPS tags: {exc}")
            continue
        where = f"frame {i}"
        if valid_lat_lon(path, where, lat, lon, problems):
            fixes.append(t, lat, lon, alt, h_acc, f"{where} ({path.name})")
    return fixes
