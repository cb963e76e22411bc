"""Evaluation metrics exactly as ``../shared/design/evaluation.md`` defines them.

- MC, 2D map completeness = |explored ∩ GT free| / |GT free| on the GT 5 cm grid (the
  numerator is masked by GT free, unlike the reference code, so MC ≤ 1).
- SC, 3D scene completeness = area-weighted share of GT surface samples whose nearest
  reconstructed point is within ε (5 cm; also 2.5 and 10 cm).
- OC, object completeness = share of the *observable* GT object voxels (2 cm) observed with
  the right instance within the valid sensing range (the object map only records in-range
  observations). Observable = seen from some reachable camera position at all
  (``ground_truth.observable_object_voxels``); GT and observed voxels are keyed just inside the
  surface the same way (``scanbot_common.core.voxel_keys``).
- OQ, object quality = OC weighted by the voxel's best q(v) over all observations.
- time = distance / 0.25 m/s + rotation / 0.5 rad/s.
- time-to-threshold: distance and time at which SC ≥ 0.7 and MC ≥ 0.6 first hold together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scanbot_common.core.grid import GridMap

SC_EPSILONS_M = (0.025, 0.05, 0.10)
LINEAR_SPEED_MPS = 0.25
ANGULAR_SPEED_RADPS = 0.5


def map_completeness(explored: GridMap, gt_free: GridMap) -> float:
    """MC. ``explored``: the online map (any cell ≠ −1 is explored), any origin/resolution.
    ``gt_free``: the GT grid (0 = free floor). Each GT free cell is looked up at its centre."""
    free_rc = np.argwhere(gt_free.data == 0)
    if len(free_rc) == 0:
        raise ValueError("gt_free: the ground-truth grid has no free cell")
    rc = explored.world_to_cell(gt_free.cell_to_world(free_rc))
    inside = explored.in_bounds(rc)
    seen = np.zeros(len(rc), bool)
    seen[inside] = explored.data[rc[inside, 0], rc[inside, 1]] != -1
    return float(seen.mean())


def scene_completeness(
    gt_points: np.ndarray,
    gt_weights_m2: np.ndarray,
    recon_points: np.ndarray,
    epsilons_m=SC_EPSILONS_M,
) -> dict[float, float]:
    """SC for each ε: Σ w·[nearest reconstructed point ≤ ε] / Σ w.

    ``gt_points`` (N, 3) and ``gt_weights_m2`` (N,) from the GT surface samples;
    ``recon_points`` (M, 3), the TSDF surface (or accumulated points in fast mode).
    """
    gt = np.asarray(gt_points, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(gt_weights_m2, dtype=np.float64).reshape(-1)
    if len(gt) != len(w) or len(gt) == 0:
        raise ValueError(
            f"gt_points/gt_weights_m2: need equal non-zero lengths, {len(gt)}/{len(w)}"
        )
    if not np.all(w >= 0) or w.sum() <= 0:
        raise ValueError("gt_weights_m2: must be non-negative with a positive sum")
    recon = np.asarray(recon_points, dtype=np.float64).reshape(-1, 3)
    recon = recon[np.isfinite(recon).all(axis=1)]
    if len(recon) == 0:
        return {float(e): 0.0 for e in epsilons_m}
    d, _ = cKDTree(recon).query(gt, k=1, distance_upper_bound=max(epsilons_m) * 1.0001, workers=-1)
    return {float(e): float(w[d <= e].sum() / w.sum()) for e in epsilons_m}


@dataclass(frozen=True)
class ObjectScores:
    oc: float
    oq: float
    per_instance_oc: dict[int, float]
    per_instance_oq: dict[int, float]


def voxel_keys(centres_m: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """(N, 3) voxel centres (lattice anchored at the origin) → (N, 3) int64 indices."""
    return np.floor(np.asarray(centres_m, dtype=np.float64) / voxel_size_m).astype(np.int64)


def object_scores(
    gt_centres_m: np.ndarray,
    gt_instance: np.ndarray,
    obs_centres_m: np.ndarray,
    obs_instance: np.ndarray,
    obs_quality: np.ndarray,
    voxel_size_m: float = 0.02,
    observable: np.ndarray | None = None,
) -> ObjectScores:
    """OC and OQ over the GT object voxels (only the ``observable`` ones, a (N,) bool mask,
    when given), and per instance.

    A GT voxel counts as observed when the object map holds the same voxel (same lattice cell)
    attributed to the same instance; OQ adds the voxel's best observation quality q ∈ [0, 1].
    An instance with no observable voxel is left out of the per-instance dicts.
    """
    return ObjectScorer(gt_centres_m, gt_instance, voxel_size_m, observable).score(
        obs_centres_m, obs_instance, obs_quality
    )


class ObjectScorer:
    """:func:`object_scores` with the GT side (voxel keys, the observable mask, the instance
    index) prepared once: an episode scores its object map against the same GT at every
    metric sample."""

    def __init__(self, gt_centres_m: np.ndarray, gt_instance: np.ndarray,
                 voxel_size_m: float = 0.02, observable: np.ndarray | None = None):  # fmt: skip
        gk = voxel_keys(gt_centres_m, voxel_size_m)
        gi = np.asarray(gt_instance, dtype=np.int64).reshape(-1)
        if len(gk) != len(gi) or len(gi) == 0:
            raise ValueError("gt_centres_m/gt_instance: need equal non-zero lengths")
        if observable is not None:
            keep = np.asarray(observable, bool).reshape(-1)
            if len(keep) != len(gi):
                raise ValueError(f"observable: {len(keep)} entries for {len(gi)} GT voxels")
            if not keep.any():
                raise ValueError("observable: no GT voxel is observable")
            gk, gi = gk[keep], gi[keep]
        self.voxel_size_m = voxel_size_m
        self.gi, self.gpk = gi, _pack(gk)
        self.insts, self.idx = np.unique(gi, return_inverse=True)
        self.count = np.bincount(self.idx, minlength=len(self.insts))

    def score(self, obs_centres_m: np.ndarray, obs_instance: np.ndarray,
              obs_quality: np.ndarray) -> ObjectScores:  # fmt: skip
        ok = np.asarray(obs_instance).reshape(-1)
        oq = np.asarray(obs_quality, dtype=np.float64).reshape(-1)
        oc_keys = (voxel_keys(obs_centres_m, self.voxel_size_m) if len(ok)
                   else np.zeros((0, 3), np.int64))  # fmt: skip
        if not (len(oc_keys) == len(ok) == len(oq)):
            raise ValueError("obs_*: need equal lengths")
        if len(oq) and (oq.min() < 0 or oq.max() > 1 + 1e-6):
            raise ValueError("obs_quality: must lie in [0, 1]")
        gpk, gi, opk = self.gpk, self.gi, _pack(oc_keys)
        order = np.argsort(opk, kind="stable")
        opk, ok_s, oq_s = opk[order], ok[order].astype(np.int64), oq[order]
        pos = np.minimum(np.searchsorted(opk, gpk), max(len(opk) - 1, 0))
        if len(opk):
            hit = (opk[pos] == gpk) & (ok_s[pos] == gi)
            q = np.where(hit, oq_s[pos], 0.0)
        else:
            hit, q = np.zeros(len(gpk), bool), np.zeros(len(gpk))
        # per instance in one pass (a mask per instance was O(instances × voxels) at every
        # metric sample: tenths of a second on an extra-large house)
        hits = np.bincount(self.idx, weights=hit, minlength=len(self.insts))
        qsum = np.bincount(self.idx, weights=q, minlength=len(self.insts))
        per_oc = {
            int(i): float(h / c) for i, h, c in zip(self.insts, hits, self.count, strict=True)
        }
        per_oq = {
            int(i): float(v / c) for i, v, c in zip(self.insts, qsum, self.count, strict=True)
        }
        return ObjectScores(float(hit.mean()), float(q.mean()), per_oc, per_oq)


_BITS = 21
_OFF = 1 << (_BITS - 1)


def _pack(ijk: np.ndarray) -> np.ndarray:
    """(N, 3) int voxel indices (|i| < 2²⁰) → (N,) unique int64 keys."""
    if np.abs(ijk).max(initial=0) >= _OFF:
        raise ValueError("voxel indices beyond ±2^20 voxels")
    v = ijk.astype(np.int64) + _OFF
    return (v[:, 0] << (2 * _BITS)) | (v[:, 1] << _BITS) | v[:, 2]


def travel_time_s(distance_m: float, rotation_rad: float) -> float:
    """The evaluation's time model: distance / 0.25 m/s + rotation / 0.5 rad/s."""
    if distance_m < 0 or rotation_rad < 0:
        raise ValueError("distance_m and rotation_rad must be ≥ 0")
    return distance_m / LINEAR_SPEED_MPS + rotation_rad / ANGULAR_SPEED_RADPS


def time_to_threshold(
    distance_m, time_s, sc, mc, sc_threshold: float = 0.7, mc_threshold: float = 0.6
) -> tuple[float, float]:
    """(distance, time) at the first sample where SC ≥ 0.7 and MC ≥ 0.6; (nan, nan) if never."""
    d, t = np.asarray(distance_m, float), np.asarray(time_s, float)
    ok = (np.asarray(sc, float) >= sc_threshold) & (np.asarray(mc, float) >= mc_threshold)
    if not ok.any():
        return math.nan, math.nan
    i = int(np.argmax(ok))
    return float(d[i]), float(t[i])


def area_under_curve(distance_m, values, budget_m: float) -> float:
    """Normalised area under a metric's curve: its mean over x ∈ [0, budget] (x = distance or
    time), the curve step-held between samples and after the last one, 0 before the first.
    The curve is sampled at ≤ 1 m (``EpisodeConfig.metrics_every_m``); the integral uses a
    grid of 1001 points, i.e. budget/1000 resolution."""
    if not budget_m > 0:
        raise ValueError(f"budget_m: must be > 0, got {budget_m}")
    d = np.asarray(distance_m, float)
    v = np.asarray(values, float)
    if len(d) == 0:
        return 0.0
    if np.any(np.diff(d) < 0):
        raise ValueError("distance_m: must be non-decreasing")
    grid = np.linspace(0.0, budget_m, 1001)
    idx = np.searchsorted(d, grid, side="right") - 1
    held = np.where(idx >= 0, v[np.clip(idx, 0, None)], 0.0)
    return float(np.trapezoid(held, grid) / budget_m)
