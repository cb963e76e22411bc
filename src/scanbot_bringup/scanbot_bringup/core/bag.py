"""Crash-safe rosbag2 recording (metadata.yaml + MCAP files) with ``rosbags``.

A recorder killed with SIGKILL must leave a bag that opens and holds every message written
before the last second. rosbags writes an MCAP file's summary and the bag's ``metadata.yaml``
only on close, so the bag is written in *segments*: every ``segment_s`` seconds the current
segment is closed (its MCAP file is complete), moved into the bag directory, and the bag's
``metadata.yaml`` is rewritten (atomically) to list all closed segments. A kill loses at most
the open segment. The result is an ordinary multi-file rosbag2 bag (version 9, storage
``mcap``) that rosbags, ``mcap`` + ``mcap-ros2-support`` and Foxglove open.

Messages arrive already CDR-serialised (from rclpy's ``serialize_message`` or rosbags'
``serialize_cdr``), so this module needs no ROS at all.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagRecorder:
    """Write CDR messages into a segmented rosbag2 bag at ``path`` (must not exist)."""

    def __init__(self, path, segment_s: float = 1.0, clock=time.monotonic):
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag path exists already: {self.path}")
        if not segment_s > 0:
            raise ValueError(f"segment_s: must be > 0, got {segment_s}")
        self.path.mkdir(parents=True)
        self.segment_s = segment_s
        self._clock = clock
        self._topics: dict[str, str] = {}
        self._writer: Writer | None = None
        self._conns: dict[str, object] = {}
        self._seg_index = 0
        self._seg_started = 0.0
        self._seg_count = 0
        self._closed_segments: list[dict] = []
        self.closed = False

    @property
    def name(self) -> str:
        return self.path.name

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic, e.g. ('/odom', 'nav_msgs/msg/Odometry'); types from ROS 2 Jazzy."""
        if msgtype not in TYPESTORE.types:
            raise ValueError(f"msgtype: {msgtype!r} is not a ROS 2 Jazzy message type")
        if topic in self._topics and self._topics[topic] != msgtype:
            raise ValueError(f"topic {topic}: already declared as {self._topics[topic]}")
        if topic not in self._topics:
            self._topics[topic] = msgtype
            if self._writer is not None:
                self._conns[topic] = self._writer.add_connection(
                    topic, msgtype, typestore=TYPESTORE
                )

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialised message; rolls the segment when it is ``segment_s`` old."""
        if self.closed:
            raise RuntimeError("bag is closed")
        if topic not in self._topics:
            raise ValueError(f"topic {topic}: not declared with add_topic()")
        if self._writer is not None and self._clock() - self._seg_started >= self.segment_s:
            self._close_segment()
        if self._writer is None:
            self._open_segment()
        self._writer.write(self._conns[topic], int(timestamp_ns), bytes(data))
        self._seg_count += 1

    def write_message(self, topic: str, timestamp_ns: int, msg) -> None:
        """Serialise a rosbags message object (e.g. tf2_msgs/msg/TFMessage) and write it."""
        self.write(topic, timestamp_ns, TYPESTORE.serialize_cdr(msg, self._topics[topic]))

    def flush(self) -> None:
        """Close the open segment now (everything written so far becomes durable)."""
        if self._writer is not None:
            self._close_segment()

    def close(self) -> None:
        if self.closed:
            return
        self.flush()
        self._write_metadata()
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ segments

    def _seg_dir(self, k: int) -> Path:
        return self.path / f".segment_{k}"

    def _open_segment(self) -> None:
        self._writer = Writer(self._seg_dir(self._seg_index), version=9,
                              storage_plugin=StoragePlugin.MCAP)  # fmt: skip
        self._writer.open()
        self._conns = {
            t: self._writer.add_connection(t, m, typestore=TYPESTORE)
            for t, m in self._topics.items()
        }
        self._seg_started = self._clock()
        self._seg_count = 0

    def _close_segment(self) -> None:
        writer, self._writer = self._writer, None
        writer.close()
        seg = self._seg_dir(self._seg_index)
        meta = yaml.safe_load((seg / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        src = seg / meta["relative_file_paths"][0]
        dst_name = f"{self.name}_{self._seg_index}.mcap"
        os.replace(src, self.path / dst_name)
        shutil.rmtree(seg)
        meta["relative_file_paths"] = [dst_name]
        meta["files"][0]["path"] = dst_name
        self._closed_segments.append(meta)
        self._seg_index += 1
        self._write_metadata()

    def _write_metadata(self) -> None:
        segs = [s for s in self._closed_segments if s["message_count"] > 0]
        topics: dict[str, dict] = {}
        for s in self._closed_segments:
            for t in s["topics_with_message_count"]:
                name = t["topic_metadata"]["name"]
                if name not in topics:
                    topics[name] = {"topic_metadata": t["topic_metadata"], "message_count": 0}
                topics[name]["message_count"] += t["message_count"]
        for name, msgtype in self._topics.items():  # declared topics without messages yet
            topics.setdefault(name, {
                "topic_metadata": {"name": name, "type": msgtype, "serialization_format": "cdr",
                                   "offered_qos_profiles": [], "type_description_hash": ""},
                "message_count": 0,
            })  # fmt: skip
        start = min((s["starting_time"]["nanoseconds_since_epoch"] for s in segs), default=0)
        end = max(
            (s["starting_time"]["nanoseconds_since_epoch"] + s["duration"]["nanoseconds"]
             for s in segs), default=0,
        )  # fmt: skip
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(s["message_count"] for s in segs),
            "topics_with_message_count": list(topics.values()),
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [s["relative_file_paths"][0] for s in segs],
            "files": [s["files"][0] for s in segs],
            "custom_data": {"recorder": "scanbot_bringup.core.bag"},
            "ros_distro": "jazzy",
        }
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        os.replace(tmp, self.path / "metadata.yaml")
        # empty segments leave no file: remove them so relative_file_paths lists every mcap
        for s in self._closed_segments:
            if s["message_count"] == 0:
                (self.path / s["relative_file_paths"][0]).unlink(missing_ok=True)


def consolidate_bag(path) -> Path:
    """Merge a closed segmented bag into one MCAP file (``<name>.mcap``), for tools that open a
    single file (Foxglove, ``mcap`` CLI). Ordered to survive an interruption (not kill-tested):
    the merged file is written aside, moved in, then ``metadata.yaml`` is switched to it atomically, and only then are the segments
    removed — interrupted at any point, the directory is a valid bag. Returns the MCAP path; a
    bag that already has one file is left as it is."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    meta_path = path / "metadata.yaml"
    info = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    files = list(info["relative_file_paths"])
    if len(files) <= 1:
        return path / files[0] if files else path
    work = path / ".merge"
    shutil.rmtree(work, ignore_errors=True)
    with Reader(path) as reader:
        writer = Writer(work, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = {}
        for c in reader.connections:
            if c.topic not in conns:
                conns[c.topic] = writer.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
        for conn, ts, raw in reader.messages():
            writer.write(conns[conn.topic], ts, raw)
        writer.close()
    merged = yaml.safe_load((work / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    name = f"{path.name}.mcap"
    os.replace(work / merged["relative_file_paths"][0], path / name)
    shutil.rmtree(work)
    merged["relative_file_paths"] = [name]
    merged["files"][0]["path"] = name
    merged["custom_data"] = {**(info.get("custom_data") or {}), "consolidated_from": len(files)}
    merged["ros_distro"] = info.get("ros_distro", "jazzy")
    tmp = path / "metadata.yaml.tmp"
    tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": merged}, sort_keys=False))
    os.replace(tmp, meta_path)
    for f in files:
        if f != name:
            (path / f).unlink(missing_ok=True)
    return path / name


def read_bag(path):
    """Yield (topic, msgtype, timestamp_ns, rawdata) of every message, in time order."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        for conn, ts, raw in reader.messages():
            yield conn.topic, conn.msgtype, ts, raw
