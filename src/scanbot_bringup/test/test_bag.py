"""Segmented rosbag2 recording: readable by rosbags and mcap, and survives SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader

from scanbot_bringup.core.bag import TYPESTORE, BagRecorder, consolidate_bag, read_bag

Odometry = TYPESTORE.types["nav_msgs/msg/Odometry"]
Header = TYPESTORE.types["std_msgs/msg/Header"]
Time = TYPESTORE.types["builtin_interfaces/msg/Time"]


def _odom(i: int) -> bytes:
    T = TYPESTORE.types  # noqa: N806 - message classes by ROS type name
    o = Odometry(
        header=Header(stamp=Time(sec=i, nanosec=0), frame_id="odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(i), y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            ),
            covariance=np.zeros(36),
        ),
    )
    return TYPESTORE.serialize_cdr(o, "nav_msgs/msg/Odometry")


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _three_segments(bag, extra_topic: str, extra=None) -> None:
    """30 odometry messages over 3 s of recorder clock → 3 one-second segments; ``extra(rec,
    i)`` may write more per step."""
    clock = FakeClock()
    with BagRecorder(bag, segment_s=1.0, clock=clock) as rec:
        rec.add_topic("/odom", "nav_msgs/msg/Odometry")
        rec.add_topic(extra_topic, "std_msgs/msg/String")
        for i in range(30):
            clock.t = i * 0.1
            rec.write("/odom", 1_000_000_000 + i * 100_000_000, _odom(i))
            if extra is not None:
                extra(rec, i)


def test_segments_read_back_with_rosbags_and_mcap(tmp_path):
    bag = tmp_path / "run"
    _three_segments(bag, "/never")
    files = sorted(p.name for p in bag.glob("*.mcap"))
    assert files == ["run_0.mcap", "run_1.mcap", "run_2.mcap"]
    assert not list(bag.glob(".segment_*"))
    with Reader(bag) as r:
        assert r.message_count == 30
        xs = [TYPESTORE.deserialize_cdr(raw, c.msgtype).pose.pose.position.x
              for c, _, raw in r.messages()]  # fmt: skip
        assert xs == [float(i) for i in range(30)]
        assert {c.topic for c in r.connections} >= {"/odom"}
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    seen = []
    for f in files:
        with open(bag / f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            seen += [m.pose.pose.position.x for *_, m in reader.iter_decoded_messages()]
    assert seen == [float(i) for i in range(30)]


def test_consolidate_merges_segments_into_one_mcap_file(tmp_path):
    bag = tmp_path / "run"
    String = TYPESTORE.types["std_msgs/msg/String"]  # noqa: N806 - a message class

    def chatter(rec, i):
        if i % 10 == 0:
            rec.write_message(
                "/chatter", 1_000_000_000 + i * 100_000_000 + 1, String(data=f"m{i}")
            )

    _three_segments(bag, "/chatter", chatter)
    assert len(list(bag.glob("*.mcap"))) == 3
    out = consolidate_bag(bag)
    assert out == bag / "run.mcap" and sorted(p.name for p in bag.iterdir()) == [
        "metadata.yaml", "run.mcap"]  # fmt: skip
    with Reader(bag) as r:
        assert r.message_count == 33
        msgs = [(c.topic, ts) for c, ts, _ in r.messages()]
        assert [ts for _, ts in msgs] == sorted(ts for _, ts in msgs)
        xs = [TYPESTORE.deserialize_cdr(raw, c.msgtype).pose.pose.position.x
              for c, _, raw in r.messages() if c.topic == "/odom"]  # fmt: skip
        assert xs == [float(i) for i in range(30)]
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(out, "rb") as fh:  # one file with a summary: what Foxglove opens and seeks in
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == 33
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert sum(1 for _ in reader.iter_decoded_messages()) == 33
    assert consolidate_bag(bag) == out, "a one-file bag is left as it is"


def test_consolidation_keeps_every_message_channel_and_order_of_the_segments(tmp_path):
    """The merged file holds exactly the segments' messages in time order (a message stamped
    earlier than the previous segment's last one included), message-less topics too."""
    bag = tmp_path / "m"
    clock = FakeClock()
    with BagRecorder(bag, segment_s=1.0, clock=clock) as rec:
        rec.add_topic("/odom", "nav_msgs/msg/Odometry")
        rec.add_topic("/never", "std_msgs/msg/String")
        for i in range(30):
            clock.t = i * 0.1
            rec.write("/odom", 1_000_000_000 + i * 100_000_000, _odom(i))
        rec.write("/odom", 1_050_000_000, _odom(99))  # late: stamped inside segment 0's span
        rec.add_topic("/late_topic", "std_msgs/msg/String")  # declared in the last segment only
    with Reader(bag) as r:
        before = [(c.topic, ts, bytes(raw)) for c, ts, raw in r.messages()]
    consolidate_bag(bag)
    with Reader(bag) as r:
        after = [(c.topic, ts, bytes(raw)) for c, ts, raw in r.messages()]
        assert {c.topic for c in r.connections} == {"/odom", "/never", "/late_topic"}
    # rosbags yields a multi-file bag file by file (the late message after segment 2's); the
    # merged file is in time order, ties in segment order
    assert [ts for _, ts, _ in before][20] == 1_050_000_000
    assert after == sorted(before, key=lambda m: m[1]) and len(after) == 31
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}  # fmt: skip
    assert counts == {"/odom": 31, "/never": 0, "/late_topic": 0}
    assert info["files"][0]["message_count"] == info["message_count"] == 31
    assert info["starting_time"]["nanoseconds_since_epoch"] == 1_000_000_000
    assert info["duration"]["nanoseconds"] == 2_900_000_000


def test_consolidation_that_would_lose_messages_leaves_the_bag_as_it_was(tmp_path):
    bag = tmp_path / "x"
    _three_segments(bag, "/never")
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    info = yaml.safe_load(text)
    info["rosbag2_bagfile_information"]["message_count"] = 31  # one more than the segments hold
    meta.write_text(yaml.safe_dump(info, sort_keys=False))
    files = sorted(p.name for p in bag.iterdir())
    with pytest.raises(RuntimeError, match="merged 30 messages, the metadata lists 31"):
        consolidate_bag(bag)
    assert sorted(p.name for p in bag.iterdir()) == files, "segments kept, nothing half-merged"


def test_rejects_unknown_types_topics_and_existing_path(tmp_path):
    rec = BagRecorder(tmp_path / "b")
    with pytest.raises(ValueError, match="not a ROS 2 Jazzy message type"):
        rec.add_topic("/x", "my_msgs/msg/Nope")
    with pytest.raises(ValueError, match="not declared"):
        rec.write("/x", 0, b"")
    rec.close()
    with pytest.raises(FileExistsError):
        BagRecorder(tmp_path / "b")


CHILD = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {testdir!r})
    from test_bag import _odom
    from scanbot_bringup.core.bag import BagRecorder
    rec = BagRecorder({bag!r}, segment_s=0.25)
    rec.add_topic("/odom", "nav_msgs/msg/Odometry")
    i = 0
    while True:
        rec.write("/odom", 1_000_000_000 + i * 10_000_000, _odom(i))
        print(i, time.monotonic(), flush=True)
        i += 1
        time.sleep(0.01)
    """
)


def test_sigkill_leaves_a_bag_with_everything_but_the_last_second(tmp_path):
    bag = tmp_path / "killed"
    script = CHILD.format(testdir=os.path.dirname(__file__), bag=str(bag))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    written = []
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        i, t = line.split()
        written.append((int(i), float(t)))
    kill_t = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    assert len(written) > 50, "the child did not write"
    with Reader(bag) as r:
        got = [TYPESTORE.deserialize_cdr(raw, c.msgtype).pose.pose.position.x
               for c, _, raw in r.messages()]  # fmt: skip
    must_have = [i for i, t in written if t < kill_t - 1.0]
    assert got[: len(must_have)] == [float(i) for i in must_have], json.dumps(
        {"got": len(got), "must": len(must_have)}
    )
    assert [t for t, *_ in read_bag(bag)]  # the helper reads it too


def _chunk_compressions(mcap_path) -> set[str]:
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as fh:
        return {c.compression for c in make_reader(fh).get_summary().chunk_indexes}


def test_chunks_are_zstd_by_default_and_every_reader_decodes_them(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "z"
    _three_segments(bag, "/never")
    for f in sorted(bag.glob("*.mcap")):
        assert _chunk_compressions(f) == {"zstd"}
        with open(f, "rb") as fh:
            assert sum(1 for _ in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()) == 10  # fmt: skip
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    # storage-level compression, as rosbag2 writes it: the bag itself is not "compressed"
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert len(list(read_bag(bag))) == 30
    out = consolidate_bag(bag)
    assert _chunk_compressions(out) == {"zstd"}
    assert len(list(read_bag(bag))) == 30


def test_uncompressed_bags_on_request_and_bad_compression_refused(tmp_path):
    rec = BagRecorder(tmp_path / "n", compression="none")
    rec.add_topic("/odom", "nav_msgs/msg/Odometry")
    rec.write("/odom", 1, _odom(1))
    rec.close()
    assert _chunk_compressions(next((tmp_path / "n").glob("*.mcap"))) == {""}
    with pytest.raises(ValueError, match="compression"):
        BagRecorder(tmp_path / "x", compression="gzip")


def test_compression_shrinks_a_depth_like_payload(tmp_path):
    """A float depth image of smooth walls (what the camera sends) shrinks under zstd."""
    Image = TYPESTORE.types["sensor_msgs/msg/Image"]  # noqa: N806 - a message class
    yy, xx = np.mgrid[0:128, 0:128]
    depth = (2.0 + 0.01 * xx + 0.002 * yy).astype(np.float32)
    depth[40:90, 30:70] = 1.2  # an object in front of the wall
    sizes = {}
    for comp in ("none", "zstd"):
        rec = BagRecorder(tmp_path / comp, compression=comp)
        rec.add_topic("/depth", "sensor_msgs/msg/Image")
        for i in range(20):
            img = Image(header=Header(stamp=Time(sec=i, nanosec=0), frame_id="cam"), height=128,
                        width=128, encoding="32FC1", is_bigendian=0, step=512,
                        data=np.frombuffer(depth.tobytes(), np.uint8))  # fmt: skip
            rec.write_message("/depth", i, img)
        rec.close()
        sizes[comp] = sum(f.stat().st_size for f in (tmp_path / comp).glob("*.mcap"))
    assert sizes["zstd"] * 5 < sizes["none"], sizes


def test_offered_qos_is_written_in_rosbag2_form_and_kept_by_consolidation(tmp_path):
    from rosbags.interfaces import QosDurability, QosReliability

    from scanbot_bringup.core.bag import make_qos

    bag = tmp_path / "q"
    clock = FakeClock()
    with BagRecorder(bag, segment_s=1.0, clock=clock) as rec:
        rec.add_topic("/tf_static", "tf2_msgs/msg/TFMessage",
                      make_qos("reliable", "transient_local", 1))  # fmt: skip
        rec.add_topic("/odom", "nav_msgs/msg/Odometry", make_qos("best_effort", "volatile", 5))
        rec.add_topic("/silent", "std_msgs/msg/String", make_qos("reliable", "transient_local", 1))
        TF = TYPESTORE.types["tf2_msgs/msg/TFMessage"]  # noqa: N806 - a message class
        rec.write_message("/tf_static", 1, TF(transforms=[]))
        for i in range(20):
            clock.t = i * 0.1
            rec.write("/odom", 2 + i, _odom(i))
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in info["topics_with_message_count"]}  # fmt: skip
    assert qos["/tf_static"][0]["durability"] == "transient_local"
    assert qos["/tf_static"][0]["reliability"] == "reliable" and qos["/tf_static"][0]["depth"] == 1
    assert qos["/odom"][0]["reliability"] == "best_effort" and qos["/odom"][0]["depth"] == 5
    assert qos["/silent"][0]["durability"] == "transient_local", "declared, never written"
    assert set(qos["/odom"][0]) == {  # rosbag2's v9 keys, nothing more or less
        "history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
        "liveliness_lease_duration", "avoid_ros_namespace_conventions"}  # fmt: skip
    consolidate_bag(bag)
    with Reader(bag) as r:  # read back through rosbags' own parser
        by_topic = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert by_topic["/tf_static"][0].durability == QosDurability.TRANSIENT_LOCAL
    assert by_topic["/odom"][0].reliability == QosReliability.BEST_EFFORT
    with pytest.raises(ValueError, match="unknown policy"):
        make_qos("sometimes", "volatile", 1)


def test_metadata_appended_incrementally_equals_the_whole_document(tmp_path):
    """metadata.yaml is rewritten at every segment with its per-segment lists appended as
    pre-rendered YAML (a whole-document dump grew to 223 ms per segment after 40 min): the
    result parses to exactly what a whole dump of the same entries gives."""
    bag = tmp_path / "bag"
    text = TYPESTORE.serialize_cdr(TYPESTORE.types["std_msgs/msg/String"](data="a"),
                                   "std_msgs/msg/String")  # fmt: skip
    _three_segments(bag, "/chatter", lambda rec, i: rec.write(
        "/chatter", 1_000_000_000 + i * 100_000_000, text))  # fmt: skip
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = meta["files"]
    assert [f["path"] for f in files] == meta["relative_file_paths"] == [
        f"bag_{k}.mcap" for k in range(len(files))]  # fmt: skip
    assert (
        len(files) == 3 and sum(f["message_count"] for f in files) == meta["message_count"] == 60
    )
    starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in files]
    ends = [s + f["duration"]["nanoseconds"] for s, f in zip(starts, files, strict=True)]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == min(starts)
    assert meta["duration"]["nanoseconds"] == max(ends) - min(starts)
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["topics_with_message_count"]} == {"/odom": 30, "/chatter": 30}  # fmt: skip


def test_a_run_whose_bag_the_merge_refuses_keeps_it_as_segments_and_goes_on(tmp_path):
    """`scan` merges every bag of the run; one it refuses stays segmented (still a valid bag)
    with a warning, instead of failing the scan after its mission."""
    from scanbot_bringup.scan import merge_bags

    _three_segments(tmp_path / "bag", "/never")
    _three_segments(tmp_path / "bag.2", "/never")
    meta = tmp_path / "bag.2" / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"]["message_count"] = 29
    meta.write_text(yaml.safe_dump(info, sort_keys=False))
    said = []
    assert merge_bags(tmp_path, said.append) == 1
    assert sorted(p.name for p in (tmp_path / "bag").iterdir()) == ["bag.mcap", "metadata.yaml"]
    assert len(list((tmp_path / "bag.2").glob("bag.2_*.mcap"))) == 3
    assert len(said) == 1 and "not merged" in said[0] and "bag.2" in said[0]
    assert len(list(read_bag(tmp_path / "bag.2"))) == 30
