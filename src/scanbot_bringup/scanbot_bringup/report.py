"""Tables and plots of evaluation runs: results.md, SC/MC/OQ curves, trajectory plots."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

SPLIT_ORDER = ("small", "medium", "large", "xlarge")


def load_episodes(run_dir) -> list[dict]:
    eps = []
    for f in sorted(Path(run_dir, "episodes").glob("*.json")):
        eps.append(json.loads(f.read_text()))
    return eps


def _ms(values, digits: int = 3) -> str:
    """'mean ± std' of the finite values, or '–' when there are none."""
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], float)
    if len(v) == 0:
        return "–"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def summary_rows(episodes: list[dict]):
    groups = defaultdict(list)
    for e in episodes:
        groups[(e["scene"]["split"], e["method"], e["config"]["pose_mode"])].append(e)
    key = lambda k: (SPLIT_ORDER.index(k[0]) if k[0] in SPLIT_ORDER else 9, k[1], k[2])  # noqa: E731
    for k in sorted(groups, key=key):
        yield k, groups[k]


def write_report(run_dir) -> Path:
    run_dir = Path(run_dir)
    eps = load_episodes(run_dir)
    meta = (
        json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    )
    lines = ["# Evaluation results", ""]
    for c, rev in zip(meta.get("commands", []), meta.get("code", []) or [""] * 99, strict=False):
        lines += [f"Command: `{c}`" + (f" (code {rev})" if rev else ""), ""]
    if eps:
        e0 = eps[0]
        cam = e0["config"]["world"]["camera"]
        lines += [
            f"Scene generator {e0['scene']['generator']}; camera {cam['width_px']}×"
            f"{cam['height_px']} px, {cam['hfov_deg']}° HFOV at {cam['height_m']} m, range "
            f"{cam['max_range_m']} m; {len(eps)} episodes. SC uses the TSDF surface "
            f"({e0['config']['tsdf_voxel_m'] * 100:.0f} cm voxels). time = distance/0.25 m/s + "
            "rotation/0.5 rad/s. Mean ± std over scenes.",
            "",
        ]
    hdr = ("| split | method | pose | n | MC | SC@2.5 | SC@5 | SC@10 | OC | OQ | distance (m) "
           "| time (s) | ROIs | NBVs | replans | to SC≥0.7 & MC≥0.6 (m) | end |")  # fmt: skip
    lines += [hdr, "|" + "---|" * (hdr.count("|") - 1)]
    for (split, method, pose), g in summary_rows(eps):
        f = [e["final"] for e in g]
        s = [e["stats"] for e in g]
        ends = defaultdict(int)
        for e in g:
            ends[e["termination"]] += 1
        reached = [x["distance_to_threshold_m"] for x in s]
        n_reached = sum(1 for x in reached if x is not None and not math.isnan(x))
        lines.append(
            f"| {split} | {method} | {pose} | {len(g)} | {_ms(x['mc'] for x in f)} "
            f"| {_ms(x['sc']['0.025'] for x in f)} | {_ms(x['sc']['0.05'] for x in f)} "
            f"| {_ms(x['sc']['0.1'] for x in f)} | {_ms(x['oc'] for x in f)} "
            f"| {_ms(x['oq'] for x in f)} | {_ms((x['distance_m'] for x in f), 1)} "
            f"| {_ms((x['time_s'] for x in f), 0)} | {_ms((x['rois'] for x in s), 1)} "
            f"| {_ms((x['nbvs'] for x in s), 1)} | {_ms((x['replans'] for x in s), 0)} "
            f"| {_ms(reached, 1)} ({n_reached}/{len(g)}) "
            f"| {', '.join(f'{k} {v}' for k, v in sorted(ends.items()))} |"
        )
    lines += ["", "Curves: " + ", ".join(f"`curves_{s}.png`" for s in _splits(eps)), ""]
    out = run_dir / "results.md"
    out.write_text("\n".join(lines) + "\n")
    for split in _splits(eps):
        plot_curves(
            [e for e in eps if e["scene"]["split"] == split], run_dir / f"curves_{split}.png"
        )
    return out


def _splits(eps):
    return [s for s in SPLIT_ORDER if any(e["scene"]["split"] == s for e in eps)]


def curve_on_grid(ep: dict, key: str, grid: np.ndarray) -> np.ndarray:
    """A metric of one episode, step-held on a distance grid (held after the episode ends)."""
    d = np.array([c["distance_m"] for c in ep["curve"]])
    v = np.array([c["sc"]["0.05"] if key == "sc" else c[key] for c in ep["curve"]])
    idx = np.searchsorted(d, grid, side="right") - 1
    return np.where(idx >= 0, v[np.clip(idx, 0, None)], 0.0)


def plot_curves(eps: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not eps:
        return
    budget = max(e["config"]["max_distance_m"] for e in eps)
    grid = np.linspace(0, budget, 200)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    by_method = defaultdict(list)
    for e in eps:
        by_method[f"{e['method']} ({e['config']['pose_mode']})"].append(e)
    for ax, key, label in zip(axes, ("sc", "mc", "oq"), ("SC (ε = 5 cm)", "MC", "OQ")):
        for name, g in sorted(by_method.items()):
            ys = np.stack([curve_on_grid(e, key, grid) for e in g])
            m, s = ys.mean(0), ys.std(0)
            ax.plot(grid, m, label=name)
            ax.fill_between(grid, m - s, m + s, alpha=0.2)
        ax.set_xlabel("distance travelled (m)")
        ax.set_ylabel(label)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{eps[0]['scene']['split']} split, mean ± std over scenes")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_trajectory(ep: dict, path: Path) -> None:
    """Top-down view: GT free space, walls/objects, GT and estimated trajectories."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from scanbot_sim_bridge.core import ground_truth as gt
    from scanbot_sim_bridge.core.scene import generate_scene

    scene = generate_scene(ep["scene"]["split"], ep["scene"]["seed"])
    free = gt.free_space_grid(scene)
    h, w = free.data.shape
    ox, oy = free.origin_xy_m
    ext = (ox, ox + w * free.resolution_m, oy, oy + h * free.resolution_m)
    img = np.where(free.data == 0, 1.0, np.where(free.data == 100, 0.2, 0.6))
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(img, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1)
    tg, te = np.asarray(ep["trajectory_gt"]), np.asarray(ep["trajectory_est"])
    if len(tg):
        ax.plot(tg[:, 0], tg[:, 1], "b-", lw=1.2, label="ground truth")
        ax.plot(tg[0, 0], tg[0, 1], "go", label="start")
    if len(te) and ep["config"]["pose_mode"] != "gt":
        ax.plot(te[:, 0], te[:, 1], "r--", lw=0.8, label="estimated")
    f = ep["final"]
    ax.set_title(f"{ep['episode']}: SC {f['sc']['0.05']:.2f}, MC {f['mc']:.2f}, "
                 f"{f['distance_m']:.0f} m, {ep['termination']}", fontsize=9)  # fmt: skip
    ax.legend(fontsize=8, loc="upper right")
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
