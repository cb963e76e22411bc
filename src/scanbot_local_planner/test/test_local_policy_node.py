"""local_policy node with real rclpy, in-process: object map + ROI in, NBV goal out."""

import json
import math
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from scanbot_common import conversions as cv
from scanbot_common import qos
from scanbot_common.core.cloud_codec import FLOAT32, UINT32, fields_to_dtype
from scanbot_common.core.grid import GridMap
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_local_planner.local_policy_node import LocalPolicyNode, object_map_from_cloud

FIELDS = (("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1),
          ("instance", 12, UINT32, 1), ("quality", 16, FLOAT32, 1))  # fmt: skip


def _object_cloud():
    ys, zs = np.meshgrid(np.arange(-0.29, 0.3, 0.02), np.arange(0.01, 0.8, 0.02))
    arr = np.zeros(ys.size, fields_to_dtype(FIELDS, 20, False))
    arr["x"], arr["y"], arr["z"] = 2.01, ys.ravel(), zs.ravel()
    arr["instance"], arr["quality"] = 5, 0.9
    return cv.structured_to_cloud(arr, "map")


def _call(ex, client):
    fut = client.call_async(Trigger.Request())
    end = time.monotonic() + 10
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    return fut.result()


def test_select_returns_a_view_of_the_unseen_side(rclpy_context):
    node = LocalPolicyNode(context=rclpy_context)
    peer = rclpy.create_node("peer", context=rclpy_context)
    got = []
    peer.create_subscription(PoseStamped, "/scanbot/nbv_goal", got.append, qos.COMMAND)
    markers = []
    peer.create_subscription(MarkerArray, "/scanbot/markers", markers.append, qos.COMMAND)
    grid_pub = peer.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    obj_pub = peer.create_publisher(PointCloud2, "/scanbot/object_map", qos.LATCHED)
    pose_pub = peer.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
    roi_pub = peer.create_publisher(PoseStamped, "/scanbot/roi_goal", qos.COMMAND)
    client = peer.create_client(Trigger, "/local_policy/select")
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    assert client.wait_for_service(timeout_sec=10.0)
    assert _call(ex, client).message.startswith("STOP: no occupancy")

    occ = np.zeros((200, 200), np.int8)
    grid = GridMap(occ, 0.05, (-5.0, -5.0))
    rc = grid.world_to_cell(np.array([[2.0, -0.3], [2.6, 0.3]]))
    occ[rc[0, 0] : rc[1, 0] + 1, rc[0, 1] : rc[1, 1] + 1] = 100
    grid_pub.publish(cv.grid_to_occupancy(GridMap(occ, 0.05, (-5.0, -5.0))))
    obj_pub.publish(_object_cloud())
    end = time.monotonic() + 10
    while (
        node.grid is None or node.objects.size == 0 or node.roi is None
    ) and time.monotonic() < end:
        pose_pub.publish(
            cv.transform_to_odometry(se2_to_matrix(0.0, 0.0, 0.0), "map", "base_link")
        )
        roi_pub.publish(cv.transform_to_pose_stamped(se2_to_matrix(2.3, 0.0, 0.0), "map"))
        ex.spin_once(timeout_sec=0.05)
    resp = _call(ex, client)
    assert resp.success, resp.message
    view = json.loads(resp.message)
    assert view["objects"] == [5] and view["x"] > 1.5
    end = time.monotonic() + 5
    while not got and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    yaw = cv.pose_stamped_to_transform(got[0]).T
    assert math.isclose(math.atan2(yaw[1, 0], yaw[0, 0]), view["yaw"], abs_tol=1e-6)
    # markers: candidate arrows coloured by feasibility, the selected object's box
    end = time.monotonic() + 5
    while not any(m.ns == "objects" for a in markers for m in a.markers) and (
        time.monotonic() < end
    ):
        ex.spin_once(timeout_sec=0.05)
    last = [m for m in markers[-1].markers]
    arrows = [m for m in last if m.ns == "candidates" and m.action == Marker.ADD]
    colours = {(round(m.color.r, 2), round(m.color.g, 2)) for m in arrows}
    assert len(arrows) >= 8 and colours <= {(0.1, 0.9), (0.9, 0.1)}
    box = next(m for m in last if m.ns == "objects")
    assert box.id == 5 and box.type == Marker.CUBE
    # the test cloud is the face the robot saw: x = 2.0 m, 0.6 m wide, 0.8 m high
    assert 1.9 < box.pose.position.x < 2.7 and box.scale.y > 0.4 and box.scale.z > 0.6
    # ~/reset (the next scan of one graph): the taken view, map, objects, pose and ROI go
    assert node.policy.taken
    # the ROI / pose loop above may still have messages in flight: retire its publishers
    # and drain them, or one taken after the reset refills the ROI (CI of session 6)
    peer.destroy_publisher(roi_pub)
    peer.destroy_publisher(pose_pub)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    reset = _call(ex, peer.create_client(Trigger, "/local_policy/reset"))
    assert reset.success and node.policy.taken == [] and node.roi is None
    assert node.grid is None and node.pose is None and node.objects.size == 0
    assert _call(ex, client).message.startswith("STOP: no occupancy")
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def test_object_cloud_parser_rejects_missing_fields():
    import pytest

    with pytest.raises(ValueError, match="quality"):
        object_map_from_cloud(cv.points_to_cloud(np.zeros((3, 3), np.float32), "map"))


def test_learned_policy_node_answers_like_the_core(rclpy_context, tmp_path):
    """policy: learned with a model_path: the node's answer is the core's on the same inputs."""
    import torch
    from rclpy.parameter import Parameter

    from scanbot_local_planner.core.interface import LocalObservation
    from scanbot_local_planner.core.learned_nbv import (
        LearnedNbvConfig,
        LearnedNbvPolicy,
        LocalNet,
        save_model,
    )

    torch.manual_seed(0)
    save_model(tmp_path / "m", LocalNet(), LearnedNbvConfig(min_gain_voxels=0.0))
    node, peer, ex, client = _selecting_node(rclpy_context, [
        Parameter("policy", value="learned"), Parameter("model_path", value=str(tmp_path / "m"))])  # fmt: skip
    assert isinstance(node.policy, LearnedNbvPolicy)
    cloud, grid = _object_cloud(), node.grid
    resp = _call(ex, client)
    core = LearnedNbvPolicy.from_dir(tmp_path / "m")
    want = core.select(LocalObservation(object_map_from_cloud(cloud), grid, (0.0, 0.0, 0.0),
                                        (2.3, 0.0)))  # fmt: skip
    if want.stop:
        assert not resp.success and resp.message.startswith("STOP")
    else:
        assert resp.success, resp.message
        view = json.loads(resp.message)
        assert np.allclose([view["x"], view["y"], view["yaw"]], want.view)
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def _selecting_node(rclpy_context, overrides):
    """A local_policy node with ``overrides`` and a peer feeding it the box scene of the tests
    above; returns (node, peer, executor, select client) once the node has every input."""
    node = LocalPolicyNode(context=rclpy_context, parameter_overrides=overrides)
    peer = rclpy.create_node("peer", context=rclpy_context)
    grid_pub = peer.create_publisher(OccupancyGrid, "/scanbot/occupancy", qos.LATCHED)
    obj_pub = peer.create_publisher(PointCloud2, "/scanbot/object_map", qos.LATCHED)
    pose_pub = peer.create_publisher(Odometry, "/scanbot/pose", qos.COMMAND)
    roi_pub = peer.create_publisher(PoseStamped, "/scanbot/roi_goal", qos.COMMAND)
    client = peer.create_client(Trigger, "/local_policy/select")
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    assert client.wait_for_service(timeout_sec=10.0)
    occ = np.zeros((200, 200), np.int8)
    grid = GridMap(occ, 0.05, (-5.0, -5.0))
    rc = grid.world_to_cell(np.array([[2.0, -0.3], [2.6, 0.3]]))
    occ[rc[0, 0] : rc[1, 0] + 1, rc[0, 1] : rc[1, 1] + 1] = 100
    grid_pub.publish(cv.grid_to_occupancy(grid))
    obj_pub.publish(_object_cloud())
    end = time.monotonic() + 10
    while (
        node.grid is None or node.objects.size == 0 or node.roi is None
    ) and time.monotonic() < end:
        pose_pub.publish(
            cv.transform_to_odometry(se2_to_matrix(0.0, 0.0, 0.0), "map", "base_link")
        )
        roi_pub.publish(cv.transform_to_pose_stamped(se2_to_matrix(2.3, 0.0, 0.0), "map"))
        ex.spin_once(timeout_sec=0.05)
    return node, peer, ex, client


def _close(node, peer, ex):
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def _view(resp):
    assert resp.success, resp.message
    v = json.loads(resp.message)
    return (v["x"], v["y"], v["yaw"])


def test_a_respawned_node_resumes_its_memory_of_taken_views(rclpy_context, tmp_path):
    """Found by the kill table: a restarted greedy planner re-sent views it had already sent.
    The node writes its memory after every decision; restore_checkpoint (what the launcher
    adds on a respawn) brings it back, so the restarted node answers what the dead one would
    have; ~/reset deletes it."""
    from rclpy.parameter import Parameter

    run = Parameter("output_dir", value=str(tmp_path))
    node, peer, ex, client = _selecting_node(rclpy_context, [run])
    first, second = _view(_call(ex, client)), _view(_call(ex, client))
    assert first != second
    _close(node, peer, ex)
    saved = json.loads((tmp_path / "checkpoint" / "local_policy.json").read_text())
    assert saved["policy"] == "greedy" and saved["selected"] == 2
    assert [tuple(v) for v in saved["memory"]["taken"]] == [first, second]

    # a fresh start (no restore_checkpoint) ignores it: the first view is sent again
    node, peer, ex, client = _selecting_node(rclpy_context, [run])
    assert _view(_call(ex, client)) == first
    _close(node, peer, ex)
    (tmp_path / "checkpoint" / "local_policy.json").write_text(json.dumps(saved))

    restart = [run, Parameter("restore_checkpoint", value=True)]
    node, peer, ex, client = _selecting_node(rclpy_context, restart)
    assert node.selected == 2
    third = _view(_call(ex, client))
    assert third not in (first, second)
    reset = peer.create_client(Trigger, "/local_policy/reset")
    assert reset.wait_for_service(timeout_sec=10.0)
    assert _call(ex, reset).success
    assert not (tmp_path / "checkpoint" / "local_policy.json").exists()
    _close(node, peer, ex)


def test_a_malformed_or_foreign_checkpoint_is_refused_and_the_node_starts_clean(
    rclpy_context, tmp_path
):
    from rclpy.parameter import Parameter

    ck = tmp_path / "checkpoint" / "local_policy.json"
    ck.parent.mkdir()
    restart = [Parameter("output_dir", value=str(tmp_path)),
               Parameter("restore_checkpoint", value=True)]  # fmt: skip
    for text in ("{not json", json.dumps({"policy": "learned", "memory": {"taken": []}}),
                 json.dumps({"policy": "greedy", "memory": {"taken": [[0, "a", 0]]}})):  # fmt: skip
        ck.write_text(text)
        node = LocalPolicyNode(context=rclpy_context, parameter_overrides=restart)
        assert node.policy.memory() == {"taken": []} and node.selected == 0
        node.destroy_node()


def test_a_deactivated_local_policy_answers_inactive_and_resumes(rclpy_context):
    """The local policy is a managed node: deactivated (over DDS), ``select`` answers the
    inactive refusal the mission asks again for (not a STOP the mission would act on) and
    takes no view; activated, it answers from the inputs it kept."""
    from scanbot_common.core.select_protocol import LOCAL_INACTIVE, is_not_ready
    from scanbot_common.testing import lifecycle_state, lifecycle_transition, spinner

    node, peer, ex, client = _selecting_node(rclpy_context, [])
    spin_until = spinner(ex)

    try:
        assert lifecycle_transition(peer, "local_policy", "deactivate", spin_until)
        assert lifecycle_state(peer, "local_policy", spin_until) == "inactive"
        got = _call(ex, client)
        assert (got.success, got.message) == (False, LOCAL_INACTIVE)
        assert is_not_ready(got.success, got.message)
        assert node.selected == 0 and node.inactive_drops["select"] == 1
        assert lifecycle_transition(peer, "local_policy", "activate", spin_until)
        _view(_call(ex, client))
        assert node.selected == 1
    finally:
        _close(node, peer, ex)
