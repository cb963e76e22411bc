global_policy:
  ros__parameters:
    policy: frontier          # frontier | random | learned
    model_path: ""            # learned: model directory ("" = the shipped models/global_policy)
    seed: 0
    map_frame: map
    occupancy_topic: /scanbot/occupancy
    pose_topic: /scanbot/pose
    quality_map_topic: /scanbot/quality_map
    navigation_result_topic: /scanbot/navigation_result
    roi_goal_topic: /scanbot/roi_goal
    markers_topic: /scanbot/markers
    pose_timeout_s: 2.0
    decisions_dir: ""        # record every decision (observation + answer) here; "" = off
    output_dir: ""           # run dir: the node's memory -> checkpoint/global_policy.json ("" = none)
    restore_checkpoint: false # start from that memory (the launcher sets it on a respawn)
    frontier.potential_scale: 12.0   # tuned on validation seeds (docs/results/frontier_tuning.md)
    frontier.gain_scale: 1.0
    frontier.min_frontier_size_m: 0.5
    frontier.blacklist_radius_m: 0.5
    frontier.min_goal_distance_m: 0.3
    frontier.revisit_radius_m: 0.75
    frontier.goal_clearance_m: 0.4
    frontier.passage_clearance_m: 0.375
    frontier.robot_search_radius_m: 0.5
    frontier.fallback_unconnected: true
