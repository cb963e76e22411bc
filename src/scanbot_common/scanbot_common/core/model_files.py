"""Model directories and resumable training runs, shared by the learned global and local
policies: one ``model.pt`` (a state dict, read with ``weights_only=True``) + ``config.json``
(configs and the model card) per directory; a checkpoint, a CSV log and a dataclass command
line per training run. torch is imported only by the functions that need it."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
from pathlib import Path

MODEL_FILE, CONFIG_FILE = "model.pt", "config.json"


def find_model_dir(path: str, default: str, near: str, train_hint: str) -> Path:
    """A model directory: ``path`` if it exists (or is absolute), else the same relative path
    under the nearest parent of the file ``near`` that has it (the workspace root holds
    ``models/``); '' = ``default``. FileNotFoundError says where it looked and
    ``train_hint``."""
    p = Path(path or default)
    if p.exists() or p.is_absolute():
        return p
    here = Path(near).resolve()
    for parent in here.parents:
        if (parent / p).exists():
            return parent / p
    raise FileNotFoundError(
        f"model directory {p} not found (here or above {here.parent}); {train_hint}"
    )


def save_model(directory, state_dict, config: dict, card: dict | None = None) -> Path:
    """``directory/model.pt`` (written atomically) + ``config.json`` {config, card}."""
    import torch

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / (MODEL_FILE + ".tmp")
    torch.save(state_dict, tmp)
    tmp.replace(d / MODEL_FILE)
    (d / CONFIG_FILE).write_text(json.dumps({"config": config, "card": card or {}}, indent=1))
    return d


def read_model(directory) -> tuple[dict, dict]:
    """(state dict, {config, card}) of :func:`save_model`'s directory; FileNotFoundError when
    it is not one."""
    import torch

    d = Path(directory)
    if not (d / MODEL_FILE).is_file() or not (d / CONFIG_FILE).is_file():
        raise FileNotFoundError(f"{d}: no {MODEL_FILE} + {CONFIG_FILE} (a trained model dir)")
    meta = json.loads((d / CONFIG_FILE).read_text())
    return torch.load(d / MODEL_FILE, map_location="cpu", weights_only=True), meta


def append_row(path: Path, row: dict) -> None:
    """One row of a training log CSV (the header with the first row). A row with columns the
    file's header lacks (a run resumed by a newer version) rewrites the file with the union of
    the columns, older rows empty in the new ones, atomically — no value lands under another
    column's name."""
    if path.exists():
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            if [k for k in row if k not in header]:
                rows = list(reader)
                fields = header + [k for k in row if k not in header]
                tmp = path.with_suffix(".tmp")
                with tmp.open("w", newline="") as g:
                    w = csv.DictWriter(g, fieldnames=fields, restval="")
                    w.writeheader()
                    w.writerows(rows)
                    w.writerow(row)
                os.replace(tmp, path)
                return
        with path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=header, restval="").writerow(row)
        return
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        w.writeheader()
        w.writerow(row)


def save_checkpoint(path: Path, net, opt, iteration: int, cfg) -> None:
    """Network, optimiser, the finished iteration and the run's config (JSON), atomically."""
    import torch

    tmp = path.with_suffix(".tmp")
    torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "iteration": iteration,
                "config": json.dumps(dataclasses.asdict(cfg), sort_keys=True)}, tmp)  # fmt: skip
    os.replace(tmp, path)


def resume_checkpoint(path: Path, net, opt, cfg, may_change: tuple[str, ...],
                      before: dict | None = None) -> int:  # fmt: skip
    """Load ``path`` into ``net`` / ``opt`` when it exists; returns the next iteration (0 when
    there is no checkpoint). SystemExit when it was made with another configuration than
    ``cfg`` in any field but ``may_change`` (a field the checkpoint does not name, added to
    the config since, counts as its value in ``before`` — what runs did before the field
    existed — or else as its default)."""
    import torch

    if not path.exists():
        return 0
    state = torch.load(path, weights_only=True)

    def key(d: dict) -> dict:
        return {k: v for k, v in d.items() if k not in may_change}

    # a field added since the checkpoint was written counts as its default
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)
                if f.default is not dataclasses.MISSING}  # fmt: skip
    defaults.update(before or {})
    stored = {**json.loads(json.dumps(defaults)), **json.loads(state["config"])}
    if key(stored) != key(json.loads(json.dumps(dataclasses.asdict(cfg)))):
        flags = ", ".join("--" + k.replace("_", "-") for k in may_change)
        raise SystemExit(f"{path}: made with another configuration (only {flags} may change "
                         "on resume); use another --out")  # fmt: skip
    net.load_state_dict(state["net"])
    opt.load_state_dict(state["opt"])
    return int(state["iteration"]) + 1


def _parse_bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def config_from_argv(cls, argv, prog: str, description: str):
    """A config dataclass from ``--field-name value`` options (one per field, its default and
    type); a field's ValueError becomes a usage error. A bool field takes true/false (1/0,
    yes/no, on/off)."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    for f in dataclasses.fields(cls):
        kind = _parse_bool if isinstance(f.default, bool) else type(f.default)
        p.add_argument("--" + f.name.replace("_", "-"), type=kind, default=f.default)
    a = p.parse_args(argv)
    try:
        return cls(**{f.name: getattr(a, f.name) for f in dataclasses.fields(cls)})
    except ValueError as exc:
        p.error(str(exc))
