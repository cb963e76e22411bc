"""The local policy's room-level evaluation (the paper's Fig. 17 and Fig. 18 protocols).

On held-out rooms (evaluation houses only: seeds ≥ 100000), every method starts from the same
state (the same :meth:`LocalEnv.reset` seed: position, prior frames, look-around) and runs one
local episode (≤ 4 views, as the mission allows per ROI):

- **Fig. 17**: GT object voxels reconstructed per metre, ``gained / (distance + 1 m)`` per room
  (the 1 m keeps a room where a method stops at once finite), greedy NBV against the learned
  policy, paired room by room, binned by the number of GT objects in the ROI's room; plus the
  ratio of sums Σ gained / Σ (distance + 1) with a paired bootstrap CI;
- **Fig. 18**: the share of chosen views that are feasible (reachable and seeing their object,
  by the simulator's labels) with the feasibility predictor and with the map checks instead
  (``use_predictor: false``), and the predictor's precision and recall over every candidate.

Methods: ``greedy``, ``learned`` (predictor mask), ``learned_map`` (map-check mask), ``teacher``
(privileged: true gains; the upper bound of this kind of policy). Resumable: one JSON line per
room and method in ``--out``/rooms.jsonl; the report is rebuilt from it.

    scanbot train local evaluate --out runs/local_eval --rooms 80
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from scanbot_common.core.paired import compare
from scanbot_common.core.seeds import parse_scenes
from scanbot_local_planner.core.learned_nbv import LearnedNbvPolicy, find_model_dir, load_model
from scanbot_local_planner.training.local_env import LocalEnv, LocalEnvConfig
from scanbot_local_planner.training.train_local import precision_recall, run_episode

METHODS = ("greedy", "learned", "learned_map", "teacher")
BINS = ((0, 3), (4, 6), (7, 1000))


def room_vpm(r: dict) -> float:
    return r["gained"] / (r["distance_m"] + 1.0)


def ratio_ci(a: list[dict], b: list[dict], n_boot: int = 10000, seed: int = 0):
    """(B's Σ gained / Σ (distance + 1)) / (A's) − 1, and its paired-bootstrap 95 % CI."""
    ga = np.array([r["gained"] for r in a], float)
    da = np.array([r["distance_m"] + 1.0 for r in a])
    gb = np.array([r["gained"] for r in b], float)
    db = np.array([r["distance_m"] + 1.0 for r in b])
    if not len(ga):
        return float("nan"), (float("nan"), float("nan"))

    def stat(i):
        return (gb[i].sum(-1) / db[i].sum(-1)) / np.maximum(ga[i].sum(-1) / da[i].sum(-1), 1e-9)

    rng = np.random.default_rng(seed)
    boots = stat(rng.integers(0, len(ga), size=(n_boot, len(ga)))) - 1
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return float(stat(np.arange(len(ga))) - 1), (float(lo), float(hi))


def pct(x: float) -> str:
    """A relative change as a signed percentage; beyond ±999 % (a near-zero baseline in some
    bootstrap resamples) only the bound."""
    return f"{x:+.1%}" if abs(x) < 9.99 else (">+999%" if x > 0 else "<-999%")


def report(rows: list[dict], model: str, condition: str = "") -> str:
    by = {m: {r["seed"]: r for r in rows if r["kind_name"] == m} for m in METHODS}
    seeds = sorted(set.intersection(*(set(v) for v in by.values() if v)) if rows else [])
    lines = [
        "## Local policy on held-out rooms (Fig. 17 / Fig. 18 protocols)", "",
        f"Model: `{model}`. {len(seeds)} rooms (evaluation houses), each method from the same "
        f"start state ({condition or 'the training distribution'} and a look-around); one "
        "local episode of ≤ 4 views. Voxels = GT object voxels (2 cm) newly in the object map; "
        "per metre = gained / (distance + 1 m).", "",
        "### Object voxels per metre, by the number of GT objects in the ROI's room", "",
        "| objects | rooms | greedy | learned | teacher | learned − greedy per room [95 % CI] "
        "| ratio of sums learned/greedy − 1 [95 % CI] | P(learned better) |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for lo, hi in (*BINS, (4, 1000), (0, 1000)):
        ss = [s for s in seeds if lo <= by["greedy"][s]["room_objects"] <= hi]
        if not ss:
            continue
        g = [by["greedy"][s] for s in ss]
        learned = [by["learned"][s] for s in ss]
        t = [by["teacher"][s] for s in ss]
        c = compare([room_vpm(r) for r in g], [room_vpm(r) for r in learned], True)
        ratio, (rlo, rhi) = ratio_ci(g, learned)
        name = f"{lo}–{hi}" if hi < 1000 else (f"≥ {lo}" if lo else "all")
        rtext = (f"{pct(ratio)} [{pct(rlo)}, {pct(rhi)}]" if sum(r["gained"] for r in g)
                 else "n/a (greedy gained nothing)")  # fmt: skip
        lines.append(
            f"| {name} | {len(ss)} | {np.mean([room_vpm(r) for r in g]):.0f} | "
            f"{np.mean([room_vpm(r) for r in learned]):.0f} | "
            f"{np.mean([room_vpm(r) for r in t]):.0f} | {c.mean_diff:+.0f} "
            f"[{c.ci_low:+.0f}, {c.ci_high:+.0f}] | {rtext} | {c.p_improvement:.2f} |"
        )
    lines += ["", "### Distance and views per room (means)", "",
              "| method | gained voxels | distance m | views | failed goals |", "|---|---|---|---|---|"]  # fmt: skip
    for m in METHODS:
        rr = [by[m][s] for s in seeds]
        if rr:
            lines.append(f"| {m} | {np.mean([r['gained'] for r in rr]):.0f} | "
                         f"{np.mean([r['distance_m'] for r in rr]):.2f} | "
                         f"{np.mean([r['steps'] for r in rr]):.2f} | "
                         f"{np.mean([r['failed'] for r in rr]):.2f} |")  # fmt: skip
    lines += ["", "### Feasibility (Fig. 18)", "",
              "| mask | chosen views | feasible share |", "|---|---|---|"]  # fmt: skip
    for m, label in (("learned", "feasibility predictor"), ("learned_map", "map checks"),
                     ("greedy", "greedy NBV (reachable share)")):  # fmt: skip
        rr = [by[m][s] for s in seeds]
        n = sum(r["chosen"] for r in rr)
        f = sum(r["chosen_feasible"] for r in rr)
        lines.append(f"| {label} | {n} | {f / max(n, 1):.3f} |")
    prec, rec, n = precision_recall([by["learned"][s] for s in seeds])
    lines += ["", f"Feasibility predictor over {n} candidates of the learned episodes: "
              f"precision {prec:.3f}, recall {rec:.3f} (threshold 0.5)."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scanbot train local evaluate",
                                description=__doc__.split("\n")[0])  # fmt: skip
    p.add_argument("--out", default="runs/local_eval")
    p.add_argument("--model", default="", help="model directory (default: models/local_policy)")
    p.add_argument(
        "--scenes",
        default="small:100000-100029;medium:100000-100019",
        help="evaluation houses (split:seeds; seeds ≥ 100000)",
    )
    p.add_argument("--rooms", type=int, default=80, help="rooms (reset seeds 0..rooms−1)")
    p.add_argument(
        "--prior-views",
        default="0-3",
        metavar="LO-HI",
        help="frames of earlier exploration fused before the look-around (uniform "
        "count; the training environment's default 0-3; more known space "
        "around the ROI, as after a long drive, e.g. 6-16)",
    )
    p.add_argument("--prior-radius-m", type=float, default=3.0)
    p.add_argument("--report-only", action="store_true")
    a = p.parse_args(argv)
    try:
        scenes = parse_scenes(a.scenes, "eval")
        model = find_model_dir(a.model)
        lo, hi = (int(v) for v in a.prior_views.split("-", 1))
        env_cfg = LocalEnvConfig(scenes=tuple(scenes), prior_views=(lo, hi),
                                 prior_radius_m=a.prior_radius_m)  # fmt: skip
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "rooms.jsonl"
    rows = [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []
    done = {(r["seed"], r["kind_name"]) for r in rows}
    if not a.report_only:
        net, cfg, _ = load_model(model)
        env = LocalEnv(env_cfg)
        policies = {
            "learned": LearnedNbvPolicy(net, cfg),
            "learned_map": LearnedNbvPolicy(net, dataclasses.replace(cfg, use_predictor=False)),
        }
        for seed in range(a.rooms):
            for m in METHODS:
                if (seed, m) in done:
                    continue
                kind = "learned" if m.startswith("learned") else m
                pol = policies.get(m, policies["learned"])
                r = run_episode(env, seed, kind, pol, with_labels=True)
                r["kind_name"] = m
                rows.append(r)
                with path.open("a") as f:
                    f.write(json.dumps(r) + "\n")
            print(f"room {seed}: " + ", ".join(
                f"{r['kind_name']} {r['gained']}/{r['distance_m']:.1f} m"
                for r in rows if r["seed"] == seed), flush=True)  # fmt: skip
    text = report(rows, str(model), f"{a.prior_views} prior frames within {a.prior_radius_m} m")
    (out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
