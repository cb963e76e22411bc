"""Point the ROS wheels' exported CMake targets at this machine's Python and numpy headers.

The PyPI ros-* wheels were built in a manylinux container: their ``share/*/cmake/*.cmake``
files name ``/opt/python/cp311-cp311/include/python3.11`` and that container's numpy include
directory, so CMake's generate step fails ("includes non-existent path") for any interface
package built against them (the workspace's ``tf2_msgs``). Idempotent: rewrites only files
that still name the builder's paths. Usage: ``python scripts/fix_ros_cmake.py VENV``.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

BUILDER_PY = "/opt/python/cp311-cp311/include/python3.11"
BUILDER_NUMPY = re.compile(
    r"/opt/python/cp311-cp311/lib/python3\.11/site-packages/numpy/_core/include"
)


def main(venv: str) -> int:
    import numpy

    py_inc = sysconfig.get_paths()["include"]
    if not Path(py_inc, "Python.h").is_file():
        print(f"fix_ros_cmake: no Python.h in {py_inc} (install python3.11-dev)", file=sys.stderr)
        return 1
    fixed = 0
    for f in Path(venv, "share").glob("*/cmake/*.cmake"):
        text = f.read_text()
        if BUILDER_PY not in text and not BUILDER_NUMPY.search(text):
            continue
        text = BUILDER_NUMPY.sub(numpy.get_include(), text.replace(BUILDER_PY, py_inc))
        f.write_text(text)
        fixed += 1
    print(f"fix_ros_cmake: {fixed} CMake files pointed at {py_inc} and {numpy.get_include()}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else ".venv"))
