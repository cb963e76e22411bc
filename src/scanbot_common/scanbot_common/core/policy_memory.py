"""A planner's memory between decisions, kept across a restart of its node.

The planners are deterministic functions of their inputs *and* of what they chose before: the
greedy NBV planner never takes a view twice, frontier exploration does not send a visited ROI
again, the learned policies carry a view history or a recurrent state. A node that dies and is
respawned loses that memory and repeats itself (found by the kill table: a restarted local
policy re-sent views it had already sent). Each policy core exposes ``memory()`` (a JSON-able
dict) and ``restore_memory(dict)``; the node writes it with :class:`JsonCheckpoint` after every
decision (a few hundred bytes, atomically) and reads it back when the launcher respawns it.
No rclpy here (docs/security.md: plain JSON, no pickle)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from scanbot_common.core.safe_files import check_file_name, output_file


def float_rows(memory, key: str, width: int) -> list[tuple[float, ...]]:
    """``memory[key]`` as a list of ``width``-tuples of finite floats; ValueError naming
    ``key`` (and the bad row) when it is missing or malformed."""
    if not isinstance(memory, dict) or not isinstance(memory.get(key), list):
        raise ValueError(f"policy memory: {key!r} must be a list of {width}-number rows")
    rows = []
    for i, v in enumerate(memory[key]):
        ok = (
            isinstance(v, (list, tuple))
            and len(v) == width
            and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                for c in v
            )
        )
        if not ok:
            raise ValueError(
                f"policy memory: {key}[{i}] must be {width} finite numbers, got {v!r}"
            )
        rows.append(tuple(float(c) for c in v))
    return rows


def optional_row(memory, key: str, width: int) -> tuple[float, ...] | None:
    """``memory[key]``: None, or one row as :func:`float_rows` checks it."""
    if not isinstance(memory, dict) or key not in memory:
        raise ValueError(f"policy memory: {key!r} missing")
    if memory[key] is None:
        return None
    return float_rows({key: [memory[key]]}, key, width)[0]


class JsonCheckpoint:
    """``<output_dir>/checkpoint/<name>``: a small JSON state written atomically (a crash leaves
    the previous file or none) inside the run directory; ``output_dir`` '' = disabled (every
    call a no-op, :meth:`read` None)."""

    def __init__(self, output_dir: str, name: str):
        check_file_name(name)  # ValueError: a separator, "..", an absolute path
        self.path = Path(output_dir) / "checkpoint" / name if output_dir else None

    def write(self, state: dict) -> bool:
        """False when disabled; OSError / ValueError (a symlinked or foreign path) raised."""
        if self.path is None:
            return False
        text = json.dumps(state, allow_nan=False)
        with output_file(self.path.parent, self.path.name) as tmp:
            tmp.write_text(text)
        return True

    def try_write(self, state: dict, on_error) -> bool:
        """:meth:`write` for a node that must go on when the disk does not: a failure is passed
        to ``on_error(message)`` (the node's logger) and False returned."""
        try:
            return self.write(state)
        except (OSError, ValueError) as exc:
            on_error(f"checkpoint {self.path} not written: {exc}")
            return False

    def read(self) -> dict | None:
        """The state, None when disabled or absent; ValueError when it is not a JSON object."""
        if self.path is None or not self.path.is_file():
            return None
        data = json.loads(self.path.read_text())  # json.JSONDecodeError is a ValueError
        if not isinstance(data, dict):
            raise ValueError(f"{self.path}: not a JSON object")
        return data

    def read_for(self, policy: str) -> dict | None:
        """:meth:`read`, and ValueError unless the state was written by ``policy`` (a node
        restarted with another policy must not take its predecessor's memory)."""
        data = self.read()
        if data is not None and data.get("policy") != policy:
            raise ValueError(
                f"written by policy {data.get('policy')!r}, this node runs {policy!r}"
            )
        return data

    def delete(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)
