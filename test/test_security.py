"""The code-execution boundary, checked on the source tree (docs/security.md): nothing ScanBot
loads — model files, scenes, graph files, bags, tables, configs — goes through a loader that
can run code, and nothing is evaluated or handed to a shell.

The scan walks the AST of every Python file of the workspace (packages, bench, scripts, tests)
and fails on: ``pickle`` / ``marshal`` / ``shelve`` / ``dill`` loads, builtin ``eval`` /
``exec`` / ``compile``, ``yaml.load`` without a safe loader, ``yaml.unsafe_load`` /
``full_load``, ``torch.load`` without ``weights_only=True``, ``numpy.load`` with
``allow_pickle=True``, ``subprocess`` with ``shell=True`` and ``os.system`` / ``os.popen``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("src", "bench", "scripts", "test")
SAFE_YAML_LOADERS = {"SafeLoader", "CSafeLoader", "BaseLoader", "CBaseLoader"}


def _name(node) -> str:
    """'a.b.c' of a Name/Attribute chain, '' otherwise."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _name(node.value)
        return f"{base}.{node.attr}" if base else ""
    return ""


def _kw(call: ast.Call, name: str):
    return next((k.value for k in call.keywords if k.arg == name), None)


def _is_true(node) -> bool:
    return isinstance(node, ast.Constant) and node.value is True


def problems(source: str, filename: str = "<src>") -> list[str]:
    """Every unsafe call in ``source``, as 'line: what'."""
    out = []
    for node in ast.walk(ast.parse(source, filename)):
        if not isinstance(node, ast.Call):
            continue
        name = _name(node.func)
        line = f"{filename}:{node.lineno}"
        if name in ("eval", "exec", "compile", "__import__"):
            out.append(f"{line}: builtin {name}()")
        elif name.split(".")[0] in ("pickle", "cPickle", "marshal", "shelve", "dill") and (
            name.endswith(("load", "loads", "open", "Unpickler"))
        ):
            out.append(f"{line}: {name}() can run code")
        elif name in ("yaml.unsafe_load", "yaml.full_load", "yaml.unsafe_load_all",
                      "yaml.full_load_all"):  # fmt: skip
            out.append(f"{line}: {name}()")
        elif name in ("yaml.load", "yaml.load_all"):
            loader = _kw(node, "Loader") or (node.args[1] if len(node.args) > 1 else None)
            if _name(loader).split(".")[-1] not in SAFE_YAML_LOADERS:
                out.append(f"{line}: {name}() without a safe Loader")
        elif name == "torch.load" and not _is_true(_kw(node, "weights_only")):
            out.append(f"{line}: torch.load() without weights_only=True")
        elif name in ("np.load", "numpy.load") and _is_true(_kw(node, "allow_pickle")):
            out.append(f"{line}: {name}(allow_pickle=True)")
        elif name.startswith("subprocess.") and _is_true(_kw(node, "shell")):
            out.append(f"{line}: {name}(shell=True)")
        elif name in ("os.system", "os.popen"):
            out.append(f"{line}: {name}()")
    return out


def _files():
    for top in SCANNED:
        for path in sorted((ROOT / top).rglob("*.py")):
            if not any(part in ("build", "install", "log", ".venv") for part in path.parts):
                yield path


def test_the_workspace_has_no_code_executing_loader_or_shell():
    files = list(_files())
    assert len(files) > 100, "the scan found the sources"
    found = [p for f in files for p in problems(f.read_text(), str(f.relative_to(ROOT)))]
    assert not found, "\n".join(found)


@pytest.mark.parametrize(
    "code",
    [
        "import pickle\npickle.loads(b'')",
        "import yaml\nyaml.load(open('x'))",
        "import yaml\nyaml.load(s, Loader=yaml.FullLoader)",
        "import yaml\nyaml.full_load(s)",
        "import torch\ntorch.load('m.pt')",
        "import torch\ntorch.load('m.pt', weights_only=False)",
        "import numpy as np\nnp.load('a.npz', allow_pickle=True)",
        "eval('1 + 1')",
        "exec('x = 1')",
        "import subprocess\nsubprocess.run('ls', shell=True)",
        "import os\nos.system('ls')",
    ],
)
def test_the_scanner_catches_each_unsafe_call(code):
    assert problems(code), code


@pytest.mark.parametrize(
    "code",
    [
        "import yaml\nyaml.safe_load(s)",
        "import yaml\nyaml.load(s, Loader=yaml.CSafeLoader)",
        "import torch\ntorch.load('m.pt', map_location='cpu', weights_only=True)",
        "import numpy as np\nnp.load('a.npz', allow_pickle=False)",
        "net.eval()",
        "import subprocess\nsubprocess.run(['ls'])",
    ],
)
def test_the_scanner_passes_the_safe_forms(code):
    assert not problems(code), problems(code)
