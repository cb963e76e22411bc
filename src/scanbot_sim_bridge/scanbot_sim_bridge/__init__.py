"""Procedural houses, pybullet world and robot, ground truth, batched ray caster, and the sim_bridge node."""
