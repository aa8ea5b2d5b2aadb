"""Writing a survey folder (SURVEY_FORMAT.md): the simulator's product.

The survey is written under a hidden temporary name beside its final place,
renamed into place when every file is closed, and READY is created last, in
the final folder: a watcher of `<field>/<date>/READY` never sees a
half-written survey. Video frames are streamed into the encoder and bag
messages into the bag as they are produced; nothing holds a whole survey.
Every text file is formatted with fixed precision so that a seed gives the
same bytes on every run.
"""

from __future__ import annotations

import datetime as dt
import os
import shutil
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.typesys import Stores, get_typestore

from pipeline.errors import FarmmapError

TYPESTORE = get_typestore(Stores.ROS1_NOETIC)


class SurveyWriter:
    """A survey folder being written: files go to a temporary folder until `finish`."""

    def __init__(self, out_root: Path, field: str, date: dt.date) -> None:
        self.final = Path(out_root) / field / date.isoformat()
        self.tmp = self.final.parent / f".{date.isoformat()}.partial-{os.getpid()}"
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True)

    def path(self, rel: str) -> Path:
        p = self.tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def text(self, rel: str, content: str) -> None:
        self.path(rel).write_text(content, encoding="utf-8", newline="\n")

    def binary(self, rel: str, content: bytes) -> None:
        self.path(rel).write_bytes(content)

    def csv(self, rel: str, header: str, columns: list[NDArray | list], formats: list[str]) -> None:
        """A CSV with one header line and rows formatted per column (`formats`: %-style)."""
        n = len(columns[0]) if columns else 0
        with self.path(rel).open("w", encoding="utf-8", newline="\n") as f:
            f.write(header + "\n")
            for i in range(n):
                f.write(",".join(fmt % col[i] for fmt, col in zip(formats, columns)) + "\n")

    def finish(self) -> Path:
        """Move the survey into place (replacing an older one), then write READY."""
        old = None
        if self.final.exists():
            old = self.final.parent / f".{self.final.name}.old-{os.getpid()}"
            os.replace(self.final, old)
        os.replace(self.tmp, self.final)
        (self.final / "READY").touch()
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.final

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


class VideoWriter:
    """An mp4 (h264 or mpeg4, yuv420p) fed one RGB frame at a time."""

    def __init__(self, path: Path, fps: float, width: int, height: int, codec: str, crf: int) -> None:
        self.container = av.open(str(path), mode="w", format="mp4")
        name = "libx264" if codec == "h264" else "mpeg4"
        rate = Fraction(fps).limit_denominator(1000)
        self.stream = self.container.add_stream(name, rate=rate)
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, "yuv420p"
        self.stream.time_base = Fraction(1, 1) / rate
        # one encoder thread: x264's output depends on its thread count, and auto would follow the machine
        self.stream.codec_context.thread_count = 1
        if name == "libx264":
            self.stream.options = {"crf": str(crf), "preset": "veryfast", "threads": "1"}
        else:
            self.stream.codec_context.bit_rate = 4_000_000
        self.count = 0

    def write(self, rgb: NDArray[np.uint8]) -> None:
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.count
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.count += 1

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


def _header(stamp_ns: int, frame_id: str, seq: int):
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    return Header(seq=seq, stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                  frame_id=frame_id)


def cloud_message(stamp_ns: int, frame_id: str, seq: int, xyz: NDArray[np.float32], dt: NDArray[np.float32]) -> bytes:
    """A serialised ROS 1 sensor_msgs/PointCloud2 with fields x, y, z, t (float32, t since sweep start)."""
    PointCloud2 = TYPESTORE.types["sensor_msgs/msg/PointCloud2"]
    PointField = TYPESTORE.types["sensor_msgs/msg/PointField"]
    n = len(xyz)
    rec = np.empty((n, 4), "<f4")
    rec[:, :3], rec[:, 3] = xyz, dt
    fields = [PointField(name=k, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, k in enumerate("xyzt")]
    msg = PointCloud2(header=_header(stamp_ns, frame_id, seq), height=1, width=n, fields=fields,
                      is_bigendian=False, point_step=16, row_step=16 * n,
                      data=rec.view(np.uint8).reshape(-1), is_dense=True)
    return bytes(TYPESTORE.serialize_ros1(msg, PointCloud2.__msgtype__))


def scan_message(stamp_ns: int, frame_id: str, seq: int, angle_min: float, angle_max: float, inc: float,
                 time_inc: float, scan_time: float, range_min: float, range_max: float, ranges: NDArray[np.float32],
                 intensities: NDArray[np.float32]) -> bytes:
    """A serialised ROS 1 sensor_msgs/LaserScan (no return: +inf, REP 117)."""
    LaserScan = TYPESTORE.types["sensor_msgs/msg/LaserScan"]
    msg = LaserScan(header=_header(stamp_ns, frame_id, seq), angle_min=float(angle_min), angle_max=float(angle_max),
                    angle_increment=float(inc), time_increment=float(time_inc), scan_time=float(scan_time),
                    range_min=float(range_min), range_max=float(range_max), ranges=np.asarray(ranges, np.float32),
                    intensities=np.asarray(intensities, np.float32))
    return bytes(TYPESTORE.serialize_ros1(msg, LaserScan.__msgtype__))


class BagWriter:
    """A ROS 1 bag with one connection per topic; messages must come in time order."""

    def __init__(self, path: Path, topics: dict[str, str]) -> None:
        self.bag = Bag1Writer(path)
        self.bag.open()
        self.connections = {t: self.bag.add_connection(t, msgtype, typestore=TYPESTORE) for t, msgtype in topics.items()}
        self.last_ns = -1
        self.count = 0

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        if stamp_ns < self.last_ns:
            raise FarmmapError(f"bag message on {topic} at {stamp_ns} ns is older than the previous one")
        self.bag.write(self.connections[topic], stamp_ns, data)
        self.last_ns = stamp_ns
        self.count += 1

    def close(self) -> None:
        self.bag.close()
