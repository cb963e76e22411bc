"""What a scan shows on the terminal: one live status line on a TTY, plain lines otherwise.

The mission node logs a ``[progress]`` line every ``progress_period_s`` (``format_progress``);
the launcher hands every node's output line to a :class:`Console`:

- ``PlainConsole`` (CI, pipes): every line, prefixed with its node's name, as before;
- ``StatusConsole`` (a terminal): one line redrawn in place — state, distance / budget, explored
  area, ROIs, NBVs, elapsed wall time and an estimate of what is left — with only warnings,
  errors and the launcher's own messages printed above it. Every line of every node is in the
  run's ``logs/<node>.log`` either way (the launcher writes them).

No rclpy here: the format and its parser are plain functions, tested against each other.
"""

from __future__ import annotations

import math
import re
import shutil
import sys
import threading
import time

PROGRESS_RE = re.compile(
    r"\[progress\] state (?P<state>\S+), distance (?P<distance_m>[-+0-9.e]+|nan)"
    r"(?: / (?P<budget_m>[-+0-9.e]+|inf|nan))? m, explored (?P<explored_m2>[-+0-9.e]+|nan) m², "
    r"ROIs (?P<rois>\d+), NBVs (?P<nbvs>\d+)(?:, sim time (?P<sim_time_s>[-+0-9.e]+|nan) s)?"
)
#: distance driven before the status line estimates the time left (metres)
MIN_RATE_DISTANCE_M = 2.0
#: rcutils' default console format starts "[SEVERITY] [stamp] [logger]: ".
SEVERITY_RE = re.compile(r"^\[(WARN|ERROR|FATAL)\]")


def format_progress(state: str, distance_m: float, budget_m: float, explored_m2: float,
                    rois: int, nbvs: int, sim_time_s: float) -> str:  # fmt: skip
    """The mission's progress log line (``parse_progress`` reads it back)."""
    return (
        f"[progress] state {state}, distance {distance_m:.1f} / {budget_m:g} m, explored "
        f"{explored_m2:.1f} m², ROIs {rois}, NBVs {nbvs}, sim time {sim_time_s:.1f} s"
    )


def parse_progress(line: str) -> dict | None:
    """A progress line anywhere in ``line`` → its fields (floats, ints, the state); None when
    the line is not one. Older lines without the budget or sim time parse with those None."""
    m = PROGRESS_RE.search(line)
    if m is None:
        return None
    out: dict = {"state": m["state"], "rois": int(m["rois"]), "nbvs": int(m["nbvs"])}
    for k in ("distance_m", "budget_m", "explored_m2", "sim_time_s"):
        out[k] = None if m[k] is None else float(m[k])
    return out


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds) or seconds < 0:
        return "--:--"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def status_text(p: dict, elapsed_s: float, rate_m_per_s: float | None) -> str:
    """The status line for progress ``p`` after ``elapsed_s`` of wall time; the estimate of
    what is left assumes the rest of the distance budget is driven at ``rate_m_per_s`` (metres
    per wall second) — an upper bound, since the mission may end on coverage first."""
    d, budget = p["distance_m"], p.get("budget_m")
    dist = (
        f"{d:.1f} m"
        if budget is None or not math.isfinite(budget)
        else (
            f"{d:.1f}/{budget:g} m ({100 * min(d / budget, 1.0):.0f}%)"
            if budget > 0
            else f"{d:.1f} m"
        )
    )
    left = "--:--"
    if p["state"] == "finished":
        left = "0:00"
    elif budget is not None and math.isfinite(budget) and rate_m_per_s and rate_m_per_s > 0:
        left = _clock(max(budget - d, 0.0) / rate_m_per_s)
    return (f"scan: {p['state']} | {dist} | explored {p['explored_m2']:.0f} m² | "
            f"ROIs {p['rois']} NBVs {p['nbvs']} | {_clock(elapsed_s)} elapsed, ≤{left} left")  # fmt: skip


class PlainConsole:
    """Every line, as it comes."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdout
        self._lock = threading.Lock()

    def node_line(self, node: str, line: str) -> None:
        self.message(f"[{node}] {line}")

    def message(self, line: str) -> None:
        with self._lock:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        pass


class StatusConsole(PlainConsole):
    """One live status line (redrawn with ``\\r``), warnings and errors above it."""

    def __init__(self, stream=None, clock=time.monotonic, width=None):
        super().__init__(stream)
        self._clock = clock
        self._t0 = clock()
        self._width = width
        self._progress: dict | None = None
        self._first: tuple[float, float] | None = None  # (wall s, distance m) of the first line
        self._rate: float | None = None
        self._drawn = False

    def _cols(self) -> int:
        return self._width or shutil.get_terminal_size((100, 24)).columns

    def _draw(self) -> None:
        if self._progress is None:
            return
        text = status_text(self._progress, self._clock() - self._t0, self._rate)
        self.stream.write("\r\x1b[2K" + text[: max(self._cols() - 1, 10)])
        self.stream.flush()
        self._drawn = True

    def node_line(self, node: str, line: str) -> None:
        p = parse_progress(line)
        if p is not None:
            with self._lock:
                now = self._clock()
                if self._first is None:
                    self._first = (now, p["distance_m"])
                elif p["distance_m"] - self._first[1] >= MIN_RATE_DISTANCE_M:
                    # the pace so far (after the first metres: a rate from the first
                    # decimetres, while the robot is still accelerating, is meaningless)
                    self._rate = (p["distance_m"] - self._first[1]) / (now - self._first[0])
                self._progress = p
                self._draw()
        elif SEVERITY_RE.match(line):
            self.message(f"[{node}] {line}")

    def message(self, line: str) -> None:
        with self._lock:
            if self._drawn:
                self.stream.write("\r\x1b[2K")
            print(line, file=self.stream, flush=True)
            self._draw()

    def close(self) -> None:
        with self._lock:
            if self._drawn:
                self.stream.write("\n")
                self.stream.flush()
                self._drawn = False


def make_console(mode: str, stream=None) -> PlainConsole:
    """'status' | 'plain' | 'auto' (status when ``stream`` is a terminal)."""
    stream = stream or sys.stdout
    if mode not in ("auto", "status", "plain"):
        raise ValueError(f"console: {mode!r}; choose auto, status or plain")
    if mode == "auto":
        mode = "status" if hasattr(stream, "isatty") and stream.isatty() else "plain"
    return StatusConsole(stream) if mode == "status" else PlainConsole(stream)
