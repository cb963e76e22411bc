# slam_fusion parameters: field names of scanbot_perception.config (units in the names).
slam_fusion:
  ros__parameters:
    depth_topic: "/camera/depth/image_raw"
    camera_info_topic: "/camera/depth/camera_info"
    instances_topic: "/camera/instances/image_raw"
    categories_topic: "/camera/instances/categories"
    odom_topic: "/odom"
    external_pose_topic: "/sim/ground_truth/odom"
    pose_topic: "/scanbot/pose"
    frame_cloud_topic: "/scanbot/frame_cloud"
    map_cloud_topic: "/scanbot/map_cloud"
    object_map_topic: "/scanbot/object_map"
    save_service: "/scanbot/save"
    map_frame: "map"
    odom_frame: "odom"
    base_frame: "base_link"
    publish_tf: true          # REP-105 map→odom on /tf with every pose
    camera_xyz_m: [0.0, 0.0, 1.25]
    camera_rpy_rad: [-1.570796, 0.0, -1.570796]
    odom_origin_xyyaw: [0.0, 0.0, 0.0]
    max_odom_age_s: 0.2
    instance_sync_tol_s: 0.02
    depth_decimation: 1        # every n-th pixel (5: 640x480 -> 128x96)
    map_cloud_period_s: 15.0   # TSDF surface (2.0 s to extract once measured; the lockstep waits)
    object_map_period_s: 5.0   # object voxels, for the local policy
    diagnostics_period_s: 1.0
    frame_cloud_voxel_m: 0.0
    output_dir: "runs/perception"
    checkpoint_period_s: 5.0   # TSDF, object map, pose to <output_dir>/checkpoint/
    checkpoint_max_share: 0.05   # at most 5 % of wall time: a write of t s waits t / 0.05 for the next
    restore_checkpoint: false   # the launcher sets it true when it respawns the node
    pose:
      mode: "odometry_model"      # odometry_model | odometry_icp | odometry | external
      voxel_size_m: 0.08
      max_range_m: 6.0
      min_range_m: 0.2
      fixed_threshold_m: 0.1
      max_points_per_voxel: 10
      max_num_iterations: 10
      convergence_criterion: 0.001
      min_points: 200
      min_extent_m: 0.3
      min_constraint_ratio: 0.15
      max_correction_m: 0.25
      max_correction_rad: 0.15
      icp_weight: 1.0
      planar: true
      max_num_threads: 1
      # odometry_model: frame-to-model tracking against the TSDF, Kalman-fused with odometry
      model_depth_max_m: 4.0
      model_iterations: 8
      model_pixel_stride: 3
      model_correspondence_m: 0.15
      model_refresh_frames: 12
      model_refresh_m: 1.0
      model_refresh_rad: 0.35
      model_min_fitness: 0.3
      model_depth_outlier_m: 0.07
      model_depth_huber_m: 0.02
      model_normal_agreement: 0.8
      model_sigma_xy_m: 0.02
      model_sigma_yaw_rad: 0.01
      odom_sigma_per_m: 0.03
      odom_yaw_sigma_per_rad: 0.15
      odom_yaw_sigma_per_m: 0.01
      odom_turn_scale_sigma: 0.03
      odom_turn_scale_walk: 0.001
      odom_yaw_rate_sigma: 0.005
      odom_yaw_rate_walk: 1.0e-5
      odom_distance_scale_sigma: 0.02
      odom_distance_scale_walk: 0.001
      model_gate_chi2: 11.34
      model_reject_inflation: 1.0
      model_reject_agree_m: 0.05
      model_reject_agree_rad: 0.05
      model_skip_gated_frames: false
      model_yaw_search_rad: 0.15
      model_yaw_search_steps: 0
      model_doubt_search_steps: 6
      model_doubt_max_frames: 12
      model_doubt_slack_m: 0.1
      model_doubt_slack_rad: 0.1
      model_doubt_margin: 0.05
      model_doubt_confirm: true
      model_degraded_sigma_m: 0.05
      model_degraded_sigma_rad: 0.05
      # loop closure over keyframes (odometry_model; docs/perception.md "Loop closure")
      loop_closure: false
      loop_keyframe_m: 0.3
      loop_keyframe_rad: 0.26
      loop_voxel_m: 0.05
      loop_search_radius_m: 1.0
      loop_search_rad: 0.6
      loop_min_travel_m: 8.0
      loop_submap_keyframes: 3
      loop_max_tries: 2
      loop_icp_distance_m: 0.08
      loop_min_fitness: 0.5
      loop_max_rmse_m: 0.03
      loop_max_correction_m: 0.5
      loop_max_correction_rad: 0.2
      loop_min_correction_m: 0.03
      loop_min_correction_rad: 0.01
      loop_edge_weight: 1.0
      loop_keep_frames: true
    tsdf:
      voxel_size_m: 0.05
      block_resolution: 8
      block_count: 20000
      trunc_voxel_multiplier: 4.0
      max_depth_m: 4.0
      weight_threshold: 0.5
    object_map:
      voxel_size_m: 0.02
      min_range_m: 0.1
      max_range_m: 3.0
      best_distance_m: 1.5
      max_distance_m: 3.0
      eta: 1.0
      psi_t_rad: 0.785398
    cloud:
      min_depth_m: 0.1
      max_depth_m: 3.0
      pixel_stride: 1
