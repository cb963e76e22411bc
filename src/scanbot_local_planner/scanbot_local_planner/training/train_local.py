"""Training of the learned local policy: privileged-teacher DAgger on the fast local environment.

Each iteration collects local episodes on training houses (:class:`LocalEnv`), records every
step's tensors and the oracle's labels of all its candidates (:meth:`LocalEnv.labels`), trains
the two heads on everything collected so far, and judges the policy on fixed validation
episodes. Iteration 0 follows the teacher (the candidate of highest *true* gain per metre among
the truly feasible ones, STOP below ``min_gain_voxels``; an ``epsilon`` share of random choices
for varied states); later ones follow the learned policy, a ``beta`` share of steps the
teacher's (DAgger: the states the learner itself reaches). Losses: the gain head regresses
log(1 + voxels) (MSE over every rendered candidate), the feasibility head is a multi-label BCE
(``alpha_mask`` weight, as the paper's mask loss). The validation figure (object voxels per
metre, ratio of sums over the episodes) picks ``best``. Resumable: the checkpoint, the data and
the log live in ``--out``; rerunning the same command continues.

    scanbot train local run --out runs/train_local [--iterations 4 …]
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from scanbot_common.core.model_files import (
    append_row,
    config_from_argv,
    resume_checkpoint,
    save_checkpoint,
)
from scanbot_common.core.seeds import parse_scenes
from scanbot_local_planner.core.greedy_nbv import GreedyNbvPolicy
from scanbot_local_planner.core.learned_nbv import (
    LearnedNbvConfig,
    LearnedNbvPolicy,
    LocalNet,
    LocalNetConfig,
    LocalStep,
    save_model,
)
from scanbot_local_planner.core.local_tensors import LocalTensors, TensorConfig
from scanbot_local_planner.training.local_env import Labels, LocalEnv, LocalEnvConfig


@dataclass(frozen=True)
class TrainLocalConfig:
    out: str = "runs/train_local"
    train: str = "small:0-59;medium:0-29"
    """Training houses (split:seeds; training seeds only)."""
    val: str = "small:90000-90009;medium:90000-90004"
    """Validation houses (validation seeds only): choose the checkpoint, nothing else."""
    iterations: int = 4
    episodes_per_iteration: int = 250
    val_episodes: int = 60
    epsilon: float = 0.2
    """Share of random (kept) choices in the teacher's episodes."""
    beta: float = 0.3
    """Share of the teacher's choices in the learner's episodes (iterations ≥ 1)."""
    epochs: int = 6
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-5
    alpha_mask: float = 1.0
    prior_views: str = "0-3"
    """Frames of earlier exploration before each episode's look-around (``lo-hi``, uniform):
    how much is known around the ROI (more = closer to the state after a long drive)."""
    prior_radius_m: float = 3.0
    """Those frames are taken within this distance of the start (the room evaluation's dense
    condition: 6–16 frames within 4 m)."""
    patch_cells: int = 24
    """Cells per side of each candidate's floor patch (``TensorConfig.patch_cells``; 0 = none,
    the network of runs before it)."""
    seed: int = 0
    threads: int = 1

    def policy_config(self) -> LearnedNbvConfig:
        """The policy (and network) this run trains."""
        return LearnedNbvConfig(net=LocalNetConfig(patch_cells=self.patch_cells),
                                tensors=TensorConfig(patch_cells=self.patch_cells))  # fmt: skip

    def __post_init__(self):
        if min(self.iterations, self.episodes_per_iteration, self.epochs, self.batch) < 1:
            raise ValueError("iterations, episodes_per_iteration, epochs and batch must be ≥ 1")
        if self.val_episodes < 1:
            raise ValueError(f"val_episodes: must be ≥ 1, got {self.val_episodes}")
        for name in ("epsilon", "beta"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name}: in [0, 1], got {getattr(self, name)}")
        if not (self.lr > 0 and self.alpha_mask >= 0):
            raise ValueError("lr must be > 0 and alpha_mask ≥ 0")
        if not (np.isfinite(self.prior_radius_m) and self.prior_radius_m > 0):
            raise ValueError(f"prior_radius_m: must be > 0, got {self.prior_radius_m}")
        self.prior_range()
        self.policy_config()

    def prior_range(self) -> tuple[int, int]:
        try:
            lo, hi = (int(v) for v in self.prior_views.split("-", 1))
        except ValueError:
            raise ValueError(f"prior_views: 'lo-hi', got {self.prior_views!r}") from None
        if not 0 <= lo <= hi:
            raise ValueError(f"prior_views: 0 ≤ lo ≤ hi, got {self.prior_views!r}")
        return lo, hi


# ---------------------------------------------------------------------- compact steps


def compact(t: LocalTensors, lab: Labels) -> dict[str, np.ndarray]:
    """A step as a few small arrays (≈ 45 kB per object): the object cubes' binary channels
    bit-packed, the quality channel as uint8 (it is quantised to 1/255), the floor channels
    as one z-slice — exact: :func:`expand` rebuilds the float tensors bit for bit."""
    o = t.objects
    K = len(t.mask)

    def pad(a):  # labels exist for the candidates of present objects only
        return np.pad(np.asarray(a), (0, K - len(a)))

    return {
        "occ": np.packbits(o[:, [0, 2]] > 0.5, axis=-1),
        "q": np.rint(o[:, 1] * 255).astype(np.uint8),
        "floor": (o[:, 3:5, 0] > 0.5),
        "region": t.region.astype(np.uint8),
        "cand": t.cand, "cand_uv": t.cand_uv, "mask": t.mask, "travel_m": t.travel_m,
        "gain": pad(lab.gain).astype(np.float32), "reachable": pad(lab.reachable),
        "visible": pad(lab.visible), "rendered": pad(lab.rendered),
        "valid": np.repeat(t.object_valid, len(t.mask) // len(t.object_valid)),
        **({"patch": np.packbits(t.patch > 0.5, axis=-1)} if t.patch.size else {}),
    }  # fmt: skip


def expand(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The float tensors of :func:`compact`'s step (objects (k, 5, L, L, L) …)."""
    occ = np.unpackbits(c["occ"], axis=-1).astype(np.float32)
    k, L = c["q"].shape[0], c["q"].shape[-1]
    obj = np.empty((k, 5, L, L, L), np.float32)
    obj[:, 0], obj[:, 2] = occ[:, 0], occ[:, 1]
    obj[:, 1] = c["q"].astype(np.float32) / 255
    obj[:, 3:5] = c["floor"][:, :, None].astype(np.float32)
    out = {"objects": obj, "region": c["region"].astype(np.float32), "cand": c["cand"],
           "cand_uv": c["cand_uv"]}  # fmt: skip
    if "patch" in c:
        out["patch"] = np.unpackbits(c["patch"], axis=-1).astype(np.float32)
    return out


def save_data(path: Path, steps: list[dict]) -> None:
    if not steps:
        return
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **{k: np.stack([s[k] for s in steps]) for k in steps[0]})
    os.replace(tmp, path)


def load_data(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    n = len(next(iter(arrays.values())))
    return [{k: v[i] for k, v in arrays.items()} for i in range(n)]


# ---------------------------------------------------------------------- episodes


def teacher_choice(step: LocalStep, lab: Labels, cfg: LearnedNbvConfig) -> int | None:
    """The privileged teacher: true gain per metre among truly feasible, choosable views."""
    t = step.tensors
    n = len(lab.gain)
    ok = np.zeros(len(t.mask), bool)
    ok[:n] = lab.feasible & (lab.gain >= cfg.min_gain_voxels)
    ok &= t.mask
    if not ok.any():
        return None
    gain = np.zeros(len(t.mask))
    gain[:n] = lab.gain
    return int(np.argmax(np.where(ok, gain / (t.travel_m + cfg.distance_offset_m), -np.inf)))


def run_episode(
    env: LocalEnv,
    seed: int,
    kind: str,
    learned: LearnedNbvPolicy,
    rng: np.random.Generator | None = None,
    epsilon: float = 0.0,
    beta: float = 0.0,
    record: list | None = None,
    with_labels: bool = False,
) -> dict:
    """One local episode from ``env.reset(seed)``. ``kind``: 'greedy', 'learned' or 'teacher'
    (the learned policy object builds the candidates and tensors for the latter two). With
    ``record`` every step's compact tensors + labels are appended; ``with_labels`` labels the
    chosen views (feasible share, the Fig. 18 figure) at the cost of rendering every step."""
    if kind not in ("greedy", "learned", "teacher"):
        raise ValueError(f"kind: greedy, learned or teacher, got {kind!r}")
    obs = env.reset(seed)
    learned.reset(seed)
    greedy = GreedyNbvPolicy(learned.cfg.greedy)
    chosen_feasible, chosen = 0, 0
    pred, true = [], []
    while not env.done:
        view = None
        if kind == "greedy":
            d = greedy.select(obs)
            view = d.view
            if with_labels and view is not None:
                lab = env.labels(np.array([view]), np.array([d.info.get("instance", -1)]))
                chosen_feasible += int(lab.reachable[0])
                chosen += 1
        else:
            step = learned.evaluate(obs)
            cs = step.candidates
            if cs.count == 0:
                env.step(None)
                break
            need = record is not None or kind == "teacher" or with_labels
            lab = env.labels(cs.pose, cs.instance) if need else None
            if record is not None:
                record.append(compact(step.tensors, lab))
            j_learned = learned.choose(step, learned.keep_mask(step))
            use_teacher = kind == "teacher" or (rng is not None and rng.random() < beta)
            j = teacher_choice(step, lab, learned.cfg) if use_teacher else j_learned
            if kind == "teacher" and j is not None and rng is not None and rng.random() < epsilon:
                ok = np.flatnonzero(step.tensors.mask[: cs.count])
                j = int(rng.choice(ok)) if len(ok) else j
            if lab is not None:
                pred += step.p_feasible[: cs.count].tolist()
                true += lab.feasible.tolist()
                if j is not None:
                    chosen_feasible += int(lab.feasible[j])
                    chosen += 1
            if j is not None:
                view = tuple(float(v) for v in cs.pose[j])
                learned.history.append(view)
                learned.core.taken.append(view)
        env.step(view)
        if view is None:
            break
        obs = env.observation()
    return {
        "seed": int(seed), "kind": kind, "house": "/".join(map(str, env.house_key)),
        "gained": int(env.gained_voxels),
        "distance_m": float(env.distance_m), "steps": int(env.steps),
        "failed": int(env.failed), "objects": env.room_objects(),
        "room_objects": env.room_object_count(), "roi": list(env.roi),
        "chosen": chosen, "chosen_feasible": chosen_feasible,
        "p_feasible": pred, "feasible": true,
    }  # fmt: skip


def voxels_per_m(results: list[dict]) -> float:
    """Σ gained voxels / Σ (distance + 1 m): an episode that stops at once still counts."""
    g = sum(r["gained"] for r in results)
    d = sum(r["distance_m"] + 1.0 for r in results)
    return g / d if d else 0.0


def precision_recall(results: list[dict], threshold: float = 0.5) -> tuple[float, float, int]:
    """The feasibility predictor's (precision, recall, candidates) over episodes' labelled
    candidates (``run_episode(..., with_labels=True)``)."""
    p = np.array([x for r in results for x in r["p_feasible"]]) >= threshold
    t = np.array([x for r in results for x in r["feasible"]], bool)
    tp = float(np.sum(p & t))
    return tp / max(int(p.sum()), 1), tp / max(int(t.sum()), 1), len(t)


# ---------------------------------------------------------------------- training


def train_epoch(net: LocalNet, opt, data: list[dict], cfg: TrainLocalConfig, rng) -> dict:
    net.train()
    order = rng.permutation(len(data))
    g_losses, f_losses = [], []
    for b0 in range(0, len(order), cfg.batch):
        batch = [data[i] for i in order[b0 : b0 + cfg.batch]]
        big = [expand(s) for s in batch]
        keys = ["objects", "region", "cand", "cand_uv"] + (
            ["patch"] if net.cfg.patch_cells else []
        )
        inp = {k: torch.from_numpy(np.stack([b[k] for b in big])) for k in keys}
        gain, feas = net(**inp)

        def pad(name, batch=batch):
            return torch.from_numpy(np.stack([s[name] for s in batch]))

        target = torch.log1p(pad("gain").float())
        rendered = pad("rendered").bool()
        valid = torch.from_numpy(np.stack([s["valid"] for s in batch])).bool()
        feasible = (pad("reachable").bool() & pad("visible").bool()).float()
        g_loss = (F.mse_loss(gain, target, reduction="none") * rendered).sum() / rendered.sum()
        f_loss = (F.binary_cross_entropy_with_logits(feas, feasible, reduction="none")
                  * valid).sum() / valid.sum().clamp(min=1)  # fmt: skip
        loss = g_loss + cfg.alpha_mask * f_loss
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        g_losses.append(float(g_loss.detach()))
        f_losses.append(float(f_loss.detach()))
    net.eval()
    return {"gain_loss": float(np.mean(g_losses)), "feas_loss": float(np.mean(f_losses))}


def plot_curves(log_path: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    if not rows:
        return
    it = [int(r["iteration"]) for r in rows]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.5))
    ax[0].plot(it, [float(r["gain_loss"]) for r in rows], "o-", label="gain (MSE log)")
    ax[0].plot(it, [float(r["feas_loss"]) for r in rows], "o-", label="feasibility (BCE)")
    ax[0].set(xlabel="DAgger iteration", ylabel="training loss")
    ax[0].legend()
    for key, lab in (("val_vpm", "learned"), ("val_vpm_greedy", "greedy NBV"),
                     ("val_vpm_teacher", "teacher (privileged)")):  # fmt: skip
        ax[1].plot(it, [float(r[key]) for r in rows], "o-", label=lab)
    ax[1].set(xlabel="DAgger iteration", ylabel="validation object voxels / m")
    ax[1].legend()
    ax[2].plot(it, [float(r["val_precision"]) for r in rows], "o-", label="precision")
    ax[2].plot(it, [float(r["val_recall"]) for r in rows], "o-", label="recall")
    ax[2].set(xlabel="DAgger iteration", ylabel="feasibility predictor (validation)")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


#: What a resumed run may change: the iteration count, where it lives, how fast.
MAY_CHANGE = ("iterations", "out", "threads")


def val_seeds(cfg: TrainLocalConfig) -> list[int]:
    """Reset seeds of the validation episodes (fixed: the same rooms every iteration)."""
    return list(range(cfg.val_episodes))


def train(cfg: TrainLocalConfig, progress=print) -> Path:
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    prior = cfg.prior_range()
    train_env = LocalEnv(LocalEnvConfig(scenes=tuple(parse_scenes(cfg.train, "train")),
                                        prior_views=prior,
                                        prior_radius_m=cfg.prior_radius_m))  # fmt: skip
    val_env = LocalEnv(LocalEnvConfig(scenes=tuple(parse_scenes(cfg.val, "validation")),
                                      prior_views=prior,
                                      prior_radius_m=cfg.prior_radius_m))  # fmt: skip
    lcfg = cfg.policy_config()
    torch.manual_seed(cfg.seed)
    net = LocalNet(lcfg.net)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ckpt = out / "checkpoint.pt"
    # runs from before the patches trained the network without them
    start_it = resume_checkpoint(ckpt, net, opt, cfg, MAY_CHANGE, before={"patch_cells": 0})
    if start_it:
        progress(f"resuming after iteration {start_it - 1}")
    data = load_data(out / "data.npz")
    policy = LearnedNbvPolicy(net, lcfg)
    base_path = out / "validation_baselines.json"
    if base_path.exists():
        base = json.loads(base_path.read_text())
    else:
        base = {k: [run_episode(val_env, s, k, policy) for s in val_seeds(cfg)]
                for k in ("greedy", "teacher")}  # fmt: skip
        base_path.write_text(json.dumps(base))
    vpm_g, vpm_t = voxels_per_m(base["greedy"]), voxels_per_m(base["teacher"])
    progress(f"validation voxels/m: greedy {vpm_g:.1f}, teacher {vpm_t:.1f}")
    log_path = out / "log.csv"
    best = -1.0
    if log_path.exists():
        best = max([float(r["val_vpm"]) for r in csv.DictReader(log_path.open())], default=-1)
    for it in range(start_it, cfg.iterations):
        t0 = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, it])
        kind = "teacher" if it == 0 else "learned"
        base_seed = it * cfg.episodes_per_iteration
        for e in range(cfg.episodes_per_iteration):
            run_episode(train_env, base_seed + e, kind, policy, rng, cfg.epsilon,
                        cfg.beta, record=data)  # fmt: skip
        t_roll = time.perf_counter() - t0
        losses = {}
        for _ in range(cfg.epochs):
            losses = train_epoch(net, opt, data, cfg, rng)
        val = [run_episode(val_env, s, "learned", policy, with_labels=True)
               for s in val_seeds(cfg)]  # fmt: skip
        vpm = voxels_per_m(val)
        prec, rec, _ = precision_recall(val)
        row = {
            "iteration": it, "steps": len(data), **{k: round(v, 5) for k, v in losses.items()},
            "val_vpm": round(vpm, 2), "val_vpm_greedy": round(vpm_g, 2),
            "val_vpm_teacher": round(vpm_t, 2), "val_precision": round(prec, 4),
            "val_recall": round(rec, 4),
            "val_feasible_chosen": round(sum(r["chosen_feasible"] for r in val)
                                         / max(sum(r["chosen"] for r in val), 1), 4),
            "val_distance_m": round(float(np.mean([r["distance_m"] for r in val])), 3),
            "rollout_s": round(t_roll, 1), "wall_s": round(time.perf_counter() - t0, 1),
        }  # fmt: skip
        append_row(log_path, row)
        card = {"iteration": it, "val_voxels_per_m": vpm, "val_precision": prec,
                "val_recall": rec, "train": cfg.train, "val": cfg.val}  # fmt: skip
        if vpm > best:
            best = vpm
            save_model(out / "best", net, lcfg, card)
        save_model(out / "last", net, lcfg, card)
        save_data(out / "data.npz", data)
        save_checkpoint(ckpt, net, opt, it, cfg)
        plot_curves(log_path, out / "curves.png")
        progress(" ".join(f"{k}={v}" for k, v in row.items()))
    return out / "best"


def main(argv=None) -> int:
    cfg = config_from_argv(TrainLocalConfig, argv, "scanbot train local run",
                           __doc__.split("\n")[0])  # fmt: skip
    train(cfg, progress=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
