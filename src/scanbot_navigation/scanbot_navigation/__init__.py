"""Costmap, incremental D* Lite planner, path-following controller, and the navigator node."""
