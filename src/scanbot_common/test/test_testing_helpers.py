"""The shared test helpers must be able to fail: purity checker and domain allocation."""

import multiprocessing as mp
import sys

import pytest

from scanbot_common import testing


def test_purity_checker_flags_direct_and_indirect_ros_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "fakepkg" / "core"
    pkg.mkdir(parents=True)
    (tmp_path / "fakepkg" / "__init__.py").write_text("")
    (tmp_path / "fakepkg" / "helper.py").write_text("import rclpy\n")
    (pkg / "__init__.py").write_text("")
    (pkg / "clean.py").write_text("import math\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path) + ":" + ":".join(sys.path))
    testing.assert_core_is_pure("fakepkg.core")  # clean so far

    (pkg / "direct.py").write_text("from sensor_msgs.msg import Image\n")
    assert testing.static_ros_imports(pkg)
    (pkg / "direct.py").unlink()
    (pkg / "indirect.py").write_text("from fakepkg import helper\n")
    assert not testing.static_ros_imports(pkg)
    with pytest.raises(AssertionError, match="loads ROS modules"):
        testing.assert_core_is_pure("fakepkg.core")


def _hold(q, release):
    with testing.allocate_domain_id(start=5) as d:
        q.put(d)
        release.wait(30)


def test_domain_ids_are_exclusive_across_processes():
    ctx = mp.get_context("spawn")
    q, release = ctx.Queue(), ctx.Event()
    p = ctx.Process(target=_hold, args=(q, release))
    p.start()
    try:
        other = q.get(timeout=60)
        with testing.allocate_domain_id(start=5) as mine:
            assert mine != other
    finally:
        release.set()
        p.join(30)
