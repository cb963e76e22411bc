# quality_map parameters: field names of scanbot_perception.config (units in the names).
quality_map:
  ros__parameters:
    frame_cloud_topic: "/scanbot/frame_cloud"
    pose_topic: "/scanbot/pose"
    categories_topic: "/camera/instances/categories"
    quality_map_topic: "/scanbot/quality_map"
    occupancy_topic: "/scanbot/occupancy"
    publish_period_s: 0.5
    occupancy_period_s: 0.0
    diagnostics_period_s: 1.0
    max_pose_age_s: 0.2
    checkpoint_period_s: 10.0   # map to <output_dir>/checkpoint/ (atomic)
    checkpoint_max_share: 0.05   # at most 5 % of wall time on checkpoints
    restore_checkpoint: false   # the launcher sets it true when it respawns the node
    output_dir: "runs/perception"
    map:
      map_size_m: 36.0
      cell_size_m: 0.05
      min_depth_m: 0.1
      max_depth_m: 3.0
      min_height_m: 0.2
      max_height_m: 1.25
      obstacle_max_height_m: 1.35   # obstacle channel + occupancy: the robot's 1.3 m height + margin
      best_distance_m: 1.5
      num_direction_bins: 8
      quality_levels: 0
      categories: ["chair", "table", "cabinet", "sofa", "bed", "sink", "bathtub", "counter", "toilet"]
      structural_categories: ["wall", "floor", "ceiling", "door", "window"]
      trajectory_length_steps: 200.0   # primitive steps: 0.5 m of travel or 20° of turn each
      trajectory_step_m: 0.5
      trajectory_step_rad: 0.3490658503988659
      obstacle_count_threshold: 10.0
      occupied_min_count: 2
      clear_floor_max_height_m: 0.1   # occupancy clearing: a floor return with no band point frees ...
      clear_min_frames: 3             # ... a cell cleared in >= 3 frames (0: never clear) ...
      clear_ratio: 2.0                # ... and in > 2x as many frames as it was hit
      crop_pool: 3
      global_pool: 9
