"""Labels of the global policy's two auxiliary tasks (paper §4.3; reference-facts.md §2.7, §4.5).

- **PCP** (path complexity prediction): how many left and right turn *events* the robot makes on
  its way to the chosen goal, counted as the reference does (``scanbot_navigation.core.turns``:
  the second consecutive 20° turn primitive, after a forward move), binned into
  :data:`PCP_CLASSES` classes per side, ``clip(n, 0, 5) // 2`` → {0–1, 2–3, 4+}.
- **SPR** (scanning progress recollection): the share of the quality entries a decision's frames
  saw that it raised — (number of (quality channel, cell) entries of the quality map that
  increased from the start to the end of the navigation) / (number of those entries that were
  > 0 in the frames seen during the navigation): the paper's Δ_q / n_o, in [0, 1] (the
  reference's CPU path returns the bare count, a bug not copied).

The fast decision environment computes both for every step (``info["turns_left"]``,
``["turns_right"]``, ``["quality_increase_ratio"]``) with :class:`QualityIncrease` and
:func:`lattice_turns`; the full backend gives the navigator's own turn counts.
"""

from __future__ import annotations

import math

import numpy as np

from scanbot_navigation.config import TurnCountConfig
from scanbot_navigation.core.turns import TurnCounter

PCP_CLIP = 5
PCP_INTERVAL = 2
PCP_CLASSES = math.ceil((PCP_CLIP + 1) / PCP_INTERVAL)  # 3 per side


def pcp_class(turns: int) -> int:
    """The PCP class of a turn-event count: clip(n, 0, 5) // 2."""
    if isinstance(turns, float) and not math.isfinite(turns):
        raise ValueError(f"pcp_class: a turn count, got {turns}")
    return min(max(int(turns), 0), PCP_CLIP) // PCP_INTERVAL


def lattice_turns(
    views: list[tuple[int, int]], before: list[float], start_heading: int, headings: int,
    cfg: TurnCountConfig | None = None,
) -> tuple[int, int]:  # fmt: skip
    """(left, right) turn events of a lattice motion: ``views`` the (node, heading) sequence and
    ``before`` the distance travelled before each (``decision_env.lattice_motion``), starting at
    ``start_heading``; headings count counter-clockwise (+ = left), each step one bin."""
    tc = TurnCounter(cfg)
    h, d = start_heading, 0.0
    step = 2 * math.pi / headings
    for (_, hv), dv in zip(views, before, strict=True):
        turn = (hv - h) % headings
        signed = turn if turn <= headings // 2 else turn - headings
        # the lattice turns in place, then drives: the turn before the forward move
        tc.add(0.0, signed * step)
        tc.add(max(0.0, dv - d), 0.0)
        h, d = hv, dv
    return tc.left, tc.right


class QualityIncrease:
    """Accumulates the quality entries one decision's frames touch and gives the SPR label.

    Call :meth:`before_frame` with each frame's ``flat`` / ``value`` (the
    ``QualityMap.max_flat`` indices and values) *before* the frame is applied, then
    :meth:`ratio` after the last one. The map is max-merged, so the smallest value read at an
    index is its value before the decision."""

    def __init__(self, layers: np.ndarray, channels: range):
        self.layers = layers  # (C−1, n, n), read live
        n2 = layers.shape[1] * layers.shape[2]
        self.lo, self.hi = channels.start * n2, channels.stop * n2
        self._idx: list[np.ndarray] = []
        self._old: list[np.ndarray] = []

    def before_frame(self, flat: np.ndarray, value: np.ndarray) -> None:
        flat = np.asarray(flat, dtype=np.int64)
        keep = (flat >= self.lo) & (flat < self.hi) & (np.asarray(value) > 0)
        idx = flat[keep]
        self._idx.append(idx)
        self._old.append(self.layers.reshape(-1)[idx])  # fancy indexing: a copy

    def ratio(self) -> float:
        """Δ_q / n_o for the frames seen so far (0 when they saw no quality entry)."""
        if not self._idx:
            return 0.0
        idx = np.concatenate(self._idx)
        if len(idx) == 0:
            return 0.0
        old = np.concatenate(self._old)
        order = np.lexsort((old, idx))  # by index, then the smallest value first
        idx, old = idx[order], old[order]
        first = np.ones(len(idx), bool)
        first[1:] = idx[1:] != idx[:-1]
        idx, old = idx[first], old[first]
        new = self.layers.reshape(-1)[idx]
        return float((new > old).sum()) / float(len(idx))
