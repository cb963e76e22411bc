# sim_bridge parameters: names = SimBridgeConfig fields (sections camera/robot/noise), see docs/sim.md
sim_bridge:
  ros__parameters:
    scene_file: ''
    split: small
    seed: 0
    real_time_factor: 1.0
    camera_rate_hz: 10.0
    odom_rate_hz: 50.0
    diagnostics_rate_hz: 1.0
    cmd_timeout_s: 0.5
    cmd_vel_stamped: false
    map_frame: map
    odom_frame: odom
    base_frame: base_link
    camera_frame: camera_depth_optical_frame
    depth_encoding: "16UC1"   # millimetres, as a structured-light camera (or 32FC1 metres)
    publish_tf: true   # /tf odom→base_link with the odometry, /tf_static the camera mount
    sensor_qos: sensor
    latched_qos: latched
    command_qos: command
    lockstep_topic: ''
    lockstep_type: nav_msgs/msg/OccupancyGrid
    lockstep_timeout_s: 5.0
    renderer: raycast
    camera:
      width_px: 128
      height_px: 128
      hfov_deg: 90.0
      height_m: 1.25
      tilt_deg: 0.0
      x_offset_m: 0.0
      min_range_m: 0.1
      max_range_m: 10.0
    robot:
      radius_m: 0.3
      height_m: 1.3
      max_linear_mps: 1.0
      max_angular_radps: 1.5
      sim_rate_hz: 50.0
      max_substep_m: 0.02
    noise:
      seed: 0
      depth_sigma_base_m: 0.0
      depth_sigma_quadratic_per_m: 0.0
      depth_dropout: 0.0
      odom_linear_sigma: 0.0
      odom_angular_sigma: 0.0
      odom_yaw_drift_radps: 0.0
