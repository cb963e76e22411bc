"""Test helpers shared by every package: private ROS domains and the core-purity check.

Import the fixtures in a package's ``test/conftest.py``::

    from scanbot_common.testing import ros_domain, rclpy_context  # noqa: F401
"""

from __future__ import annotations

import ast
import importlib.util
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

from scanbot_common import dds
from scanbot_common.dds import allocate_domain_id  # noqa: F401 - re-exported for tests
from scanbot_common.lifecycle_client import (  # noqa: F401 - re-exported for tests
    lifecycle_state,
    lifecycle_transition,
)


@pytest.fixture
def ros_domain(monkeypatch):
    """A private ROS_DOMAIN_ID plus the shipped DDS profile and localhost discovery.

    Sets them in ``os.environ`` (so ``rclpy.init`` and child processes inherit them) and
    yields the domain id. ``node_environment(domain_id=...)`` builds the same for children.
    """
    with allocate_domain_id() as domain:
        for key, value in dds.node_environment(domain_id=domain).items():
            if os.environ.get(key) != value:
                monkeypatch.setenv(key, value)
        yield domain


@pytest.fixture
def rclpy_context(ros_domain):
    """An initialised rclpy Context on the test's private domain; shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


# ------------------------------------------------------------------ core purity

FORBIDDEN_EXACT = ("rclpy",)


def _forbidden(module: str) -> bool:
    top = module.split(".")[0]
    return top in FORBIDDEN_EXACT or top.endswith("_msgs") or top.endswith("_srvs")


def static_ros_imports(core_dir: Path) -> list[str]:
    """``file:line module`` for every import of rclpy or a ``*_msgs``/``*_srvs`` package."""
    hits = []
    for path in sorted(Path(core_dir).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            hits += [f"{path}:{node.lineno} {n}" for n in names if _forbidden(n)]
    return hits


def runtime_ros_imports(core_package: str) -> list[str]:
    """Import every module of ``core_package`` in a fresh interpreter; list ROS modules loaded.

    Catches indirect imports (a core module importing a helper that imports rclpy).
    """
    code = (
        "import importlib, pkgutil, sys\n"
        f"pkg = importlib.import_module({core_package!r})\n"
        "for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
        "bad = sorted(n for n in sys.modules if n.split('.')[0] == 'rclpy'\n"
        "             or n.split('.')[0].endswith(('_msgs', '_srvs')))\n"
        "print('\\n'.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )
    if out.returncode != 0:
        raise AssertionError(f"importing {core_package} failed:\n{out.stderr}")
    return [line for line in out.stdout.splitlines() if line.strip()]


def assert_core_is_pure(core_package: str) -> None:
    """Fail if ``<pkg>.core`` imports rclpy or any ``*_msgs`` package, directly or not."""
    spec = importlib.util.find_spec(core_package)
    if spec is None or not spec.submodule_search_locations:
        raise AssertionError(f"{core_package} is not an importable package")
    core_dir = Path(list(spec.submodule_search_locations)[0])
    static = static_ros_imports(core_dir)
    assert not static, f"{core_package} imports ROS directly:\n" + "\n".join(static)
    loaded = runtime_ros_imports(core_package)
    assert not loaded, f"importing {core_package} loads ROS modules: {loaded}"


def core_modules(core_package: str) -> list[str]:
    pkg = importlib.import_module(core_package)
    return [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]


def spinner(executor, slice_s: float = 0.05):
    """``spin_until(cond, timeout=10.0)`` for ``executor``: spin until ``cond()`` or the
    timeout; returns ``cond()``."""
    import time

    def spin_until(cond, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            executor.spin_once(timeout_sec=slice_s)
        return cond()

    return spin_until
