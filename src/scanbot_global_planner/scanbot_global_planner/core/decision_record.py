"""One global-policy decision on disk: what the policy saw and what it answered.

The global_policy node writes one record per ``~/select`` call when its ``decisions_dir`` is
set (the sim launch sets ``<run_dir>/decisions``), so a scan that ends early — a rare graph
timing, a robot's odd map — can be replayed decision by decision instead of guessed at:

    python -m scanbot_global_planner.core.decision_record explain RUN/decisions/0007.npz

reruns the frontier search on the recorded observation and prints every frontier with and
without the connectivity check, the robot's component and the blacklists.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from scanbot_common.core.grid import GridMap
from scanbot_common.core.safe_files import output_file
from scanbot_global_planner.core.interface import GlobalObservation

FORMAT = 1


def record_name(index: int) -> str:
    if not (isinstance(index, int) and index >= 0):
        raise ValueError(f"decision index: must be an int ≥ 0, got {index!r}")
    return f"{index:04d}.npz"


def save_decision(directory, index: int, obs: GlobalObservation, answer: dict,
                  visited_xy=()) -> Path:  # fmt: skip
    """Write decision ``index`` atomically to ``directory/NNNN.npz``; returns the path."""
    g = obs.occupancy
    arrays = {
        "format": np.int64(FORMAT),
        "occupancy": np.asarray(g.data, np.int8),
        "resolution_m": np.float64(g.resolution_m),
        "origin_xy_m": np.asarray(g.origin_xy_m, np.float64),
        "origin_yaw_rad": np.float64(g.origin_yaw_rad),
        "pose_xy_yaw": np.asarray(obs.pose_xy_yaw, np.float64),
        "failed_goals_xy": np.asarray(obs.failed_goals_xy, np.float64).reshape(-1, 2),
        "visited_xy": np.asarray(visited_xy, np.float64).reshape(-1, 2),
        "answer": np.array(json.dumps(answer)),
        "channel_names": np.array(json.dumps(list(obs.channel_names))),
    }
    if obs.quality_map is not None:
        arrays["quality_map"] = np.asarray(obs.quality_map, np.uint8)
    name = record_name(index)
    with output_file(directory, name) as tmp:
        np.savez_compressed(tmp, **arrays)
    return Path(directory) / name


def load_decision(path) -> tuple[GlobalObservation, dict, tuple[tuple[float, float], ...]]:
    """(observation, answer, visited goals) of a record; ValueError when it is not one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["format"]) != FORMAT:
                raise ValueError(f"{path}: format {int(z['format'])}, expected {FORMAT}")
            grid = GridMap(z["occupancy"].astype(np.int8), float(z["resolution_m"]),
                           tuple(map(float, z["origin_xy_m"])), float(z["origin_yaw_rad"]))  # fmt: skip
            quality = z["quality_map"] if "quality_map" in z.files else None
            obs = GlobalObservation(
                grid,
                tuple(map(float, z["pose_xy_yaw"])),
                quality,
                tuple(json.loads(str(z["channel_names"]))),
                tuple(tuple(map(float, p)) for p in z["failed_goals_xy"]),
            )
            answer = json.loads(str(z["answer"]))
            visited = tuple(tuple(map(float, p)) for p in z["visited_xy"])
    except KeyError as exc:
        raise ValueError(f"{path}: not a decision record (missing {exc})") from None
    return obs, answer, visited


def explain(path, out=sys.stdout) -> dict:
    """Print (and return) the frontier search on a record: connected and unconnected."""
    import dataclasses

    from scanbot_global_planner.core.frontier import FrontierConfig, find_frontiers

    obs, answer, visited = load_decision(path)
    cfg = FrontierConfig()
    connected = find_frontiers(obs, cfg, visited)
    loose = find_frontiers(obs, dataclasses.replace(cfg, passage_clearance_m=0.0), visited)
    every = find_frontiers(obs, dataclasses.replace(cfg, passage_clearance_m=0.0, revisit_radius_m=0.0,
                                                    blacklist_radius_m=0.0), ())  # fmt: skip
    g = obs.occupancy
    report = {
        "answer": answer,
        "pose_xy_yaw": obs.pose_xy_yaw,
        "known_cells": int((g.data >= 0).sum()),
        "failed_goals": len(obs.failed_goals_xy),
        "visited_goals": len(visited),
        "frontiers_connected": len(connected),
        "frontiers_unconnected": len(loose),
        "frontiers_without_memory_or_blacklist": len(every),
    }
    print(json.dumps(report, indent=1), file=out)
    for title, fs in (("connected", connected), ("unconnected (fallback)", loose),
                      ("all, no memory/blacklist", every)):  # fmt: skip
        print(f"-- {title}: {len(fs)}", file=out)
        for f in fs[:20]:
            xy = g.cell_to_world(np.array([f.goal_cell]))[0]
            print(f"   goal ({xy[0]:.2f}, {xy[1]:.2f})  size {f.size_m:.2f} m  "
                  f"distance {f.distance_m:.2f} m  cost {f.cost:.2f}", file=out)  # fmt: skip
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scanbot_global_planner.core.decision_record",
                                 description=__doc__.splitlines()[0])  # fmt: skip
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("explain", help="rerun the frontier search on recorded decisions")
    e.add_argument("records", nargs="+", type=Path)
    args = ap.parse_args(argv)
    for p in args.records:
        print(f"== {p}")
        try:
            explain(p)
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
