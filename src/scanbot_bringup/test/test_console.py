"""The scan's console: the progress line's format and parser agree, the status line draws in
place with warnings above it, plain mode passes everything through."""

import io
import math

from hypothesis import given
from hypothesis import strategies as st

from scanbot_bringup.console import (
    PlainConsole,
    StatusConsole,
    format_progress,
    make_console,
    parse_progress,
    status_text,
)

STATES = st.sampled_from(["starting", "look_around", "global", "local", "navigating", "done"])


@given(STATES, st.floats(0, 1e4), st.floats(1, 1e4) | st.just(math.inf), st.floats(0, 1e5),
       st.integers(0, 10_000), st.integers(0, 10_000), st.floats(0, 1e6))  # fmt: skip
def test_progress_line_round_trips(state, d, budget, area, rois, nbvs, sim):
    line = "[INFO] [1734.5] [mission]: " + format_progress(state, d, budget, area, rois, nbvs, sim)
    p = parse_progress(line)
    assert p is not None and p["state"] == state and (p["rois"], p["nbvs"]) == (rois, nbvs)
    assert abs(p["distance_m"] - d) <= 0.05 + 1e-9 * d
    assert abs(p["explored_m2"] - area) <= 0.05 + 1e-9 * area
    assert p["budget_m"] == budget or abs(p["budget_m"] - budget) <= 1e-5 * budget
    assert abs(p["sim_time_s"] - sim) <= 0.05 + 1e-9 * sim


@given(st.text(max_size=200))
def test_other_lines_are_not_progress(text):
    if "[progress]" not in text:
        assert parse_progress(text) is None


def test_older_progress_lines_without_budget_still_parse():
    p = parse_progress("[progress] state global, distance 3.0 m, explored 12.5 m², ROIs 1, NBVs 0")
    assert p["distance_m"] == 3.0 and p["budget_m"] is None and p["sim_time_s"] is None


def test_status_text_estimates_what_is_left():
    p = parse_progress(format_progress("navigating", 30.0, 60.0, 41.0, 3, 7, 100.0))
    text = status_text(p, 90.0, 0.5)  # 30 m left at 0.5 m per wall second
    assert "30.0/60 m (50%)" in text and "ROIs 3 NBVs 7" in text
    assert "1:30 elapsed" in text and "≤1:00 left" in text
    assert "--:-- left" in status_text(p, 90.0, None)


class _Clock:
    t = 0.0

    def __call__(self):
        return self.t


def test_status_console_redraws_one_line_and_prints_warnings_above():
    out, clock = io.StringIO(), _Clock()
    con = StatusConsole(out, clock=clock, width=200)
    con.node_line("slam_fusion", "[INFO] [1.0] [slam_fusion]: integrated frame 12")
    assert out.getvalue() == "", "info lines go to the log file only"
    con.node_line("mission", "[INFO] [1.0] [mission]: " + format_progress(
        "global", 0.0, 60.0, 5.0, 0, 0, 1.0))  # fmt: skip
    clock.t = 1.0
    con.node_line("mission", "[INFO] [1.5] [mission]: " + format_progress(
        "navigating", 0.2, 60.0, 6.0, 1, 0, 2.0))  # fmt: skip
    assert out.getvalue().endswith("--:-- left"), "no estimate from the first decimetres"
    clock.t = 10.0
    con.node_line("mission", "[INFO] [2.0] [mission]: " + format_progress(
        "navigating", 5.0, 60.0, 20.0, 1, 0, 20.0))  # fmt: skip
    con.node_line("navigator", "[WARN] [2.1] [navigator]: goal blocked, replanning")
    con.close()
    text = out.getvalue()
    assert text.count("\n") == 2, repr(text)  # the warning's line + the final newline
    assert "[navigator] [WARN] [2.1] [navigator]: goal blocked" in text
    last = text.rstrip("\n").split("\r\x1b[2K")[-1]
    assert last.startswith("scan: navigating | 5.0/60 m") and "≤1:50 left" in last, last


def test_plain_console_and_make_console():
    out = io.StringIO()
    con = PlainConsole(out)
    con.node_line("mission", "hello")
    assert out.getvalue() == "[mission] hello\n"
    assert isinstance(make_console("auto", io.StringIO()), PlainConsole)
    assert not isinstance(make_console("auto", io.StringIO()), StatusConsole)
    assert isinstance(make_console("status", io.StringIO()), StatusConsole)
    import pytest

    with pytest.raises(ValueError, match="console"):
        make_console("fancy")
