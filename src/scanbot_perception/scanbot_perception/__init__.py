"""Pose estimation (KISS-ICP on odometry), Open3D TSDF fusion, instance object map, 2D quality map; slam_fusion and quality_map nodes."""
