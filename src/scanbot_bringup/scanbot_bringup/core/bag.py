"""Crash-safe rosbag2 recording (metadata.yaml + MCAP files) with ``mcap`` and ``rosbags``.

A recorder killed with SIGKILL must leave a bag that opens and holds every message written
before the last second. An MCAP file's summary and the bag's ``metadata.yaml`` are complete
only once written at the end, so the bag is written in *segments*: every ``segment_s`` seconds the current
segment is closed (its MCAP file is complete), moved into the bag directory, and the bag's
``metadata.yaml`` is rewritten (atomically) to list all closed segments. A kill loses at most
the open segment. The result is an ordinary multi-file rosbag2 bag (version 9, storage
``mcap``) that rosbags, ``mcap`` + ``mcap-ros2-support`` and Foxglove open.

Compression: by default every MCAP chunk is zstd-compressed (what ``ros2 bag record
--storage-preset-profile zstd_fast`` produces: storage-level compression, so the metadata's
``compression_format`` / ``compression_mode`` stay empty and every MCAP reader decompresses
transparently). QoS: each topic carries the QoS profile its publishers offer, written into the
metadata's ``offered_qos_profiles`` in rosbag2's v9 form, so ``ros2 bag play`` republishes
``/tf_static`` and the latched maps as transient-local (rosbag2 issue #1049: without it a late
subscriber never gets them).

Messages arrive already CDR-serialised (from rclpy's ``serialize_message`` or rosbags'
``serialize_cdr``), so this module needs no ROS at all.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

#: rmw's "infinite" duration, as rosbag2 writes it for deadline / lifespan / lease duration.
QOS_INFINITE = QosTime(sec=9223372036, nsec=854775807)
COMPRESSIONS = ("zstd", "none")


def make_qos(reliability: str, durability: str, depth: int, history: str = "keep_last") -> Qos:
    """A rosbag2 QoS entry from policy names ('reliable' | 'best_effort', 'transient_local' |
    'volatile', depth ≥ 0, 'keep_last' | 'keep_all'); ValueError naming a bad one."""
    try:
        rel = QosReliability.__members__[reliability.upper()]
        dur = QosDurability.__members__[durability.upper()]
        his = QosHistory.__members__[history.upper()]
    except KeyError as exc:
        raise ValueError(f"qos: unknown policy {exc.args[0]!r}") from None
    if not (isinstance(depth, int) and depth >= 0):
        raise ValueError(f"qos: depth must be an int ≥ 0, got {depth!r}")
    return Qos(history=his, depth=depth, reliability=rel, durability=dur,
               deadline=QOS_INFINITE, lifespan=QOS_INFINITE,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=QOS_INFINITE,
               avoid_ros_namespace_conventions=False)  # fmt: skip


def _yaml_dump(data) -> str:
    """YAML text with libyaml when there is one (the recorder's hot path: pure-Python YAML
    cost it most of its CPU — bench/bench_bag_compression.py, docs/benchmarks.md)."""
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(data, Dumper=dumper, sort_keys=False, default_flow_style=False)


def _indent(text: str, n: int) -> str:
    pad = " " * n
    return "".join(pad + line if line.strip() else line for line in text.splitlines(True))


class BagRecorder:
    """Write CDR messages into a segmented rosbag2 bag at ``path`` (must not exist).

    Each segment is one MCAP file written with the ``mcap`` library as rosbag2's MCAP storage
    writes it (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` channels whose metadata holds
    ``offered_qos_profiles``), first as ``.<name>_<k>.mcap.part`` and renamed when complete;
    ``metadata.yaml`` lists the complete ones."""

    def __init__(self, path, segment_s: float = 1.0, clock=time.monotonic,
                 compression: str = "zstd"):  # fmt: skip
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag path exists already: {self.path}")
        if not segment_s > 0:
            raise ValueError(f"segment_s: must be > 0, got {segment_s}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression: {compression!r}; choose one of {COMPRESSIONS}")
        self.path.mkdir(parents=True)
        self.segment_s = segment_s
        self.compression = compression
        self._clock = clock
        self._topics: dict[str, str] = {}
        self._qos: dict[str, list[Qos]] = {}
        self._qos_text: dict[str, str] = {}  # the channel metadata's YAML, per topic
        self._hash: dict[str, str] = {}  # RIHS01 type hash, per topic
        self._msgdef: dict[str, str] = {}  # ros2msg definition, per type
        self._seg: _Segment | None = None
        self._seg_index = 0
        self._seg_started = 0.0
        self._files: list[dict] = []  # the metadata's "files" entries of the closed segments
        # ... and their YAML, rendered once each: rewriting metadata.yaml at every segment from
        # the whole list cost O(segments) — 12 ms per 1 s segment at the start, 223 ms after
        # 40 min (bench/bench_bag_metadata.py) — so only the small rest is dumped each time
        self._files_yaml: list[str] = []
        self._paths_yaml: list[str] = []
        self._start_ns: int | None = None
        self._end_ns = 0
        self._messages = 0
        self._counts: dict[str, int] = {}  # messages per topic in closed segments
        self.closed = False

    @property
    def name(self) -> str:
        return self.path.name

    def add_topic(self, topic: str, msgtype: str, qos: Qos | None = None) -> None:
        """Declare a topic, e.g. ('/odom', 'nav_msgs/msg/Odometry', make_qos('reliable',
        'volatile', 10)); types from ROS 2 Jazzy; ``qos`` is what its publishers offer (None:
        unknown, written as rosbag2 does for a topic without publishers: an empty list)."""
        if msgtype not in TYPESTORE.types:
            raise ValueError(f"msgtype: {msgtype!r} is not a ROS 2 Jazzy message type")
        if qos is not None and not isinstance(qos, Qos):
            raise ValueError(f"qos: expected a rosbags Qos (make_qos), got {type(qos).__name__}")
        if topic in self._topics and self._topics[topic] != msgtype:
            raise ValueError(f"topic {topic}: already declared as {self._topics[topic]}")
        if topic in self._topics:
            return
        self._topics[topic] = msgtype
        self._qos[topic] = [qos] if qos is not None else []
        self._qos_text[topic] = _yaml_dump(dump_qos_v9(self._qos[topic])).strip()
        self._hash[topic] = TYPESTORE.hash_rihs01(msgtype)
        if msgtype not in self._msgdef:
            self._msgdef[msgtype] = TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0]
        self._counts[topic] = 0
        if self._seg is not None:
            self._seg.add_channel(topic, self)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialised message; rolls the segment when it is ``segment_s`` old."""
        if self.closed:
            raise RuntimeError("bag is closed")
        if topic not in self._topics:
            raise ValueError(f"topic {topic}: not declared with add_topic()")
        if self._seg is not None and self._clock() - self._seg_started >= self.segment_s:
            self._close_segment()
        if self._seg is None:
            self._seg = _Segment(self._part_path(self._seg_index), self)
            self._seg_started = self._clock()
        self._seg.write(topic, int(timestamp_ns), bytes(data))

    def write_message(self, topic: str, timestamp_ns: int, msg) -> None:
        """Serialise a rosbags message object (e.g. tf2_msgs/msg/TFMessage) and write it."""
        self.write(topic, timestamp_ns, TYPESTORE.serialize_cdr(msg, self._topics[topic]))

    def flush(self) -> None:
        """Close the open segment now (everything written so far becomes durable)."""
        if self._seg is not None:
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

    def _part_path(self, k: int) -> Path:
        return self.path / f".{self.name}_{k}.mcap.part"

    def _close_segment(self) -> None:
        seg, self._seg = self._seg, None
        seg.finish()
        dst_name = f"{self.name}_{self._seg_index}.mcap"
        os.replace(seg.path, self.path / dst_name)
        entry = {
            "path": dst_name,
            "starting_time": {"nanoseconds_since_epoch": seg.start_ns},
            "duration": {"nanoseconds": seg.end_ns - seg.start_ns},
            "message_count": seg.count,
        }  # fmt: skip
        self._files.append(entry)
        self._files_yaml.append(_indent(_yaml_dump([entry]), 2))
        self._paths_yaml.append(_indent(_yaml_dump([dst_name]), 2))
        self._start_ns = seg.start_ns if self._start_ns is None else min(self._start_ns,
                                                                          seg.start_ns)  # fmt: skip
        self._end_ns = max(self._end_ns, seg.end_ns)
        self._messages += seg.count
        for topic, n in seg.counts.items():
            self._counts[topic] += n
        self._seg_index += 1
        self._write_metadata()

    def _write_metadata(self) -> None:
        start = self._start_ns if self._start_ns is not None else 0
        end = self._end_ns if self._files else 0
        topics = [
            {"topic_metadata": {"name": t, "type": m, "serialization_format": "cdr",
                                "offered_qos_profiles": dump_qos_v9(self._qos[t]),
                                "type_description_hash": self._hash[t]},
             "message_count": self._counts[t]}
            for t, m in self._topics.items()
        ]  # fmt: skip
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._messages,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "custom_data": {"recorder": "scanbot_bringup.core.bag",
                            "mcap_chunk_compression": self.compression},
            "ros_distro": "jazzy",
        }  # fmt: skip
        # the two per-segment lists are appended as pre-rendered YAML (same document as
        # dumping them in place; tested against that)
        text = _yaml_dump({"rosbag2_bagfile_information": info})
        for key, items in (("relative_file_paths", self._paths_yaml),
                           ("files", self._files_yaml)):  # fmt: skip
            text += f"  {key}:" + (" []\n" if not items else "\n" + "".join(items))
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(text)
        os.replace(tmp, self.path / "metadata.yaml")


class _Segment:
    """One MCAP file of a bag being recorded (see :class:`BagRecorder`)."""

    def __init__(self, path: Path, bag: BagRecorder):
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        self.path = path
        self._fh = open(path, "wb")  # noqa: SIM115 - closed in finish()
        comp = CompressionType.ZSTD if bag.compression == "zstd" else CompressionType.NONE
        self._w = McapWriter(self._fh, compression=comp)
        self._w.start(profile="ros2", library="scanbot_bringup.core.bag")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for topic in bag._topics:
            self.add_channel(topic, bag)
        self.count = 0
        self.counts: dict[str, int] = {}
        self.start_ns = 2**63 - 1
        self.end_ns = 0

    def add_channel(self, topic: str, bag: BagRecorder) -> None:
        msgtype = bag._topics[topic]
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._w.register_schema(
                name=msgtype, encoding="ros2msg", data=bag._msgdef[msgtype].encode()
            )
        self._channels[topic] = self._w.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[msgtype],
            metadata={"offered_qos_profiles": bag._qos_text[topic]})  # fmt: skip
        self._seq[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self._w.add_message(self._channels[topic], log_time=timestamp_ns, data=data,
                            publish_time=timestamp_ns, sequence=self._seq[topic])  # fmt: skip
        self._seq[topic] += 1
        self.count += 1
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.start_ns = min(self.start_ns, timestamp_ns)
        self.end_ns = max(self.end_ns, timestamp_ns)

    def finish(self) -> None:
        self._w.finish()
        self._fh.close()


def consolidate_bag(path, compression: str | None = None) -> Path:
    """Merge a closed segmented bag into one MCAP file (``<name>.mcap``), for tools that open a
    single file (Foxglove, ``mcap`` CLI). Ordered to survive an interruption (not kill-tested):
    the merged file is written aside, moved in, then ``metadata.yaml`` is switched to it
    atomically, and only then are the segments removed — interrupted at any point, the
    directory is a valid bag. Returns the MCAP path; a bag that already has one file is left as
    it is. Messages come out in time order (ties in segment order) with every topic's schema and
    channel metadata (its offered QoS) as the segments hold them; chunks are compressed with
    ``compression`` (None: as the recorder compressed them). Raises RuntimeError, leaving the
    bag as it was, when the merged file would not hold exactly the messages the metadata lists.

    Done with the ``mcap`` library record by record, not with rosbags: rosbags parses every
    segment's channel QoS YAML with a pure-Python parser, 85 % of a 16.5 s merge of a 199-segment
    scan bag (bench/bench_bag_merge.py, docs/benchmarks.md)."""
    import heapq

    from mcap.reader import make_reader
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    path = Path(path)
    meta_path = path / "metadata.yaml"
    info = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    files = list(info["relative_file_paths"])
    if compression is None:
        compression = (info.get("custom_data") or {}).get("mcap_chunk_compression", "zstd")
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression: {compression!r}; choose one of {COMPRESSIONS}")
    if len(files) <= 1:
        return path / files[0] if files else path
    name = f"{path.name}.mcap"
    work = path / ".merge"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    part = work / name
    comp = CompressionType.ZSTD if compression == "zstd" else CompressionType.NONE
    topics_meta = [t["topic_metadata"] for t in info["topics_with_message_count"]]
    counts = {t["name"]: 0 for t in topics_meta}
    start_ns, end_ns, total = 0, 0, 0
    handles = [open(path / f, "rb") for f in files]  # noqa: SIM115 - closed below
    try:
        readers = [make_reader(fh) for fh in handles]
        with open(part, "wb") as out:
            w = McapWriter(out, compression=comp)
            w.start(profile="ros2", library="scanbot_bringup.core.bag")
            schema_ids: dict[tuple, int] = {}
            chan_ids: dict[str, int] = {}
            seq: dict[str, int] = {}

            def register(topic, schema_name, schema_data, metadata):
                key = (schema_name, schema_data)
                if key not in schema_ids:
                    schema_ids[key] = w.register_schema(
                        name=schema_name, encoding="ros2msg", data=schema_data)  # fmt: skip
                chan_ids[topic] = w.register_channel(
                    topic=topic, message_encoding="cdr", schema_id=schema_ids[key],
                    metadata=dict(metadata))  # fmt: skip
                seq[topic] = 0

            # every channel of every segment (message-less ones too), in order of first
            # appearance; then any topic of the metadata no segment holds
            for r in readers:
                summary = r.get_summary()
                if summary is None:
                    raise RuntimeError(f"{r}: a segment without a summary (not closed)")
                for ch in summary.channels.values():
                    if ch.topic not in chan_ids:
                        sc = summary.schemas[ch.schema_id]
                        register(ch.topic, sc.name, sc.data, ch.metadata)
            for t in topics_meta:
                if t["name"] not in chan_ids:
                    register(t["name"], t["type"],
                             TYPESTORE.generate_msgdef(t["type"], ros_version=2)[0].encode(),
                             {"offered_qos_profiles":
                              _yaml_dump(t.get("offered_qos_profiles") or []).strip()})  # fmt: skip

            def stream(k, reader):
                for _, channel, message in reader.iter_messages(log_time_order=True):
                    yield message.log_time, k, channel.topic, message

            # in time order (heapq.merge is stable: ties in segment order), so the first
            # message's time is the start and the last's the end
            for log_time, _, topic, m in heapq.merge(
                *(stream(k, r) for k, r in enumerate(readers)), key=lambda e: e[0]
            ):
                w.add_message(chan_ids[topic], log_time=log_time, data=m.data,
                              publish_time=m.publish_time, sequence=seq[topic])  # fmt: skip
                seq[topic] += 1
                counts[topic] = counts.get(topic, 0) + 1
                start_ns = log_time if total == 0 else start_ns
                end_ns = log_time
                total += 1
            w.finish()
        if total != info["message_count"]:
            raise RuntimeError(f"{path}: merged {total} messages, the metadata lists "
                               f"{info['message_count']}; the segmented bag is left as it was")  # fmt: skip
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)  # nothing half-merged stays behind
        raise
    finally:
        for fh in handles:
            fh.close()
    os.replace(part, path / name)
    shutil.rmtree(work)
    merged = dict(info)
    merged["duration"] = {"nanoseconds": end_ns - start_ns}
    merged["starting_time"] = {"nanoseconds_since_epoch": start_ns}
    merged["message_count"] = total
    merged["topics_with_message_count"] = [
        {"topic_metadata": t, "message_count": counts[t["name"]]} for t in topics_meta]  # fmt: skip
    merged["relative_file_paths"] = [name]
    merged["files"] = [{"path": name, "starting_time": {"nanoseconds_since_epoch": start_ns},
                        "duration": merged["duration"], "message_count": total}]  # fmt: skip
    merged["custom_data"] = {
        **(info.get("custom_data") or {}),
        "consolidated_from": str(len(files)),
        "mcap_chunk_compression": compression,
    }  # rosbag2: string values
    merged.setdefault("ros_distro", "jazzy")
    tmp = path / "metadata.yaml.tmp"
    tmp.write_text(_yaml_dump({"rosbag2_bagfile_information": merged}))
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
