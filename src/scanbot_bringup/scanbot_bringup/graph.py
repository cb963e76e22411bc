"""Graph files: the ROS 2 YAML launch format (the subset ScanBot uses), parsed without ``launch``.

A graph file is a valid ``ros2 launch`` YAML file, so on a full ROS install
``ros2 launch scanbot_bringup sim.launch.yaml`` starts the same graph. Supported::

    launch:
    - arg: {name: domain, default: "0"}
    - node:
        pkg: scanbot_perception
        exec: slam_fusion
        name: slam_fusion
        on_exit: shutdown            # optional: the graph ends when this node exits
        respawn: true                # optional: restarted when it dies (bounded, back-off)
        respawn_delay: 1.0           # optional: seconds before the first restart (doubling)
        param:
        - {from: "$(find-pkg-share scanbot_perception)/config/slam_fusion.yaml"}
        - {name: use_sim_time, value: true}
        remap:
        - {from: /camera/depth/image_raw, to: /head_camera/depth_registered/image_raw}
        args: "--extra --cli --args"   # optional

Substitutions: ``$(var NAME)`` (declared ``arg``s, overridable), ``$(find-pkg-share PKG)``,
``$(env NAME)`` and ``$(env NAME DEFAULT)``.
"""

from __future__ import annotations

import os
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import yaml

_SUBST = re.compile(r"\$\((var|find-pkg-share|env)\s+([^)\s]+)(?:\s+([^)]*))?\)")


@dataclass(frozen=True)
class NodeSpec:
    pkg: str
    exec: str
    name: str
    params_files: tuple[str, ...] = ()
    params: tuple[tuple[str, object], ...] = ()
    remaps: tuple[tuple[str, str], ...] = ()
    args: tuple[str, ...] = ()
    on_exit_shutdown: bool = False
    #: restarted by the launcher when it dies (ROS 2 launch's ``respawn``), after
    #: ``respawn_delay`` seconds, doubling with each restart, at most the launcher's limit
    respawn: bool = False
    respawn_delay: float = 1.0


@dataclass(frozen=True)
class Graph:
    nodes: tuple[NodeSpec, ...]
    args: dict[str, str] = field(default_factory=dict)
    source: str = ""


def find_pkg_share(pkg: str, prefixes: list[str] | None = None) -> Path:
    """The package's share directory via the ament index in AMENT_PREFIX_PATH."""
    for prefix in prefixes or os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / pkg
        if marker.exists():
            return Path(prefix) / "share" / pkg
    raise ValueError(f"$(find-pkg-share {pkg}): package not found in AMENT_PREFIX_PATH")


def find_executable(pkg: str, exe: str, prefixes: list[str] | None = None) -> Path:
    """``<prefix>/lib/<pkg>/<exe>``, where ``ros2 run`` looks."""
    share = find_pkg_share(pkg, prefixes)
    path = share.parent.parent / "lib" / pkg / exe
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise ValueError(f"node {pkg}/{exe}: no executable at {path} (is the workspace built?)")
    return path


def _substitute(value, variables: dict[str, str], where: str):
    if isinstance(value, list):
        return [_substitute(v, variables, where) for v in value]
    if not isinstance(value, str):
        return value

    def repl(m: re.Match) -> str:
        kind, name, default = m.group(1), m.group(2), m.group(3)
        if kind == "var":
            if name not in variables:
                raise ValueError(f"{where}: $(var {name}) is not a declared arg")
            return variables[name]
        if kind == "env":
            if name in os.environ:
                return os.environ[name]
            if default is None:
                raise ValueError(f"{where}: $(env {name}) is not set and has no default")
            return default
        return str(find_pkg_share(name))

    return _SUBST.sub(repl, value)


def parse_graph(text: str, overrides: dict[str, str] | None = None, source: str = "") -> Graph:
    """Parse a graph file's text; ``overrides`` set declared args (like ``name:=value``)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{source or 'graph'}: not valid YAML: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("launch"), list):
        raise ValueError(f"{source or 'graph'}: expected a top-level 'launch:' list")
    variables: dict[str, str] = {}
    overrides = dict(overrides or {})
    nodes = []
    for i, entry in enumerate(doc["launch"]):
        where = f"{source or 'graph'}: launch[{i}]"
        if not isinstance(entry, dict) or len(entry) != 1:
            raise ValueError(f"{where}: each entry must be one 'arg:' or 'node:' mapping")
        kind, body = next(iter(entry.items()))
        if not isinstance(body, dict):
            raise ValueError(f"{where}.{kind}: expected a mapping")
        if kind == "arg":
            name = body.get("name")
            if not isinstance(name, str) or not name:
                raise ValueError(f"{where}.arg: needs a name")
            if name in overrides:
                variables[name] = str(overrides.pop(name))
            elif "default" in body:
                variables[name] = str(_substitute(str(body["default"]), variables, where))
            else:
                raise ValueError(f"{where}.arg {name}: no default and no value given")
        elif kind == "node":
            nodes.append(_parse_node(body, variables, f"{where}.node"))
        else:
            raise ValueError(f"{where}: unsupported entry {kind!r} (only 'arg' and 'node')")
    if overrides:
        raise ValueError(f"{source or 'graph'}: unknown args {sorted(overrides)}")
    names = [n.name for n in nodes]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ValueError(f"{source or 'graph'}: duplicate node names {sorted(dup)}")
    if not nodes:
        raise ValueError(f"{source or 'graph'}: no nodes")
    return Graph(tuple(nodes), variables, source)


def _parse_node(body: dict, variables: dict[str, str], where: str) -> NodeSpec:
    def sub(v):
        return _substitute(v, variables, where)

    for key in ("pkg", "exec"):
        if not isinstance(body.get(key), str) or not body[key]:
            raise ValueError(f"{where}: '{key}' is required")
    unknown = set(body) - {"pkg", "exec", "name", "param", "remap", "args", "on_exit",
                           "namespace", "output", "respawn", "respawn_delay"}  # fmt: skip
    if unknown:
        raise ValueError(f"{where}: unsupported keys {sorted(unknown)}")
    files, params = [], []
    for p in body.get("param", []) or []:
        if "from" in p:
            files.append(sub(p["from"]))
        elif "name" in p and "value" in p:
            params.append((p["name"], sub(p["value"])))
        else:
            raise ValueError(f"{where}.param: each entry needs 'from' or 'name' + 'value'")
    remaps = []
    for r in body.get("remap", []) or []:
        if "from" not in r or "to" not in r:
            raise ValueError(f"{where}.remap: each entry needs 'from' and 'to'")
        remaps.append((sub(r["from"]), sub(r["to"])))
    on_exit = body.get("on_exit")
    if on_exit not in (None, "shutdown"):
        raise ValueError(f"{where}.on_exit: only 'shutdown' is supported, got {on_exit!r}")
    respawn = sub(body.get("respawn", False))
    if isinstance(respawn, str):
        if respawn.lower() not in ("true", "false"):
            raise ValueError(f"{where}.respawn: true or false, got {respawn!r}")
        respawn = respawn.lower() == "true"
    if not isinstance(respawn, bool):
        raise ValueError(f"{where}.respawn: true or false, got {respawn!r}")
    if respawn and on_exit == "shutdown":
        raise ValueError(f"{where}: a node whose exit ends the graph cannot respawn")
    try:
        delay = float(sub(body.get("respawn_delay", 1.0)))
    except (TypeError, ValueError):
        delay = float("nan")
    if not (0.0 <= delay <= 600.0):
        raise ValueError(f"{where}.respawn_delay: seconds in [0, 600], got "
                         f"{body.get('respawn_delay')!r}")  # fmt: skip
    return NodeSpec(
        pkg=sub(body["pkg"]),
        exec=sub(body["exec"]),
        name=sub(body.get("name", body["exec"])),
        params_files=tuple(files),
        params=tuple(params),
        remaps=tuple(remaps),
        args=tuple(shlex.split(sub(body.get("args", "")))),
        on_exit_shutdown=on_exit == "shutdown",
        respawn=respawn,
        respawn_delay=delay,
    )


def load_graph(path, overrides: dict[str, str] | None = None) -> Graph:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"graph file not found: {path}")
    return parse_graph(path.read_text(), overrides, str(path))


def _param_literal(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value == "":
        return "''"  # an empty string, not a missing value
    return str(value)


def node_command(spec: NodeSpec, executable: Path, extra_params: dict | None = None) -> list[str]:
    """The command line ``ros2 run`` would build: executable + --ros-args."""
    cmd = [str(executable), *spec.args, "--ros-args", "-r", f"__node:={spec.name}"]
    for f in spec.params_files:
        if not Path(f).is_file():
            raise ValueError(f"node {spec.name}: params file not found: {f}")
        cmd += ["--params-file", f]
    for name, value in list(spec.params) + list((extra_params or {}).items()):
        cmd += ["-p", f"{name}:={_param_literal(value)}"]
    for a, b in spec.remaps:
        cmd += ["-r", f"{a}:={b}"]
    return cmd
