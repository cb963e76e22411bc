"""The learned global policy: a CNN + GRU that ranks candidate goals (:mod:`.candidates`) —
or, the paper's head (:class:`GoalNet`, ``NetConfig.head = "gaussian"``), draws a goal in the
egocentric window from a tanh-squashed Gaussian (for the head ablation).

Network (:class:`RankNet`), per decision:

- two conv encoders, one on the whole map max-pooled to S × S (channels 0..C−1 of the quality
  map's policy observation) and one on the egocentric crop (channels C..2C−1), each
  3 convs (3×3; strides 1, 2, 2) → a (width·2) × S/4 × S/4 feature map;
- a summary (mean + max over each feature map) and the pose / previous-goal features feed a
  GRU cell (the memory across decisions);
- each candidate: the two feature maps sampled (bilinear) at its position, its scalar
  features and the GRU state → an MLP → one logit; invalid candidates masked;
- a critic head on the GRU state and the summary (for PPO; the asymmetric critic may be given
  privileged inputs in training);
- with ``aux_heads``, the two auxiliary tasks of the paper (§4.3; labels in
  :mod:`.aux_labels`): **PCP** predicts the left / right turn-event classes of the path to the
  chosen goal from that candidate's scorer input (the map features sampled at the goal, its
  scalars and the GRU state: the paper's f_map(o_t) ⊕ f_goal(a_t)); **SPR** predicts the
  share of the seen quality entries the decision raised from the summary of o_t and the GRU
  state after o_{t+1} (the reference's h_{t+2}).

:class:`LearnedPolicy` implements the :class:`~.interface.GlobalPolicy` interface on top of it
for the in-process runner, the evaluation and the ``global_policy`` node: the same candidates,
the same observation, one forward pass per decision.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from scanbot_common.core import model_files
from scanbot_common.core.policy_memory import float_rows, optional_row
from scanbot_global_planner.core.aux_labels import PCP_CLASSES
from scanbot_global_planner.core.candidates import (
    FEATURES,
    CandidateConfig,
    Candidates,
    feature_names,
    find_candidates,
)
from scanbot_global_planner.core.frontier import FrontierConfig
from scanbot_global_planner.core.interface import GlobalObservation, RoiGoal
from scanbot_perception.core.quality_map import max_pool, observation_from_channels

POSE_FEATURES = 7  # x, y (map-normalised), cos, sin yaw, previous goal dx, dy, has one


@dataclass(frozen=True)
class NetConfig:
    map_channels: int = 21
    """C: channels of the quality map (the observation has 2C)."""
    obs_cells: int = 80
    """S: the observation's side."""
    crop_pool: int = 3
    """The crop's cell = map cell × crop_pool (0.15 m)."""
    width: int = 32
    hidden: int = 128
    num_features: int = len(FEATURES)
    scorer_hidden: int = 128
    """Width of the per-candidate scorer's hidden layers."""
    scorer_layers: int = 1
    """Hidden layers of the per-candidate scorer (1 = the shipped v2 network)."""
    head: str = "rank"
    """'rank' (:class:`RankNet`, the shipped one) or 'gaussian' (:class:`GoalNet`, the paper's)."""
    aux_heads: bool = False
    """The PCP and SPR auxiliary heads (training only; :meth:`_PolicyNet.pcp_logits`,
    :meth:`_PolicyNet.spr_ratio`). They do not change a decision: a model with them decides
    exactly as without."""

    def __post_init__(self):
        if min(self.map_channels, self.obs_cells, self.width, self.hidden, self.scorer_hidden,
               self.scorer_layers) < 1:  # fmt: skip
            raise ValueError("NetConfig: sizes must be ≥ 1")
        if self.obs_cells % 4:
            raise ValueError(f"obs_cells: a multiple of 4, got {self.obs_cells}")
        if self.head not in ("rank", "gaussian"):
            raise ValueError(f"head: 'rank' or 'gaussian', got {self.head!r}")


def _encoder(c_in: int, w: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, w, 3, 1, 1), nn.ReLU(),
        nn.Conv2d(w, w, 3, 2, 1), nn.ReLU(),
        nn.Conv2d(w, 2 * w, 3, 2, 1), nn.ReLU(),
    )  # fmt: skip


class _PolicyNet(nn.Module):
    """What both heads share: the two map encoders, the summary, the GRU, the critic, the
    auxiliary heads, and one decision at a time (GRU state carried)."""

    #: the head's name in :class:`NetConfig` (``head``)
    head = ""

    def _trunk_modules(self, cfg: NetConfig) -> None:
        w2 = 2 * cfg.width
        self.global_enc = _encoder(cfg.map_channels, cfg.width)
        self.crop_enc = _encoder(cfg.map_channels, cfg.width)
        self.summary = nn.Sequential(nn.Linear(4 * w2 + POSE_FEATURES, cfg.hidden), nn.ReLU())
        self.gru = nn.GRUCell(cfg.hidden, cfg.hidden)

    def _critic_and_init(self, cfg: NetConfig, actor_out: nn.Linear, actor_gain: float,
                         pcp_in: int) -> None:  # fmt: skip
        self.critic = nn.Sequential(nn.Linear(cfg.hidden + cfg.hidden, 64), nn.ReLU(),
                                    nn.Linear(64, 1))  # fmt: skip
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.Linear):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)
        nn.init.orthogonal_(actor_out.weight, actor_gain)
        nn.init.orthogonal_(self.critic[-1].weight, 1.0)
        if cfg.aux_heads:  # created last: the other tensors initialise as without them
            self.pcp = nn.Sequential(nn.Linear(pcp_in, 64), nn.ReLU(),
                                     nn.Linear(64, 2 * PCP_CLASSES))  # fmt: skip
            self.spr = nn.Linear(2 * cfg.hidden, 1)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, self.cfg.hidden)

    def _trunk(self, obs, pose, h):
        """(global features, crop features, summary s, h′)."""
        C = self.cfg.map_channels
        g = self.global_enc(obs[:, :C])
        c = self.crop_enc(obs[:, C:])
        summ = torch.cat([g.mean((2, 3)), g.amax((2, 3)), c.mean((2, 3)), c.amax((2, 3))], 1)
        s = self.summary(torch.cat([summ, pose], 1))
        return g, c, s, self.gru(s, h)

    def forward(
        self,
        obs: torch.Tensor,
        pose: torch.Tensor,
        feats: torch.Tensor,
        uv_global: torch.Tensor,
        uv_crop: torch.Tensor,
        mask: torch.Tensor,
        h: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One decision for a batch.

        ``obs`` (B, 2C, S, S) in [0, 1]; ``pose`` (B, POSE_FEATURES); ``feats`` (B, K, F);
        ``uv_global``, ``uv_crop`` (B, K, 2) candidate positions in grid_sample coordinates
        ([-1, 1], x = column); ``mask`` (B, K) bool; ``h`` (B, hidden).
        Returns (action parameters — the head's: see :meth:`log_prob`, value (B,), h′)."""
        logits, value, h, _, _ = self.forward_parts(obs, pose, feats, uv_global, uv_crop, mask, h)
        return logits, value, h

    def pcp_logits(self, x_chosen: torch.Tensor) -> torch.Tensor:
        """(B, 2, PCP_CLASSES) logits of the left (index 0) and right turn classes from
        :meth:`pcp_input`."""
        return self.pcp(x_chosen).view(-1, 2, PCP_CLASSES)

    def spr_ratio(self, summary_t: torch.Tensor, h_next: torch.Tensor) -> torch.Tensor:
        """(B,) predicted quality-increase ratio in [0, 1] of decision t from o_t's summary and
        the GRU state after o_{t+1} (tanh, then (y + 1) / 2, as the reference)."""
        return (torch.tanh(self.spr(torch.cat([summary_t, h_next], 1)).squeeze(-1)) + 1) / 2


class RankNet(_PolicyNet):
    """The ranking head: logits over K candidates (invalid ones masked); an action is the
    candidate's index."""

    head = "rank"

    def __init__(self, cfg: NetConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or NetConfig()
        w2 = 2 * cfg.width
        self._trunk_modules(cfg)
        self.feat = nn.Sequential(nn.Linear(cfg.num_features, 32), nn.ReLU())
        layers, d = [], 2 * w2 + 32 + cfg.hidden
        for _ in range(cfg.scorer_layers):
            layers += [nn.Linear(d, cfg.scorer_hidden), nn.ReLU()]
            d = cfg.scorer_hidden
        self.scorer = nn.Sequential(*layers, nn.Linear(d, 1))
        self._critic_and_init(cfg, self.scorer[-1], 0.01, 2 * w2 + 32 + cfg.hidden)

    def forward_parts(self, obs, pose, feats, uv_global, uv_crop, mask, h):
        """:meth:`forward` and the auxiliary heads' inputs: (logits (B, K), value, h′,
        per-candidate scorer inputs (B, K, D), summary (B, hidden))."""
        g, c, s, h = self._trunk(obs, pose, h)
        sg = F.grid_sample(g, uv_global[:, :, None, :], align_corners=False).squeeze(-1)
        sc = F.grid_sample(c, uv_crop[:, :, None, :], align_corners=False).squeeze(-1)
        K = feats.shape[1]
        x = torch.cat([sg.transpose(1, 2), sc.transpose(1, 2), self.feat(feats),
                       h[:, None, :].expand(-1, K, -1)], 2)  # fmt: skip
        logits = self.scorer(x).squeeze(-1).masked_fill(~mask, float("-inf"))
        value = self.critic(torch.cat([h, s], 1))
        return logits, value.squeeze(-1), h, x, s

    # -- the action distribution (categorical over the valid candidates)
    def log_prob(self, logits, mask, actions):
        """(log π(a) (B,), entropy (B,)) of ``actions`` (B,) int64."""
        logp_all = torch.log_softmax(logits, 1)
        logp = logp_all.gather(1, actions[:, None]).squeeze(1)
        ent = -(logp_all.exp() * logp_all.masked_fill(~mask, 0.0)).sum(1)
        return logp, ent

    def sample(self, logits_row: torch.Tensor, rng: np.random.Generator) -> int:
        p = torch.softmax(logits_row, 0).numpy().astype(np.float64)
        return int(rng.choice(len(p), p=p / p.sum()))

    def greedy(self, logits_row: torch.Tensor) -> int:
        return int(torch.argmax(logits_row))

    def action_log_prob(self, logits_row: torch.Tensor, action) -> float:
        return float(torch.log_softmax(logits_row, 0)[int(action)])

    def goal_xy(self, action, cands: Candidates, obs: GlobalObservation) -> tuple[float, float]:
        return float(cands.xy[action, 0]), float(cands.xy[action, 1])

    def pcp_input(self, x, s, actions):
        """The chosen candidates' scorer inputs (the map at the goal ⊕ its features ⊕ h)."""
        return x[torch.arange(len(actions)), actions]


#: bounds of the goal head's log σ (the reference leaves σ unbounded: it reached 7.39, sending
#: most samples outside the window, where they were clipped to its edge)
GOAL_LOG_STD = (math.log(0.05), math.log(1.0))


class GoalNet(_PolicyNet):
    """The paper's head: a goal in the egocentric window, a tanh-squashed Gaussian.

    The actor gives μ and a bounded log σ (:data:`GOAL_LOG_STD`) for u ∈ R²; the goal is the
    robot's position + tanh(u) · R, R the crop's half side (``obs_cells`` / 2 crop cells, 6 m).
    An action is u itself, so the log-probability is that of the sample taken, with the
    squashing's Jacobian — the reference scored the unclipped sample of a clipped action.
    Deterministic: tanh(μ). The candidates are not an input (the episode still ends when
    the candidate search finds no goal left, as with the ranking head)."""

    head = "gaussian"

    def __init__(self, cfg: NetConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or NetConfig(head="gaussian")
        self._trunk_modules(cfg)
        self.actor = nn.Sequential(nn.Linear(2 * cfg.hidden, cfg.scorer_hidden), nn.ReLU(),
                                   nn.Linear(cfg.scorer_hidden, 4))  # fmt: skip
        self._critic_and_init(cfg, self.actor[-1], 0.01, cfg.hidden + 2)

    def forward_parts(self, obs, pose, feats, uv_global, uv_crop, mask, h):
        """(μ ⊕ log σ (B, 4), value, h′, None, summary); the candidate inputs are ignored."""
        _, _, s, h = self._trunk(obs, pose, h)
        out = self.actor(torch.cat([h, s], 1))
        lo, hi = GOAL_LOG_STD
        log_std = lo + (hi - lo) * torch.sigmoid(out[:, 2:])
        value = self.critic(torch.cat([h, s], 1))
        return torch.cat([out[:, :2], log_std], 1), value.squeeze(-1), h, None, s

    def log_prob(self, params, mask, actions):
        """(log π(a) (B,) of the squashed sample, entropy of u (B,)) of ``actions`` = u (B, 2)."""
        mu, log_std = params[:, :2], params[:, 2:]
        u = actions.to(mu.dtype)
        z = (u - mu) / log_std.exp()
        logn = -0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)
        jac = torch.log(1 - torch.tanh(u) ** 2 + 1e-6)
        ent = (0.5 + 0.5 * math.log(2 * math.pi) + log_std).sum(1)
        return (logn - jac).sum(1), ent

    def sample(self, params_row: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
        mu, std = params_row[:2].numpy(), params_row[2:].exp().numpy()
        return (mu + std * rng.standard_normal(2)).astype(np.float32)

    def greedy(self, params_row: torch.Tensor) -> np.ndarray:
        return params_row[:2].numpy().astype(np.float32)

    def action_log_prob(self, params_row: torch.Tensor, action) -> float:
        a = torch.as_tensor(np.asarray(action, np.float32))[None]
        return float(self.log_prob(params_row[None], None, a)[0][0])

    def goal_xy(self, action, cands: Candidates, obs: GlobalObservation) -> tuple[float, float]:
        x, y, _ = obs.pose_xy_yaw
        r = self.window_half_m(obs)
        a = np.tanh(np.asarray(action, np.float64))
        return float(x + r * a[0]), float(y + r * a[1])

    def window_half_m(self, obs: GlobalObservation) -> float:
        """R: half the side of the egocentric crop (the window goals are drawn in)."""
        return self.cfg.obs_cells / 2 * obs.occupancy.resolution_m * self.cfg.crop_pool

    def pcp_input(self, x, s, actions):
        """The paper's f_map(o_t) ⊕ goal: the summary and the squashed goal."""
        return torch.cat([s, torch.tanh(actions.to(s.dtype))], 1)


HEADS = {"rank": RankNet, "gaussian": GoalNet}


def build_net(cfg: NetConfig) -> _PolicyNet:
    """The network of ``cfg.head``."""
    return HEADS[cfg.head](cfg)


@dataclass(frozen=True)
class DecisionInput:
    """The network's numpy inputs for one decision (see :meth:`_PolicyNet.forward`)."""

    obs: np.ndarray  # (2C, S, S) float32
    pose: np.ndarray  # (POSE_FEATURES,) float32
    feats: np.ndarray  # (K, F) float32
    uv_global: np.ndarray  # (K, 2) float32
    uv_crop: np.ndarray  # (K, 2) float32
    mask: np.ndarray  # (K,) bool


def policy_input(obs: GlobalObservation, crop_pool: int, obs_cells: int) -> np.ndarray:
    """The (2C, S, S) observation: ``obs.policy_input`` or, from a full-resolution quality map
    (the node's), the same thing rebuilt (:func:`observation_from_channels`)."""
    if obs.policy_input is not None:
        return np.asarray(obs.policy_input, dtype=np.float32)
    if obs.quality_map is None:
        raise ValueError("the learned policy needs the quality map (none in the observation)")
    q = obs.quality_map
    grid = obs.occupancy
    n = grid.data.shape[0]
    if q.shape[1:] != grid.data.shape:
        raise ValueError(f"quality map {q.shape[1:]} and occupancy {grid.data.shape} differ: "
                         "the policy needs the full-resolution quality map")  # fmt: skip
    if n % obs_cells:
        raise ValueError(f"map of {n} cells is not a multiple of the observation's {obs_cells}")
    rc = grid.world_to_cell(np.array(obs.pose_xy_yaw[:2]))[0]
    return observation_from_channels(q, (int(rc[0]), int(rc[1])), crop_pool, n // obs_cells,
                                     obs_cells)  # fmt: skip


def decision_input(
    obs: GlobalObservation,
    cands: Candidates,
    net_cfg: NetConfig,
    previous_goal: tuple[float, float] | None,
) -> DecisionInput:
    """Candidates + observation → the network's inputs."""
    grid = obs.occupancy
    res = grid.resolution_m
    n = grid.data.shape[0]
    size = n * res
    ox, oy = grid.origin_xy_m
    x, y, yaw = obs.pose_xy_yaw
    half = size / 2.0
    pose = np.array([(x - ox - half) / half, (y - oy - half) / half, math.cos(yaw),
                     math.sin(yaw), 0.0, 0.0, 0.0], np.float32)  # fmt: skip
    if previous_goal is not None:
        pose[4:] = ((previous_goal[0] - x) / 10.0, (previous_goal[1] - y) / 10.0, 1.0)
    S, k = net_cfg.obs_cells, net_cfg.crop_pool
    xy = cands.xy
    uv_g = np.stack([2 * (xy[:, 0] - ox) / size - 1, 2 * (xy[:, 1] - oy) / size - 1], 1)
    # the crop: S × S cells of k map cells, the robot's pooled cell at index S // 2
    ac = math.floor((x - ox) / res) // k
    ar = math.floor((y - oy) / res) // k
    col = (xy[:, 0] - ox) / (res * k) - (ac - S // 2)
    row = (xy[:, 1] - oy) / (res * k) - (ar - S // 2)
    uv_c = np.stack([2 * col / S - 1, 2 * row / S - 1], 1)
    return DecisionInput(
        policy_input(obs, k, S), pose, cands.features.astype(np.float32),
        uv_g.astype(np.float32), uv_c.astype(np.float32), cands.mask.copy(),
    )  # fmt: skip


def batch_inputs(items: list[DecisionInput]) -> dict[str, torch.Tensor]:
    return {
        "obs": torch.from_numpy(np.stack([i.obs for i in items])),
        "pose": torch.from_numpy(np.stack([i.pose for i in items])),
        "feats": torch.from_numpy(np.stack([i.feats for i in items])),
        "uv_global": torch.from_numpy(np.stack([i.uv_global for i in items])),
        "uv_crop": torch.from_numpy(np.stack([i.uv_crop for i in items])),
        "mask": torch.from_numpy(np.stack([i.mask for i in items])),
    }


# ---------------------------------------------------------------------- the policy


@dataclass(frozen=True)
class LearnedConfig:
    net: NetConfig = field(default_factory=NetConfig)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    deterministic: bool = True
    """Argmax of the logits (evaluation); False samples (training rollouts)."""

    def __post_init__(self):
        n = len(feature_names(self.candidates))
        if self.net.num_features != n:
            raise ValueError(f"the network takes {self.net.num_features} candidate features, "
                             f"the candidate configuration gives {n}")  # fmt: skip

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> LearnedConfig:
        c = dict(d["candidates"])
        c["frontier"] = FrontierConfig(**c["frontier"])
        return cls(NetConfig(**d["net"]), CandidateConfig(**c), bool(d.get("deterministic", True)))


#: The shipped model (``scanbot train global run``; models/global_policy/README.md).
DEFAULT_MODEL_DIR = "models/global_policy"


def find_model_dir(path: str = "") -> Path:
    """A model directory: ``path`` if it exists (or is absolute), else the same relative path
    under the nearest parent of this file that has it (the workspace root holds ``models/``);
    '' = :data:`DEFAULT_MODEL_DIR`."""
    return model_files.find_model_dir(path, DEFAULT_MODEL_DIR, __file__,
                                      "train one with `scanbot train global run` or pass its path")  # fmt: skip


def init_from(net: _PolicyNet, init: _PolicyNet) -> list[str]:
    """Copy ``init``'s weights into ``net`` (fine-tuning): every tensor of the same shape, and
    the candidate-feature layer's weights into its first columns when ``net`` takes more
    candidate features (the new columns zero, so ``net`` starts as ``init`` does). Returns the
    names of the tensors ``net`` keeps its own initialisation for; raises ValueError when a
    tensor is of another shape in any other way."""
    src, dst = init.state_dict(), net.state_dict()
    own = []
    for k, v in dst.items():
        w = src.get(k)
        if w is None:
            own.append(k)
        elif w.shape == v.shape:
            dst[k] = w.clone()
        elif k == "feat.0.weight" and w.shape[0] == v.shape[0] and w.shape[1] < v.shape[1]:
            dst[k] = torch.cat([w, torch.zeros(v.shape[0], v.shape[1] - w.shape[1])], 1)
        else:
            raise ValueError(f"{k}: {tuple(w.shape)} in the initial model, {tuple(v.shape)} here")
    net.load_state_dict(dst)
    return own


def save_model(directory, net: _PolicyNet, cfg: LearnedConfig, card: dict | None = None) -> Path:
    """``directory/model.pt`` (state dict) + ``config.json`` (configs and ``card``)."""
    return model_files.save_model(directory, net.state_dict(), cfg.to_json(), card)


def load_model(directory) -> tuple[_PolicyNet, LearnedConfig, dict]:
    """(net in eval mode, config, card) from :func:`save_model`'s directory; weights are read
    with ``torch.load(weights_only=True)``."""
    state, meta = model_files.read_model(directory)
    cfg = LearnedConfig.from_json(meta["config"])
    net = build_net(cfg.net)
    net.load_state_dict(state)
    net.eval()
    return net, cfg, meta.get("card", {})


class LearnedPolicy:
    """Global policy: the candidate the network ranks highest; None when there is none."""

    name = "learned"

    def __init__(self, net: _PolicyNet, cfg: LearnedConfig, seed: int = 0):
        self.net, self.cfg = net, cfg
        self.visited: list[tuple[float, float]] = []
        self.previous_goal: tuple[float, float] | None = None
        self.h = net.initial_state()
        self.rng = torch.Generator().manual_seed(seed)

    @classmethod
    def from_dir(cls, directory, seed: int = 0) -> LearnedPolicy:
        net, cfg, _ = load_model(directory)
        return cls(net, cfg, seed)

    def reset(self, seed: int) -> None:
        self.visited = []
        self.previous_goal = None
        self.h = self.net.initial_state()
        self.rng = torch.Generator().manual_seed(int(seed))

    def memory(self) -> dict:
        """The state between decisions, JSON-able: the ROIs sent, the previous goal (an input),
        the GRU's recurrent state and the sampling generator's state."""
        return {
            "visited": [list(v) for v in self.visited],
            "previous_goal": None if self.previous_goal is None else list(self.previous_goal),
            "h": self.h.detach().cpu().reshape(-1).tolist(),
            "rng": self.rng.get_state().tolist(),
        }

    def restore_memory(self, memory: dict) -> None:
        visited = float_rows(memory, "visited", 2)
        previous = optional_row(memory, "previous_goal", 2)
        h0 = self.net.initial_state()
        h = float_rows({"h": [memory.get("h")]}, "h", h0.numel())[0]
        rng = memory.get("rng")
        if not (isinstance(rng, list) and all(isinstance(b, int) and 0 <= b < 256 for b in rng)):
            raise ValueError("policy memory: 'rng' must be a list of bytes")
        gen = torch.Generator()
        try:
            gen.set_state(torch.tensor(rng, dtype=torch.uint8))
        except RuntimeError as exc:
            raise ValueError(f"policy memory: 'rng' is not a generator state: {exc}") from exc
        self.visited, self.previous_goal, self.rng = visited, previous, gen
        self.h = torch.tensor(h, dtype=h0.dtype).reshape(h0.shape)

    def prepare(self, obs: GlobalObservation) -> GlobalObservation:
        """The observation as the training environment gives it: the policy input and the
        quality map max-pooled by ``crop_pool`` (with its geometry). A full-resolution map (the
        ``global_policy`` node's, from /scanbot/quality_map) is pooled here; max-pooling the
        uint8 map equals pooling the float map (rounding is monotonic)."""
        if obs.policy_input is not None and obs.quality_cell_m is not None:
            return obs
        k, S = self.cfg.net.crop_pool, self.cfg.net.obs_cells
        q = obs.quality_map
        if q is None:
            raise ValueError("the learned policy needs the quality map (none in the observation)")
        grid = obs.occupancy
        if q.shape[1:] != grid.data.shape:
            raise ValueError(f"quality map {q.shape[1:]} and occupancy {grid.data.shape} differ")
        pooled = max_pool(q, k)
        return dataclasses.replace(
            obs, quality_map=pooled, policy_input=policy_input(obs, k, S),
            quality_origin_xy_m=grid.origin_xy_m, quality_cell_m=grid.resolution_m * k,
        )  # fmt: skip

    def scores(self, obs: GlobalObservation) -> tuple[Candidates, torch.Tensor, DecisionInput]:
        """(candidates, logits (K,), inputs) of this decision; advances the GRU state."""
        obs = self.prepare(obs)
        cands = find_candidates(obs, self.cfg.candidates, self.visited)
        di = decision_input(obs, cands, self.cfg.net, self.previous_goal)
        with torch.no_grad():
            logits, _, self.h = self.net(**batch_inputs([di]), h=self.h)
        return cands, logits[0], di

    def select(self, obs: GlobalObservation) -> RoiGoal | None:
        cands, logits, _ = self.scores(obs)
        if cands.count == 0:
            return None
        net = self.net
        if net.head == "gaussian":
            if self.cfg.deterministic:
                u = net.greedy(logits)
            else:
                std = logits[2:].exp()
                u = (logits[:2] + std * torch.randn(2, generator=self.rng)).numpy()
            xy = net.goal_xy(u, cands, obs)
            info = {"action": [float(v) for v in u], "candidates": cands.count}
            score = net.action_log_prob(logits, u)
        else:
            if self.cfg.deterministic:
                k = int(torch.argmax(logits))
            else:
                p = torch.softmax(logits, 0)
                k = int(torch.multinomial(p, 1, generator=self.rng))
            xy = net.goal_xy(k, cands, obs)
            info = {"index": k, "candidates": cands.count, **cands.info[k]}
            score = float(torch.softmax(logits, 0)[k])
        self.visited.append(xy)
        self.previous_goal = xy
        return RoiGoal(xy, self.name, score, info)
