"""What every ScanBot node shares: config dataclasses as ROS parameters, and the Jazzy-safe main.

``declare_config(node, Config)`` declares one parameter per dataclass field (the field name,
optionally prefixed) and builds the validated config, so the YAML keys, the ROS parameters and
the core's config fields are the same names. ``run_node(NodeClass)`` is the ``main()`` of every
executable (ros2/demos style: spin, exit quietly on Ctrl-C or external shutdown, always clean up).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import time
from collections import Counter
from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node


def _to_param(value):
    return list(value) if isinstance(value, tuple) else value


def _from_param(value, default, name: str):
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"parameter {name}: expected true/false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"parameter {name}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name}: expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"parameter {name}: expected a string, got {value!r}")
        return value
    if isinstance(default, tuple):
        items = tuple(value)
        if default and isinstance(default[0], float):
            return tuple(float(v) for v in items)
        return items
    return value


def declare_config(node: Node, cls, prefix: str = ""):
    """Declare every init field of dataclass ``cls`` as parameter ``<prefix><field>`` and return
    the config built from their values. ValueError (from the dataclass's validation or a type
    mismatch) names the parameter."""
    values = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default):
            raise TypeError(f"{cls.__name__}.{f.name}: nested configs need their own prefix")
        name = prefix + f.name
        value = node.declare_parameter(
            name, _to_param(default), ParameterDescriptor(dynamic_typing=True)
        ).value
        values[f.name] = _from_param(value, default, name)
    return cls(**values)


#: the executors a node can spin in (``SCANBOT_EXECUTOR``)
EXECUTORS = ("events", "single_threaded")
#: the longest a SIGINT waits for a node's spin loop to notice it (s)
SPIN_SLICE_S = 0.2


def make_executor(kind: str, context=None):
    """``events``: rclpy's experimental EventsExecutor (Jazzy ≥ 7.1.4), which takes a message
    for ~130 µs of CPU against the SingleThreadedExecutor's ~500 µs (measured on this machine,
    raw subscriptions at ~260 messages/s) — every node wakes for /clock at 50 Hz of sim time
    besides its topics; ``single_threaded``: rclpy's default."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single_threaded":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor: one of {EXECUTORS}, got {kind!r}")


def spin(node: Node, kind: str) -> None:
    """Spin ``node`` in a ``kind`` executor until the context shuts down or a SIGINT / SIGTERM
    arrives — in a ``spin_once`` loop, not ``spin()``: the EventsExecutor's ``spin()`` stays in
    C++ and a SIGINT (the launcher's stop) never reaches Python's handler (seen: the node kept
    running).

    In the main thread the first of the two signals only sets a flag the loop reads between
    callbacks, so the callback running when the launcher stops the graph finishes; a second one
    (the launcher escalating SIGINT → SIGTERM) raises KeyboardInterrupt, so a callback that
    never returns is still interrupted and ``close()`` runs. Python's default SIGINT
    handler raised KeyboardInterrupt wherever the node was — seen: inside the recorder's MCAP
    writer between taking a chunk's data and writing it, which lost the last segment's ~100
    messages and left its indexes pointing at nothing (the bag merge refused it)."""
    import signal
    import threading

    executor = make_executor(kind)
    executor.add_node(node)
    stop: list[int] = []

    def on_signal(signum, _frame):
        if stop:  # the second one (the launcher escalating): interrupt whatever runs
            raise KeyboardInterrupt
        stop.append(signum)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
    finally:
        # back to what was there; a handler set outside Python (rclpy's own) reads as None:
        # then Python's defaults, so a second signal during close() still ends the process
        defaults = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else defaults[sig])
        executor.shutdown(timeout_sec=1.0)


def executor_kind() -> str:
    """The executor every node spins in: ``SCANBOT_EXECUTOR`` (``events``, the default, or
    ``single_threaded``). An environment variable, not a ROS parameter: nodes refuse parameters
    they do not know (the simulator checks every one, perception refuses changes after start)."""
    kind = os.environ.get("SCANBOT_EXECUTOR", EXECUTORS[0])
    if kind not in EXECUTORS:
        raise ValueError(f"SCANBOT_EXECUTOR: one of {EXECUTORS}, got {kind!r}")
    return kind


def run_node(factory: Callable[[], Node], args=None) -> None:
    """Init, build the node, spin (in the executor ``SCANBOT_EXECUTOR`` names, the EventsExecutor
    by default) until Ctrl-C / shutdown, then always destroy and shut down."""
    kind = executor_kind()  # a bad value fails before the node starts
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        spin(node, kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy can fail to take a message while SIGINT tears the context down; that is the
        # shutdown we asked for, anything while the context is still valid is a real error
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()


class ManagedNode(LifecycleNode):
    """A ROS 2 managed (lifecycle) node: the standard ``~/change_state``, ``~/get_state``,
    ``~/get_available_transitions`` services and ``~/transition_event`` topic, so a lifecycle
    manager (Nav2's ``lifecycle_manager``, ``ros2 lifecycle set``) can pause and resume it.

    The ScanBot meaning of the states (docs/reliability.md, "Managed nodes"):

    - **active**: the node works as an unmanaged one would;
    - **inactive** (``deactivate``): the node keeps its map and its latest inputs and answers
      its services, but does no work — its work input (a depth frame, a frame cloud, a goal,
      a ``select`` request) is dropped and counted in ``inactive_drops`` (``/diagnostics``),
      and :meth:`on_inactive` stops what it drives (the navigator: the goal cancelled, the
      base stopped); ``activate`` resumes;
    - **unconfigured** (``cleanup``): the map and memory dropped, as ``~/reset`` does
      (:meth:`on_cleanup_state`); ``configure`` then ``activate`` starts it again empty;
    - **finalized** (``shutdown``): inactive for good (the process still has to exit).

    ``autostart`` (a ROS parameter, default true) configures and activates the node as it
    starts, so a graph without a lifecycle manager runs as before. A subclass calls
    :meth:`start_lifecycle` at the end of its constructor; until then (and in every state but
    active) :attr:`active` is False."""

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self._active = False
        self.inactive_drops: Counter[str] = Counter()
        # declared first: a subclass's on-set-parameters callback never sees it
        self._autostart = self.declare_parameter(
            "autostart", True, ParameterDescriptor(dynamic_typing=True, read_only=True)
        ).value
        if not isinstance(self._autostart, bool):
            raise ValueError(f"parameter autostart: expected true/false, got {self._autostart!r}")
        self._guard_change_state()

    def __init_subclass__(cls, **kwargs):
        """A subclass constructor that raises (a refused parameter) destroys the half-built
        node: left to the garbage collector it stays in the ROS graph — and keeps its DDS
        participant alive — for as long as anything references it."""
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return

        @functools.wraps(init)
        def guarded_init(self, *args, **kw):
            try:
                init(self, *args, **kw)
            except BaseException:
                with contextlib.suppress(Exception):
                    self.destroy_node()
                raise

        cls.__init__ = guarded_init

    def destroy_node(self) -> None:
        """Destroy the node and its lifecycle state machine. rclpy's ``LifecycleNode`` (Jazzy)
        leaves the state machine alive, and it holds the rcl node: the destroyed node stayed in
        the graph (and its context's DDS participant alive) until the object was garbage
        collected. A later context on the same domain in the same process then saw the stale
        lifecycle services — one request reader fewer than reply writers, so rmw_fastrtps
        reported ``/<node>/get_state`` not ready (test_nodes.py, 1 run in ~7). Idempotent."""
        if getattr(self, "_scanbot_destroyed", False):
            return
        self._scanbot_destroyed = True
        super().destroy_node()
        machine = getattr(self, "_state_machine", None)
        if machine is not None:
            machine.destroy_when_not_in_use()

    def _guard_change_state(self) -> None:
        """rclpy (Jazzy 7.1.5) raises RCLError out of ``~/change_state`` for a transition the
        current state does not have (``activate`` while unconfigured) — one wrong
        ``ros2 lifecycle set`` would kill the node. Answered ``success: false`` instead, as
        rclcpp does (test_navigator_node.py caught it)."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        srv = self._service_change_state
        inner = srv.callback

        def guarded(request, response):
            try:
                return inner(request, response)
            except _rclpy.RCLError as exc:
                self.get_logger().warning(
                    f"lifecycle transition {request.transition.id} "
                    f"({request.transition.label or 'by id'}) refused in state "
                    f"{self.lifecycle_state}: {exc}"
                )
                response.success = False
                return response

        srv.callback = guarded

    def start_lifecycle(self) -> None:
        """Configure and activate now when ``autostart``; else wait unconfigured."""
        if self._autostart:
            self.trigger_configure()
            self.trigger_activate()
        else:
            self.get_logger().info(
                f"autostart false: {self.get_name()} waits unconfigured for a lifecycle manager"
            )

    @property
    def active(self) -> bool:
        """Whether the node is in the lifecycle's active state (its work is done)."""
        return self._active

    @property
    def lifecycle_state(self) -> str:
        """``unconfigured`` / ``inactive`` / ``active`` / ``finalized`` (or a transition)."""
        return self._state_machine.current_state[1]

    def drop_inactive(self, what: str) -> None:
        """Count (and log, throttled) a work input dropped because the node is not active."""
        self.inactive_drops[what] += 1
        self.get_logger().info(
            f"{self.lifecycle_state}: {what} dropped ({self.inactive_drops[what]} so far)",
            throttle_duration_sec=5.0,
        )

    def on_inactive(self) -> None:
        """Stop what the node drives (called on deactivate and shutdown); default: nothing."""

    def on_cleanup_state(self) -> str:
        """Drop the map and memory (called on cleanup); default: the node's ``reset_scan``."""
        reset = getattr(self, "reset_scan", None)
        return reset() if callable(reset) else "nothing to drop"

    def _transition(self, name: str, fn: Callable[[], object]) -> TransitionCallbackReturn:
        try:
            out = fn()
        except (OSError, ValueError, RuntimeError) as exc:
            self.get_logger().error(f"lifecycle {name} failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f"lifecycle {name}" + (f": {out}" if isinstance(out, str) else ""))
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("configure", lambda: None)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # lifecycle publishers, if any, enabled
        if ret == TransitionCallbackReturn.SUCCESS:
            self._active = True
            self.get_logger().info("lifecycle activate")
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        ret = self._transition("deactivate", self.on_inactive)
        return ret if ret != TransitionCallbackReturn.SUCCESS else super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("cleanup", self.on_cleanup_state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        was_active, self._active = self._active, False
        return self._transition("shutdown", self.on_inactive if was_active else lambda: None)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        return self._transition("error", self.on_inactive)

    def lifecycle_diagnostics(self) -> dict:
        """The lifecycle's keys for ``/diagnostics``."""
        out = {"lifecycle_state": self.lifecycle_state,
               "inactive_dropped": sum(self.inactive_drops.values())}  # fmt: skip
        out.update({f"inactive_dropped.{k}": v for k, v in sorted(self.inactive_drops.items())})
        return out


class RejectCounter:
    """Counts skipped inputs by reason and logs each, at most once per ``throttle_s`` per
    reason (a steady clock: log throttling must not stall with a paused /clock)."""

    def __init__(self, node: Node, throttle_s: float = 2.0):
        self.node = node
        self.counts: Counter[str] = Counter()
        self.throttle_ns = int(throttle_s * 1e9)
        self.last_reason = ""
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._logged: dict[str, int] = {}

    def __call__(self, reason: str, detail: str) -> None:
        self.counts[reason] += 1
        self.last_reason = f"{reason}: {detail}"
        now = self._steady.now().nanoseconds
        if now - self._logged.get(reason, -self.throttle_ns) >= self.throttle_ns:
            self._logged[reason] = now
            n = self.counts[reason]
            self.node.get_logger().warning(f"skipped input ({reason}, {n} so far): {detail}")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def start_checkpointing(node: Node, restore: bool, restore_fn: Callable[[], None],
                        period_s: float, checkpoint_fn: Callable[[], object],
                        max_share: float = 0.0) -> CheckpointPacer | None:  # fmt: skip
    """A node's checkpoint/restore wiring: ``restore_fn()`` now when ``restore`` (the launcher
    sets it on a respawn), then ``checkpoint_fn()`` every ``period_s`` of *wall* time (a
    paused /clock must not stop it; 0 = never), paced by :class:`CheckpointPacer` so that
    checkpoints take at most ``max_share`` of the wall time (0 = no bound)."""
    if restore:
        restore_fn()
    if period_s <= 0:
        return None
    pacer = CheckpointPacer(checkpoint_fn, max_share)
    node.create_timer(period_s, pacer.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    return pacer


class CheckpointPacer:
    """Calls ``checkpoint_fn`` on a tick unless the last call is too recent for its cost: a
    checkpoint that took t s starts the next one no sooner than t / ``max_share`` s after it
    began (at 5 %, a write that takes t s is followed by the next t / 0.05 s later, not after a fixed 5 s; the
    cost of a checkpoint grows with the map, so a fixed period makes a long scan spend ever
    more of its time writing them — 30 % of slam_fusion's samples in one profiled scan)."""

    def __init__(self, checkpoint_fn: Callable[[], object], max_share: float,
                 clock: Callable[[], float] = time.monotonic):  # fmt: skip
        if not (0.0 <= max_share <= 1.0):
            raise ValueError(f"checkpoint max_share: in [0, 1], got {max_share}")
        self.fn, self.max_share, self.clock = checkpoint_fn, max_share, clock
        self.next_s = -math.inf
        self.calls = 0
        self.last_cost_s = 0.0

    def tick(self) -> bool:
        """One timer tick: True when it checkpointed."""
        t0 = self.clock()
        if t0 < self.next_s:
            return False
        self.fn()
        self.calls += 1
        self.last_cost_s = self.clock() - t0
        if self.max_share > 0:
            self.next_s = t0 + self.last_cost_s / self.max_share
        return True


def add_reset_service(node: Node, reset_fn: Callable[[], str]) -> None:
    """``~/reset`` (std_srvs/Trigger): ``reset_fn()`` puts the node back to the state of a new
    scan in the same running graph (its map, goals and counters emptied, its parameters kept)
    and returns what it did; the mission calls it between the scans of a multi-scan run (soak).
    A failure (OSError / ValueError / RuntimeError) is answered, not raised."""
    from std_srvs.srv import Trigger

    def _on_reset(request, response):
        try:
            response.message = reset_fn()
            response.success = True
        except (OSError, ValueError, RuntimeError) as exc:
            response.success, response.message = False, f"reset failed: {exc}"
            node.get_logger().error(response.message)
        else:
            node.get_logger().info(f"reset: {response.message}")
        return response

    node.create_service(Trigger, "~/reset", _on_reset)


def scan_output_dir(base, scan: int):
    """Where a node writes the outputs of scan ``scan`` (1-based) of a run: the run directory
    itself for the first, ``scan_<n>/`` in it for the next ones (a soak keeps every scan's)."""
    from pathlib import Path

    return Path(base) if scan <= 1 else Path(base) / f"scan_{scan}"


class JumpAwareTime:
    """The node's ROS time for measuring durations, with the clock's jumps taken out.

    A /clock that jumps — a simulator skipping ahead or going back, a bag replayed from
    another point, a wall clock stepped by NTP — must neither fire a timeout (a goal aborted
    because the pose seems 30 s old) nor hold one back (a wait that never ends because time
    went back). ``now_s()`` is the clock's now minus every jump of more than ``threshold_s``
    (rclpy jump callbacks, the mechanism tf2 clears its buffer on); message stamps still come
    from ``node.get_clock()``. ``on_jump(delta_ns)`` runs after each jump (a node with
    time-ordered buffers clears them on a backward one, as tf2 does)."""

    def __init__(self, node: Node, threshold_s: float = 2.0,
                 on_jump: Callable[[int], None] | None = None):  # fmt: skip
        from rclpy.clock import JumpThreshold
        from rclpy.duration import Duration

        if not threshold_s > 0:
            raise ValueError(f"threshold_s: must be > 0, got {threshold_s}")
        self.node = node
        self.jumped_ns = 0
        self.jumps = 0
        self._on_jump = on_jump
        self._handle = node.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(seconds=threshold_s),
                          min_backward=Duration(seconds=-threshold_s), on_clock_change=False),
            post_callback=self._jumped,
        )  # fmt: skip

    def _jumped(self, jump) -> None:
        delta = int(jump.delta.nanoseconds)
        if self.node.get_clock().now().nanoseconds - delta <= 0:
            return  # the first /clock after the start (the clock was 0): no jump
        self.jumped_ns += delta
        self.jumps += 1
        self.node.get_logger().warning(
            f"the clock jumped {'back' if delta < 0 else 'ahead'} by {abs(delta) * 1e-9:.1f} s: "
            "the jump is not counted as elapsed time"
        )
        if self._on_jump is not None:
            self._on_jump(delta)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds - self.jumped_ns

    def now_s(self) -> float:
        return self.now_ns() * 1e-9
