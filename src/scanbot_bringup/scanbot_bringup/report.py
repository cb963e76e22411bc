"""Tables and plots of evaluation runs: results.md, paired comparisons, curves, trajectories."""

from __future__ import annotations

import json
import math
import warnings
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from scanbot_common.core.paired import (
    DEFAULT_METRICS,
    SPLIT_ORDER,
    GroupComparison,
    compare_episodes,
    method_of,
    scene_key,
    sensor_of,
)


def load_episodes(run_dir) -> list[dict]:
    eps = []
    for f in sorted(Path(run_dir, "episodes").glob("*.json")):
        eps.append(json.loads(f.read_text()))
    return eps


def load_runs(run_dirs: Iterable) -> tuple[list[dict], int]:
    """Episodes of several run directories, and how many were replaced: an episode of a later
    directory replaces one of an earlier directory with the same method and scene key."""
    by_key: dict = {}
    replaced = 0
    for d in run_dirs:
        for e in load_episodes(d):
            k = (method_of(e), scene_key(e))
            replaced += k in by_key
            by_key[k] = e
    return list(by_key.values()), replaced


def _vals(values) -> np.ndarray:
    out = []
    for x in values:
        if x is None or isinstance(x, bool):
            continue
        try:
            x = float(x)
        except (TypeError, ValueError):
            continue
        if math.isfinite(x):
            out.append(x)
    return np.asarray(out, float)


def _ms(values, digits: int = 3) -> str:
    """'mean ± std' of the finite values, or '–' when there are none (None/NaN/missing)."""
    v = _vals(values)
    if len(v) == 0:
        return "–"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def _median(lists, digits: int = 1) -> str:
    """Median over every value of several lists (None = missing list), or '–'."""
    v = _vals(x for lst in lists if lst for x in lst)
    return "–" if len(v) == 0 else f"{np.median(v):.{digits}f}"


def _group_key(e: dict) -> tuple[str, str, str, str]:
    return (e["scene"]["split"], method_of(e), e["config"]["pose_mode"], sensor_of(e))


def summary_rows(episodes: list[dict]):
    """((split, method, pose mode, sensor), episodes) in report order."""
    groups = defaultdict(list)
    for e in episodes:
        groups[_group_key(e)].append(e)
    key = lambda k: (SPLIT_ORDER.index(k[0]) if k[0] in SPLIT_ORDER else 9, k[0], k[1], k[2],  # noqa: E731
                     k[3])  # fmt: skip
    for k in sorted(groups, key=key):
        yield k, groups[k]


_HDR = ("| split | method | pose | sensor | n | MC | SC@2.5 | SC@5 | SC@10 | OC | OQ "
        "| AUC SC@5 (d) | AUC MC (d) | AUC OC (d) | AUC SC@5 (t) | distance (m) | time (s) "
        "| ROIs | NBVs | replans | collisions (total) | to SC≥0.7 & MC≥0.6 (m) "
        "| global decision (ms) | local decision (ms) | observable share | end |")  # fmt: skip


def _summary_row(key, g: list[dict]) -> str:
    split, method, pose, sensor = key
    f = [e["final"] for e in g]
    s = [e["stats"] for e in g]
    auc = [e.get("auc") or {} for e in g]
    ends = defaultdict(int)
    for e in g:
        ends[e["termination"]] += 1
    reached = [x.get("distance_to_threshold_m") for x in s]
    n_reached = len(_vals(reached))
    coll = _vals(x.get("collisions") for x in s)
    coll_txt = "–" if len(coll) == 0 else f"{coll.mean():.1f} ({coll.sum():.0f})"
    return (
        f"| {split} | {method} | {pose} | {sensor} | {len(g)} | {_ms(x['mc'] for x in f)} "
        f"| {_ms(x['sc']['0.025'] for x in f)} | {_ms(x['sc']['0.05'] for x in f)} "
        f"| {_ms(x['sc']['0.1'] for x in f)} | {_ms(x['oc'] for x in f)} "
        f"| {_ms(x['oq'] for x in f)} | {_ms(a.get('sc_distance') for a in auc)} "
        f"| {_ms(a.get('mc_distance') for a in auc)} | {_ms(a.get('oc_distance') for a in auc)} "
        f"| {_ms(a.get('sc_time') for a in auc)} | {_ms((x['distance_m'] for x in f), 1)} "
        f"| {_ms((x['time_s'] for x in f), 0)} | {_ms((x.get('rois') for x in s), 1)} "
        f"| {_ms((x.get('nbvs') for x in s), 1)} | {_ms((x.get('replans') for x in s), 0)} "
        f"| {coll_txt} | {_ms(reached, 1)} ({n_reached}/{len(g)}) "
        f"| {_median(x.get('global_decision_ms') for x in s)} "
        f"| {_median(x.get('local_decision_ms') for x in s)} "
        f"| {_ms(x.get('observable_share') for x in s)} "
        f"| {', '.join(f'{k} {v}' for k, v in sorted(ends.items()))} |"
    )


def write_report(run_dir, baseline: str = "frontier") -> Path:
    """results.md (summary table, paired comparison against ``baseline``) and the curves."""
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
        budgets = _budgets(eps)
        lines += [
            f"Scene generator {e0['scene']['generator']}; camera {cam['width_px']}×"
            f"{cam['height_px']} px, {cam['hfov_deg']}° HFOV at {cam['height_m']} m, range "
            f"{cam['max_range_m']} m; {len(eps)} episodes. SC uses the TSDF surface "
            f"({e0['config']['tsdf_voxel_m'] * 100:.0f} cm voxels). time = distance/0.25 m/s + "
            "rotation/0.5 rad/s. Mean ± std over scenes. AUC: the normalised area under the "
            "curve against distance (d) up to the split's distance budget or against time (t) "
            "up to its time budget" + (f" ({budgets})" if budgets else "") + "; '–' where the "
            "episodes predate a field. Collisions: mean per episode (total). Decision times: "
            "median compute time of a global (ROI) / local (NBV) decision over every decision.",
            "",
        ]
    lines += [_HDR, "|" + "---|" * (_HDR.count("|") - 1)]
    lines += [_summary_row(k, g) for k, g in summary_rows(eps)]
    lines += ["", "Curves: " + ", ".join(f"`curves_{s}.png`" for s in _splits(eps)), ""]
    if eps:
        lines += paired_section(eps, baseline)
    out = run_dir / "results.md"
    out.write_text("\n".join(lines) + "\n")
    for split in _splits(eps):
        plot_curves(
            [e for e in eps if e["scene"]["split"] == split], run_dir / f"curves_{split}.png"
        )
    return out


def _budgets(eps) -> str:
    out = {}
    for e in eps:
        b = e.get("auc_budget")
        if isinstance(b, dict) and e["scene"]["split"] not in out:
            out[e["scene"]["split"]] = b
    return ", ".join(
        f"{s} {out[s].get('distance_m', math.nan):.0f} m / {out[s].get('time_s', math.nan):.0f} s"
        for s in sorted(out, key=lambda s: SPLIT_ORDER.index(s) if s in SPLIT_ORDER else 9)
    )


# --------------------------------------------------------------------------- paired comparison

HOW_TO_READ = (
    "How to read: each row pairs the two methods scene by scene (same split, seed, pose mode "
    "and sensor); Δ = method − baseline; ↑/↓: higher/lower is better. The 95 % CI is a "
    "percentile bootstrap over scenes (10 000 resamples): a CI that excludes 0 means the "
    "scenes support a difference. Wilcoxon p is the two-sided signed-rank test of the "
    "per-scene differences; p < 0.05 is the usual bar (with few scenes the smallest possible "
    "p is large: 0.002 at n = 10, 0.25 at n = 3). P(improvement) is the share of scenes where "
    "the method is better (ties ½): above 0.5 favours the method, below 0.5 the baseline. "
    "IQM: interquartile mean (the mean of the middle 50 % of scenes). Distance (time) to "
    "SC ≥ 0.7 & MC ≥ 0.6 in a scene that never reached it counts as the distance (time) "
    "budget: censored, the note says how often."
)


def _num(x: float, digits: int, sign: bool = False) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def paired_tables(comparisons: Sequence[GroupComparison]) -> list[str]:
    """Markdown: one table per group × method, one row per metric."""
    lines: list[str] = []
    hdr = ("| metric | n | baseline | method | Δ mean [95 % CI] | Δ % | Wilcoxon p "
           "| P(improvement) | IQM baseline → method | note |")  # fmt: skip
    for g in comparisons:
        lines += [f"### {g.split} · {g.pose_mode} · {g.sensor}: {g.method} vs {g.baseline} "
                  f"({g.n_scenes} scenes)", "", hdr, "|" + "---|" * (hdr.count("|") - 1)]  # fmt: skip
        for r in g.rows:
            c, dg = r.comparison, r.metric.digits
            ci = (f"{_num(c.mean_diff, dg, True)} [{_num(c.ci_low, dg, True)}, "
                  f"{_num(c.ci_high, dg, True)}]") if c.n else "–"  # fmt: skip
            pct = "–" if not math.isfinite(c.rel_diff_pct) else f"{c.rel_diff_pct:+.1f} %"
            iq = f"{_num(c.iqm_a, dg)} → {_num(c.iqm_b, dg)}" if c.n else "–"
            lines.append(
                f"| {r.metric.label} {'↑' if r.metric.higher_is_better else '↓'} | {c.n} | {_num(c.mean_a, dg)} | {_num(c.mean_b, dg)} "
                f"| {ci} | {pct} | {_p(c.wilcoxon_p)} | {_num(c.p_improvement, 2)} | {iq} "
                f"| {r.note} |"
            )
        lines.append("")
    return lines


def paired_section(
    episodes: list[dict],
    baseline: str = "frontier",
    methods: Sequence[str] | None = None,
    metrics: Sequence[str] = DEFAULT_METRICS,
) -> list[str]:
    """The report's "Paired comparison against <baseline>" section (markdown lines)."""
    lines = [f"## Paired comparison against {baseline}", ""]
    present = {method_of(e) for e in episodes}
    if baseline not in present:
        return lines + [f"No episodes of the baseline {baseline!r} in this run.", ""]
    comps = compare_episodes(episodes, baseline, methods, metrics)
    lines += [HOW_TO_READ, ""]
    if not comps:
        return lines + [f"No other method ran on the scenes of {baseline!r}.", ""]
    return lines + paired_tables(comps)


def _splits(eps):
    known = [s for s in SPLIT_ORDER if any(e["scene"]["split"] == s for e in eps)]
    return known + sorted({e["scene"]["split"] for e in eps} - set(known))


def curve_on_grid(ep: dict, key: str, grid: np.ndarray) -> np.ndarray:
    """A metric of one episode, step-held on a distance grid (held after the episode ends).

    ``key``: 'sc' (SC at 5 cm), 'mc', 'oc' or 'oq'; NaN everywhere when the curve lacks it.
    """
    grid = np.asarray(grid, float)
    curve = ep["curve"]
    if not curve:
        return np.zeros_like(grid)
    d = np.array([c["distance_m"] for c in curve], float)
    v = np.array(
        [_finite_or_nan(c["sc"]["0.05"] if key == "sc" else c.get(key)) for c in curve], float
    )
    idx = np.searchsorted(d, grid, side="right") - 1
    return np.where(idx >= 0, v[np.clip(idx, 0, None)], 0.0)


def _finite_or_nan(x) -> float:
    try:
        return math.nan if x is None else float(x)
    except (TypeError, ValueError):
        return math.nan


def distance_grid(budget_m: float, min_points: int = 200) -> np.ndarray:
    """0 … budget with at least one sample per metre (and at least ``min_points``)."""
    n = max(min_points, math.ceil(budget_m) + 1)
    return np.linspace(0.0, budget_m, n)


CURVE_METRICS = (("sc", "SC (ε = 5 cm)"), ("mc", "MC"), ("oc", "OC"), ("oq", "OQ"))
_SENSOR_STYLE = {"ideal": "-", "realistic": "--"}


def plot_curves(eps: list[dict], path: Path) -> None:
    """SC@5, MC, OC and OQ against distance: mean ± std over scenes, one line per method,
    pose mode and sensor (the sensor is the line style: ideal solid, realistic dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not eps:
        return
    budget = max(e["config"]["max_distance_m"] for e in eps)
    grid = distance_grid(budget)
    fig, axes = plt.subplots(1, len(CURVE_METRICS), figsize=(5 * len(CURVE_METRICS), 4))
    by_line = defaultdict(list)
    for e in eps:
        by_line[(method_of(e), e["config"]["pose_mode"], sensor_of(e))].append(e)
    colours = {}
    for method, pose, _ in sorted(by_line):
        colours.setdefault((method, pose), f"C{len(colours) % 10}")
    for ax, (key, label) in zip(axes, CURVE_METRICS):
        for (method, pose, sensor), g in sorted(by_line.items()):
            ys = np.stack([curve_on_grid(e, key, grid) for e in g])
            if np.all(np.isnan(ys)):
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a column of only NaN
                m, s = np.nanmean(ys, 0), np.nanstd(ys, 0)
            col = colours[(method, pose)]
            ax.plot(grid, m, _SENSOR_STYLE.get(sensor, ":"), color=col,
                    label=f"{method} ({pose}, {sensor})")  # fmt: skip
            ax.fill_between(grid, m - s, m + s, alpha=0.15, color=col)
        ax.set_xlabel("distance travelled (m)")
        ax.set_ylabel(label)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[-1].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"{eps[0]['scene']['split']} split, mean ± std over scenes")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_trajectory(ep: dict, path) -> None:
    """Top-down view: GT free space, walls/objects, GT and estimated trajectories, and the ROI
    and NBV goals when ``ep["goals"]`` has them ({"roi": [[x, y], ...], "nbv": [...]}, ROIs
    numbered in order). ``path``: a file path or a binary file object (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from scanbot_sim_bridge.core import ground_truth as gt
    from scanbot_sim_bridge.core.scene import Scene, generate_scene

    sfile = ep["scene"].get("file")
    scene = (
        Scene.load(sfile) if sfile else generate_scene(ep["scene"]["split"], ep["scene"]["seed"])
    )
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
    goals = ep.get("goals") or {}
    roi, nbv = np.asarray(goals.get("roi", []), float), np.asarray(goals.get("nbv", []), float)
    if len(nbv):
        ax.plot(nbv[:, 0], nbv[:, 1], "c^", ms=4, alpha=0.8, label=f"NBV goals ({len(nbv)})")
    if len(roi):
        ax.plot(roi[:, 0], roi[:, 1], "m*", ms=10, label=f"ROI goals ({len(roi)})")
        for i, (x, y) in enumerate(roi, 1):
            ax.annotate(str(i), (x, y), xytext=(3, 3), textcoords="offset points",
                        fontsize=7, color="m")  # fmt: skip
    f = ep["final"]
    ax.set_title(f"{ep['episode']}: SC {f['sc']['0.05']:.2f}, MC {f['mc']:.2f}, "
                 f"{f['distance_m']:.0f} m, {ep['termination']}", fontsize=9)  # fmt: skip
    ax.legend(fontsize=8, loc="upper right")
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
