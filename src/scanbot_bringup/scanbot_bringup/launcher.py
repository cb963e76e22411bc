"""Process launcher for ScanBot graphs (there is no ``ros2 launch`` on PyPI).

Starts each node's installed executable (``install/<pkg>/lib/<pkg>/<exe>``, where ``ros2 run``
looks) with its parameters and the DDS environment, prefixes every output line with the node's
name, and supervises:

- a node marked ``on_exit: shutdown`` exiting (normally: the mission ended) shuts the graph down
  cleanly and the run succeeds if it exited 0;
- any other node exiting is a failure: the launcher reports its name, exit code and last log
  lines, then shuts everything down — unless the node is marked ``respawn``: then it is
  started again after ``respawn_delay`` s (doubling with each restart, at most 60 s), at most
  ``max_respawns`` times, each restart reported, with the ROS parameter
  ``restore_checkpoint:=true`` added (a node that checkpoints its state resumes from it);
  beyond that it is a failure as above;
- Ctrl-C (SIGINT) or SIGTERM shuts everything down: SIGINT to each node, SIGTERM after
  ``grace_s``, SIGKILL after twice that.

With ``log_dir`` every node's whole output goes to ``<log_dir>/<node>.log`` (and the launcher's
own lines to ``launcher.log``), whatever the console shows; ``console`` is a
:mod:`scanbot_bringup.console` console (plain lines by default; the live status line on a
terminal).
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from scanbot_bringup.console import PlainConsole
from scanbot_bringup.graph import Graph, find_executable, node_command
from scanbot_common import dds


@dataclass
class LaunchResult:
    ok: bool
    reason: str
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    failed_node: str | None = None
    last_lines: list[str] = field(default_factory=list)


class _Proc:
    def __init__(self, spec, popen: subprocess.Popen, tail: int, console, log_path=None):
        self.spec, self.popen = spec, popen
        self.lines: collections.deque[str] = collections.deque(maxlen=tail)
        self._console = console
        self.log_path = log_path
        self._log = open(log_path, "a", buffering=1) if log_path else None  # noqa: SIM115
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self):
        try:
            for raw in self.popen.stdout:
                line = raw.rstrip("\n")
                self.lines.append(line)
                if self._log is not None:
                    self._log.write(line + "\n")
                self._console.node_line(self.spec.name, line)
        finally:
            if self._log is not None:
                self._log.close()


class Launcher:
    """Run a :class:`Graph` until its shutdown node exits, a node dies, or a signal arrives."""

    def __init__(
        self,
        graph: Graph,
        domain_id: int,
        use_sim_time: bool = False,
        discovery_range: str = "LOCALHOST",
        grace_s: float = 5.0,
        tail_lines: int = 20,
        out=None,
        extra_env: dict[str, str] | None = None,
        log_dir=None,
        console=None,
        max_respawns: int = 3,
    ):
        self.graph = graph
        self.env = dds.node_environment(domain_id=domain_id, discovery_range=discovery_range)
        self.env.update(extra_env or {})
        self.use_sim_time = use_sim_time
        self.grace_s = grace_s
        self.tail_lines = tail_lines
        self.console = console or PlainConsole(out or sys.stdout)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self._launcher_log = None
        self._lock = threading.Lock()
        self.procs: list[_Proc] = []
        if not (isinstance(max_respawns, int) and max_respawns >= 0):
            raise ValueError(f"max_respawns: an int ≥ 0, got {max_respawns!r}")
        self.max_respawns = max_respawns
        self.respawns: dict[str, int] = {}  # restarts so far, per node
        self._commands: dict[str, list[str]] = {}
        self._restart_at: dict[str, float] = {}  # node → monotonic time of its pending restart
        self._stop = threading.Event()
        self._stop_reason = ""

    def _print(self, line: str) -> None:
        with self._lock:
            if self._launcher_log is not None:
                self._launcher_log.write(line + "\n")
        self.console.message(line)

    def start(self) -> None:
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self._launcher_log = open(self.log_dir / "launcher.log", "a", buffering=1)  # noqa: SIM115
        commands = []
        for spec in self.graph.nodes:  # resolve everything before starting anything
            exe = find_executable(spec.pkg, spec.exec)
            extra = {"use_sim_time": True} if self.use_sim_time else {}
            commands.append((spec, node_command(spec, exe, extra)))
        for spec, cmd in commands:
            self._commands[spec.name] = cmd
            self.procs.append(self._spawn(spec))
            self._print(f"[launcher] started {spec.name} (pid {self.procs[-1].popen.pid})")

    def _spawn(self, spec, restart: bool = False) -> _Proc:
        cmd = self._commands[spec.name]
        if restart:  # a node that checkpoints its state resumes from it (others ignore it)
            cmd = [*cmd, "-p", "restore_checkpoint:=true"]
        popen = subprocess.Popen(
            cmd,
            # a restart talks over UDP only: the dead process's shared-memory port can leave
            # its successor deaf (scanbot_common/fastdds_profile_udp.xml)
            env=dds.respawn_environment(self.env) if restart else self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            start_new_session=True,  # our Ctrl-C must not hit them before we decide
        )
        log = self.log_dir / f"{spec.name}.log" if self.log_dir is not None else None
        return _Proc(spec, popen, self.tail_lines, self.console, log)

    def _respawn_due(self) -> None:
        """Start the nodes whose restart time has come."""
        now = time.monotonic()
        for i, p in enumerate(self.procs):
            at = self._restart_at.get(p.spec.name)
            if at is not None and now >= at:
                del self._restart_at[p.spec.name]
                self.procs[i] = self._spawn(p.spec, restart=True)
                self._print(f"[launcher] respawned {p.spec.name} (pid {self.procs[i].popen.pid}, "
                            f"restart {self.respawns[p.spec.name]}/{self.max_respawns})")  # fmt: skip

    def request_stop(self, reason: str) -> None:
        self._stop_reason = reason
        self._stop.set()

    def wait(self, timeout_s: float | None = None, poll_s: float = 0.1) -> LaunchResult:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        result = None
        while result is None:
            if self._stop.is_set():
                result = LaunchResult(False, f"stopped: {self._stop_reason}")
                break
            self._respawn_due()
            for p in self.procs:
                if p.spec.name in self._restart_at:
                    continue  # dead, restart pending
                code = p.popen.poll()
                if code is None:
                    continue
                p.thread.join(timeout=1.0)
                n = self.respawns.get(p.spec.name, 0)
                if p.spec.respawn and not p.spec.on_exit_shutdown and n < self.max_respawns:
                    self.respawns[p.spec.name] = n + 1
                    delay = min(p.spec.respawn_delay * 2**n, 60.0)
                    self._restart_at[p.spec.name] = time.monotonic() + delay
                    self._print(f"[launcher] {p.spec.name} died with exit code {code}; "
                                f"restarting it in {delay:.1f} s ({n + 1}/{self.max_respawns}); "
                                f"its last line: {p.lines[-1] if p.lines else '(none)'}")  # fmt: skip
                    continue
                if p.spec.on_exit_shutdown:
                    result = LaunchResult(code == 0, f"{p.spec.name} exited with code {code}")
                    if code != 0:
                        result.failed_node, result.last_lines = p.spec.name, list(p.lines)
                else:
                    again = f" after {n} restarts" if p.spec.respawn else ""
                    result = LaunchResult(
                        False,
                        f"node {p.spec.name} died with exit code {code}{again}",
                        failed_node=p.spec.name,
                        last_lines=list(p.lines),
                    )
                break
            if result is None and deadline is not None and time.monotonic() > deadline:
                result = LaunchResult(False, f"timed out after {timeout_s:.0f} s")
            if result is None:
                time.sleep(poll_s)
        if result.failed_node:
            self._print(f"[launcher] ERROR: {result.reason}; its last log lines:")
            for line in result.last_lines:
                self._print(f"[launcher]   | {line}")
            failed = next(p for p in self.procs if p.spec.name == result.failed_node)
            if failed.log_path is not None:
                self._print(f"[launcher]   (its whole log: {failed.log_path})")
        self.shutdown()
        result.exit_codes = {p.spec.name: p.popen.returncode for p in self.procs}
        self._print(f"[launcher] {'finished' if result.ok else 'FAILED'}: {result.reason}")
        self.console.close()
        with self._lock:
            if self._launcher_log is not None:
                self._launcher_log.close()
                self._launcher_log = None
        return result

    def shutdown(self) -> None:
        alive = [p for p in self.procs if p.popen.poll() is None]
        for sig, wait_s in ((signal.SIGINT, self.grace_s), (signal.SIGTERM, self.grace_s),
                            (signal.SIGKILL, self.grace_s)):  # fmt: skip
            for p in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, sig)
            end = time.monotonic() + wait_s
            while time.monotonic() < end and any(p.popen.poll() is None for p in alive):
                time.sleep(0.05)
            alive = [p for p in alive if p.popen.poll() is None]
            if not alive:
                break
        for p in self.procs:
            p.thread.join(timeout=1.0)

    def run(self, timeout_s: float | None = None) -> LaunchResult:
        """start() + wait(), with SIGINT/SIGTERM turned into a clean shutdown."""
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(
                    sig, lambda s, f: self.request_stop(signal.Signals(s).name)
                )
        try:
            self.start()
            return self.wait(timeout_s)
        finally:
            for sig, h in handlers.items():
                signal.signal(sig, h)
