"""Parameters of the global_policy node (the policy cores have their own config dataclasses)."""

from __future__ import annotations

from dataclasses import dataclass

POLICIES = ("frontier", "random", "learned")


@dataclass(frozen=True)
class GlobalPolicyNodeConfig:
    policy: str = "frontier"
    """Which policy answers ``~/select``: 'frontier', 'random' or 'learned' (``model_path``)."""
    model_path: str = ""
    """The learned policy's model directory ('' = the shipped models/global_policy, found from
    the working directory or above the installed package)."""
    seed: int = 0
    """Seed of the random policy."""
    map_frame: str = "map"
    occupancy_topic: str = "/scanbot/occupancy"
    pose_topic: str = "/scanbot/pose"
    quality_map_topic: str = "/scanbot/quality_map"
    navigation_result_topic: str = "/scanbot/navigation_result"
    roi_goal_topic: str = "/scanbot/roi_goal"
    markers_topic: str = "/scanbot/markers"
    pose_timeout_s: float = 2.0
    """A pose older than this (node clock) is stale: selection is refused."""
    decisions_dir: str = ""
    """When set, every ``~/select`` answer is recorded there with the observation it was made
    on (``NNNN.npz``, :mod:`scanbot_global_planner.core.decision_record`; the sim launch sets
    ``<run_dir>/decisions``); "" = nothing written."""
    output_dir: str = ""
    """The run directory: after every decision the node's memory — the policy's (visited ROIs,
    the learned policy's recurrent state, the random policy's generator), the failed goals it
    was told of and its decision count — is written atomically to
    ``<output_dir>/checkpoint/global_policy.json`` ('' = not written)."""
    restore_checkpoint: bool = False
    """Start with that memory (the launcher sets it when it respawns the node: a restarted
    policy must not send visited ROIs again, nor overwrite the decision records)."""

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f"policy: one of {POLICIES}, got {self.policy!r}")
        if not self.pose_timeout_s > 0:
            raise ValueError(f"pose_timeout_s: must be > 0, got {self.pose_timeout_s}")
