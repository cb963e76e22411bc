"""global_policy node with real rclpy, in-process: select → ROI goal published."""

import io
import json
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String, UInt8MultiArray
from std_srvs.srv import Trigger

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.grid import GridMap
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_global_planner.core.decision_record import explain, load_decision
from scanbot_global_planner.global_policy_node import GlobalPolicyNode


def _call(ex, client, timeout=10.0):
    fut = client.call_async(Trigger.Request())
    end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert fut.done(), "service call timed out"
    return fut.result()


def test_select_publishes_a_frontier_goal_and_blacklists_failures(rclpy_context, tmp_path):
    records = tmp_path / "decisions"
    node = GlobalPolicyNode(context=rclpy_context, parameter_overrides=[
        Parameter("decisions_dir", Parameter.Type.STRING, str(records))])  # fmt: skip
    peer = rclpy.create_node("peer", context=rclpy_context)
    goals = []
    peer.create_subscription(PoseStamped, "/scanbot/roi_goal", goals.append, qos.COMMAND)
    grid_pub = peer.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    pose_pub = peer.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
    res_pub = peer.create_publisher(String, "/scanbot/navigation_result", qos.COMMAND)
    client = peer.create_client(Trigger, "/global_policy/select")
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    assert client.wait_for_service(timeout_sec=10.0)

    first = _call(ex, client)
    assert not first.success and "no occupancy grid" in first.message

    occ = np.zeros((40, 40), np.int8)
    occ[:, :2] = -1  # one frontier along the left edge
    grid_pub.publish(cv.grid_to_occupancy(GridMap(occ, 0.1, (0.0, 0.0))))
    end = time.monotonic() + 10
    while (node.grid is None or node.pose is None) and time.monotonic() < end:
        pose_pub.publish(
            cv.transform_to_odometry(se2_to_matrix(2.0, 2.0, 0.0), "map", "base_link")
        )
        ex.spin_once(timeout_sec=0.05)
    resp = _call(ex, client)
    assert resp.success, resp.message
    goal = json.loads(resp.message)
    assert goal["x"] < 0.5 and goal["source"] == "frontier"
    end = time.monotonic() + 5
    while not goals and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert goals and goals[0].header.frame_id == "map"
    q = goals[0].pose.orientation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0)  # any heading

    # the navigator reports it unreachable → blacklisted; the only frontier is gone
    res_pub.publish(String(data=json.dumps(
        {"source": "roi", "status": "unreachable", "goal_xy": [goal["x"], goal["y"]]})))  # fmt: skip
    end = time.monotonic() + 5
    while not node.failed and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    pose_pub.publish(cv.transform_to_odometry(se2_to_matrix(2.0, 2.0, 0.0), "map", "base_link"))
    ex.spin_once(timeout_sec=0.1)
    again = _call(ex, client)
    assert not again.success and again.message == "no goal left"

    # both answered decisions are on disk with what they were made on (the "not ready" one,
    # made on nothing, is not); replaying the last explains it: the only frontier is blacklisted
    assert sorted(p.name for p in records.iterdir()) == ["0000.npz", "0001.npz"]
    obs0, answer0, visited0 = load_decision(records / "0000.npz")
    assert answer0["success"] and json.loads(answer0["message"])["x"] == goal["x"]
    np.testing.assert_array_equal(obs0.occupancy.data, occ)
    assert obs0.pose_xy_yaw == (2.0, 2.0, 0.0) and visited0 == ()
    obs1, answer1, visited1 = load_decision(records / "0001.npz")
    assert answer1 == {"success": False, "message": "no goal left"}
    assert obs1.failed_goals_xy == ((goal["x"], goal["y"]),) and len(visited1) == 1
    report = explain(records / "0001.npz", out=io.StringIO())
    assert report["frontiers_connected"] == 0 and report["frontiers_unconnected"] == 0
    assert report["frontiers_without_memory_or_blacklist"] == 1

    # ~/reset (the next scan of one graph): blacklist, memory, map and pose forgotten; the
    # same frontier is offered again once a new grid and pose came; the records go on
    reset = _call(ex, peer.create_client(Trigger, "/global_policy/reset"))
    assert reset.success and node.failed == [] and node.grid is None  # (a queued pose may come)
    assert not _call(ex, client).success  # no map yet
    grid_pub.publish(cv.grid_to_occupancy(GridMap(occ, 0.1, (0.0, 0.0))))
    end = time.monotonic() + 10
    while (node.grid is None or node.pose is None) and time.monotonic() < end:
        pose_pub.publish(
            cv.transform_to_odometry(se2_to_matrix(2.0, 2.0, 0.0), "map", "base_link")
        )
        ex.spin_once(timeout_sec=0.05)
    after = _call(ex, client)
    assert after.success and json.loads(after.message)["x"] == goal["x"], after.message
    assert (records / "0002.npz").is_file(), "decision records are not overwritten"
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def test_learned_policy_node_answers_from_the_published_maps(rclpy_context):
    from rclpy.parameter import Parameter

    from scanbot_common.core.select_protocol import GLOBAL_NO_QUALITY_MAP
    from scanbot_global_planner.core.decision_env import FastDecisionEnv
    from scanbot_global_planner.core.learned import LearnedPolicy, find_model_dir
    from scanbot_global_planner.core.view_table import ViewTable, table_camera
    from scanbot_sim_bridge.core.example_scenes import two_rooms

    env = FastDecisionEnv(ViewTable.build(two_rooms(), table_camera()))
    obs = env.reset()
    expected = LearnedPolicy.from_dir(find_model_dir()).select(obs)  # the runner's decision

    node = GlobalPolicyNode(context=rclpy_context,
                            parameter_overrides=[Parameter("policy", value="learned")])  # fmt: skip
    peer = rclpy.create_node("peer", context=rclpy_context)
    grid_pub = peer.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    pose_pub = peer.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
    q_pub = peer.create_publisher(UInt8MultiArray, "/scanbot/quality_map", qos.LATCHED)
    client = peer.create_client(Trigger, "/global_policy/select")
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    assert client.wait_for_service(timeout_sec=10.0)
    x, y, yaw = obs.pose_xy_yaw
    grid_pub.publish(cv.grid_to_occupancy(obs.occupancy))
    end = time.monotonic() + 10
    while (node.grid is None or node.pose is None) and time.monotonic() < end:
        pose_pub.publish(cv.transform_to_odometry(se2_to_matrix(x, y, yaw), "map", "base_link"))
        ex.spin_once(timeout_sec=0.05)
    early = _call(ex, client)
    assert not early.success and early.message == GLOBAL_NO_QUALITY_MAP
    q_pub.publish(cv.chw_to_multiarray(env.qmap.to_uint8(), env.qmap.names))
    end = time.monotonic() + 10
    while node.quality is None and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    pose_pub.publish(cv.transform_to_odometry(se2_to_matrix(x, y, yaw), "map", "base_link"))
    ex.spin_once(timeout_sec=0.1)
    resp = _call(ex, client)
    assert resp.success, resp.message
    goal = json.loads(resp.message)
    assert goal["source"] == "learned"
    assert abs(goal["x"] - expected.xy_m[0]) < 1e-6 and abs(goal["y"] - expected.xy_m[1]) < 1e-6
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def _ready_node(rclpy_context, overrides, occ):
    """A global_policy node with ``overrides`` fed the grid ``occ`` (0.1 m cells at the
    origin) and a pose at (2, 2) by a peer; (node, peer, executor, select client, results)."""
    node = GlobalPolicyNode(context=rclpy_context, parameter_overrides=overrides)
    peer = rclpy.create_node("peer", context=rclpy_context)
    grid_pub = peer.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    pose_pub = peer.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
    res_pub = peer.create_publisher(String, "/scanbot/navigation_result", qos.COMMAND)
    client = peer.create_client(Trigger, "/global_policy/select")
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    assert client.wait_for_service(timeout_sec=10.0)
    grid_pub.publish(cv.grid_to_occupancy(GridMap(occ, 0.1, (0.0, 0.0))))
    end = time.monotonic() + 10
    while (node.grid is None or node.pose is None) and time.monotonic() < end:
        pose_pub.publish(
            cv.transform_to_odometry(se2_to_matrix(2.0, 2.0, 0.0), "map", "base_link")
        )
        ex.spin_once(timeout_sec=0.05)
    return node, peer, ex, client, res_pub


def test_a_respawned_node_resumes_its_memory_and_decision_records(rclpy_context, tmp_path):
    """A restarted frontier node (restore_checkpoint, as the launcher adds on a respawn) goes
    on where the dead one stopped: the visited ROI and the failed goal are not offered again,
    the decision records are not overwritten; a fresh start ignores the checkpoint."""
    occ = np.zeros((40, 40), np.int8)
    occ[:, :2] = -1  # a frontier along the left edge
    occ[:2, 20:] = -1  # and one along the bottom
    records = tmp_path / "decisions"
    base = [Parameter("output_dir", value=str(tmp_path)),
            Parameter("decisions_dir", value=str(records))]  # fmt: skip
    node, peer, ex, client, res_pub = _ready_node(rclpy_context, base, occ)
    first = json.loads(_call(ex, client).message)
    res_pub.publish(String(data=json.dumps(
        {"source": "roi", "status": "unreachable", "goal_xy": [first["x"], first["y"]]})))  # fmt: skip
    end = time.monotonic() + 5
    while not node.failed and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    second = json.loads(_call(ex, client).message)
    assert (second["x"], second["y"]) != (first["x"], first["y"])
    want = _call(ex, client)  # what the node would answer next
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()
    saved = json.loads((tmp_path / "checkpoint" / "global_policy.json").read_text())
    assert saved["decisions"] == 3 and saved["failed"] == [[first["x"], first["y"]]]
    assert len(saved["memory"]["visited"]) == 2 + int(want.success)

    # restart: restore the checkpoint as it was after the second decision
    saved["decisions"], saved["selected"] = 2, 2
    saved["memory"]["visited"] = saved["memory"]["visited"][:2]
    (tmp_path / "checkpoint" / "global_policy.json").write_text(json.dumps(saved))
    restart = [*base, Parameter("restore_checkpoint", value=True)]
    node, peer, ex, client, _ = _ready_node(rclpy_context, restart, occ)
    assert node.failed == [(first["x"], first["y"])] and node.decisions == 2
    got = _call(ex, client)
    assert (got.success, got.message) == (want.success, want.message)
    assert sorted(p.name for p in records.iterdir()) == ["0000.npz", "0001.npz", "0002.npz"]
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()

    # a fresh start (no restore) begins again: the first ROI is offered first
    node, peer, ex, client, _ = _ready_node(rclpy_context, base, occ)
    assert json.loads(_call(ex, client).message)["x"] == first["x"]
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def test_a_malformed_or_foreign_checkpoint_is_refused(rclpy_context, tmp_path):
    ck = tmp_path / "checkpoint" / "global_policy.json"
    ck.parent.mkdir()
    restart = [Parameter("output_dir", value=str(tmp_path)),
               Parameter("restore_checkpoint", value=True)]  # fmt: skip
    good = {"policy": "frontier", "selected": 1, "decisions": 1, "failed": [],
            "memory": {"visited": [[1.0, 2.0]]}}  # fmt: skip
    for bad in ("[]", json.dumps({**good, "policy": "random"}),
                json.dumps({**good, "decisions": -1}), json.dumps({**good, "failed": [[1.0]]}),
                json.dumps({**good, "memory": {"visited": [[1.0, "x"]]}})):  # fmt: skip
        ck.write_text(bad)
        node = GlobalPolicyNode(context=rclpy_context, parameter_overrides=restart)
        assert node.policy.visited == [] and node.decisions == 0 and node.failed == []
        node.destroy_node()
    ck.write_text(json.dumps(good))
    node = GlobalPolicyNode(context=rclpy_context, parameter_overrides=restart)
    assert node.policy.visited == [(1.0, 2.0)] and node.decisions == 1
    node.destroy_node()


def test_a_deactivated_policy_answers_inactive_and_resumes_with_its_memory(rclpy_context,
                                                                           tmp_path):  # fmt: skip
    """The global policy is a managed node: deactivated (over DDS), ``select`` answers the
    inactive refusal the mission asks again for, and decides nothing; activated, it goes on
    with its memory (the visited ROI not offered again); cleanup forgets it (as ~/reset);
    shut down, it answers "finalized"."""
    from scanbot_common.core.select_protocol import GLOBAL_FINALIZED, GLOBAL_INACTIVE, is_not_ready
    from scanbot_common.testing import lifecycle_transition, spinner

    occ = np.zeros((40, 40), np.int8)
    occ[:, :2] = -1
    occ[:2, 20:] = -1
    node, peer, ex, client, _ = _ready_node(rclpy_context, [], occ)
    spin_until = spinner(ex)

    try:
        first = json.loads(_call(ex, client).message)
        assert lifecycle_transition(peer, "global_policy", "deactivate", spin_until)
        decisions = node.decisions
        got = _call(ex, client)
        assert (got.success, got.message) == (False, GLOBAL_INACTIVE)
        assert is_not_ready(got.success, got.message)  # the mission asks again
        assert node.decisions == decisions and node.inactive_drops["select"] == 1
        assert lifecycle_transition(peer, "global_policy", "activate", spin_until)
        second = json.loads(_call(ex, client).message)
        assert (second["x"], second["y"]) != (first["x"], first["y"])  # memory kept
        assert lifecycle_transition(peer, "global_policy", "deactivate", spin_until)
        assert lifecycle_transition(peer, "global_policy", "cleanup", spin_until)
        assert lifecycle_transition(peer, "global_policy", "configure", spin_until)
        assert lifecycle_transition(peer, "global_policy", "activate", spin_until)
        assert node.grid is None  # cleanup dropped the inputs too: the next grid is awaited
        assert lifecycle_transition(peer, "global_policy", "shutdown", spin_until)
        got = _call(ex, client)  # finalized: never again (the mission aborts on it)
        assert (got.success, got.message) == (False, GLOBAL_FINALIZED)
        assert not is_not_ready(got.success, got.message)
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
