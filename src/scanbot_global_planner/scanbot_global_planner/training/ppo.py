"""``scanbot train global ppo``: PPO fine-tuning of an imitation-trained global policy on the
fast decision environment (learning.md: clone a privileged teacher with DAgger, then fine-tune
with PPO; warm the critic up before PPO moves the actor — PIRLNav).

Why: the teacher sees the ground truth, the learner only its map; imitating the teacher's
choices cannot find the choices best *for what the learner knows* (its agreement with the
teacher stays below 0.4 on held-out states, docs/training.md). PPO optimises the learner's
own return.

Reward: the environment's 'coverage' reward, r = −(1 − SC)·Δd / budget per decision, which over
an episode sums to −(1 − AUC of SC against distance) — the evaluation's area under the curve;
an episode whose policy has no goal left is charged the rest of the budget at its final SC
(``env.finish()``). With ``threshold_weight`` w > 0 each decision is also charged
−w·(distance it drove while the SC proxy was below the validation threshold) / budget (the rest
of the budget when the episode ends short of it), so the episode's sum adds −w·(distance to the
threshold) / budget — the issue's second measure.

Auxiliary tasks (the paper's §4.3, on by default at its 0.05 each; ``--pcp-coef 0 --spr-coef
0`` turns them off): **PCP** — cross-entropy of the left / right turn-event classes of the path
to the goal taken (``info["turns_left"]``, ``["turns_right"]`` of the environment, binned by
``aux_labels.pcp_class``), predicted from the chosen candidate's scorer input; **SPR** — squared
error of the share of seen quality entries the decision raised (``info["quality_increase_ratio"]``),
predicted from o_t's summary and the GRU state after o_{t+1}. An initial model without the heads
gets them (it ranks exactly as before); in the critic warm-up they train with the critic head,
the trunk untouched. Total loss = L_PPO + α_PCP·L_PCP + α_SPR·L_SPR.

Advantages: 'gae' (default) — GAE(γ, λ) on the critic; 'rloo' — ``group_size`` episodes start
from the same node and heading of the same scene, and every decision of an episode gets its
return minus the mean return of the group's *other* episodes (leave-one-out; the houses differ
far more than the policies do, docs/training.md, so a per-start baseline removes most of the
variance the critic cannot).

One update: ``episodes_per_update`` episodes on training scenes (random start node and heading,
up to ``max_decisions`` decisions), the candidate sampled from the policy's softmax; advantages
by GAE(γ, λ) — an episode cut by the decision cap (a time limit) bootstraps from the value of
its last observation, one that spent its budget or ran out of goals does not — or by the
group's leave-one-out baseline; then ``epochs``
passes of the clipped surrogate over minibatches of whole episodes (back-propagation through
the GRU from its zero state, as the policy runs), stopped early when the approximate KL passes
``target_kl``. The first ``critic_warmup`` updates train the critic head alone. Every
``val_every`` updates the greedy policy runs on the validation scenes from their real starts
(as ``scanbot train global run`` validates; ``best/`` by AUC). Checkpoint, ``log.csv`` and
``curves.png`` after every update; every validated model in ``validated/<update>/``; rerunning
the same command resumes.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from scanbot_common.backends import BACKENDS, run_jobs, worker_pool
from scanbot_common.core.model_files import (
    append_row,
    config_from_argv,
    resume_checkpoint,
    save_checkpoint,
)
from scanbot_common.core.seeds import parse_scenes
from scanbot_global_planner.core.aux_labels import pcp_class
from scanbot_global_planner.core.candidates import find_candidates
from scanbot_global_planner.core.learned import (
    LearnedConfig,
    RankNet,
    batch_inputs,
    build_net,
    decision_input,
    find_model_dir,
    init_from,
    load_model,
    save_model,
)
from scanbot_global_planner.training.teacher import TeacherConfig
from scanbot_global_planner.training.train import (
    THRESHOLD_SC,
    EnvCache,
    _compact,
    relative_distance,
    threshold_sc,
    unroll,
    validate,
    validation_baselines,
)

ADVANTAGES = ("gae", "rloo")


@dataclass(frozen=True)
class PPOConfig:
    out: str = "runs/ppo_global"
    """Run directory: checkpoint, log.csv, curves.png, best/ and last/ models."""
    init_model: str = "models/global_policy"
    """The imitation-trained model to fine-tune (its network and candidates are kept)."""
    cache: str = "runs/view_tables"
    train: str = "small:0-19;medium:0-9"
    """Training scenes — training seeds only."""
    val: str = "small:90000-90007;medium:90000-90005"
    """Validation scenes (``best/``) — validation seeds only."""
    updates: int = 40
    episodes_per_update: int = 8
    max_decisions: int = 40
    epochs: int = 4
    batch_episodes: int = 4
    lr: float = 1e-4
    gamma: float = 1.0
    """The rewards already weigh distance; γ = 1 keeps their sum the AUC."""
    gae_lambda: float = 0.95
    clip: float = 0.1
    value_coef: float = 0.5
    entropy_coef: float = 0.01
    target_kl: float = 0.02
    critic_warmup: int = 2
    """Updates that train the critic head alone (the actor untouched)."""
    val_every: int = 4
    advantage: str = "gae"
    """'gae' (the critic) or 'rloo' (leave-one-out over ``group_size`` episodes from one start)."""
    group_size: int = 1
    """Episodes per start (scene, node, heading); ``episodes_per_update`` must be a multiple."""
    threshold_weight: float = 0.0
    """w: each decision also charged −w·(distance driven below the SC threshold) / budget."""
    reach_weight: float = 0.0
    """ρ: each decision also charged −ρ·(distance from its goal to where the robot stopped) /
    budget — the paper's reachability term, for the goal head (a candidate is reachable)."""
    head: str = ""
    """'' keeps the initial model's head; 'gaussian' / 'rank' puts that head on the initial
    model's trunk (encoders, GRU, critic copied; the new actor initialised) — the head ablation."""
    pcp_coef: float = 0.05
    """α_PCP: weight of the path-complexity auxiliary loss (0 = off; the paper's 0.05)."""
    spr_coef: float = 0.05
    """α_SPR: weight of the scanning-progress auxiliary loss (0 = off; the paper's 0.05)."""
    seed: int = 0
    threads: int = 1
    rollout_workers: int = 1
    """Processes (or Ray tasks in flight) collecting an update's rollout groups; the episodes
    are the same for any number (each group draws from its own seed)."""
    backend: str = "process"
    """'process' (a local pool) or 'ray' (Ray tasks, ``ray_address``'s cluster)."""
    ray_address: str = ""
    """With ``backend`` 'ray': '' = RAY_ADDRESS or a local Ray, 'auto', 'ray://host:10001',
    'local' (a private local instance)."""

    def __post_init__(self):
        for name in ("updates", "episodes_per_update", "max_decisions", "epochs",
                     "batch_episodes", "val_every", "threads"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be ≥ 1")
        if not (self.lr > 0 and 0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1):
            raise ValueError("lr > 0, gamma in (0, 1], gae_lambda in [0, 1]")
        if not (0 < self.clip < 1 and self.target_kl > 0 and self.critic_warmup >= 0):
            raise ValueError("clip in (0, 1), target_kl > 0, critic_warmup ≥ 0")
        if min(self.value_coef, self.entropy_coef, self.threshold_weight, self.pcp_coef,
               self.spr_coef, self.reach_weight) < 0:  # fmt: skip
            raise ValueError("value_coef, entropy_coef, threshold_weight, reach_weight, "
                             "pcp_coef, spr_coef ≥ 0")  # fmt: skip
        if self.rollout_workers < 1 or self.backend not in BACKENDS:
            raise ValueError(f"rollout_workers ≥ 1 and backend one of {BACKENDS}")
        if self.head not in ("", "rank", "gaussian"):
            raise ValueError(f"head: '', 'rank' or 'gaussian', got {self.head!r}")
        if self.advantage not in ADVANTAGES:
            raise ValueError(f"advantage: one of {ADVANTAGES}, got {self.advantage!r}")
        if self.group_size < 1 or self.episodes_per_update % self.group_size:
            raise ValueError("group_size ≥ 1 and a divisor of episodes_per_update")
        if self.advantage == "rloo" and self.group_size < 2:
            raise ValueError("advantage 'rloo' needs group_size ≥ 2")


@dataclass
class Episode:
    inputs: list  # DecisionInput, obs as uint8
    actions: np.ndarray  # (T,) int64
    logp: np.ndarray  # (T,) float32, of the acting policy
    values: np.ndarray  # (T,) float32
    rewards: np.ndarray  # (T,) float32
    bootstrap: float  # the value after the last step (0 at a true end)
    auc: float = 0.0
    pcp: np.ndarray | None = None  # (T, 2) int64 left / right turn classes (aux_labels)
    spr: np.ndarray | None = None  # (T,) float32 quality-increase ratio of each decision
    advantages: np.ndarray | None = None
    returns: np.ndarray | None = None


def below_threshold_m(env, d0: float, target_sc: float) -> float:
    """Distance the episode drove from ``d0`` to where it is now while the SC proxy was below
    ``target_sc`` (0 once it has reached it)."""
    dc = env.distance_to(target_sc)
    return max(0.0, (env.distance_m if dc is None else min(env.distance_m, dc)) - d0)


def collect(env, net: RankNet, lcfg, rng: np.random.Generator, max_decisions: int,
            start_seed: int | None = None, threshold_weight: float = 0.0,
            target_sc: float = 0.7, reach_weight: float = 0.0) -> Episode:  # fmt: skip
    """One training episode with actions sampled from the policy, cut after ``max_decisions``
    (then bootstrapped from the critic's value of the next observation). The environment's
    own decision cap must lie beyond it, so that only the budget truncates a step. The start
    (node, heading) is drawn from ``start_seed`` (a fresh one from ``rng`` when None); with
    ``threshold_weight`` w the rewards add −w·(distance below ``target_sc``) / budget, with
    ``reach_weight`` ρ −ρ·(distance from the goal to where the robot stopped) / budget."""
    if not getattr(env.cfg, "aux_labels", False):
        raise ValueError("collect needs an environment with aux_labels (its steps' labels)")
    if env.cfg.max_decisions <= max_decisions:
        raise ValueError(f"the environment's decision cap ({env.cfg.max_decisions}) must exceed "
                         f"max_decisions ({max_decisions})")  # fmt: skip
    if start_seed is None:
        start_seed = int(rng.integers(2**31))
    budget = env.cfg.max_distance_m
    obs = env.reset(start_seed, random_start=True)
    visited: list[tuple[float, float]] = []
    prev = None
    h = net.initial_state()
    inputs, actions, logps, values, rewards, pcp, spr = [], [], [], [], [], [], []
    bootstrap = 0.0
    for t in range(max_decisions + 1):
        cands = find_candidates(obs, lcfg.candidates, visited)
        if cands.count == 0:
            d_end = env.distance_m
            r_end = env.finish()
            if threshold_weight and env.distance_to(target_sc) is None:
                r_end -= threshold_weight * max(0.0, budget - d_end) / budget
            if rewards:
                rewards[-1] += r_end
            break
        di = decision_input(obs, cands, lcfg.net, prev)
        with torch.no_grad():
            logits, value, h = net(**batch_inputs([di]), h=h)
        if t == max_decisions:  # cut by the decision cap: a time limit, bootstrap
            bootstrap = float(value[0])
            break
        k = net.sample(logits[0], rng)
        xy = net.goal_xy(k, cands, obs)
        visited.append(xy)
        prev = xy
        d0 = env.distance_m
        out = env.step(xy)
        r = float(out.reward)
        if threshold_weight:
            r -= threshold_weight * below_threshold_m(env, d0, target_sc) / budget
        if reach_weight:  # the paper's reachability term: the goal's distance from the stop
            x, y, _ = out.obs.pose_xy_yaw
            r -= reach_weight * math.dist((x, y), xy) / budget
        inputs.append(_compact(di))
        actions.append(k)
        logps.append(max(net.action_log_prob(logits[0], k), math.log(1e-12)))
        values.append(float(value[0]))
        rewards.append(r)
        pcp.append((pcp_class(out.info["turns_left"]), pcp_class(out.info["turns_right"])))
        spr.append(out.info["quality_increase_ratio"])
        obs = out.obs
        if out.truncated:  # the budget is spent (the rewards charged it): a true end
            break
    dtype = np.int64 if net.head == "rank" else np.float32  # candidate index / goal u (2,)
    return Episode(inputs, np.array(actions, dtype), np.array(logps, np.float32),
                   np.array(values, np.float32), np.array(rewards, np.float32), bootstrap,
                   env.auc(), np.array(pcp, np.int64).reshape(-1, 2),
                   np.array(spr, np.float32))  # fmt: skip


def gae(ep: Episode, gamma: float, lam: float) -> None:
    """``ep.advantages`` and ``ep.returns`` (advantages + values) by GAE(γ, λ)."""
    T = len(ep.rewards)
    adv = np.zeros(T, np.float32)
    last = 0.0
    for t in reversed(range(T)):
        nxt = ep.values[t + 1] if t + 1 < T else ep.bootstrap
        delta = ep.rewards[t] + gamma * nxt - ep.values[t]
        last = delta + gamma * lam * last
        adv[t] = last
    ep.advantages = adv
    ep.returns = adv + ep.values


def rloo(group: list[Episode]) -> None:
    """Leave-one-out advantages over episodes from one start: every decision of episode i gets
    R_i − mean_{j≠i} R_j (R the episode's reward sum; the critic is not used); ``returns`` are
    the rewards-to-go (the critic still trains on them, for the log's explained variance)."""
    if len(group) < 2:
        raise ValueError("a leave-one-out baseline needs ≥ 2 episodes")
    totals = np.array([float(e.rewards.sum()) for e in group])
    for i, e in enumerate(group):
        base = (totals.sum() - totals[i]) / (len(group) - 1)
        e.advantages = np.full(len(e.rewards), totals[i] - base, np.float32)
        e.returns = np.cumsum(e.rewards[::-1])[::-1].astype(np.float32) + np.float32(e.bootstrap)


def aux_tasks(net: RankNet, cfg: PPOConfig) -> tuple[bool, bool]:
    """(PCP on, SPR on): a positive coefficient and a network with the heads."""
    heads = net.cfg.aux_heads
    return heads and cfg.pcp_coef > 0, heads and cfg.spr_coef > 0


def ppo_update(net: RankNet, opt, episodes: list[Episode], cfg: PPOConfig, rng,
               critic_only: bool) -> dict:  # fmt: skip
    """``cfg.epochs`` passes over ``episodes`` (with advantages); returns the last pass's means."""
    net.train()
    all_adv = np.concatenate([e.advantages for e in episodes])
    mu, sd = float(all_adv.mean()), float(all_adv.std()) + 1e-8
    use_pcp, use_spr = aux_tasks(net, cfg)
    stats = {}
    for epoch in range(cfg.epochs):
        order = rng.permutation(len(episodes))
        sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0, "clipped": 0.0,
                "pcp_loss": 0.0, "pcp_acc": 0.0, "spr_loss": 0.0}  # fmt: skip
        n = n_spr = 0
        for b0 in range(0, len(order), cfg.batch_episodes):
            batch = [episodes[i] for i in order[b0 : b0 + cfg.batch_episodes]]
            pl, vl, ent, kl, clipped, count = 0.0, 0.0, 0.0, 0.0, 0.0, 0
            pcp_l, spr_l, pcp_acc, spr_count = 0.0, 0.0, 0.0, 0
            prev_summary: dict[int, torch.Tensor] = {}  # episode → summary of its o_{t−1}
            steps = unroll(
                net,
                [len(e.actions) for e in batch],
                lambda i, t, b=batch: b[i].inputs[t],
                parts=True,
            )
            for t, live, inp, logits, value, x, summ, h_new in steps:
                a = torch.from_numpy(np.stack([batch[i].actions[t] for i in live]))
                logp, e = net.log_prob(logits, inp["mask"], a)
                old = torch.tensor([float(batch[i].logp[t]) for i in live])
                adv = torch.tensor([(float(batch[i].advantages[t]) - mu) / sd for i in live])
                ret = torch.tensor([float(batch[i].returns[t]) for i in live])
                ratio = torch.exp(logp - old)
                surr = torch.min(ratio * adv, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv)
                pl = pl - surr.sum()
                vl = vl + ((value - ret) ** 2).sum()
                ent = ent + e.sum()
                kl = kl + (old - logp).detach().sum()
                clipped += float(((ratio - 1).abs() > cfg.clip).float().sum())
                count += len(live)
                if use_pcp:  # the turn classes of the path to the goal taken
                    xa = net.pcp_input(x, summ, a)
                    lab = torch.tensor(np.stack([batch[i].pcp[t] for i in live]))
                    pl_logits = net.pcp_logits(xa)
                    pcp_l = pcp_l + F.cross_entropy(pl_logits.reshape(-1, pl_logits.shape[-1]),
                                                    lab.reshape(-1), reduction="sum") / 2  # fmt: skip
                    pcp_acc += float((pl_logits.argmax(-1) == lab).float().mean(1).sum())
                if use_spr:  # decision t−1's ratio from o_{t−1}'s summary and h after o_t
                    pairs = [(j, i) for j, i in enumerate(live) if i in prev_summary]
                    if pairs:
                        rows = torch.tensor([j for j, _ in pairs])
                        s_prev = torch.stack([prev_summary[i] for _, i in pairs])
                        pred = net.spr_ratio(s_prev, h_new[rows])
                        lab = torch.tensor([float(batch[i].spr[t - 1]) for _, i in pairs])
                        spr_l = spr_l + ((pred - lab) ** 2).sum()
                        spr_count += len(pairs)
                    prev_summary = {i: summ[j] for j, i in enumerate(live)}
            aux = 0.0
            if use_pcp:
                aux = aux + cfg.pcp_coef * pcp_l / count
            if use_spr and spr_count:
                aux = aux + cfg.spr_coef * spr_l / spr_count
            if critic_only:
                loss = cfg.value_coef * vl / count + aux
            else:
                loss = (pl + cfg.value_coef * vl - cfg.entropy_coef * ent) / count + aux
            opt.zero_grad()
            loss.backward()
            if critic_only:  # only the critic head (and the auxiliary heads) move
                for name, prm in net.named_parameters():
                    if not name.startswith(("critic.", "pcp.", "spr.")) and prm.grad is not None:
                        prm.grad = None
            torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
            opt.step()
            for k, v in (("policy_loss", pl), ("value_loss", vl), ("entropy", ent), ("kl", kl),
                         ("pcp_loss", pcp_l)):  # fmt: skip
                sums[k] += float(v.detach()) if torch.is_tensor(v) else float(v)
            sums["spr_loss"] += float(spr_l.detach()) if torch.is_tensor(spr_l) else 0.0
            sums["clipped"] += clipped
            sums["pcp_acc"] += pcp_acc
            n += count
            n_spr += spr_count
        stats = {k: v / max(n_spr if k == "spr_loss" else n, 1) for k, v in sums.items()}
        stats["epochs"] = epoch + 1
        if not critic_only and stats["kl"] > cfg.target_kl:
            break
    net.eval()
    return stats


def plot_curves(log_path: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    if not rows:
        return
    u = [int(r["update"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(u, [float(r["train_auc"]) for r in rows], "o-", label="training episodes")
    ax[0].set(xlabel="PPO update", ylabel="AUC of SC (fast env, sampled actions)")
    vu = [(int(r["update"]), float(r["val_auc"])) for r in rows if r.get("val_auc")]
    if vu:
        ax[1].plot(*zip(*vu, strict=True), "o-", label="learned (greedy)")
        ax[1].axhline(float(rows[0]["val_auc_frontier"]), color="gray", ls="--", label="frontier")
        ax[1].axhline(float(rows[0]["val_auc_init"]), color="k", ls=":", label="initial model")
        ax[1].legend()
    ax[1].set(xlabel="PPO update", ylabel="validation AUC of SC (fast env)")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


#: What a resumed run may change.
MAY_CHANGE = ("updates", "out", "cache", "threads", "rollout_workers", "backend", "ray_address")


def train_ppo(cfg: PPOConfig, progress=print) -> Path:
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    train_scenes = parse_scenes(cfg.train, "train")
    val_scenes = parse_scenes(cfg.val, "validation")
    net, lcfg, card0 = load_model(find_model_dir(cfg.init_model))
    lcfg = dataclasses.replace(lcfg, deterministic=True)
    torch.manual_seed(cfg.seed)
    want = dataclasses.replace(
        lcfg.net, head=cfg.head or lcfg.net.head,
        aux_heads=lcfg.net.aux_heads or cfg.pcp_coef > 0 or cfg.spr_coef > 0,
    )  # fmt: skip
    if want != lcfg.net:
        # the auxiliary heads added (the model decides exactly as before), or the other head put
        # on the initial model's trunk
        lcfg = dataclasses.replace(lcfg, net=want)
        init, net = net, build_net(want)
        init_from(net, init)
        net.eval()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    ckpt = out / "checkpoint.pt"
    # runs from before the auxiliary tasks ran without them
    start = resume_checkpoint(ckpt, net, opt, cfg, MAY_CHANGE, {"pcp_coef": 0.0, "spr_coef": 0.0})
    rng = np.random.default_rng([cfg.seed, start])
    if start:
        progress(f"resuming after update {start - 1}")
    env_of = EnvCache(cfg.cache)
    base = validation_baselines(out / "validation_baselines.json", val_scenes, env_of, lcfg,
                                TeacherConfig())  # fmt: skip
    fr_auc = float(np.mean([r["auc"] for r in base["frontier"]]))
    log_path = out / "log.csv"
    rows = list(csv.DictReader(log_path.open())) if log_path.exists() else []
    if rows:
        init_auc = float(rows[0]["val_auc_init"])
        best_auc = max(float(r["val_auc"]) for r in rows if r.get("val_auc"))
    else:
        init = validate(net, lcfg, val_scenes, env_of)
        init_auc = best_auc = float(np.mean([r["auc"] for r in init]))
        # best/ starts as the initial model: PPO must beat it on validation to replace it
        save_model(out / "best", net, lcfg, {**card0, "ppo_update": -1, "val_auc_fast": init_auc})
        progress(f"validation AUC: frontier {fr_auc:.4f}, the initial model {init_auc:.4f} "
                 f"(distance to SC {THRESHOLD_SC[base['visibility']]}: "
                 f"{100 * relative_distance(init, base['frontier']):+.1f} % of frontier's)")  # fmt: skip
    with worker_pool(cfg.rollout_workers, cfg.backend, cfg.ray_address or None) as pool:
        for u in range(start, cfg.updates):
            best_auc = _one_update(u, cfg, net, opt, lcfg, card0, rng, train_scenes, val_scenes,
                                   env_of, base, fr_auc, init_auc, best_auc, log_path, ckpt, out,
                                   pool, progress)  # fmt: skip
    return out / "best"


def rollout_jobs(u: int, cfg: PPOConfig, net, lcfg, train_scenes, rng) -> list[dict]:
    """The update's rollout groups as jobs (:func:`rollout_group`): each a scene, a start and
    its own sampling seed drawn here, so the episodes do not depend on how many workers run
    them or in which order."""
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    state, net_json = buf.getvalue(), json.dumps(lcfg.to_json())
    # what a worker keeps its network by: this one, whatever run or update it belongs to
    key = hashlib.sha256(state + net_json.encode()).hexdigest()
    jobs = []
    for g in range(cfg.episodes_per_update // cfg.group_size):
        split, seed = train_scenes[int(rng.integers(len(train_scenes)))]
        jobs.append({"id": f"update {u} group {g}", "update": u, "split": split, "seed": seed,
                     "start_seed": int(rng.integers(2**31)), "rng_seed": int(rng.integers(2**63)),
                     "group_size": cfg.group_size, "max_decisions": cfg.max_decisions,
                     "threshold_weight": cfg.threshold_weight, "reach_weight": cfg.reach_weight,
                     "cache": cfg.cache, "lcfg": net_json, "state": state,
                     "net_key": key})  # fmt: skip
    return jobs


#: a rollout worker's caches: its fast environments, and the network it was last sent
_WORKER: dict = {}


def rollout_group(job: dict) -> dict:
    """One rollout group (a worker's job): ``group_size`` sampled episodes from one start of one
    training scene, with the update's network. Returns {"id", "episodes"}."""
    import torch

    if _WORKER.get("cache") != job["cache"]:
        _WORKER.clear()
        _WORKER.update(cache=job["cache"], env_of=EnvCache(job["cache"], aux_labels=True))
    if _WORKER.get("net_key") != job["net_key"]:
        lcfg = LearnedConfig.from_json(json.loads(job["lcfg"]))
        net = build_net(lcfg.net)
        net.load_state_dict(torch.load(io.BytesIO(job["state"]), weights_only=True))
        net.eval()
        _WORKER.update(net_key=job["net_key"], net=net, lcfg=lcfg)
    net, lcfg = _WORKER["net"], _WORKER["lcfg"]
    env = _WORKER["env_of"](job["split"], job["seed"], job["max_decisions"] + 1)
    rng = np.random.default_rng(job["rng_seed"])
    episodes = [collect(env, net, lcfg, rng, job["max_decisions"], job["start_seed"],
                        job["threshold_weight"], threshold_sc(env), job["reach_weight"])
                for _ in range(job["group_size"])]  # fmt: skip
    return {"id": job["id"], "episodes": episodes}


def _one_update(u, cfg, net, opt, lcfg, card0, rng, train_scenes, val_scenes, env_of, base,
                fr_auc, init_auc, best_auc, log_path, ckpt, out, pool, progress) -> float:  # fmt: skip
    """Update ``u``: the rollouts (on ``pool``'s workers), advantages, the PPO step, validation,
    the log row, the models and the checkpoint. Returns the best validation AUC so far."""
    t0 = time.perf_counter()
    episodes = []
    jobs = rollout_jobs(u, cfg, net, lcfg, train_scenes, rng)
    for res in run_jobs(jobs, rollout_group, cfg.rollout_workers, pool=pool, progress=False):
        group = [ep for ep in res["episodes"] if len(ep.actions)]
        if cfg.advantage == "rloo":
            if len(group) < 2:  # nothing to compare with
                continue
            rloo(group)
        else:
            for ep in group:
                gae(ep, cfg.gamma, cfg.gae_lambda)
        episodes += group
    t_roll = time.perf_counter() - t0
    critic_only = u < cfg.critic_warmup
    st = ppo_update(net, opt, episodes, cfg, rng, critic_only) if episodes else {}
    row = {"update": u, "critic_only": int(critic_only), "episodes": len(episodes),
           "decisions": sum(len(e.actions) for e in episodes),
           "train_auc": round(float(np.mean([e.auc for e in episodes])), 5),
           "explained_variance": round(_explained_variance(episodes), 4),
           **{k: round(v, 5) for k, v in st.items()},
           "val_auc": "", "val_dist_rel": "",
           "val_auc_frontier": round(fr_auc, 5), "val_auc_init": round(init_auc, 5),
           "rollout_s": round(t_roll, 1)}  # fmt: skip
    card = {**card0, "ppo_update": u, "ppo_from": cfg.init_model, "train": cfg.train,
            "val": cfg.val}  # fmt: skip
    if (u + 1) % cfg.val_every == 0 or u + 1 == cfg.updates:
        val = validate(net, lcfg, val_scenes, env_of)
        val_auc = float(np.mean([r["auc"] for r in val]))
        row["val_auc"] = round(val_auc, 5)
        row["val_dist_rel"] = round(relative_distance(val, base["frontier"]), 4)
        # every validated model is kept (~1 MB), so a checkpoint can be chosen on validation
        # by another criterion than the AUC best/ is chosen by (the distance, both)
        save_model(out / "validated" / f"{u:04d}", net, lcfg,
                   {**card, "val_auc_fast": val_auc, "val_dist_rel": row["val_dist_rel"]})  # fmt: skip
        if val_auc > best_auc:
            best_auc = val_auc
            save_model(out / "best", net, lcfg, {**card, "val_auc_fast": val_auc})
    row["wall_s"] = round(time.perf_counter() - t0, 1)
    append_row(log_path, row)
    save_model(out / "last", net, lcfg, card)
    save_checkpoint(ckpt, net, opt, u, cfg)
    plot_curves(log_path, out / "curves.png")
    progress(" ".join(f"{k}={v}" for k, v in row.items()))
    return best_auc


def _explained_variance(episodes: list[Episode]) -> float:
    if not episodes:
        return math.nan
    v = np.concatenate([e.values for e in episodes])
    r = np.concatenate([e.returns for e in episodes])
    var = float(np.var(r))
    return float("nan") if var < 1e-12 else 1.0 - float(np.var(r - v)) / var


def main(argv=None) -> int:
    cfg = config_from_argv(PPOConfig, argv, "scanbot train global ppo", __doc__.split("\n")[0])
    train_ppo(cfg, progress=lambda s: print(s, flush=True))
    return 0
