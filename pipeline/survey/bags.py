"""Lidar bags: ROS 1 `*.bag` files and ROS 2 bag folders, read through `rosbags.highlevel.AnyReader`.

Messages are iterated once, in bag-time order across every bag of lidar/
(`heapq.merge`), and decoded one at a time. The sweep topics are survey.yaml's
`lidar.topics`, else every PointCloud2 and LaserScan topic; each must be the
topic of a rig.yaml sensor, which names its sweeps. NavSatFix is a GNSS
source: the topic of rig.yaml's `gnss` sensor, else the first NavSatFix topic.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.survey.config import ValidateConfig
from pipeline.survey.gnss import Fixes, valid_lat_lon
from pipeline.survey.problems import Problems
from pipeline.survey.rosmsgs import NAVSATFIX, SWEEP_TYPES, decode_laserscan, decode_navsatfix, decode_pointcloud2, raw_stamp_s, stamp_s
from pipeline.types import Rig, Sweep


@dataclass
class _Topic:
    bag: Path
    conn: Any  # rosbags Connection
    sensor: str
    kind: str  # "cloud" | "scan" | "navsatfix"


class BagFile:
    """One bag (`rosbag1`: a .bag file, `rosbag2`: a folder with metadata.yaml)."""

    def __init__(self, fmt: str, path: Path) -> None:
        self.format = fmt
        self.path = path

    def open(self) -> Any:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        # ROS 2 bags may lack message definitions; AnyReader then falls back on this typestore
        return AnyReader([self.path], default_typestore=get_typestore(Stores.LATEST))


class BagLidar:
    """Every bag of lidar/, as one time-ordered stream of sweeps and NavSatFix fixes."""

    def __init__(self, bags: list[BagFile], topics: list[str] | None, rig: Rig | None, survey_yaml: Path, rig_yaml: Path) -> None:
        self.bags = bags
        self.selected = topics
        self.rig = rig
        self.survey_yaml = survey_yaml
        self.rig_yaml = rig_yaml

    def _open(self, stack: ExitStack, problems: Problems) -> list[tuple[BagFile, Any]]:
        readers = []
        for bag in self.bags:
            try:
                reader = stack.enter_context(bag.open())
            except Exception as exc:  # rosbags raises its own errors per format; all mean unreadable
                problems.add(bag.path, None, f"cannot open bag: {type(exc).__name__}: {exc}")
                continue
            if reader.message_count == 0:
                problems.add(bag.path, None, "empty bag: it has no messages")
                continue
            readers.append((bag, reader))
        return readers

    def _topics(self, readers: list[tuple[BagFile, Any]], problems: Problems) -> list[_Topic]:
        sweep: list[_Topic] = []
        by_topic: dict[str, list[tuple[BagFile, Any]]] = {}
        for bag, reader in readers:
            for conn in reader.connections:
                by_topic.setdefault(conn.topic, []).append((bag, conn))
        wanted = self.selected
        if wanted is None:
            wanted = sorted(t for t, cs in by_topic.items() if any(c.msgtype in SWEEP_TYPES for _, c in cs))
            if readers and not wanted:
                problems.add(readers[0][0].path, None, "no sensor_msgs/PointCloud2 or LaserScan topic in the lidar bags")
        for topic in wanted:
            if topic not in by_topic:
                if readers:
                    have = ", ".join(sorted(by_topic)) or "none"
                    problems.add(self.survey_yaml, "key lidar.topics", f"topic {topic} is not in the lidar bags (topics: {have})")
                continue
            sensor = self.rig.by_topic(topic) if self.rig is not None else topic
            for bag, conn in by_topic[topic]:
                if conn.msgtype not in SWEEP_TYPES:
                    problems.add(bag.path, f"topic {topic}", f"topic {topic} is {conn.msgtype}, not sensor_msgs/PointCloud2 or LaserScan")
                elif sensor is None:
                    problems.add(self.rig_yaml, f"topic {topic}", f"no sensor in rig.yaml has topic {topic}, so its sweeps have no mount")
                else:
                    sweep.append(_Topic(bag.path, conn, sensor, SWEEP_TYPES[conn.msgtype]))
        return sweep

    def _navsat(self, readers: list[tuple[BagFile, Any]]) -> list[_Topic]:
        gnss_topic = self.rig["gnss"].topic if self.rig is not None and "gnss" in self.rig else None
        found = [(bag, c) for bag, r in readers for c in r.connections if c.msgtype == NAVSATFIX]
        names = sorted({c.topic for _, c in found})
        pick = gnss_topic if gnss_topic in names else (names[0] if names else None)
        return [_Topic(bag.path, c, "gnss", "navsatfix") for bag, c in found if c.topic == pick]

    def has_navsatfix(self, problems: Problems) -> bool:
        with ExitStack() as stack:
            return bool(self._navsat(self._open(stack, problems)))

    def _stream(self, readers: list[tuple[BagFile, Any]], topics: list[_Topic]) -> Iterator[tuple[int, int, _Topic, Any, bytes]]:
        """(bag time ns, bag index, topic, reader, raw) over every bag, in time order."""
        def one(i: int, reader: Any, mine: list[_Topic]) -> Iterator[tuple[int, int, _Topic, Any, bytes]]:
            by_id = {id(t.conn): t for t in mine}
            for conn, ts, raw in reader.messages([t.conn for t in mine]):
                yield ts, i, by_id[id(conn)], reader, raw

        streams = []
        for i, (bag, reader) in enumerate(readers):
            mine = [t for t in topics if t.bag == bag.path]
            if mine:
                streams.append(one(i, reader, mine))
        return heapq.merge(*streams, key=lambda m: (m[0], m[1]))

    def iter_sweeps(
        self, problems: Problems, config: ValidateConfig, fixes: list[Fixes] | None = None
    ) -> Iterator[Sweep]:
        """Every sweep, decoded; NavSatFix fixes go into `fixes` in the same pass when it is given."""
        with ExitStack() as stack:
            readers = self._open(stack, problems)
            topics = self._topics(readers, problems)
            if fixes is not None:
                navsat = self._navsat(readers)
                topics = topics + navsat
                per_bag = {t.bag: Fixes(t.bag, "navsatfix") for t in navsat}
                fixes.extend(per_bag.values())
            counts: dict[tuple[Path, str], int] = {}
            for ts, _, topic, reader, raw in self._stream(readers, topics):
                key = (topic.bag, topic.conn.topic)
                index = counts.get(key, 0)
                counts[key] = index + 1
                where = f"topic {topic.conn.topic} message {index}"
                try:
                    msg = reader.deserialize(raw, topic.conn.msgtype)
                except Exception as exc:  # a corrupt message: report it and go on with the next
                    problems.add(topic.bag, where, f"cannot deserialise {topic.conn.msgtype}: {exc}")
                    continue
                t = stamp_s(msg) or ts * 1e-9  # an unset header stamp falls back on the bag time
                if topic.kind == "navsatfix":
                    self._fix(per_bag[topic.bag], msg, t, where, problems)
                    continue
                sweep = self._sweep(topic, msg, t, where, config, problems)
                if sweep is not None:
                    yield sweep

    @staticmethod
    def _fix(out: Fixes, msg: Any, t: float, where: str, problems: Problems) -> None:
        fix = decode_navsatfix(msg)
        if not fix.has_fix:
            out.dropped_no_fix += 1
        elif valid_lat_lon(out.file, where, fix.lat, fix.lon, problems):
            out.append(t, fix.lat, fix.lon, fix.alt, fix.h_acc_m, where)

    @staticmethod
    def _sweep(topic: _Topic, msg: Any, t: float, where: str, config: ValidateConfig, problems: Problems) -> Sweep | None:
        try:
            d = decode_pointcloud2(msg, t) if topic.kind == "cloud" else decode_laserscan(msg)
        except ValueError as exc:
            problems.add(topic.bag, where, str(exc))
            return None
        if d.n_raw and d.n_nan == d.n_raw:
            problems.add(topic.bag, where, f"all {d.n_raw} points of the sweep are NaN")
            return None
        if d.n_raw and d.n_nan / d.n_raw > config.max_nan_fraction:
            problems.add(topic.bag, where, f"{d.n_nan} of {d.n_raw} points are NaN ({d.n_nan / d.n_raw:.0%}, max_nan_fraction = {config.max_nan_fraction:g})")
            return None
        return Sweep(t=t, sensor=topic.sensor, kind=topic.kind, points_xyz=d.points_xyz, point_dt=d.point_dt, n_nan=d.n_nan)  # type: ignore[arg-type]

    def sweep_times(self, problems: Problems) -> list[tuple[float, str]]:
        """(t, sensor) of every sweep from the header stamps in the raw bytes: no point is decoded."""
        out: list[tuple[float, str]] = []
        with ExitStack() as stack:
            readers = self._open(stack, problems)
            for ts, i, topic, _, raw in self._stream(readers, self._topics(readers, problems)):
                t = raw_stamp_s(raw, readers[i][0].format == "rosbag2")
                out.append((t or ts * 1e-9, topic.sensor))
        return out

    def read_fixes(self, problems: Problems) -> list[Fixes]:
        """The NavSatFix fixes of the bags, one `Fixes` per bag."""
        with ExitStack() as stack:
            readers = self._open(stack, problems)
            navsat = self._navsat(readers)
            per_bag = {t.bag: Fixes(t.bag, "navsatfix") for t in navsat}
            counts: dict[Path, int] = {}
            for ts, _, topic, reader, raw in self._stream(readers, navsat):
                index = counts.get(topic.bag, 0)
                counts[topic.bag] = index + 1
                msg = reader.deserialize(raw, topic.conn.msgtype)
                self._fix(per_bag[topic.bag], msg, stamp_s(msg) or ts * 1e-9, f"topic {topic.conn.topic} message {index}", problems)
            return list(per_bag.values())
