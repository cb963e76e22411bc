"""sim_bridge node on a private ROS domain, real rclpy in-process."""

import json
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from scanbot_common import conversions as conv
from scanbot_common.qos import COMMAND, LATCHED, SENSOR, TF, TF_STATIC
from scanbot_sim_bridge.sim_bridge_node import SimBridgeNode

PARAMS = {
    "split": "small", "seed": 2, "real_time_factor": 4.0, "camera_rate_hz": 10.0,
    "odom_rate_hz": 25.0, "camera.width_px": 40, "camera.height_px": 30,
}  # fmt: skip


def make_node(ctx, **extra):
    values = {**PARAMS, **extra}
    return SimBridgeNode(
        context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
    )


class Probe:
    def __init__(self, ctx):
        self.node = Node("probe", context=ctx)
        self.got = {
            k: []
            for k in (
                "depth",
                "info",
                "inst",
                "cats",
                "odom",
                "gt",
                "clock",
                "diag",
                "tf",
                "tf_static",
            )  # fmt: skip
        }
        sub = self.node.create_subscription
        sub(Image, "/camera/depth/image_raw", lambda m: self.got["depth"].append(m), SENSOR)
        sub(CameraInfo, "/camera/depth/camera_info", lambda m: self.got["info"].append(m), SENSOR)
        sub(Image, "/camera/instances/image_raw", lambda m: self.got["inst"].append(m), SENSOR)
        sub(String, "/camera/instances/categories", lambda m: self.got["cats"].append(m), LATCHED)
        sub(Odometry, "/odom", lambda m: self.got["odom"].append(m), COMMAND)
        sub(Odometry, "/sim/ground_truth/odom", lambda m: self.got["gt"].append(m), COMMAND)
        sub(Clock, "/clock", lambda m: self.got["clock"].append(m), 10)
        sub(DiagnosticArray, "/diagnostics", lambda m: self.got["diag"].append(m), COMMAND)
        sub(TFMessage, "/tf", lambda m: self.got["tf"].append(m), TF)
        sub(TFMessage, "/tf_static", lambda m: self.got["tf_static"].append(m), TF_STATIC)
        self.cmd = self.node.create_publisher(Twist, "/cmd_vel", COMMAND)


def spin_until(executor, pred, wall_limit_s=30.0):
    end = time.monotonic() + wall_limit_s
    while time.monotonic() < end and not pred():
        executor.spin_once(timeout_sec=0.05)
    return pred()


@pytest.fixture
def graph(rclpy_context):
    sim = make_node(rclpy_context)
    probe = Probe(rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(probe.node)
    yield sim, probe, ex
    ex.shutdown()
    probe.node.destroy_node()
    sim.destroy_node()


def stamps_s(msgs):
    return np.array([conv.time_to_ns(m.header.stamp) for m in msgs]) / 1e9


def test_publishes_every_stream_at_its_configured_sim_rate(graph):
    sim, probe, ex = graph
    assert spin_until(ex, lambda: len(probe.got["depth"]) >= 12 and len(probe.got["odom"]) >= 30)
    # rates are checked on the sim-time stamps: exact, whatever the machine's speed
    d = np.diff(stamps_s(probe.got["depth"]))
    assert np.allclose(d / 0.1, np.round(d / 0.1), atol=1e-6) and (np.round(d / 0.1) >= 1).all()
    assert np.median(d) == pytest.approx(0.1, abs=1e-6), "camera at 10 Hz of sim time"
    o = np.diff(stamps_s(probe.got["odom"]))
    assert np.median(o) == pytest.approx(0.04, abs=1e-6), "odometry at 25 Hz"
    c = np.array([conv.time_to_ns(m.clock) for m in probe.got["clock"]]) / 1e9
    assert np.median(np.diff(c)) == pytest.approx(0.02, abs=1e-6), "/clock every 50 Hz step"
    img = probe.got["depth"][-1]
    assert (img.encoding, img.width, img.height) == ("16UC1", 40, 30)  # mm, as the device
    assert img.header.frame_id == "camera_depth_optical_frame"
    depth = conv.depth_image_to_metres(img)
    assert np.isfinite(depth).mean() > 0.9
    assert probe.got["inst"][-1].encoding == "16UC1"
    intr = conv.camera_info_to_intrinsics(probe.got["info"][-1])
    assert intr == sim.world.intrinsics
    assert spin_until(ex, lambda: probe.got["cats"])
    cats = json.loads(probe.got["cats"][-1].data)
    assert cats == {str(k): v for k, v in sim.world.scene.categories().items()}
    gt = probe.got["gt"][-1]
    assert (gt.header.frame_id, gt.child_frame_id) == ("map", "base_link")
    assert probe.got["odom"][-1].header.frame_id == "odom"
    # REP-105: odom→base_link with every odometry message (same stamp, same pose), and the
    # camera mount latched on /tf_static
    last = probe.got["odom"][-1]
    stamp = conv.time_to_ns(last.header.stamp)

    def tf_at(stamp_ns):
        return next((m.transforms[0] for m in probe.got["tf"]
                     if conv.time_to_ns(m.transforms[0].header.stamp) == stamp_ns), None)  # fmt: skip

    assert spin_until(ex, lambda: tf_at(stamp) is not None)
    edge = tf_at(stamp)
    assert (edge.header.frame_id, edge.child_frame_id) == ("odom", "base_link")
    np.testing.assert_allclose(conv.tf_to_transform(edge).T,
                               conv.odometry_to_transform(last).T, atol=1e-12)  # fmt: skip
    assert spin_until(ex, lambda: probe.got["tf_static"])
    cam = probe.got["tf_static"][-1].transforms[0]
    assert (cam.header.frame_id, cam.child_frame_id) == ("base_link", "camera_depth_optical_frame")
    np.testing.assert_allclose(conv.tf_to_transform(cam).T, sim.world.T_base_camera, atol=1e-12)
    assert spin_until(ex, lambda: probe.got["diag"])
    status = probe.got["diag"][-1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.name == "sim_bridge" and "collisions_total" in values
    assert values["scene"] == "small/2"


def test_a_camera_rate_that_does_not_divide_the_sim_rate_is_kept_on_average(rclpy_context):
    # Regression: 4 Hz at the 50 Hz sim rate was rounded to every 12 steps = 4.17 Hz.
    sim = make_node(rclpy_context, camera_rate_hz=4.0, real_time_factor=8.0)
    probe = Probe(rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(probe.node)
    try:
        assert spin_until(ex, lambda: len(probe.got["depth"]) >= 10)
        d = np.diff(stamps_s(probe.got["depth"]))
        gaps = set(np.round(d / 0.02).astype(int).tolist())
        assert gaps <= {12, 13, 24, 25, 26}, gaps  # 12/13 steps (a dropped frame: two gaps)
        assert {12, 13} <= gaps
        # each frame is the first 20 ms step at or after a multiple of 0.25 s of sim time
        t = stamps_s(probe.got["depth"])
        late = t - np.floor(t / 0.25 + 1e-6) * 0.25
        assert ((late > -1e-6) & (late < 0.02 - 1e-6)).all(), late
    finally:
        ex.shutdown()
        probe.node.destroy_node()
        sim.destroy_node()


def test_bad_commands_are_rejected_and_good_ones_drive(graph):
    sim, probe, ex = graph
    assert spin_until(ex, lambda: len(probe.got["gt"]) >= 2)
    probe.cmd.publish(Twist())
    spin_until(ex, lambda: False, 0.3)
    bad = Twist()
    bad.linear.x = math.nan
    probe.cmd.publish(bad)
    assert spin_until(ex, lambda: sim.rejected >= 1), "the NaN command must be counted as rejected"
    assert sim.cmd == (0.0, 0.0)
    x0 = sim.world.x, sim.world.y
    good = Twist()
    good.angular.z = 1.0
    good.linear.x = 0.3
    moved = lambda: math.hypot(sim.world.x - x0[0], sim.world.y - x0[1]) > 0.02  # noqa: E731
    # keep commanding (the base stops after cmd_timeout_s without commands)
    end = time.monotonic() + 20
    while time.monotonic() < end and not moved():
        probe.cmd.publish(good)
        spin_until(ex, moved, 0.1)
    assert moved(), "a valid command after a rejected one must drive the base"
    assert sim.rejected == 1


def test_reset_service_switches_scene(graph):
    sim, probe, ex = graph
    cli = probe.node.create_client(Trigger, "/sim/reset")
    assert spin_until(ex, lambda: cli.service_is_ready())
    sim.set_parameters([Parameter("seed", value=5), Parameter("split", value="medium")])
    fut = cli.call_async(Trigger.Request())
    assert spin_until(ex, fut.done)
    assert fut.result().success, fut.result().message
    assert (sim.world.scene.split, sim.world.scene.seed) == ("medium", 5)
    bad = sim.set_parameters([Parameter("split", value="huge")])[0]
    assert not bad.successful and "split" in bad.reason


def test_a_reset_puts_the_robot_back_while_sim_time_goes_on(graph):
    """After /sim/reset the robot is at the start again and its odometry restarts at identity,
    but /clock and every stamp go on from the last one (+1 s): a clock back at 0 would make
    every node of the graph refuse the new frames as out of order."""
    sim, probe, ex = graph
    cli = probe.node.create_client(Trigger, "/sim/reset")
    assert spin_until(ex, lambda: cli.service_is_ready())
    assert spin_until(ex, lambda: len(probe.got["depth"]) >= 3 and len(probe.got["odom"]) >= 3)
    drive = Twist()
    drive.linear.x = 0.4
    start = (sim.world.x, sim.world.y)
    moved = lambda: math.hypot(sim.world.x - start[0], sim.world.y - start[1]) > 0.05  # noqa: E731
    end = time.monotonic() + 20
    while time.monotonic() < end and not moved():
        probe.cmd.publish(drive)
        spin_until(ex, moved, 0.1)
    assert moved()
    before = sim.last_ns
    for k in probe.got:
        if k not in ("cats", "tf_static"):
            probe.got[k].clear()
    fut = cli.call_async(Trigger.Request())
    assert spin_until(ex, fut.done) and fut.result().success, fut.result()
    assert sim.resets == 1 and math.hypot(sim.world.x - start[0], sim.world.y - start[1]) < 1e-6
    ns = lambda m: conv.time_to_ns(m.header.stamp)  # noqa: E731
    later = before + 500_000_000

    def new_world_heard():
        return all(sum(ns(m) >= later for m in probe.got[k]) >= 2 for k in ("depth", "odom", "gt"))

    assert spin_until(ex, new_world_heard)
    clocks = np.array([conv.time_to_ns(m.clock) for m in probe.got["clock"]])
    assert (np.diff(clocks) > 0).all(), "the clock must stay monotonic across the reset"
    # the old world may step a little more while the reset call is on its way
    old, new = clocks[clocks < later], clocks[clocks >= later]
    assert len(new) and min(new) >= max(old, default=before) + 1_000_000_000, clocks
    new_world = min(new)
    for key in ("depth", "odom", "gt"):
        assert any(ns(m) >= new_world for m in probe.got[key]), key
    odom = [m for m in probe.got["odom"] if ns(m) >= new_world][0].pose.pose.position
    assert math.hypot(odom.x, odom.y) < 0.05  # the odometry starts again at the start pose


def test_stamped_commands_in_the_wrong_frame_are_rejected(rclpy_context):
    sim = make_node(rclpy_context, cmd_vel_stamped=True)
    pub_node = Node("pub", context=rclpy_context)
    pub = pub_node.create_publisher(TwistStamped, "/cmd_vel", COMMAND)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(pub_node)
    try:
        msg = TwistStamped()
        msg.header.frame_id = "map"
        msg.twist.linear.x = 0.5

        def sent_and_rejected():
            pub.publish(msg)
            return sim.rejected >= 1

        assert spin_until(ex, sent_and_rejected)
        assert sim.cmd == (0.0, 0.0)
    finally:
        ex.shutdown()
        pub_node.destroy_node()
        sim.destroy_node()


def test_scene_file_parameter(rclpy_context):
    from importlib.resources import files

    path = str(files("scanbot_sim_bridge") / "example_scene.json")
    sim = make_node(rclpy_context, scene_file=path)
    try:
        assert sim.world.scene.rooms[1].type == "bedroom"
        assert sim.world.scene.navigable_area_m2 == pytest.approx(14.7)
    finally:
        sim.destroy_node()


def test_lockstep_holds_sim_time_until_each_frame_is_acknowledged(rclpy_context):
    from nav_msgs.msg import OccupancyGrid

    sim = make_node(rclpy_context, lockstep_topic="/scanbot/occupancy", lockstep_timeout_s=1.0)
    probe = Probe(rclpy_context)
    ack = probe.node.create_publisher(OccupancyGrid, "/scanbot/occupancy", LATCHED)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(probe.node)
    try:
        # the chain is up (a depth subscriber and an ack publisher exist): the first frame goes
        # out, then sim time stays at it while nothing acknowledges it
        assert spin_until(ex, lambda: len(probe.got["depth"]) == 1)
        frame_s = stamps_s(probe.got["depth"])[0]
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        assert sim.world.time_s == pytest.approx(frame_s) and len(probe.got["depth"]) == 1
        # an acknowledgement stamped before the frame does not release it ...
        old = OccupancyGrid()
        old.header.stamp = conv.ns_to_time(round((frame_s - 0.05) * 1e9))
        ack.publish(old)
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        assert len(probe.got["depth"]) == 1
        # ... one stamped at the frame does, and the next frame is held in turn
        ok = OccupancyGrid()
        ok.header.stamp = probe.got["depth"][0].header.stamp
        ack.publish(ok)
        assert spin_until(ex, lambda: len(probe.got["depth"]) == 2, wall_limit_s=5.0)
        second = stamps_s(probe.got["depth"])[1]
        assert second == pytest.approx(frame_s + 0.1)
        assert sim.lockstep_timeouts == 0
        # without an acknowledgement the hold ends after lockstep_timeout_s (counted, logged)
        assert spin_until(ex, lambda: len(probe.got["depth"]) == 3, wall_limit_s=5.0)
        assert sim.lockstep_timeouts == 1
    finally:
        ex.shutdown()
        probe.node.destroy_node()
        sim.destroy_node()


def test_lockstep_resends_the_first_frame_until_the_chain_acknowledges_one(rclpy_context):
    from nav_msgs.msg import OccupancyGrid

    sim = make_node(rclpy_context, lockstep_topic="/scanbot/occupancy", lockstep_timeout_s=0.4)
    probe = Probe(rclpy_context)
    probe.node.create_publisher(OccupancyGrid, "/scanbot/occupancy", LATCHED)  # silent
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(probe.node)
    try:
        assert spin_until(ex, lambda: len(probe.got["depth"]) >= 3, wall_limit_s=10.0)
        stamps = stamps_s(probe.got["depth"])
        assert np.all(stamps == stamps[0]), "the same frame again, not the next one"
        assert len(probe.got["info"]) >= 2, "with its camera_info"
        odom = stamps_s(probe.got["odom"])  # odometry at 25 Hz: the latest is 20 ms older
        assert (odom == odom[odom <= stamps[0]].max()).sum() >= 2, "and the latest odometry"
        assert sim.world.time_s == pytest.approx(stamps[0]) and sim.lockstep_timeouts == 0
    finally:
        ex.shutdown()
        probe.node.destroy_node()
        sim.destroy_node()


def test_lockstep_type_is_validated(rclpy_context):
    with pytest.raises(ValueError, match="lockstep_type"):
        make_node(rclpy_context, lockstep_topic="/x", lockstep_type="nav_msgs/msg/Nope")
    with pytest.raises(ValueError, match="lockstep_type"):
        make_node(rclpy_context, lockstep_topic="/x", lockstep_type="OccupancyGrid")


def test_the_clock_fault_jumps_the_clock_once(rclpy_context):
    """clock_jump_at_s / clock_jump_s: at 0.5 s of sim time /clock and the stamps jump back by
    0.3 s, once; an impossible jump (below time 0) is refused with the parameter's name."""
    sim = make_node(rclpy_context, clock_jump_at_s=0.5, clock_jump_s=-0.3)
    probe = Probe(rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(probe.node)
    try:
        assert spin_until(ex, lambda: sim.world.time_s > 1.2)
        clocks = [conv.time_to_ns(m.clock) for m in probe.got["clock"]]
        steps = np.diff(clocks)
        back = np.flatnonzero(steps < 0)
        assert len(back) == 1, steps
        # -0.3 s plus the 20 ms steps between the two messages heard (a busy machine drops
        # some /clock messages of a catch-up burst)
        assert -0.3e9 < steps[back[0]] < 0 and sim.epoch_ns == -300_000_000
        assert sim.last_ns < round(sim.world.time_s * 1e9), "stamps stay 0.3 s behind"
    finally:
        ex.shutdown()
        probe.node.destroy_node()
        sim.destroy_node()
    with pytest.raises(ValueError, match="clock_jump_s"):
        from scanbot_sim_bridge.config import SimBridgeConfig

        SimBridgeConfig(clock_jump_at_s=5.0, clock_jump_s=-6.0)


def test_lockstep_starts_when_the_remapped_depth_topic_has_a_subscriber(rclpy_context):
    """fetch_sim remaps the depth topic to the Fetch's name: the lockstep start-up must count
    subscribers on that name (it counted /camera/depth/image_raw and waited its 120 s)."""
    from nav_msgs.msg import OccupancyGrid

    values = {**PARAMS, "lockstep_topic": "/scanbot/occupancy"}
    sim = SimBridgeNode(context=rclpy_context,
                        parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
                        cli_args=["--ros-args", "-r",
                                  "/camera/depth/image_raw:=/head_camera/depth_registered/image_raw"])  # fmt: skip
    node = Node("fetch_probe", context=rclpy_context)
    got = []
    node.create_subscription(Image, "/head_camera/depth_registered/image_raw", got.append, SENSOR)
    node.create_publisher(OccupancyGrid, "/scanbot/occupancy", LATCHED)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)
    ex.add_node(node)
    try:
        assert sim.pub_depth.topic_name == "/head_camera/depth_registered/image_raw"
        assert spin_until(ex, lambda: len(got) >= 1, wall_limit_s=20.0), "never started"
    finally:
        ex.shutdown()
        node.destroy_node()
        sim.destroy_node()
