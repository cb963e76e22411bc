"""Files a node writes on request (the save services): only fixed names inside the run
directory, never through a symlink, never half-written.

``output_file(directory, name)`` yields a fresh temporary path in ``directory`` for any writer
(Open3D, PIL, numpy, plain text) and, when the block succeeds, renames it onto
``directory/name`` — a rename replaces a symlink planted there instead of following it, and a
crash leaves the old file or none, never a torn one. Refused with ValueError: a ``name`` that
is not a plain file name (a separator, ``..``, an absolute path), a ``directory`` that is a
symlink, and a target that is a symlink or a directory.
No rclpy here (docs/security.md)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def check_file_name(name: str) -> str:
    """``name`` if it is one plain file name; ValueError naming the problem otherwise."""
    if not isinstance(name, str) or not name or name in (".", ".."):
        raise ValueError(f"file name {name!r}: empty or a directory reference")
    if "/" in name or "\\" in name or "\x00" in name or os.path.isabs(name):
        raise ValueError(f"file name {name!r}: must be a plain name inside the run directory")
    return name


def check_directory(directory) -> Path:
    """The output directory, created if missing; ValueError if it is a symlink (the run
    directory a node was started with must be the real one, not a pointer elsewhere)."""
    d = Path(directory)
    if d.is_symlink():
        raise ValueError(f"output directory {directory!s}: is a symlink")
    if d.exists() and not d.is_dir():
        raise ValueError(f"output directory {directory!s}: exists and is not a directory")
    d.mkdir(parents=True, exist_ok=True)
    return d


@contextlib.contextmanager
def output_file(directory, name: str):
    """Write ``directory/name`` atomically: yields the temporary path to write to."""
    d = check_directory(directory)
    target = d / check_file_name(name)
    if target.is_symlink():
        raise ValueError(f"{target}: is a symlink; refusing to write through it")
    if target.exists() and not target.is_file():
        raise ValueError(f"{target}: exists and is not a regular file")
    suffix = "".join(Path(name).suffixes)  # writers pick the format from the extension
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=suffix, dir=d)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
