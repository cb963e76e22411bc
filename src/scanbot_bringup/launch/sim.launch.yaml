# The ScanBot graph in simulation. A ROS 2 YAML launch file: `ros2 launch scanbot_bringup
# sim.launch.yaml` on a full ROS install; here `python -m scanbot_bringup.cli launch` or
# `make scan` (which also sets run_dir and collects the outputs).
launch:
- arg: {name: split, default: small}
- arg: {name: seed, default: "100000"}
- arg: {name: run_dir, default: runs/latest}
- arg: {name: pose_mode, default: external}   # external (ground truth) | odometry_icp | odometry_model (SLAM)
- arg: {name: real_time_factor, default: "1.0"}
- arg: {name: max_distance_m, default: "60.0"}
- arg: {name: use_local_policy, default: "true"}
# consecutive scans in this one graph (a soak: `scanbot soak`), the graph reset between two
- arg: {name: scans, default: "1"}
# the global policy: frontier | random | learned (model_path: "" = the shipped models/global_policy)
- arg: {name: global_policy, default: frontier}
- arg: {name: model_path, default: ""}
# the local policy: greedy | learned (local_model_path: "" = the shipped models/local_policy)
- arg: {name: local_policy, default: greedy}
- arg: {name: local_model_path, default: ""}
# lockstep: the simulator holds sim time until the occupancy grid of each camera frame is out
# (repeatable runs on any machine); '' = free-running at real_time_factor
- arg: {name: lockstep_topic, default: /scanbot/occupancy}
# wheel-odometry noise of the simulated base (scan --pose-mode odometry_icp sets the in-process
# runner's SLAM-mode values: 0.02, 0.05, 0.002)
- arg: {name: odom_linear_sigma, default: "0.0"}
- arg: {name: odom_angular_sigma, default: "0.0"}
- arg: {name: odom_yaw_drift_radps, default: "0.0"}
# the depth sensor model (scan --sensor sets the preset's values; defaults: ideal)
- arg: {name: depth_sigma_base_m, default: "0.0"}
- arg: {name: depth_sigma_quadratic_per_m, default: "0.0"}
- arg: {name: depth_sigma_offset_m, default: "0.0"}
- arg: {name: depth_dropout, default: "0.0"}
- arg: {name: grazing_dropout_start_deg, default: "90.0"}
- arg: {name: grazing_dropout_full_deg, default: "90.0"}
- arg: {name: edge_dropout_m, default: "0.0"}
- arg: {name: edge_dropout_prob, default: "1.0"}
- arg: {name: odom_linear_bias, default: "0.0"}
- arg: {name: odom_turn_bias, default: "0.0"}
- arg: {name: slip_rate_hz, default: "0.0"}
- arg: {name: slip_duration_s, default: "1.0"}
- arg: {name: slip_factor, default: "0.3"}
- arg: {name: freeze_rate_hz, default: "0.0"}
- arg: {name: freeze_duration_s, default: "5.0"}
# a clock fault: at sim time clock_jump_at_s the simulator's clock jumps by clock_jump_s
# (negative: back); 0 = never (`scanbot scan --clock-jump-at-s 60 --clock-jump-s -30`)
- arg: {name: clock_jump_at_s, default: "0.0"}
- arg: {name: clock_jump_s, default: "0.0"}
- arg: {name: camera_min_range_m, default: "0.1"}
- arg: {name: camera_max_range_m, default: "10.0"}
# SLAM poses: the map-frame start pose of the robot (the odometry origin), "[x, y, yaw]"
- arg: {name: odom_origin, default: "[0.0, 0.0, 0.0]"}
# the quality map's side (metres, a 12 m multiple, centred on the start) and its matching
# global_pool = side / 0.05 / 80 (the policy observation stays 80 x 80): set both, as
# `scanbot scan` does from the scene (QualityMapConfig().sized(map_size_for_scene(scene)))
- arg: {name: map_size_m, default: "36.0"}
- arg: {name: map_global_pool, default: "9"}
- node:
    pkg: scanbot_sim_bridge
    exec: sim_bridge
    name: sim_bridge
    param:
    - {from: "$(find-pkg-share scanbot_sim_bridge)/config/sim_bridge.yaml"}
    - {name: split, value: $(var split)}
    - {name: seed, value: $(var seed)}
    - {name: real_time_factor, value: $(var real_time_factor)}
    - {name: camera_rate_hz, value: 4.0}
    - {name: lockstep_topic, value: $(var lockstep_topic)}
    - {name: noise.odom_linear_sigma, value: $(var odom_linear_sigma)}
    - {name: noise.odom_angular_sigma, value: $(var odom_angular_sigma)}
    - {name: noise.odom_yaw_drift_radps, value: $(var odom_yaw_drift_radps)}
    - {name: noise.seed, value: $(var seed)}
    - {name: noise.depth_sigma_base_m, value: $(var depth_sigma_base_m)}
    - {name: noise.depth_sigma_quadratic_per_m, value: $(var depth_sigma_quadratic_per_m)}
    - {name: noise.depth_sigma_offset_m, value: $(var depth_sigma_offset_m)}
    - {name: noise.depth_dropout, value: $(var depth_dropout)}
    - {name: noise.grazing_dropout_start_deg, value: $(var grazing_dropout_start_deg)}
    - {name: noise.grazing_dropout_full_deg, value: $(var grazing_dropout_full_deg)}
    - {name: noise.edge_dropout_m, value: $(var edge_dropout_m)}
    - {name: noise.edge_dropout_prob, value: $(var edge_dropout_prob)}
    - {name: noise.odom_linear_bias, value: $(var odom_linear_bias)}
    - {name: noise.odom_turn_bias, value: $(var odom_turn_bias)}
    - {name: noise.slip_rate_hz, value: $(var slip_rate_hz)}
    - {name: noise.slip_duration_s, value: $(var slip_duration_s)}
    - {name: noise.slip_factor, value: $(var slip_factor)}
    - {name: noise.freeze_rate_hz, value: $(var freeze_rate_hz)}
    - {name: noise.freeze_duration_s, value: $(var freeze_duration_s)}
    - {name: clock_jump_at_s, value: $(var clock_jump_at_s)}
    - {name: clock_jump_s, value: $(var clock_jump_s)}
    - {name: camera.min_range_m, value: $(var camera_min_range_m)}
    - {name: camera.max_range_m, value: $(var camera_max_range_m)}
- node:
    pkg: scanbot_perception
    exec: slam_fusion
    name: slam_fusion
    respawn: true        # restarted when it dies (perception resumes its checkpoint)
    param:
    - {from: "$(find-pkg-share scanbot_perception)/config/slam_fusion.yaml"}
    - {name: pose.mode, value: $(var pose_mode)}
    - {name: odom_origin_xyyaw, value: $(var odom_origin)}
    - {name: output_dir, value: $(var run_dir)}
    - {name: tsdf.voxel_size_m, value: 0.03}   # as the in-process runner
    - {name: tsdf.block_count, value: 30000}
- node:
    pkg: scanbot_perception
    exec: quality_map
    name: quality_map
    respawn: true        # restarted when it dies (perception resumes its checkpoint)
    param:
    - {from: "$(find-pkg-share scanbot_perception)/config/quality_map.yaml"}
    - {name: output_dir, value: $(var run_dir)}
    - {name: map.map_size_m, value: $(var map_size_m)}
    - {name: map.global_pool, value: $(var map_global_pool)}
- node:
    pkg: scanbot_navigation
    exec: navigator
    name: navigator
    respawn: true        # restarted when it dies (perception resumes its checkpoint)
    param:
    - {from: "$(find-pkg-share scanbot_navigation)/config/navigator.yaml"}
- node:
    pkg: scanbot_global_planner
    exec: global_policy
    name: global_policy
    respawn: true        # restarted when it dies (perception resumes its checkpoint)
    param:
    - {from: "$(find-pkg-share scanbot_global_planner)/config/global_policy.yaml"}
    - {name: output_dir, value: $(var run_dir)}
    - {name: policy, value: $(var global_policy)}
    - {name: model_path, value: $(var model_path)}
    - {name: decisions_dir, value: $(var run_dir)/decisions}
- node:
    pkg: scanbot_local_planner
    exec: local_policy
    name: local_policy
    respawn: true        # restarted when it dies (perception resumes its checkpoint)
    param:
    - {from: "$(find-pkg-share scanbot_local_planner)/config/local_policy.yaml"}
    - {name: output_dir, value: $(var run_dir)}
    - {name: policy, value: $(var local_policy)}
    - {name: model_path, value: $(var local_model_path)}
- node:
    pkg: scanbot_bringup
    exec: recorder
    name: recorder
    respawn: true        # a respawned recorder goes on in <run>/bag.2 (bag.3, …); bag stays
    param:
    - {name: bag_path, value: $(var run_dir)/bag}
- node:
    pkg: scanbot_bringup
    exec: mission
    name: mission
    on_exit: shutdown
    param:
    - {from: "$(find-pkg-share scanbot_bringup)/config/mission.yaml"}
    - {name: mission.max_distance_m, value: $(var max_distance_m)}
    - {name: use_local_policy, value: $(var use_local_policy)}
    - {name: scans, value: $(var scans)}
