"""The planners' ``select`` service answers (std_srvs/Trigger), shared by the policy nodes and
the mission node: ``success: true`` carries the goal as JSON; ``success: false`` carries the
reason, and the reasons below mean "my inputs are not there yet" — ask again — rather than
"nothing left to do". At startup the mission can see the first occupancy grid a moment before a
planner does (each subscriber receives it at its own time)."""

from __future__ import annotations

GLOBAL_NOT_READY = "no occupancy grid or pose yet"
GLOBAL_POSE_STALE = "pose is stale"
GLOBAL_NO_QUALITY_MAP = "no quality map yet"
LOCAL_NOT_READY = "STOP: no occupancy grid, pose or ROI yet"
LOCAL_POSE_STALE = "STOP: pose is stale"
#: a planner a lifecycle manager has deactivated (or not activated yet): ask again
GLOBAL_INACTIVE = "global policy inactive (lifecycle)"
LOCAL_INACTIVE = "STOP: local policy inactive (lifecycle)"
#: a planner shut down by a lifecycle manager (finalized: it will not answer again)
GLOBAL_FINALIZED = "global policy finalized (lifecycle)"
LOCAL_FINALIZED = "STOP: local policy finalized (lifecycle)"

NOT_READY = frozenset({GLOBAL_NOT_READY, GLOBAL_POSE_STALE, GLOBAL_NO_QUALITY_MAP,
                       LOCAL_NOT_READY, LOCAL_POSE_STALE, GLOBAL_INACTIVE,
                       LOCAL_INACTIVE})  # fmt: skip


def is_inactive(success: bool, message: str) -> bool:
    """Whether a select answer says the planner is paused (lifecycle inactive): the mission
    waits for its activation rather than count the time as missing inputs."""
    return not success and message in (GLOBAL_INACTIVE, LOCAL_INACTIVE)


def is_finalized(success: bool, message: str) -> bool:
    """Whether a select answer says the planner was shut down (it will never decide again)."""
    return not success and message in (GLOBAL_FINALIZED, LOCAL_FINALIZED)


def is_not_ready(success: bool, message: str) -> bool:
    """Whether a select answer is a refusal for missing or stale inputs (worth retrying)."""
    return not success and message in NOT_READY
