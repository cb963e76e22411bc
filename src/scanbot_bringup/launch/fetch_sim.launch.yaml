# The simulator standing in for a Fetch: the head camera under its own topic names at its
# own resolution (640 x 480 registered depth, 16UC1 mm, ~58 deg horizontal field of view like
# its Primesense), wheel odometry on /odom, /cmd_vel in. `scanbot scan --graph robot` starts
# it beside robot.launch.yaml, so the robot graph — exactly as a Fetch runs it — is exercised
# end to end (the simulator also stands in for the robot's instance segmenter,
# /camera/instances/*, and publishes the ground truth the evaluation reads).
launch:
- arg: {name: split, default: small}
- arg: {name: seed, default: "100000"}
- arg: {name: real_time_factor, default: "1.0"}
- arg: {name: camera_rate_hz, default: "4.0"}
- arg: {name: width_px, default: "640"}
- arg: {name: height_px, default: "480"}
- arg: {name: hfov_deg, default: "58.0"}
# the head tilted down (a level 58 deg camera at 1.25 m sees the floor only beyond 3 m): the
# robot graph's slam_fusion gets the matching mount (scan --graph robot computes it)
- arg: {name: tilt_deg, default: "25.0"}
- arg: {name: lockstep_topic, default: /scanbot/occupancy}
- arg: {name: depth_topic, default: /head_camera/depth_registered/image_raw}
- arg: {name: camera_info_topic, default: /head_camera/depth_registered/camera_info}
- node:
    pkg: scanbot_sim_bridge
    exec: sim_bridge
    name: sim_bridge
    param:
    - {from: "$(find-pkg-share scanbot_sim_bridge)/config/sim_bridge.yaml"}
    - {name: split, value: $(var split)}
    - {name: seed, value: $(var seed)}
    - {name: real_time_factor, value: $(var real_time_factor)}
    - {name: camera_rate_hz, value: $(var camera_rate_hz)}
    - {name: lockstep_topic, value: $(var lockstep_topic)}
    - {name: camera.width_px, value: $(var width_px)}
    - {name: camera.height_px, value: $(var height_px)}
    - {name: camera.hfov_deg, value: $(var hfov_deg)}
    - {name: camera.tilt_deg, value: $(var tilt_deg)}
    - {name: noise.seed, value: $(var seed)}
    remap:
    - {from: /camera/depth/image_raw, to: $(var depth_topic)}
    - {from: /camera/depth/camera_info, to: $(var camera_info_topic)}
