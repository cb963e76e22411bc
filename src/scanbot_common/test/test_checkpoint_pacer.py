"""The checkpoint pacer: a checkpoint's own cost spaces out the next one."""

import pytest

from scanbot_common.node_utils import CheckpointPacer


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_a_costly_checkpoint_waits_its_cost_over_the_share_and_a_cheap_one_does_not():
    clock = FakeClock()
    cost = {"s": 0.5}

    def write():
        clock.t += cost["s"]  # the write itself takes this long

    pacer = CheckpointPacer(write, 0.05, clock)
    done = []
    for tick in range(0, 40):  # a 1 s timer for 40 s (each tick at tick s, or later)
        clock.t = max(clock.t, float(tick))
        done.append(pacer.tick())
    # 0.5 s writes at 5 %: every 10 s — at 0, 10, 20, 30
    assert [i for i, d in enumerate(done) if d] == [0, 10, 20, 30]
    assert pacer.calls == 4 and pacer.last_cost_s == pytest.approx(0.5)
    cost["s"] = 0.0  # nothing changed: a no-op checkpoint costs nothing, so the next tick goes
    clock.t = 40.0
    assert pacer.tick() and pacer.tick()


def test_no_bound_checkpoints_every_tick_and_the_share_is_checked():
    clock = FakeClock()

    def write():
        clock.t += 3.0

    pacer = CheckpointPacer(write, 0.0, clock)
    assert all(pacer.tick() for _ in range(5))
    with pytest.raises(ValueError, match="max_share"):
        CheckpointPacer(write, 1.5)
