local_policy:
  ros__parameters:
    policy: greedy            # or learned (the 3D-CNN view scorer of model_path)
    model_path: ""            # learned: model directory ("" = the shipped models/local_policy)
    map_frame: map
    occupancy_topic: /scanbot/occupancy
    pose_topic: /scanbot/pose
    object_map_topic: /scanbot/object_map
    roi_goal_topic: /scanbot/roi_goal
    nbv_goal_topic: /scanbot/nbv_goal
    markers_topic: /scanbot/markers
    pose_timeout_s: 2.0
    output_dir: ""            # run dir: the memory of taken views -> checkpoint/local_policy.json ("" = none)
    restore_checkpoint: false # start from that memory (the launcher sets it on a respawn)
    greedy.k_objects: 3
    greedy.n_views: 8
    greedy.roi_radius_m: 4.0
    greedy.view_distance_m: 1.5
    greedy.robot_radius_m: 0.3
    greedy.camera_height_m: 1.25
    greedy.min_gain_m2: 0.05
