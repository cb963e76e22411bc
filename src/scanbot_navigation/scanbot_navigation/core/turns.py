"""Left/right turn events for the PCP auxiliary task, counted the way the reference does (§4.5).

The reference moves in primitives (forward 0.5 m, turn 20°) and counts a *left event* on the
second consecutive TURN_LEFT — only once per run, only after at least one forward move in the
navigation; a forward move or an opposite turn ends the run. Our robot moves continuously, so
its motion is first cut into the same primitives: a forward primitive per ``forward_step_m`` of
travel, a turn primitive per ``turn_step_rad`` of signed heading change (residuals carry over),
and the reference rule is applied to that stream.
"""

from __future__ import annotations

import math

from scanbot_navigation.config import TurnCountConfig

FORWARD, LEFT, RIGHT = "forward", "left", "right"


class TurnCounter:
    """Feed motion increments with :meth:`add`; read ``left``/``right`` event counts."""

    def __init__(self, cfg: TurnCountConfig | None = None):
        self.cfg = cfg or TurnCountConfig()
        self.left = 0
        self.right = 0
        self.forwards = 0
        self._dist_m = 0.0
        self._yaw_rad = 0.0
        self._run_dir: str | None = None
        self._run_len = 0

    def add(self, distance_m: float, dyaw_rad: float) -> list[str]:
        """Add a motion increment (metres travelled ≥ 0, signed yaw change, +left/CCW).

        Returns the primitives it completed, in order (turns before forwards within one
        increment: the controller turns in place before it drives).
        """
        if not (math.isfinite(distance_m) and math.isfinite(dyaw_rad)) or distance_m < 0:
            raise ValueError(f"TurnCounter.add: bad increment ({distance_m}, {dyaw_rad})")
        out = []
        self._yaw_rad += dyaw_rad
        step = self.cfg.turn_step_rad
        while abs(self._yaw_rad) >= step:
            d = LEFT if self._yaw_rad > 0 else RIGHT
            self._yaw_rad -= math.copysign(step, self._yaw_rad)
            out.append(d)
            self._primitive(d)
        self._dist_m += distance_m
        while self._dist_m >= self.cfg.forward_step_m:
            self._dist_m -= self.cfg.forward_step_m
            out.append(FORWARD)
            self._primitive(FORWARD)
        return out

    def _primitive(self, p: str) -> None:
        if p == FORWARD:
            self.forwards += 1
            self._run_dir, self._run_len = None, 0
            return
        if p != self._run_dir:
            self._run_dir, self._run_len = p, 0
        self._run_len += 1
        if self._run_len == self.cfg.counted_steps and self.forwards > 0:
            if p == LEFT:
                self.left += 1
            else:
                self.right += 1
