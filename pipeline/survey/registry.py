"""The explicit registry of survey readers: format name -> reader (CONVENTIONS.md §9).

No discovery: `layout.find_layout` names each source's format from its file
name, and the survey picks the reader from these dicts. A new format is one
reader plus one line here (and one suffix in layout.py).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from pathlib import Path
from typing import Final

from pipeline.survey.bags import BagFile
from pipeline.survey.camera import ImageFolderCamera, VideoCamera
from pipeline.survey.clouds import CloudReader, read_las_cloud, read_open3d_cloud
from pipeline.survey.exif import read_exif_gnss
from pipeline.survey.gnss import Fixes, read_track_csv
from pipeline.survey.gpx import read_gpx
from pipeline.survey.nmea import read_nmea
from pipeline.survey.problems import Problems

GnssFileReader = Callable[[Path, Problems, dt.date | None], Fixes]

CAMERA_READERS: Final[dict[str, type[VideoCamera] | type[ImageFolderCamera]]] = {
    "video": VideoCamera,  # camera/<name>.mp4|.avi|.mkv + <name>.csv, PyAV
    "image-folder": ImageFolderCamera,  # camera/frames/*.jpg|*.png + frames.csv, Pillow
}

GNSS_FILE_READERS: Final[dict[str, GnssFileReader]] = {
    "nmea": read_nmea,  # gnss/*.nmea, GGA + RMC (+ GST)
    "gpx": lambda path, problems, _date: read_gpx(path, problems),  # gnss/*.gpx, GPX 1.1 trkpt
    "track-csv": lambda path, problems, _date: read_track_csv(path, problems),  # gnss/track.csv
}

BAG_READERS: Final[dict[str, type[BagFile]]] = {
    "rosbag1": BagFile,  # lidar/*.bag, rosbags AnyReader
    "rosbag2": BagFile,  # lidar/<bag>/metadata.yaml + .db3|.mcap, rosbags AnyReader
}

CLOUD_READERS: Final[dict[str, CloudReader]] = {
    "pcd": read_open3d_cloud,
    "ply": read_open3d_cloud,
    "las": read_las_cloud,
    "laz": read_las_cloud,
}

# The EXIF GPS of an image folder and the NavSatFix topics of a bag are GNSS sources
# without files of their own; they are read by `read_exif_gnss` and `BagLidar.read_fixes`.
READERS: Final[dict[str, object]] = {
    **CAMERA_READERS,
    **BAG_READERS,
    **CLOUD_READERS,
    **GNSS_FILE_READERS,
    "exif": read_exif_gnss,
}
