"""The learned local NBV policy: a 3D-CNN view scorer with a feasibility predictor and STOP.

Network (:class:`LocalNet`), per local step (inputs: :mod:`.local_tensors`):

- an **object encoder** (3 Conv3d k4 s2: L=32 → 4, then FC → ``hidden``) over each of the k
  object cubes, shared by both heads;
- a **region encoder** (Conv2d over the L'×L' floor grid), sampled bilinearly at each
  candidate's position;
- with ``patch_cells`` > 0, a **patch encoder** (3 Conv2d s2, FC → ``hidden``) over each
  candidate's own floor patch (:mod:`.local_tensors`), fed to both heads;
- per candidate: its features through an MLP, then
  - the **gain head**: log(1 + new object voxels) the view would add (supervised on the
    simulator's exact render of the view: the privileged teacher's quantity);
  - the **feasibility head** (object code + region code + candidate): P(the view is reachable
    for the footprint and sees its object), multi-label over the k·n_v candidates.

:class:`LearnedNbvPolicy` — the *masked actor with STOP*: the actor's score of a candidate is
its predicted gain per metre (gain / (travel + offset)), the distribution is restricted to the
candidates the feasibility mask keeps (the predictor at test time, the simulator's labels in
training) and renormalised, and STOP is chosen when no kept candidate is predicted to add
``min_gain_voxels``. Deterministic: the arg-max. This is the teacher's own decision rule with
its privileged quantities replaced by predictions (learning.md: learned per-candidate gain
scorers rival end-to-end RL); docs/local_policy.md says how it differs from the paper's PPO
actor and why.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from scanbot_common.core import model_files
from scanbot_common.core.policy_memory import float_rows
from scanbot_local_planner.core.greedy_nbv import GreedyNbvConfig, GreedyNbvPolicy
from scanbot_local_planner.core.interface import (
    Candidate,
    LocalObservation,
    NbvDecision,
    ObjectMapView,
)
from scanbot_local_planner.core.local_tensors import (
    CANDIDATE_FEATURES,
    OBJECT_CHANNELS,
    PATCH_CHANNELS,
    REGION_CHANNELS,
    LocalTensors,
    TensorConfig,
    build_tensors,
)


@dataclass(frozen=True)
class LocalNetConfig:
    width: int = 16
    hidden: int = 128
    num_features: int = len(CANDIDATE_FEATURES)
    grid_cells: int = 32
    region_cells: int = 64
    patch_cells: int = 0
    """Cells per side of the candidates' floor patches (0: no patch encoder, as models before
    it); must equal the tensors' ``patch_cells``."""

    def __post_init__(self):
        if min(self.width, self.hidden, self.num_features) < 1:
            raise ValueError("LocalNetConfig: sizes must be ≥ 1")
        if self.patch_cells < 0 or self.patch_cells % 8:
            raise ValueError(f"patch_cells: 0 or a multiple of 8, got {self.patch_cells}")


class LocalNet(nn.Module):
    """(gain log-voxels (B, K), feasibility logits (B, K)) for B steps of K = k·n_v views."""

    def __init__(self, cfg: LocalNetConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or LocalNetConfig()
        w, h = cfg.width, cfg.hidden
        self.object_enc = nn.Sequential(
            nn.Conv3d(OBJECT_CHANNELS, w, 4, 2, 1), nn.ReLU(),
            nn.Conv3d(w, 2 * w, 4, 2, 1), nn.ReLU(),
            nn.Conv3d(2 * w, 4 * w, 4, 2, 1), nn.ReLU(),
            nn.Flatten(), nn.Linear(4 * w * (cfg.grid_cells // 8) ** 3, h), nn.ReLU(),
        )  # fmt: skip
        self.region_enc = nn.Sequential(
            nn.Conv2d(REGION_CHANNELS, w, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(w, 2 * w, 3, 1, 1), nn.ReLU(),
        )  # fmt: skip
        self.cand_enc = nn.Sequential(nn.Linear(cfg.num_features, h), nn.ReLU())
        zp = 0
        if cfg.patch_cells:
            zp = h
            self.patch_enc = nn.Sequential(
                nn.Conv2d(PATCH_CHANNELS, w, 3, 2, 1), nn.ReLU(),
                nn.Conv2d(w, 2 * w, 3, 2, 1), nn.ReLU(),
                nn.Conv2d(2 * w, 2 * w, 3, 2, 1), nn.ReLU(),
                nn.Flatten(), nn.Linear(2 * w * (cfg.patch_cells // 8) ** 2, h), nn.ReLU(),
            )  # fmt: skip
        self.gain_head = nn.Sequential(nn.Linear(2 * h + zp, h), nn.ReLU(), nn.Linear(h, 1))
        self.feas_head = nn.Sequential(nn.Linear(2 * h + 2 * w + zp, h), nn.ReLU(),
                                       nn.Linear(h, 1))  # fmt: skip

    def forward(self, objects, region, cand, cand_uv, patch=None):
        """objects (B, k, 5, L, L, L), region (B, 3, L', L'), cand (B, K, F), cand_uv (B, K, 2),
        patch (B, K, 4, P, P) when the net has a patch encoder."""
        B, k = objects.shape[:2]
        K = cand.shape[1]
        if K % k:
            raise ValueError(f"{K} candidates are not a multiple of {k} objects")
        zo = self.object_enc(objects.flatten(0, 1)).view(B, k, -1)
        zo = zo.repeat_interleave(K // k, dim=1)  # candidate j belongs to object j // n_v
        zr = F.grid_sample(self.region_enc(region), cand_uv[:, :, None, :], align_corners=False)
        zr = zr[..., 0].transpose(1, 2)  # (B, K, 2w)
        zc = self.cand_enc(cand)
        extra = []
        if self.cfg.patch_cells:
            P = self.cfg.patch_cells
            if patch is None or tuple(patch.shape[2:]) != (PATCH_CHANNELS, P, P):
                got = None if patch is None else tuple(patch.shape)
                raise ValueError(f"this net needs patches (B, K, {PATCH_CHANNELS}, {P}, {P}), "
                                 f"got {got}")  # fmt: skip
            extra = [self.patch_enc(patch.flatten(0, 1)).view(B, K, -1)]
        gain = self.gain_head(torch.cat([zo, zc, *extra], -1))[..., 0]
        feas = self.feas_head(torch.cat([zo, zr, zc, *extra], -1))[..., 0]
        return gain, feas


def batch_tensors(items: list[LocalTensors]) -> dict[str, torch.Tensor]:
    out = {
        "objects": torch.from_numpy(np.stack([t.objects for t in items])),
        "region": torch.from_numpy(np.stack([t.region for t in items])),
        "cand": torch.from_numpy(np.stack([t.cand for t in items])),
        "cand_uv": torch.from_numpy(np.stack([t.cand_uv for t in items])),
    }
    if items and items[0].patch.size:
        out["patch"] = torch.from_numpy(np.stack([t.patch for t in items]))
    return out


# ---------------------------------------------------------------------- the policy


@dataclass(frozen=True)
class LearnedNbvConfig:
    net: LocalNetConfig = field(default_factory=LocalNetConfig)
    tensors: TensorConfig = field(default_factory=TensorConfig)
    greedy: GreedyNbvConfig = field(default_factory=GreedyNbvConfig)
    """The shared candidate generator's settings (objects, views, map checks)."""
    min_gain_voxels: float = 60.0
    """STOP when no kept candidate is predicted to add this many object voxels (2 cm)."""
    feasible_threshold: float = 0.5
    """A candidate is kept when P(feasible) ≥ this (the predictor's mask)."""
    distance_offset_m: float = 0.5
    """Score = predicted gain / (travel + offset), as the teacher's."""
    use_predictor: bool = True
    """False: the map checks of the greedy policy are the mask instead (the Fig. 18 ablation)."""

    def __post_init__(self):
        if self.net.patch_cells != self.tensors.patch_cells:
            raise ValueError(f"net.patch_cells {self.net.patch_cells} ≠ tensors.patch_cells "
                             f"{self.tensors.patch_cells}")  # fmt: skip
        if not (math.isfinite(self.min_gain_voxels) and self.min_gain_voxels >= 0):
            raise ValueError(f"min_gain_voxels: must be ≥ 0, got {self.min_gain_voxels}")
        if not 0 < self.feasible_threshold < 1:
            raise ValueError(f"feasible_threshold: in (0, 1), got {self.feasible_threshold}")
        if not (math.isfinite(self.distance_offset_m) and self.distance_offset_m > 0):
            raise ValueError(f"distance_offset_m: must be > 0, got {self.distance_offset_m}")

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> LearnedNbvConfig:
        rest = {k: v for k, v in d.items() if k not in ("net", "tensors", "greedy")}
        return cls(LocalNetConfig(**d["net"]), TensorConfig(**d["tensors"]),
                   GreedyNbvConfig(**d["greedy"]), **rest)  # fmt: skip


#: The shipped model (``scanbot train local run``; models/local_policy/README.md).
DEFAULT_MODEL_DIR = "models/local_policy"


def find_model_dir(path: str = "") -> Path:
    """``path`` if it exists (or is absolute), else the same relative path under the nearest
    parent of this file that has it; '' = :data:`DEFAULT_MODEL_DIR`."""
    return model_files.find_model_dir(path, DEFAULT_MODEL_DIR, __file__,
                                      "train one with `scanbot train local run` or pass its path")  # fmt: skip


def save_model(directory, net: LocalNet, cfg: LearnedNbvConfig, card: dict | None = None) -> Path:
    return model_files.save_model(directory, net.state_dict(), cfg.to_json(), card)


def load_model(directory) -> tuple[LocalNet, LearnedNbvConfig, dict]:
    """(net in eval mode, config, card); weights read with ``torch.load(weights_only=True)``."""
    state, meta = model_files.read_model(directory)
    cfg = LearnedNbvConfig.from_json(meta["config"])
    net = LocalNet(cfg.net)
    net.load_state_dict(state)
    net.eval()
    return net, cfg, meta.get("card", {})


def rounded_view(object_map) -> ObjectMapView:
    """The object map as the node receives it (float32 centres): both paths see one map."""
    n = object_map.size
    return ObjectMapView(
        np.asarray(object_map.centres(), np.float32).astype(np.float64).reshape(-1, 3),
        np.asarray(object_map.instance[:n], np.int64),
        np.asarray(object_map.quality[:n], np.float32),
    )


@dataclass(frozen=True)
class LocalStep:
    """One step's candidates, tensors and the network's outputs (for training and logs)."""

    tensors: LocalTensors
    candidates: object
    gain_voxels: np.ndarray
    p_feasible: np.ndarray


class LearnedNbvPolicy:
    """Local policy: the kept candidate of highest predicted gain per metre, or STOP."""

    name = "learned"

    def __init__(self, net: LocalNet, cfg: LearnedNbvConfig):
        self.net, self.cfg = net, cfg
        self.core = GreedyNbvPolicy(cfg.greedy)
        self.history: list[tuple[float, float, float]] = []

    @classmethod
    def from_dir(cls, directory) -> LearnedNbvPolicy:
        net, cfg, _ = load_model(directory)
        return cls(net, cfg)

    def reset(self, seed: int) -> None:
        del seed
        self.history = []
        self.core.reset(0)

    def memory(self) -> dict:
        """The state between decisions (the chosen views the observation stacks, and the
        greedy core's taken views), JSON-able, as :meth:`GreedyNbvPolicy.memory`."""
        return {"history": [list(v) for v in self.history], **self.core.memory()}

    def restore_memory(self, memory: dict) -> None:
        self.history = float_rows(memory, "history", 3)
        self.core.restore_memory(memory)

    def tensors(self, obs: LocalObservation) -> tuple[LocalTensors, object]:
        obs = LocalObservation(rounded_view(obs.object_map), obs.occupancy,
                               tuple(float(v) for v in obs.pose_xy_yaw),
                               tuple(float(v) for v in obs.roi_xy))  # fmt: skip
        cs = self.core.candidate_set(obs)
        g = self.cfg.greedy
        return build_tensors(obs, cs, g.k_objects, g.n_views, self.history, self.cfg.tensors,
                             g.robot_radius_m), cs  # fmt: skip

    def evaluate(self, obs: LocalObservation) -> LocalStep:
        t, cs = self.tensors(obs)
        with torch.no_grad():
            gain, feas = self.net(**batch_tensors([t]))
        return LocalStep(t, cs, np.expm1(gain[0].numpy().astype(np.float64)).clip(0),
                         torch.sigmoid(feas[0]).numpy().astype(np.float64))  # fmt: skip

    def choose(self, step: LocalStep, keep: np.ndarray) -> int | None:
        """Index of the chosen candidate among ``keep`` (bool (K,)), None = STOP."""
        t, c = step.tensors, self.cfg
        ok = keep & t.mask & (step.gain_voxels >= c.min_gain_voxels)
        if not ok.any():
            return None
        score = np.where(ok, step.gain_voxels / (t.travel_m + c.distance_offset_m), -np.inf)
        return int(np.argmax(score))

    def keep_mask(self, step: LocalStep) -> np.ndarray:
        cs = step.candidates
        n = cs.count
        keep = np.zeros(len(step.tensors.mask), bool)
        if self.cfg.use_predictor:
            keep[:n] = step.p_feasible[:n] >= self.cfg.feasible_threshold
        else:
            keep[:n] = [w == "" for w in cs.why_infeasible]
        return keep

    def select(self, obs: LocalObservation) -> NbvDecision:
        step = self.evaluate(obs)
        cs = step.candidates
        if cs.count == 0:
            return NbvDecision(None, info={"why": "no incomplete object near the ROI"})
        keep = self.keep_mask(step)
        j = self.choose(step, keep)
        cands = tuple(
            Candidate(
                tuple(float(v) for v in cs.pose[i]),
                int(cs.instance[i]),
                bool(keep[i]),
                float(step.gain_voxels[i]),
                float(step.gain_voxels[i] / (cs.travel_m[i] + self.cfg.distance_offset_m)),
                "" if keep[i] else "predicted infeasible",
            )  # fmt: skip
            for i in range(cs.count)
        )
        objs = tuple(int(o[0]) for o in cs.objects)
        if j is None:
            return NbvDecision(None, cands, objs, {"why": "no kept view is predicted to gain"})
        view = tuple(float(v) for v in cs.pose[j])
        self.history.append(view)
        self.core.taken.append(view)
        return NbvDecision(view, cands, objs, {
            "gain_voxels": float(step.gain_voxels[j]), "p_feasible": float(step.p_feasible[j]),
        })  # fmt: skip
