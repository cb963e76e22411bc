"""Fuzzing running nodes over DDS (issue #17): hypothesis strategies of malformed standard
messages, and a harness that delivers each to a node spinning in this process and checks it
was refused and counted (``RejectCounter``) without changing the node's state.

Used by the packages' ``test_fuzz_*.py``; ``SCANBOT_FUZZ_EXAMPLES`` sets the examples per topic
(``make test``: 40, ``make fuzz``: 1,000). Needs hypothesis (a test dependency)."""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import MultiArrayDimension, UInt8MultiArray
from std_srvs.srv import Trigger

EXAMPLES = int(os.environ.get("SCANBOT_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
SEC = 1_000_000_000

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
NANOSEC_BAD = st.integers(1_000_000_000, 2**32 - 1)


def _stamp(msg, sec: int, nanosec: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


# ---------------------------------------------------------------- strategies: malformed


@st.composite
def bad_clouds(draw):
    """PointCloud2 whose layout and data disagree, or whose stamp is invalid."""
    m = PointCloud2()
    m.header.frame_id = "map"
    names = draw(st.lists(st.sampled_from(["x", "y", "z", "instance", "rgb", ""]), max_size=5))
    m.fields = [
        PointField(name=n, offset=draw(st.integers(0, 64)), datatype=draw(st.integers(0, 9)),
                   count=draw(st.integers(0, 3)))
        for n in names
    ]  # fmt: skip
    m.height, m.width = draw(st.integers(0, 4)), draw(st.integers(0, 64))
    m.point_step, m.row_step = draw(st.integers(0, 64)), draw(st.integers(0, 4096))
    m.is_bigendian = draw(st.booleans())
    m.data = draw(st.binary(max_size=2048))
    m.is_dense = draw(st.booleans())
    broken_stamp = draw(st.booleans())
    _stamp(m, draw(st.integers(0, 100)), draw(NANOSEC_BAD) if broken_stamp else 0)
    consistent = (
        not broken_stamp and {"x", "y", "z"} <= set(names) and m.point_step >= 12
        and m.row_step == m.point_step * m.width and len(m.data) == m.row_step * m.height
    )  # fmt: skip
    if consistent:  # by chance a valid layout: break it for sure
        m.data = bytes(m.data)[:-1] if len(m.data) else b"\x00"
    return m


@st.composite
def bad_odometry(draw, frame="map"):
    """Odometry with NaN / inf / non-unit orientation or position, or an invalid stamp."""
    m = Odometry()
    m.header.frame_id, m.child_frame_id = frame, "base_link"
    p, q = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z = draw(FLOATS), draw(FLOATS), draw(FLOATS)
    q.x, q.y, q.z, q.w = draw(FLOATS), draw(FLOATS), draw(FLOATS), draw(FLOATS)
    nano = draw(st.integers(0, 2**32 - 1))
    _stamp(m, draw(st.integers(0, 100)), nano)
    finite = all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    norm = math.hypot(q.x, q.y, q.z, q.w) if finite else 0.0
    if finite and abs(norm - 1.0) < 1e-3 and nano < 1_000_000_000:
        q.w = 5.0  # by chance valid: make the quaternion non-unit
    return m


@st.composite
def bad_images(draw, encodings=("32FC1", "16UC1", "rgb8", "mono8", "bogus", "")):
    """Images whose encoding, step, size and data disagree."""
    m = Image()
    m.header.frame_id = "camera_depth_optical_frame"
    m.height, m.width = draw(st.integers(0, 40)), draw(st.integers(0, 40))
    m.encoding = draw(st.sampled_from(encodings))
    m.is_bigendian = draw(st.integers(0, 1))
    m.step = draw(st.integers(0, 200))
    m.data = draw(st.binary(max_size=4096))
    _stamp(m, draw(st.integers(1, 100)), 0)
    bpp = {"32FC1": 4, "16UC1": 2}.get(m.encoding)
    if bpp and m.step == m.width * bpp and len(m.data) == m.step * m.height and m.height:
        m.data = bytes(m.data) + b"\x00"  # by chance consistent: break it
    return m


@st.composite
def bad_camera_info(draw):
    m = CameraInfo()
    m.header.frame_id = "camera_depth_optical_frame"
    m.height, m.width = draw(st.integers(0, 2)), draw(st.integers(0, 2))
    m.k = [draw(FLOATS) for _ in range(9)]
    m.distortion_model = draw(st.sampled_from(["plumb_bob", "", "equidistant"]))
    return m


@st.composite
def bad_grids(draw):
    """OccupancyGrid with a size / data mismatch, a bad resolution or a non-finite or tilted
    origin (each drawn grid has at least one of them)."""
    m = OccupancyGrid()
    m.header.frame_id = "map"
    w, h = draw(st.integers(0, 40)), draw(st.integers(0, 40))
    m.info.width, m.info.height = w, h
    flaw = draw(st.sampled_from(["size", "resolution", "origin", "tilt"]))
    n = w * h
    if flaw == "size" or n == 0:
        n = draw(st.integers(0, 2000).filter(lambda k: k != w * h or w * h == 0))
    m.data = draw(st.lists(st.integers(-128, 127), min_size=n, max_size=n))
    m.info.resolution = (draw(st.sampled_from([0.0, -0.05, float("nan"), float("inf")]))
                         if flaw == "resolution" else 0.05)  # fmt: skip
    o = m.info.origin
    o.orientation.w = 1.0
    if flaw == "origin":
        o.position.x = draw(st.sampled_from([float("nan"), float("inf"), -float("inf")]))
    if flaw == "tilt":
        o.orientation.x, o.orientation.w = 0.3826834323650898, 0.9238795325127745  # 45° roll
    return m


@st.composite
def bad_goals(draw):
    """PoseStamped goals with NaN / inf coordinates or a non-unit orientation."""
    m = PoseStamped()
    m.header.frame_id = "map"
    p, q = m.pose.position, m.pose.orientation
    p.x, p.y, p.z = draw(FLOATS), draw(FLOATS), draw(FLOATS)
    q.x, q.y, q.z, q.w = draw(FLOATS), draw(FLOATS), draw(FLOATS), draw(FLOATS)
    finite = all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    if finite:
        norm = math.hypot(q.x, q.y, q.z, q.w)
        if norm == 0.0 or abs(norm - 1.0) < 1e-3:
            p.x = float("nan")  # by chance valid (or the "any heading" zero quaternion)
    return m


@st.composite
def bad_multiarrays(draw):
    """UInt8MultiArray maps (C × H × W, channel names in the first label) whose layout and data
    disagree: wrong dimension count, sizes, strides or labels, or short / long data."""
    m = UInt8MultiArray()
    dims = draw(st.lists(st.tuples(st.sampled_from(["", "channels", "obstacle,exploration",
                                                     "height", "width", "x" * 100]),
                                   st.integers(0, 30), st.integers(0, 5000)),
                         max_size=4))  # fmt: skip
    m.layout.dim = [MultiArrayDimension(label=lbl, size=n, stride=k) for lbl, n, k in dims]
    m.layout.data_offset = draw(st.integers(0, 10))
    m.data = draw(st.binary(max_size=3000))
    if len(dims) == 3:
        c, h, w = (d[1] for d in dims)
        if c * h * w == len(m.data) and m.layout.data_offset == 0:
            m.data = bytes(m.data) + b"\x00"  # by chance consistent: break it
    return m


#: JSON texts that are no navigation result the planners can use: not JSON, not an object,
#: or a failed ROI whose goal is not two finite numbers.
BAD_RESULTS = st.one_of(
    st.text(max_size=100).filter(lambda t: not t.strip().startswith(("{", "[", '"'))),
    st.sampled_from(["null", "[]", "[1, 2]", "3", '"roi"', "true", "{", "{}x"]),
    st.sampled_from(
        [
            None,
            [],
            [1.0],
            [1.0, 2.0, 3.0],
            ["a", "b"],
            [float("nan"), 0.0],
            [1e999, 0.0],
            "12",
            {"x": 1},
        ]
    ).map(
        lambda g: json.dumps(
            {"source": "roi", "status": "unreachable", **({} if g is None else {"goal_xy": g})}
        )
    ),
)


# ---------------------------------------------------------------- harness


class Harness:
    def __init__(self, ctx, node):
        self.node = node
        self.driver = rclpy.create_node("fuzzer", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(node)
        self.ex.add_node(self.driver)
        self.seen: dict[str, int] = {}
        for sub in node.subscriptions:  # count what each input callback was handed
            name, cb = sub.topic_name, sub.callback
            self.seen[name] = 0

            def counted(msg, _cb=cb, _name=name):
                self.seen[_name] += 1
                _cb(msg)

            sub.callback = counted

    def deliver(self, pub, msg, topic: str, timeout_s: float = 5.0) -> int:
        """Publish ``msg`` and spin until the node's callback has run; returns how many times
        it ran (a best-effort message the transport dropped is sent again after 1 s, so a late
        first copy may make it 2)."""
        before = self.seen[topic]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pub.publish(msg)
            end = min(time.monotonic() + 1.0, deadline)
            while time.monotonic() < end and self.seen[topic] == before:
                self.ex.spin_once(timeout_sec=0.01)
            if self.seen[topic] > before:
                self.settle(0.01)
                return self.seen[topic] - before
        return 0

    def settle(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)

    def wait_matched(self, pub) -> None:
        end = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)

    def answers(self, service: str) -> bool:
        cli = self.driver.create_client(Trigger, service)
        end = time.monotonic() + 10
        while not cli.service_is_ready() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        fut = cli.call_async(Trigger.Request())
        end = time.monotonic() + 30
        while not fut.done() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        self.driver.destroy_client(cli)
        return fut.done() and fut.result() is not None

    def close(self):
        self.ex.shutdown()
        self.driver.destroy_node()
        self.node.destroy_node()


def fuzz_topic(h, pub, topic, strategy, state, rejects):
    """Every malformed example reaches the node, is counted, and leaves ``state()`` as it
    was."""
    h.wait_matched(pub)
    before = state()
    delivered = []

    @FUZZ
    @given(strategy)
    def one(msg):
        n, seen = sum(rejects().values()), h.seen[topic]
        assert h.deliver(pub, msg, topic), f"{topic}: the node never got the message"
        # every copy the callback was handed (late duplicates included) was refused, counted
        assert sum(rejects().values()) - n == h.seen[topic] - seen, (topic, dict(rejects()), msg)
        delivered.append(1)

    h.settle(0.5)  # late copies of the previous topic's messages land before the baseline
    one()
    # hypothesis may stop early once a small strategy is exhausted, but not before many
    assert len(delivered) >= min(EXAMPLES, 25), (topic, len(delivered))
    print(f"fuzz {topic}: {len(delivered)} malformed messages, all refused and counted")
    assert state() == before, f"{topic}: malformed input changed the map"


def attributes_state(node, *names):
    """A comparable snapshot of a node's input attributes (grids by their cells, arrays by
    their bytes, anything else by its repr)."""
    out = []
    for n in names:
        v = getattr(node, n)
        if hasattr(v, "data") and hasattr(v.data, "tobytes"):  # a GridMap
            v = v.data.tobytes()
        elif isinstance(v, np.ndarray):
            v = v.tobytes()
        out.append(repr(v))
    return tuple(out)


#: the lifecycle transitions into ``finalized`` (terminal: left out so the fuzzing goes on)
_SHUTDOWN_IDS = (5, 6, 7)
_LIFECYCLE_STATES = ("unconfigured", "inactive", "active")


def fuzz_lifecycle(h, node_name: str) -> int:
    """Hypothesis-generated ``~/change_state`` requests (any transition id 0–255 but the
    shutdowns, with a valid, empty or arbitrary label) to a managed node over DDS: every one
    is answered, the node stays in one of its primary states, and its ``active`` flag agrees
    with the state it reports. Ends with the node active again; returns the requests sent."""
    from lifecycle_msgs.srv import ChangeState, GetState

    change = h.driver.create_client(ChangeState, f"/{node_name}/change_state")
    get = h.driver.create_client(GetState, f"/{node_name}/get_state")

    def call(cli, req):
        end = time.monotonic() + 10
        while not cli.service_is_ready() and time.monotonic() < end:
            h.ex.spin_once(timeout_sec=0.05)
        fut = cli.call_async(req)
        end = time.monotonic() + 10
        while not fut.done() and time.monotonic() < end:
            h.ex.spin_once(timeout_sec=0.01)
        assert fut.done() and fut.result() is not None, f"{node_name}: no answer to {req}"
        return fut.result()

    labels = st.one_of(st.just(""), st.sampled_from(
        ["configure", "activate", "deactivate", "cleanup", "bogus"]), st.text(max_size=12))  # fmt: skip
    sent = []

    @FUZZ
    @given(st.integers(0, 255).filter(lambda i: i not in _SHUTDOWN_IDS),
           labels.filter(lambda s: "shutdown" not in s))  # fmt: skip
    def one(transition_id, label):
        req = ChangeState.Request()
        req.transition.id, req.transition.label = transition_id, label
        call(change, req)
        state = call(get, GetState.Request()).current_state.label
        assert state in _LIFECYCLE_STATES, (transition_id, label, state)
        assert h.node.active == (state == "active"), (transition_id, label, state)
        sent.append(1)

    one()
    for name in ("configure", "activate"):  # back to active, whatever state it was left in
        req = ChangeState.Request()
        req.transition.label = name
        call(change, req)
    assert call(get, GetState.Request()).current_state.label == "active"
    h.driver.destroy_client(change)
    h.driver.destroy_client(get)
    return len(sent)
