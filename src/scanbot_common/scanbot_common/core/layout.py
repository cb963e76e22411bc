"""Labelled (C, H, W) layouts for multi-channel maps sent as std_msgs/UInt8MultiArray.

The first dimension's label carries the channel names, ``channel:name0|name1|...``, so a
subscriber can find a channel by name without out-of-band knowledge.
"""

from __future__ import annotations

import re

CHANNEL_PREFIX = "channel:"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


def channel_label(names) -> str:
    names = list(names)
    if not names:
        raise ValueError("channel names: at least one is needed")
    for n in names:
        if not _NAME.match(n):
            raise ValueError(f"channel names: {n!r} may only hold letters, digits, '_', '.', '-'")
    if len(set(names)) != len(names):
        raise ValueError(f"channel names: duplicates in {names}")
    return CHANNEL_PREFIX + "|".join(names)


def parse_channel_label(label: str, expected_count: int) -> tuple[str, ...]:
    """Inverse of :func:`channel_label`; unlabeled channels get names ``c0, c1, ...``."""
    if not label.startswith(CHANNEL_PREFIX):
        return tuple(f"c{i}" for i in range(expected_count))
    names = tuple(label[len(CHANNEL_PREFIX) :].split("|"))
    if len(names) != expected_count:
        raise ValueError(
            f"UInt8MultiArray.layout.dim[0].label: {len(names)} names for {expected_count} channels"
        )
    if len(set(names)) != len(names) or not all(_NAME.match(n) for n in names):
        raise ValueError("UInt8MultiArray.layout.dim[0].label: invalid or duplicate channel names")
    return names
