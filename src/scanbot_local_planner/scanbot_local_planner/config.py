"""Parameters of the local_policy node (the greedy core has its own config dataclass)."""

from __future__ import annotations

from dataclasses import dataclass

POLICIES = ("greedy", "learned")


@dataclass(frozen=True)
class LocalPolicyNodeConfig:
    policy: str = "greedy"
    """Which policy answers ``~/select``: 'greedy' (information gain per metre, the
    ``greedy.*`` parameters) or 'learned' (the 3D-CNN view scorer of ``model_path``; its own
    saved candidate settings apply)."""
    model_path: str = ""
    """The learned policy's model directory ('' = the shipped models/local_policy)."""
    map_frame: str = "map"
    occupancy_topic: str = "/scanbot/occupancy"
    pose_topic: str = "/scanbot/pose"
    object_map_topic: str = "/scanbot/object_map"
    roi_goal_topic: str = "/scanbot/roi_goal"
    nbv_goal_topic: str = "/scanbot/nbv_goal"
    markers_topic: str = "/scanbot/markers"
    pose_timeout_s: float = 2.0
    output_dir: str = ""
    """The run directory: after every decision the policy's memory (the views taken so far,
    which the greedy policy never takes again, and the learned one's view history) is written
    atomically to ``<output_dir>/checkpoint/local_policy.json`` ('' = not written)."""
    restore_checkpoint: bool = False
    """Start with that memory (the launcher sets it when it respawns the node: a restarted
    policy must not send the views it had already sent)."""

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f"policy: one of {POLICIES}, got {self.policy!r}")
        if not self.pose_timeout_s > 0:
            raise ValueError(f"pose_timeout_s: must be > 0, got {self.pose_timeout_s}")
