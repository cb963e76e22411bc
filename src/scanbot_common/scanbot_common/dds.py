"""The process environment a ScanBot node needs: DDS profile, domain id, discovery range.

Build it once with :func:`node_environment` and pass it to every child process (launcher,
system tests, benchmarks) or apply it to the current process before ``rclpy.init``.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

#: Fast DDS reads this variable once, when the first participant of a process is created.
PROFILE_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")
#: Domain ids usable on Linux without colliding with the ephemeral port range.
MAX_DOMAIN_ID = 101


def profile_path() -> Path:
    """Path of the shipped Fast DDS XML profile (16 MiB shared-memory segment)."""
    path = Path(__file__).with_name("fastdds_profile.xml")
    if not path.is_file():
        raise FileNotFoundError(f"Fast DDS profile missing: {path}")
    return path


def udp_profile_path() -> Path:
    """Path of the shipped UDP-only profile, for a respawned node (fastdds_profile_udp.xml)."""
    path = Path(__file__).with_name("fastdds_profile_udp.xml")
    if not path.is_file():
        raise FileNotFoundError(f"Fast DDS profile missing: {path}")
    return path


def respawn_environment(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` for a node restarted after it died: the shipped shared-memory profile replaced
    by the UDP-only one (a killed process's shared-memory port can leave its successor deaf:
    fastdds_profile_udp.xml says why). A profile the user chose is kept."""
    out = dict(env)
    if out.get(PROFILE_VAR) == str(profile_path()):
        out[PROFILE_VAR] = str(udp_profile_path())
    return out


def node_environment(
    domain_id: int | None = None,
    discovery_range: str = "LOCALHOST",
    use_profile: bool = True,
    base: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """Environment for a node process.

    ``domain_id``: ROS_DOMAIN_ID (0..101); None keeps the base value. ``discovery_range``:
    ROS_AUTOMATIC_DISCOVERY_RANGE (LOCALHOST for simulation; SUBNET on a robot with remote
    viewers). ``use_profile``: export the shipped profile (False gives Fast DDS defaults, for
    comparison). ``base`` defaults to ``os.environ``.
    """
    env = dict(os.environ if base is None else base)
    if domain_id is not None:
        if not 0 <= int(domain_id) <= MAX_DOMAIN_ID:
            raise ValueError(f"domain_id: must be in 0..{MAX_DOMAIN_ID}, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    if discovery_range not in DISCOVERY_RANGES:
        raise ValueError(
            f"discovery_range: must be one of {DISCOVERY_RANGES}, got {discovery_range!r}"
        )
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    if use_profile:
        env[PROFILE_VAR] = str(profile_path())
    else:
        env.pop(PROFILE_VAR, None)
    # Python children must not buffer their logs: the launcher prefixes them line by line.
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def apply_to_current_process(**kwargs) -> dict[str, str]:
    """Set :func:`node_environment` in ``os.environ`` (call before ``rclpy.init``)."""
    env = node_environment(**kwargs)
    os.environ.clear()
    os.environ.update(env)
    return env


LOCK_DIR = Path(tempfile.gettempdir()) / "scanbot_domain_locks"
#: Domains handed out by allocate_domain_id (0 is everybody's default: never used).
TEST_DOMAINS = range(1, MAX_DOMAIN_ID + 1)


@contextlib.contextmanager
def allocate_domain_id(start: int | None = None):
    """Hold an exclusive lock on a free ROS_DOMAIN_ID for the duration of the block.

    Locks are files under the temp dir locked with ``flock``: they are released when the
    process dies, so a crashed test never leaks a domain. Parallel pytest processes (colcon
    tests packages in parallel) therefore never share a domain.
    """
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    ids = list(TEST_DOMAINS)
    first = (os.getpid() if start is None else start) % len(ids)
    for k in range(len(ids)):
        domain = ids[(first + k) % len(ids)]
        fh = open(LOCK_DIR / f"{domain}.lock", "w")  # noqa: SIM115 - held for the block
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise RuntimeError(f"no free ROS domain id in {TEST_DOMAINS}")
