# The ScanBot graph on a Fetch (or any base with a depth camera and wheel odometry).
# `ros2 launch scanbot_bringup robot.launch.yaml` on a full ROS 2 Jazzy install, or
# `python -m scanbot_bringup.cli launch $(ros2 pkg prefix scanbot_bringup)/share/scanbot_bringup/launch/robot.launch.yaml`.
# Topic names are the Fetch's own: the head camera's registered depth and camera_info, /odom,
# /cmd_vel. An instance segmentation node may publish /camera/instances/* (16UC1 ids + JSON
# categories); without one the object channels stay empty and ScanBot still explores and
# reconstructs. No ground truth exists on a robot: poses come from frame-to-model tracking
# fused with the odometry (pose_mode).
launch:
- arg: {name: run_dir, default: runs/robot}
- arg: {name: depth_topic, default: /head_camera/depth_registered/image_raw}
- arg: {name: camera_info_topic, default: /head_camera/depth_registered/camera_info}
- arg: {name: odom_topic, default: /odom}
- arg: {name: cmd_vel_topic, default: /cmd_vel}
- arg: {name: max_distance_m, default: "100.0"}
# the head camera streams 640 x 480: slam_fusion uses every 5th pixel (128 x 96); 1 = all
- arg: {name: depth_decimation, default: "5"}
# odometry_model (frame-to-model tracking against the TSDF, Kalman-fused with the odometry:
# docs/perception.md; lower ATE than KISS-ICP on every drive measured) | odometry_icp (KISS-ICP)
- arg: {name: pose_mode, default: odometry_model}
# the map-frame pose of the odometry origin "[x, y, yaw]" (a known start pose; [0, 0, 0]: the
# map frame is where the robot started)
- arg: {name: odom_origin, default: "[0.0, 0.0, 0.0]"}
# the depth camera's optical frame in base_link: "[x, y, z]" and roll, pitch, yaw (fixed
# axes x-y-z) — the default is level at 1.25 m; a Fetch head tilted down by t degrees has roll
# -(90 + t) deg (e.g. 25 deg: [-2.0071, 0.0, -1.5708])
- arg: {name: camera_xyz, default: "[0.0, 0.0, 1.25]"}
- arg: {name: camera_rpy, default: "[-1.570796, 0.0, -1.570796]"}
- node:
    pkg: scanbot_perception
    exec: slam_fusion
    name: slam_fusion
    param:
    - {from: "$(find-pkg-share scanbot_perception)/config/slam_fusion.yaml"}
    - {name: pose.mode, value: $(var pose_mode)}
    - {name: odom_origin_xyyaw, value: $(var odom_origin)}
    - {name: camera_xyz_m, value: $(var camera_xyz)}
    - {name: camera_rpy_rad, value: $(var camera_rpy)}
    - {name: depth_decimation, value: $(var depth_decimation)}
    - {name: output_dir, value: $(var run_dir)}
    - {name: depth_topic, value: $(var depth_topic)}
    - {name: camera_info_topic, value: $(var camera_info_topic)}
    - {name: odom_topic, value: $(var odom_topic)}
- node:
    pkg: scanbot_perception
    exec: quality_map
    name: quality_map
    param:
    - {from: "$(find-pkg-share scanbot_perception)/config/quality_map.yaml"}
    - {name: output_dir, value: $(var run_dir)}
- node:
    pkg: scanbot_navigation
    exec: navigator
    name: navigator
    param:
    - {from: "$(find-pkg-share scanbot_navigation)/config/navigator.yaml"}
    - {name: node.pose_source, value: odometry_tf}   # control at the odometry rate (Nav2-style)
    - {name: node.odom_topic, value: $(var odom_topic)}
    remap:
    - {from: /cmd_vel, to: $(var cmd_vel_topic)}
- node:
    pkg: scanbot_global_planner
    exec: global_policy
    name: global_policy
    param:
    - {from: "$(find-pkg-share scanbot_global_planner)/config/global_policy.yaml"}
    - {name: output_dir, value: $(var run_dir)}
- node:
    pkg: scanbot_local_planner
    exec: local_policy
    name: local_policy
    param:
    - {from: "$(find-pkg-share scanbot_local_planner)/config/local_policy.yaml"}
    - {name: output_dir, value: $(var run_dir)}
- node:
    pkg: scanbot_bringup
    exec: recorder
    name: recorder
    param:
    - name: bag_path
      value: $(var run_dir)/bag
    - name: topics
      value: ["/tf:tf2_msgs/msg/TFMessage", "/tf_static:tf2_msgs/msg/TFMessage", "$(var depth_topic):sensor_msgs/msg/Image", "$(var camera_info_topic):sensor_msgs/msg/CameraInfo", "$(var odom_topic):nav_msgs/msg/Odometry", "/scanbot/pose:nav_msgs/msg/Odometry", "/scanbot/occupancy:nav_msgs/msg/OccupancyGrid", "/scanbot/map_cloud:sensor_msgs/msg/PointCloud2", "/scanbot/roi_goal:geometry_msgs/msg/PoseStamped", "/scanbot/nbv_goal:geometry_msgs/msg/PoseStamped", "/scanbot/navigation_result:std_msgs/msg/String", "/scanbot/mission:std_msgs/msg/String"]
- node:
    pkg: scanbot_bringup
    exec: mission
    name: mission
    on_exit: shutdown
    param:
    - {from: "$(find-pkg-share scanbot_bringup)/config/mission.yaml"}
    - {name: mission.max_distance_m, value: $(var max_distance_m)}
