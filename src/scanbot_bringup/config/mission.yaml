mission:
  ros__parameters:
    map_frame: map
    pose_topic: /scanbot/pose
    occupancy_topic: /scanbot/occupancy
    navigation_result_topic: /scanbot/navigation_result
    nbv_goal_topic: /scanbot/nbv_goal
    mission_topic: /scanbot/mission
    progress_topic: /scanbot/progress   # the same state as a labelled Float64MultiArray, for plots
    global_select_service: /global_policy/select
    local_select_service: /local_policy/select
    save_services: [/scanbot/save, /scanbot/quality_map/save]
    use_local_policy: true
    look_around_steps: 3
    startup_timeout_s: 120.0
    input_wait_s: 10.0
    service_timeout_s: 30.0    # a planner select unanswered this long (all retries): scan aborted (global) / ROI ends (local)
    service_retry_s: 5.0       # an unanswered select is sent again after this long (a respawned planner never got it)
    goal_timeout_s: 300.0
    progress_period_s: 2.0
    mission.max_rois: 100
    mission.max_nbvs_per_roi: 4
    mission.max_distance_m: 60.0
    mission.max_time_s: 1800.0
    mission.max_consecutive_failures: 5
    mission.look_around: true
