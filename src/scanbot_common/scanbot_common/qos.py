"""The three QoS profiles every ScanBot topic uses, and lookup by name for node parameters.

SENSOR: best effort, keep last 5 (depth, camera_info, frame clouds: a late frame is worthless).
LATCHED: reliable, transient local, depth 1 (maps, category table: late joiners get the latest).
COMMAND: reliable, keep last 10 (cmd_vel, goals, results, odometry, poses, diagnostics).
TF / TF_STATIC: tf2's (/tf reliable depth 100; /tf_static as LATCHED).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SENSOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
COMMAND = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: tf2's own profiles (tf2_ros TransformBroadcaster / StaticTransformBroadcaster), so RViz,
#: Foxglove and every tf2 listener match them.
TF = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
TF_STATIC = LATCHED

PROFILES = {"sensor": SENSOR, "latched": LATCHED, "command": COMMAND}


def qos_from_name(name: str) -> QoSProfile:
    """'sensor' | 'latched' | 'command' (case-insensitive) → the profile; ValueError otherwise."""
    try:
        return PROFILES[name.strip().lower()]
    except (KeyError, AttributeError):
        raise ValueError(
            f"qos: unknown profile {name!r}; choose one of {sorted(PROFILES)}"
        ) from None
