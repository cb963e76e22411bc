"""Pure algorithms of scanbot_sim_bridge: no rclpy, no ``*_msgs`` imports (checked by a test).

- :mod:`.scene` — the scene model, its JSON file format, ``generate_scene(split, seed)``
- :mod:`.generator` — procedural houses (versioned, split ranges guaranteed)
- :mod:`.raycast` — exact batched depth + instance rendering (numba)
- :mod:`.ground_truth` — free/reachable grids, room labels, surface samples, object voxels, oracles
- :mod:`.robot` — differential-drive base with collision resolution
- :mod:`.world` — ``SimWorld``: step (v, ω), odometry, frames, noise; ``camera_poses``
- :mod:`.pybullet_world` — the pybullet twin (rendering, independent collision checks)
"""
