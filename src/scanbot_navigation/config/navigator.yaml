# Navigator parameters: one per field of scanbot_navigation.config (same names, same units).
# See docs/navigation.md for what each does.
navigator:
  ros__parameters:
    costmap:
      robot_radius_m: 0.3
      safety_margin_m: 0.05
      inflation_band_m: 0.3
      inflation_cost: 4.0
      unknown_cost: 1.0
      unknown_footprint_cost: 1.0
      occupied_threshold: 50
      unknown_is_blocked: false
      map_edge_is_obstacle: true
    planner:
      max_expansions_per_cell: 8.0
      escape_radius_m: 0.5
      goal_tolerance_m: 0.2
    controller:
      heading_tolerance_rad: 0.5235987755982988
      arrival_radius_m: 0.3
      arrival_hysteresis_m: 0.15
      lookahead_m: 0.4
      max_linear_mps: 0.25
      max_angular_radps: 1.0
      k_heading: 2.0
      align_goal_yaw: true
      goal_yaw_tolerance_rad: 0.17453292519943295
    turns:
      forward_step_m: 0.5
      turn_step_rad: 0.3490658503988659
      counted_steps: 2
    recovery:
      stuck_window_s: 3.0
      stuck_distance_m: 0.05
      stuck_yaw_rad: 0.2617993877991494
      stuck_patch_ahead_m: 0.3
      stuck_patch_width_m: 0.35
      collisions_before_mark: 3
      max_stuck_events: 5
      goal_timeout_s: 300.0
      pose_timeout_s: 1.0
      pose_lost_abort_s: 10.0
      map_wait_s: 5.0
      narrow_passage_retry: true    # no path: the goal once more with the narrow margin
      narrow_safety_margin_m: 0.0
      local_goal_source: "nbv"      # goals of this source are local views:
      local_path_factor: 3.0        # unreachable when driven + planned > factor × straight
      local_path_extra_m: 2.0       #   line at the start + extra (factor 0: no limit)
      goal_path_factor: 3.0         # any goal: aborted when driven + planned > factor ×
      goal_path_extra_m: 10.0       #   its first plan + extra (factor 0: no limit)
      goal_detour_factor: 0.0       # other goals (ROIs): unreachable when driven + planned >
      goal_detour_extra_m: 15.0     #   factor × straight line at the start + extra (0: off;
                                    #   measured, did not pay: docs/navigation.md)
    node:
      map_frame: "map"
      control_rate_hz: 10.0
      diagnostics_rate_hz: 1.0
      occupancy_topic: "/scanbot/occupancy"
      pose_source: "pose_topic"   # | odometry_tf: odometry ∘ map→odom from /tf (Nav2-style)
      odom_topic: "/odom"
      odom_frame: "odom"
      map_odom_timeout_s: 2.0
      pose_topic: "/scanbot/pose"
      roi_goal_topic: "/scanbot/roi_goal"
      nbv_goal_topic: "/scanbot/nbv_goal"
      cmd_vel_topic: "/cmd_vel"
      path_topic: "/scanbot/path"
      result_topic: "/scanbot/navigation_result"
      occupancy_qos: "latched"
      pose_qos: "command"
      goal_qos: "command"
      cmd_vel_qos: "command"
      path_qos: "command"
      result_qos: "command"
