"""Trajectory error metrics: ATE (after rigid alignment) and RPE over a fixed distance."""

from __future__ import annotations

import numpy as np


def align_rigid(est_xyz: np.ndarray, gt_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation R and translation t with gt ≈ R est + t (Umeyama, no scale)."""
    est, gt = np.asarray(est_xyz, np.float64), np.asarray(gt_xyz, np.float64)
    if est.shape != gt.shape or est.ndim != 2 or len(est) < 2:
        raise ValueError(
            f"trajectories: need equal (N ≥ 2, D) shapes, got {est.shape}, {gt.shape}"
        )
    me, mg = est.mean(axis=0), gt.mean(axis=0)
    U, _, Vt = np.linalg.svd((gt - mg).T @ (est - me))
    S = np.eye(est.shape[1])
    S[-1, -1] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ S @ Vt
    return R, mg - R @ me


def ate_rmse(est_T: np.ndarray, gt_T: np.ndarray, planar: bool = True) -> float:
    """Absolute trajectory error (m RMSE) of (N, 4, 4) poses after rigid alignment.

    ``planar``: align and compare x, y only (a ground robot; z is the camera mount).
    """
    d = 2 if planar else 3
    est, gt = np.asarray(est_T)[:, :d, 3], np.asarray(gt_T)[:, :d, 3]
    R, t = align_rigid(est, gt)
    err = gt - (est @ R.T + t)
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def path_length(T: np.ndarray) -> float:
    xyz = np.asarray(T)[:, :3, 3]
    return float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1)))


def rpe(est_T: np.ndarray, gt_T: np.ndarray, delta_m: float = 1.0) -> tuple[float, float]:
    """Relative pose error over segments of ``delta_m`` travelled (GT): (m RMSE, rad RMSE)."""
    est, gt = np.asarray(est_T), np.asarray(gt_T)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1))]
    j = np.searchsorted(s, s + delta_m)
    ok = j < len(s)
    te, re = [], []
    for i, k in zip(np.flatnonzero(ok), j[ok], strict=True):
        dg = np.linalg.inv(gt[i]) @ gt[k]
        de = np.linalg.inv(est[i]) @ est[k]
        e = np.linalg.inv(dg) @ de
        te.append(np.linalg.norm(e[:3, 3]))
        re.append(np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1, 1)))
    if not te:
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(np.square(te)))), float(np.sqrt(np.mean(np.square(re))))
