"""What both perception nodes share: counted rejection of bad input, /diagnostics messages,
stamped pose buffers and the category table. Parameters: :mod:`scanbot_common.node_utils`."""

from __future__ import annotations

import json
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from scanbot_common.node_utils import RejectCounter
from scanbot_perception.core.se3 import blend


def reject_runtime_changes(node: Node) -> None:
    """Parameters are read once at start-up: refuse later changes with a reason."""

    def _check(params):
        names = ", ".join(p.name for p in params)
        return SetParametersResult(
            successful=False,
            reason=f"{names}: read at start-up only; restart {node.get_name()} to change",
        )

    node.add_on_set_parameters_callback(_check)


def diagnostics(
    node: Node, message: str, values: dict, rejects: RejectCounter, warn: bool = False
) -> DiagnosticArray:
    """One DiagnosticStatus named after the node: OK, or WARN when ``warn`` is set."""
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
        name=node.get_fully_qualified_name(),
        message=message,
        hardware_id="scanbot",
    )
    kv = {**values, "rejected_total": rejects.total, "last_rejection": rejects.last_reason}
    kv.update({f"rejected.{k}": v for k, v in sorted(rejects.counts.items())})
    if hasattr(node, "lifecycle_diagnostics"):  # a managed node: its state, inactive drops
        kv.update(node.lifecycle_diagnostics())
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in kv.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg


class StampedBuffer:
    """Recent (stamp_ns, 4×4 pose) samples in increasing stamp order."""

    def __init__(self, maxlen: int = 400):
        self.items: deque[tuple[int, np.ndarray]] = deque(maxlen=maxlen)

    @property
    def last_stamp(self) -> int | None:
        return self.items[-1][0] if self.items else None

    def push(self, stamp_ns: int, T: np.ndarray) -> bool:
        """False (and nothing stored) if the stamp is not newer than the last one."""
        if self.items and stamp_ns <= self.items[-1][0]:
            return False
        self.items.append((stamp_ns, T))
        return True

    def at(self, stamp_ns: int, tolerance_ns: int) -> np.ndarray | None:
        """Pose at ``stamp_ns``: interpolated between neighbours, or the nearest sample within
        ``tolerance_ns``; None if there is none."""
        if not self.items:
            return None
        stamps = [s for s, _ in self.items]
        i = int(np.searchsorted(stamps, stamp_ns))
        if i < len(stamps) and stamps[i] == stamp_ns:
            return self.items[i][1]
        if 0 < i < len(stamps):
            (s0, T0), (s1, T1) = self.items[i - 1], self.items[i]
            if s1 - s0 <= 2 * tolerance_ns:
                return blend(T0, T1, (stamp_ns - s0) / (s1 - s0))
        near = min(self.items, key=lambda it: abs(it[0] - stamp_ns))
        return near[1] if abs(near[0] - stamp_ns) <= tolerance_ns else None


def parse_categories(text: str) -> dict[int, str]:
    """JSON object {"<instance id>": "<category>"} → {id: category}; ValueError if malformed."""
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"categories: not JSON: {exc}") from None
    if not isinstance(raw, dict):
        raise ValueError("categories: expected a JSON object id → category")
    out = {}
    for k, v in raw.items():
        try:
            i = int(k)
        except ValueError:
            raise ValueError(f"categories: key {k!r} is not an integer id") from None
        if i < 0 or not isinstance(v, str):
            raise ValueError(f"categories: bad entry {k!r}: {v!r}")
        out[i] = v
    return out
