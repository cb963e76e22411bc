"""Parameters of the mission node (the mission core's own limits come from MissionConfig)."""

from __future__ import annotations

import re
from dataclasses import dataclass

_SERVICE_NAME = re.compile(r"/[A-Za-z_][A-Za-z0-9_/]*")


@dataclass(frozen=True)
class MissionNodeConfig:
    map_frame: str = "map"
    pose_topic: str = "/scanbot/pose"
    occupancy_topic: str = "/scanbot/occupancy"
    navigation_result_topic: str = "/scanbot/navigation_result"
    nbv_goal_topic: str = "/scanbot/nbv_goal"
    roi_goal_topic: str = "/scanbot/roi_goal"
    reissue_goal_on_restart: bool = True
    """When a new navigator instance appears (a respawned node: a new publisher on
    ``navigation_result_topic``) while a goal is being driven, publish that goal again on its
    topic: the respawned navigator never got it."""
    mission_topic: str = "/scanbot/mission"
    #: the same state as numbers (std_msgs/Float64MultiArray, labelled in its layout:
    #: PROGRESS_FIELDS) for plots — Foxglove's Plot panel, rqt_plot
    progress_topic: str = "/scanbot/progress"
    global_select_service: str = "/global_policy/select"
    local_select_service: str = "/local_policy/select"
    save_services: tuple[str, ...] = ("/scanbot/save", "/scanbot/quality_map/save")
    """Trigger services called when the mission ends (mesh, quality-map PNG, ...)."""
    scans: int = 1
    """Consecutive scans in this running graph (a soak): after each, the save services, then
    ``reset_services`` in order, then the next scan from the start pose."""
    reset_services: tuple[str, ...] = (
        "/navigator/reset", "/sim/reset", "/slam_fusion/reset", "/quality_map/reset",
        "/global_policy/reset", "/local_policy/reset",
    )  # fmt: skip
    """Trigger services called between two scans, in this order: the navigator stops first,
    the simulator puts the robot back (its clock goes on), then the maps and the planners are
    emptied (after the simulator, so no frame of the last scan reaches the new maps)."""
    use_local_policy: bool = True
    look_around_steps: int = 3
    """The start look-around as this many in-place heading goals (3 × 120°)."""
    startup_timeout_s: float = 120.0
    """Wall time to wait for the planners' services, a pose and a map."""
    goal_timeout_s: float = 300.0
    """A navigation goal without a result after this long (node clock) is abandoned."""
    input_wait_s: float = 10.0
    """A planner that answers "no grid/pose yet" or "pose is stale" is asked again for this
    long (wall time) before the answer counts as no goal."""
    progress_period_s: float = 2.0
    service_timeout_s: float = 30.0
    """A planner's ``select`` that has not answered after this long (wall time, every retry
    included) ends the scan as aborted, naming the planner (a global policy) or ends the ROI
    (a local policy) — never as "no goal left"."""
    service_retry_s: float = 5.0
    """A planner's ``select`` request without an answer after this long is sent again (the
    save and reset services are asked once): a planner that was
    restarted meanwhile (the launcher's respawn) never received it, and the client would wait
    for an answer that cannot come (found by the kill table: the scan ended 30 s later with
    "no goal left")."""

    def __post_init__(self):
        if self.scans < 1:
            raise ValueError(f"scans: must be ≥ 1, got {self.scans}")
        for field_name in ("save_services", "reset_services"):
            for name in getattr(self, field_name):
                if not _SERVICE_NAME.fullmatch(name) or "//" in name or name.endswith("/"):
                    raise ValueError(f"{field_name}: {name!r} is not an absolute ROS service "
                                     "name (/a/b: letters, digits, _ and /)")  # fmt: skip
        if self.look_around_steps < 0:
            raise ValueError("look_around_steps: must be ≥ 0")
        for n in ("startup_timeout_s", "goal_timeout_s", "progress_period_s", "input_wait_s",
                  "service_timeout_s", "service_retry_s"):  # fmt: skip
            if not getattr(self, n) > 0:
                raise ValueError(f"{n}: must be > 0")
