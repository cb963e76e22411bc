"""replay on a small bag written from the simulator: with and without ground truth."""

import json

import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from scanbot_bringup.core.bag import BagRecorder
from scanbot_bringup.replay import main as replay_main
from scanbot_bringup.replay import replay
from scanbot_common import conversions as cv
from scanbot_sim_bridge.core.scene import generate_scene
from scanbot_sim_bridge.core.world import SimWorld


def _write_bag(path, with_gt: bool, frames: int = 12):
    scene = generate_scene("small", 100_000)
    world = SimWorld(scene)
    rec = BagRecorder(path)
    topics = {"/camera/depth/image_raw": "sensor_msgs/msg/Image",
              "/camera/depth/camera_info": "sensor_msgs/msg/CameraInfo",
              "/camera/instances/image_raw": "sensor_msgs/msg/Image",
              "/odom": "nav_msgs/msg/Odometry", "/tf_static": "tf2_msgs/msg/TFMessage"}  # fmt: skip
    if with_gt:
        topics.update({"/sim/ground_truth/odom": "nav_msgs/msg/Odometry",
                       "/sim/scene": "std_msgs/msg/String"})  # fmt: skip
    for t, m in topics.items():
        rec.add_topic(t, m)

    static = cv.tf_message(cv.transform_to_tf(world.T_base_camera, "base_link", "cam"))
    rec.write("/tf_static", 0, serialize_message(static))
    if with_gt:
        rec.write("/sim/scene", 0, serialize_message(String(data=scene.to_json())))
    for _frame in range(frames):
        for _ in range(10):
            world.step(0.0, 0.8)  # turn in place: ~0.16 rad per frame
        stamp = int(world.time_s * 1e9)
        f = world.render()
        rec.write("/camera/depth/image_raw", stamp,
                  serialize_message(cv.metres_to_depth_image(f.depth_m, "cam", stamp)))  # fmt: skip
        rec.write("/camera/instances/image_raw", stamp,
                  serialize_message(cv.ids_to_instance_image(f.instance_ids, "cam", stamp)))  # fmt: skip
        rec.write("/camera/depth/camera_info", stamp,
                  serialize_message(cv.intrinsics_to_camera_info(world.intrinsics, "cam", stamp)))  # fmt: skip
        rec.write("/odom", stamp, serialize_message(
            cv.transform_to_odometry(world.T_odom_base, "odom", "base_link", stamp)))  # fmt: skip
        if with_gt:
            rec.write("/sim/ground_truth/odom", stamp, serialize_message(
                cv.transform_to_odometry(world.T_map_base, "map", "base_link", stamp)))  # fmt: skip
    rec.close()


def test_replay_with_ground_truth_computes_every_metric(tmp_path):
    _write_bag(tmp_path / "bag", with_gt=True)
    r = replay(tmp_path / "bag", "gt")
    assert r["frames"] == 12 and r["frames_skipped"] == 0
    for k in ("mc", "oc", "oq"):
        assert 0.0 < r[k] <= 1.0
    assert 0.0 < r["sc"]["0.05"] <= 1.0


def test_replay_without_ground_truth_omits_gt_metrics(tmp_path, capsys):
    _write_bag(tmp_path / "bag", with_gt=False)
    assert replay_main([str(tmp_path / "bag"), "--pose-mode", "gt"]) == 2  # no GT pose in it
    assert "ground_truth" in capsys.readouterr().err
    assert replay_main([str(tmp_path / "bag"), "--pose-mode", "slam"]) == 0
    r = json.loads((tmp_path / "replay_metrics.json").read_text())
    assert r["omitted"] == ["mc", "sc", "oc", "oq"] and "mc" not in r
    assert r["frames"] == 12
    assert np.isfinite(r["distance_m_estimated"])
