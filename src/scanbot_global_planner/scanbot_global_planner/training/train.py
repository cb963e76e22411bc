"""``scanbot train global run``: imitation of the privileged teacher with DAgger, on the fast
decision environment, then the checkpoint chosen on validation scenes.

One iteration: roll out episodes on training scenes (random start node and heading), acting
with the teacher with probability β = ``beta_decay``^iteration and otherwise with the learner
(sampling its softmax), every state labelled by the teacher (:mod:`.teacher`); aggregate; train
the network on all data so far (soft cross-entropy, back-propagation through each episode's
GRU); evaluate the learner greedily on the validation scenes from their real starts (area
under the fast environment's SC curve up to the split's budget, against frontier and the
teacher on the same scenes). Checkpoints (model, optimiser, data, log) after every iteration;
rerunning the same command resumes. Only training seeds are trained on, only validation seeds
choose the checkpoint (``best/``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from scanbot_common.core.model_files import (
    append_row,
    config_from_argv,
    resume_checkpoint,
    save_checkpoint,
)
from scanbot_common.core.seeds import BUDGET_M, parse_scenes
from scanbot_global_planner.core.candidates import (
    CandidateConfig,
    feature_names,
    find_candidates,
)
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv
from scanbot_global_planner.core.frontier import FrontierPolicy
from scanbot_global_planner.core.learned import (
    DecisionInput,
    LearnedConfig,
    LearnedPolicy,
    NetConfig,
    RankNet,
    batch_inputs,
    decision_input,
    find_model_dir,
    init_from,
    load_model,
    save_model,
)
from scanbot_global_planner.core.view_table import ViewTableConfig, cached_table
from scanbot_global_planner.training.teacher import TeacherConfig, teacher_target, teacher_values


@dataclass(frozen=True)
class TrainConfig:
    out: str = "runs/train_global"
    """Run directory: checkpoint, data, log.csv, curves.png, best/ (the chosen model)."""
    cache: str = "runs/view_tables"
    """View-table cache (``scanbot train global tables``)."""
    train: str = "small:0-39"
    """Training scenes as split:seeds[;split:seeds] — training seeds only."""
    val: str = "small:90000-90007"
    """Validation scenes (checkpoint choice) — validation seeds only."""
    iterations: int = 6
    episodes_per_iteration: int = 40
    max_decisions: int = 40
    """Decisions per training episode (validation episodes run to the budget)."""
    epochs: int = 3
    batch_episodes: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-5
    beta_decay: float = 0.5
    teacher_lambda_m: float = 1.0
    teacher_temperature: float = 0.1
    teacher_lookahead: int = 1
    """Goals the teacher looks ahead: 1 (gain rate) or 2 (and the best follow-up goal)."""
    teacher_target_sc: float = 0.0
    """The teacher's rates to this seen share while below it (0 = plain rates; TeacherConfig)."""
    init_model: str = ""
    """Start from this model directory's weights (fine-tuning: its candidates and network as
    this run's, except that this run may add the gain features, whose new inputs start at zero
    weight) instead of a random initialisation; '' = random."""
    gain_features: bool = False
    """Give the network the candidates' gain features (CandidateConfig.gain_features)."""
    scorer_hidden: int = 128
    scorer_layers: int = 1
    """The per-candidate scorer's hidden width and layers (NetConfig)."""
    seed: int = 0
    threads: int = 1
    """torch threads (the rollouts are single-threaded numpy)."""

    def __post_init__(self):
        for name in ("iterations", "episodes_per_iteration", "max_decisions", "epochs",
                     "batch_episodes", "threads", "scorer_hidden", "scorer_layers"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be ≥ 1")
        if not (self.lr > 0 and 0 <= self.beta_decay <= 1):
            raise ValueError("lr > 0 and beta_decay in [0, 1]")
        if self.teacher_lookahead not in (1, 2):
            raise ValueError(f"teacher_lookahead: 1 or 2, got {self.teacher_lookahead}")
        if not 0.0 <= self.teacher_target_sc <= 1.0:
            raise ValueError(f"teacher_target_sc: in [0, 1], got {self.teacher_target_sc}")


# ---------------------------------------------------------------------- data


@dataclass
class Step:
    inp: DecisionInput  # obs stored as uint8 (×255) to save memory
    target: np.ndarray  # (K,) teacher distribution


def _compact(di: DecisionInput) -> DecisionInput:
    return dataclasses.replace(di, obs=np.rint(di.obs * 255.0).astype(np.uint8))


def _expand(di: DecisionInput) -> DecisionInput:
    return dataclasses.replace(di, obs=di.obs.astype(np.float32) / 255.0)


def save_data(path: Path, episodes: list[list[Step]]) -> None:
    steps = [s for ep in episodes for s in ep]
    lens = np.array([len(ep) for ep in episodes], np.int64)
    if not steps:
        return
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, lens=lens,
             **{f: np.stack([getattr(s.inp, f) for s in steps])
                for f in ("obs", "pose", "feats", "uv_global", "uv_crop", "mask")},
             target=np.stack([s.target for s in steps]))  # fmt: skip
    tmp.replace(path)


def load_data(path: Path) -> list[list[Step]]:
    if not path.exists():
        return []
    with np.load(path) as z:
        lens = z["lens"]
        arrays = {k: z[k] for k in z.files if k != "lens"}
    out, i = [], 0
    for n in lens:
        ep = []
        for j in range(i, i + int(n)):
            inp = DecisionInput(*(arrays[f][j] for f in ("obs", "pose", "feats", "uv_global",
                                                          "uv_crop", "mask")))  # fmt: skip
            ep.append(Step(inp, arrays["target"][j]))
        out.append(ep)
        i += int(n)
    return out


# ---------------------------------------------------------------------- rollouts


def rollout(
    env: FastDecisionEnv,
    net: RankNet,
    lcfg: LearnedConfig,
    tcfg: TeacherConfig,
    beta: float,
    rng: np.random.Generator,
    max_decisions: int,
    random_start: bool,
) -> tuple[list[Step], dict]:
    """One episode; returns its teacher-labelled steps and stats (AUC of the SC proxy)."""
    obs = env.reset(int(rng.integers(2**31)), random_start=random_start)
    visited: list[tuple[float, float]] = []
    prev = None
    h = net.initial_state()
    steps: list[Step] = []
    agree = 0
    for _ in range(max_decisions):
        cands = find_candidates(obs, lcfg.candidates, visited)
        if cands.count == 0:
            env.finish()
            break
        di = decision_input(obs, cands, lcfg.net, prev)
        with torch.no_grad():
            logits, _, h = net(**batch_inputs([di]), h=h)
        student = int(torch.argmax(logits[0]))
        values = teacher_values(env, cands, tcfg)
        target = teacher_target(values, tcfg)
        if target is None:
            env.finish()
            break
        steps.append(Step(_compact(di), target))
        best = int(np.argmax(values))
        agree += int(best == student)
        if rng.random() < beta:
            k = best
        else:
            p = torch.softmax(logits[0], 0).numpy().astype(np.float64)
            k = int(rng.choice(len(p), p=p / p.sum()))
        xy = (float(cands.xy[k, 0]), float(cands.xy[k, 1]))
        visited.append(xy)
        prev = xy
        out = env.step(xy)
        obs = out.obs
        if out.truncated:
            break
    else:
        env.done = True
    return steps, {"auc": env.auc(), "sc": env.sc, "distance_m": env.distance_m,
                   "decisions": env.decisions,
                   "agreement": agree / max(1, len(steps))}  # fmt: skip


def run_policy(env: FastDecisionEnv, policy) -> dict:
    """A :class:`~..core.interface.GlobalPolicy` (frontier, learned) on the fast environment
    from the scene's start, to the budget or until it has no goal."""
    obs = env.reset()
    policy.reset(0)
    while True:
        goal = policy.select(obs)
        if goal is None:
            env.finish()
            break
        out = env.step(goal.xy_m)
        obs = out.obs
        if out.truncated:
            break
    return _episode_stats(env)


#: The SC-proxy level whose distance validation reports, by the table's sample visibility:
#: the 'zbuffer' proxy read within 0.045 of the TSDF's SC@5 along a real trajectory, so 0.7
#: is the evaluation's SC ≥ 0.7 threshold; the old 'returns' proxy read 0.05–0.10 below, and
#: 0.6 stood for it (docs/training.md).
THRESHOLD_SC = {"zbuffer": 0.7, "returns": 0.6}


def threshold_sc(env: FastDecisionEnv) -> float:
    return THRESHOLD_SC[env.table.cfg.sample_visibility]


def _episode_stats(env: FastDecisionEnv) -> dict:
    d = env.distance_to(threshold_sc(env))
    return {"auc": env.auc(), "sc": env.sc, "distance_m": env.distance_m,
            "distance_to_threshold_m": env.cfg.max_distance_m if d is None else d}  # fmt: skip


def relative_distance(runs: list[dict], base: list[dict]) -> float:
    """Mean per-scene relative change of the distance to :func:`threshold_sc` (censored at the
    budget) against ``base`` (frontier) on the same scenes; −0.1 = 10 % shorter."""
    return float(np.mean([(r["distance_to_threshold_m"] - b["distance_to_threshold_m"])
                          / max(b["distance_to_threshold_m"], 1e-6)
                          for r, b in zip(runs, base, strict=True)]))  # fmt: skip


def teacher_episode(env: FastDecisionEnv, lcfg: LearnedConfig, tcfg: TeacherConfig) -> dict:
    obs = env.reset()
    visited: list[tuple[float, float]] = []
    while True:
        cands = find_candidates(obs, lcfg.candidates, visited)
        v = teacher_values(env, cands, tcfg) if cands.count else np.array([-np.inf])
        if not np.isfinite(v).any():
            env.finish()
            break
        k = int(np.argmax(v))
        visited.append(tuple(cands.xy[k]))
        out = env.step(cands.xy[k])
        obs = out.obs
        if out.truncated:
            break
    return _episode_stats(env)


class EnvCache:
    """``env_of(split, seed, max_decisions)``: one fast environment per scene (its view table
    from ``cache``), its decision cap set per call; the split's evaluation budget; the
    auxiliary labels in each step's info only with ``aux_labels`` (PPO's rollouts)."""

    def __init__(self, cache: str, aux_labels: bool = False):
        self.cache = cache
        self.aux_labels = aux_labels
        self.envs: dict[tuple[str, int], FastDecisionEnv] = {}

    def __call__(self, split: str, seed: int, max_decisions: int) -> FastDecisionEnv:
        key = (split, seed)
        if key not in self.envs:
            t = cached_table(split, seed, self.cache)
            self.envs[key] = FastDecisionEnv(t, DecisionEnvConfig(max_distance_m=BUDGET_M[split],
                                                                  aux_labels=self.aux_labels))  # fmt: skip
        e = self.envs[key]
        e.cfg = dataclasses.replace(e.cfg, max_decisions=max_decisions)
        return e


def validate(net, lcfg: LearnedConfig, val_scenes, env_of) -> list[dict]:
    """The greedy learner's episode stats on each validation scene from its real start."""
    return [run_policy(env_of(split, seed, 100), LearnedPolicy(net, lcfg))
            for split, seed in val_scenes]  # fmt: skip


def validation_baselines(path: Path, val_scenes, env_of, lcfg, tcfg) -> dict:
    """Frontier's and the teacher's validation episodes ({frontier, teacher, visibility}), read
    from ``path`` or run and written there (again when written on other tables or before the
    threshold distance)."""
    base = json.loads(path.read_text()) if path.exists() else None
    visibility = ViewTableConfig().sample_visibility  # of the tables cached_table gives
    if base is not None and (
        any("distance_to_threshold_m" not in r for r in base["frontier"])
        or base.get("visibility", "returns") != visibility
    ):
        base = None
    if base is None:
        base = {"frontier": [], "teacher": [], "visibility": visibility}
        for split, seed in val_scenes:
            e = env_of(split, seed, 100)
            base["frontier"].append(run_policy(e, FrontierPolicy(lcfg.candidates.frontier)))
            base["teacher"].append(teacher_episode(e, lcfg, tcfg))
        path.write_text(json.dumps(base, indent=1))
    return base


# ---------------------------------------------------------------------- learning


def unroll(net, lengths: list[int], inputs_at, parts: bool = False):
    """Run ``net`` through a batch of episodes one decision at a time, each episode's GRU state
    carried from its zero state (back-propagation through time; episodes of other lengths drop
    out as they end). ``inputs_at(i, t)`` is episode i's (compact) DecisionInput at decision t.
    Yields (t, live episode indices, batched inputs, logits, values) per decision; with
    ``parts`` also the auxiliary heads' inputs: (…, scorer inputs, summary, h′)
    (:meth:`RankNet.forward_parts`)."""
    h = net.initial_state(len(lengths))
    for t in range(max(lengths)):
        live = [i for i, n in enumerate(lengths) if t < n]
        inp = batch_inputs([_expand(inputs_at(i, t)) for i in live])
        idx = torch.tensor(live)
        logits, value, h_new, x, summ = net.forward_parts(**inp, h=h[idx])
        h = h.index_copy(0, idx, h_new)
        if parts:
            yield t, live, inp, logits, value, x, summ, h_new
        else:
            yield t, live, inp, logits, value


def train_epoch(net, opt, episodes: list[list[Step]], cfg: TrainConfig, rng) -> float:
    """One pass over the episodes in batches; soft cross-entropy, BPTT through each episode."""
    net.train()
    order = rng.permutation(len(episodes))
    losses = []
    for b0 in range(0, len(order), cfg.batch_episodes):
        batch = [episodes[i] for i in order[b0 : b0 + cfg.batch_episodes]]
        total, count = 0.0, 0
        steps = unroll(net, [len(ep) for ep in batch], lambda i, t, b=batch: b[i][t].inp)
        for t, live, inp, logits, _ in steps:
            target = torch.from_numpy(np.stack([batch[i][t].target for i in live]))
            logp = torch.log_softmax(logits, 1).masked_fill(~inp["mask"], 0.0)
            total = total - (target * logp).sum()
            count += len(live)
        loss = total / count
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
    net.eval()
    return float(np.mean(losses)) if losses else math.nan


def plot_curves(log_path: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    if not rows:
        return
    it = [int(r["iteration"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(it, [float(r["loss"]) for r in rows], "o-")
    ax[0].set(xlabel="DAgger iteration", ylabel="imitation loss (soft CE)")
    for key, lab in (("val_auc", "learned"), ("val_auc_frontier", "frontier"),
                     ("val_auc_teacher", "teacher (privileged)")):  # fmt: skip
        ax[1].plot(it, [float(r[key]) for r in rows], "o-", label=lab)
    ax[1].set(xlabel="DAgger iteration", ylabel="validation AUC of SC (fast env)")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


#: What a resumed run may change: ``iterations`` (a finished run can be extended) and where
#: things live (``out``, ``cache``) or how fast (``threads``).
MAY_CHANGE = ("iterations", "out", "cache", "threads")


def train(cfg: TrainConfig, progress=print) -> Path:
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    train_scenes = parse_scenes(cfg.train, "train")
    val_scenes = parse_scenes(cfg.val, "validation")
    ccfg = CandidateConfig(gain_features=cfg.gain_features)
    ncfg = NetConfig(num_features=len(feature_names(ccfg)), scorer_hidden=cfg.scorer_hidden,
                     scorer_layers=cfg.scorer_layers)  # fmt: skip
    lcfg = LearnedConfig(ncfg, ccfg, deterministic=True)
    tcfg = TeacherConfig(
        cfg.teacher_lambda_m, cfg.teacher_temperature, cfg.teacher_lookahead, cfg.teacher_target_sc
    )
    torch.manual_seed(cfg.seed)
    net = RankNet(lcfg.net)
    if cfg.init_model:
        init_net, init_cfg, _ = load_model(find_model_dir(cfg.init_model))
        gain = {f: getattr(ccfg, f) for f in ("gain_features", "gain_range_m", "gain_rays")}
        same_net = dataclasses.replace(init_cfg.net, num_features=ncfg.num_features) == ncfg
        if not same_net or dataclasses.replace(init_cfg.candidates, **gain) != ccfg:
            raise SystemExit(f"--init-model {cfg.init_model}: its network or candidate "
                             "configuration differs from this run's")  # fmt: skip
        init_from(net, init_net)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ckpt = out / "checkpoint.pt"
    rng = np.random.default_rng(cfg.seed)
    start_it = resume_checkpoint(ckpt, net, opt, cfg, MAY_CHANGE)
    if start_it:
        rng = np.random.default_rng([cfg.seed, start_it])
        progress(f"resuming after iteration {start_it - 1}")
    episodes = load_data(out / "data.npz")
    if start_it > 0 and not episodes:
        # DAgger aggregates every iteration's states: without them the next iterations train
        # on their own states only (data.npz is large and not committed with the checkpoint)
        progress(f"WARNING: {out / 'data.npz'} is missing: the states of iterations "
                 f"0–{start_it - 1} are lost; training goes on with new states only")  # fmt: skip
    env_of = EnvCache(cfg.cache)
    log_path = out / "log.csv"
    base = validation_baselines(out / "validation_baselines.json", val_scenes, env_of, lcfg, tcfg)
    fr_auc = float(np.mean([r["auc"] for r in base["frontier"]]))
    te_auc = float(np.mean([r["auc"] for r in base["teacher"]]))
    te_dist = relative_distance(base["teacher"], base["frontier"])
    progress(
        f"validation (fast env, AUC of SC): frontier {fr_auc:.4f}, teacher {te_auc:.4f}; "
        f"distance to SC {THRESHOLD_SC[base['visibility']]}: teacher {100 * te_dist:+.1f} % "
        "of frontier's"
    )
    best_auc = -1.0
    if log_path.exists():
        rows = list(csv.DictReader(log_path.open()))
        best_auc = max([float(r["val_auc"]) for r in rows], default=-1.0)
    for it in range(start_it, cfg.iterations):
        t0 = time.perf_counter()
        beta = cfg.beta_decay**it
        stats = []
        for _ in range(cfg.episodes_per_iteration):
            split, seed = train_scenes[int(rng.integers(len(train_scenes)))]
            e = env_of(split, seed, cfg.max_decisions)
            steps, st = rollout(e, net, lcfg, tcfg, beta, rng, cfg.max_decisions, True)
            if steps:
                episodes.append(steps)
            stats.append(st)
        t_roll = time.perf_counter() - t0
        loss = math.nan
        for _ in range(cfg.epochs):
            loss = train_epoch(net, opt, episodes, cfg, rng)
        val = validate(net, lcfg, val_scenes, env_of)
        val_auc = float(np.mean([r["auc"] for r in val]))
        wall = time.perf_counter() - t0
        row = {
            "iteration": it, "beta": round(beta, 4), "episodes": len(episodes),
            "decisions": sum(len(ep) for ep in episodes), "loss": round(loss, 5),
            "train_agreement": round(float(np.mean([s["agreement"] for s in stats])), 4),
            "val_auc": round(val_auc, 5), "val_auc_frontier": round(fr_auc, 5),
            "val_auc_teacher": round(te_auc, 5),
            "val_dist_rel": round(relative_distance(val, base["frontier"]), 4),
            "val_dist_rel_teacher": round(te_dist, 4),
            "val_sc": round(float(np.mean([r["sc"] for r in val])), 4),
            "rollout_s": round(t_roll, 1), "wall_s": round(wall, 1),
        }  # fmt: skip
        append_row(log_path, row)
        card = {"iteration": it, "val_auc_fast": val_auc, "train": cfg.train, "val": cfg.val}
        if val_auc > best_auc:
            best_auc = val_auc
            save_model(out / "best", net, lcfg, card)
        save_model(out / "last", net, lcfg, card)
        save_data(out / "data.npz", episodes)
        save_checkpoint(ckpt, net, opt, it, cfg)
        plot_curves(log_path, out / "curves.png")
        progress(" ".join(f"{k}={v}" for k, v in row.items()))
    return out / "best"


def main(argv=None) -> int:
    cfg = config_from_argv(TrainConfig, argv, "scanbot train global run", __doc__.split("\n")[0])
    train(cfg, progress=lambda s: print(s, flush=True))
    return 0
