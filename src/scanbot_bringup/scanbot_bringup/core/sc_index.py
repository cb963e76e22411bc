"""Scene completeness straight from the TSDF voxels: the exact SC of
:func:`metrics.scene_completeness` on :meth:`TSDFFusion.surface_points`, without building the
point cloud or a k-d tree (what makes sampling the metrics every metre affordable).

The TSDF surface is Open3D's ``extract_point_cloud``: for every voxel o whose weight exceeds
the threshold and each axis i, if the next voxel along +i exists (its block allocated) with a
weight above the threshold and a TSDF of the opposite sign, the point
``voxel_size · (index(o) + ratio · e_i)``, ratio = −tsdf_o / (tsdf_i − tsdf_o) (Open3D 0.20,
``VoxelBlockGridImpl.h``, ExtractPointCloud). The kernel visits the same voxels, computes the
same points and, instead of storing them, marks the GT samples within ε of each (the samples
binned on a 2D grid of cells ε_max wide). Measured equal to the extraction + k-d tree path
(``test_sc_index.py``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from scanbot_perception.core.tsdf import voxel_at


@nb.njit(cache=True)
def _min_dist(tsdf, weight, keys, active, res, vs, thr, lut, lut_off, lut_shape,
              pts, cell_start, order, zs, g_ox, g_oy, g_cell, gw, gh, cap, out):  # fmt: skip
    n_blocks = len(active)
    for b in range(n_blocks):
        buf = active[b]
        kx, ky, kz = keys[b, 0], keys[b, 1], keys[b, 2]
        for zv in range(res):
            for yv in range(res):
                for xv in range(res):
                    w_o = weight[buf, zv, yv, xv]
                    if w_o <= thr:
                        continue
                    t_o = tsdf[buf, zv, yv, xv]
                    for i in range(3):
                        t_i, w_i = voxel_at(tsdf, weight, lut, lut_off, lut_shape, res, kx, ky, kz,
                                          buf, xv + (i == 0), yv + (i == 1), zv + (i == 2))  # fmt: skip
                        if not (w_i > thr and t_i * t_o < 0):
                            continue
                        ratio = (0.0 - t_o) / (t_i - t_o)
                        px = vs * (kx * res + xv + ratio * (i == 0))
                        py = vs * (ky * res + yv + ratio * (i == 1))
                        pz = vs * (kz * res + zv + ratio * (i == 2))
                        cx = int(np.floor((px - g_ox) / g_cell))
                        cy = int(np.floor((py - g_oy) / g_cell))
                        for yy in range(max(cy - 1, 0), min(cy + 2, gh)):
                            for xx in range(max(cx - 1, 0), min(cx + 2, gw)):
                                c = yy * gw + xx
                                lo, hi = cell_start[c], cell_start[c + 1]
                                # samples of a cell are sorted by z: start at pz − cap
                                while lo < hi:
                                    mid = (lo + hi) // 2
                                    if zs[mid] < pz - cap:
                                        lo = mid + 1
                                    else:
                                        hi = mid
                                for q in range(lo, cell_start[c + 1]):
                                    if zs[q] > pz + cap:
                                        break
                                    j = order[q]
                                    dx = pts[j, 0] - px
                                    dy = pts[j, 1] - py
                                    dz = pts[j, 2] - pz
                                    d2 = dx * dx + dy * dy + dz * dz
                                    if d2 < out[j]:
                                        out[j] = d2


_OFF, _M = 1 << 20, 1 << 21  # block coordinates within ±2^20 blocks packed in one int64


def _codes(keys: np.ndarray) -> np.ndarray:
    k = np.asarray(keys, np.int64).reshape(-1, 3) + _OFF
    return (k[:, 0] * _M + k[:, 1]) * _M + k[:, 2]


def _decode(codes: np.ndarray) -> np.ndarray:
    z = codes % _M
    y = (codes // _M) % _M
    x = codes // (_M * _M)
    return np.stack([x, y, z], axis=1) - _OFF


def _offset_codes(offsets) -> np.ndarray:
    o = np.asarray(offsets, np.int64)
    return (o[:, 0] * _M + o[:, 1]) * _M + o[:, 2]


_UNIT_BACK = _offset_codes([[0, 0, 0], [-1, 0, 0], [0, -1, 0], [0, 0, -1]])
_NEIGHBOURS = _offset_codes(
    [[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)]
)


def _dilate(codes: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """The unique codes of every block ``codes`` + each offset (offsets in code space)."""
    return np.unique((codes[:, None] + offsets[None, :]).reshape(-1))


class SurfaceCoverage:
    """GT surface samples binned once; :meth:`nearest` gives each sample's distance to the
    nearest TSDF surface point (inf beyond ``max_eps_m``)."""

    def __init__(self, gt_points: np.ndarray, max_eps_m: float = 0.1):
        p = np.ascontiguousarray(np.asarray(gt_points, np.float64).reshape(-1, 3))
        if len(p) == 0 or not np.isfinite(p).all():
            raise ValueError("gt_points: need a non-empty finite (N, 3) array")
        if not (np.isfinite(max_eps_m) and max_eps_m > 0):
            raise ValueError(f"max_eps_m: must be > 0, got {max_eps_m}")
        self.points, self.max_eps_m = p, float(max_eps_m)
        self.cell = self.max_eps_m * 1.0001
        self.ox, self.oy = p[:, 0].min() - self.cell, p[:, 1].min() - self.cell
        self.gw = int(np.ceil((p[:, 0].max() - self.ox) / self.cell)) + 2
        self.gh = int(np.ceil((p[:, 1].max() - self.oy) / self.cell)) + 2
        c = (np.floor((p[:, 1] - self.oy) / self.cell).astype(np.int64) * self.gw
             + np.floor((p[:, 0] - self.ox) / self.cell).astype(np.int64))  # fmt: skip
        # by cell, then by height (the kernel searches each cell's z range)
        self.order = np.lexsort((p[:, 2], c)).astype(np.int64)
        self.zs = np.ascontiguousarray(p[self.order, 2])
        self.cell_start = np.searchsorted(c[self.order], np.arange(self.gw * self.gh + 1))
        self.cell_start = self.cell_start.astype(np.int64)
        self._cache = None  # (grid uid, block size, frames, squared distances) of the last call
        self._blocks = None  # (block size, sorted block codes of the samples, their order)

    def nearest(self, tsdf_fusion, full: bool = False) -> np.ndarray:
        """(N,) distance (m) from each GT sample to the TSDF surface of ``tsdf_fusion``
        (a :class:`scanbot_perception.core.tsdf.TSDFFusion`), inf when farther than
        ``max_eps_m`` or when nothing was integrated.

        Incremental: the squared distances of the last call on the same grid are kept, and
        only the samples near the blocks integrated since
        (:meth:`~scanbot_perception.core.tsdf.TSDFFusion.blocks_changed_since`) are computed
        again — from scratch, over the surface of the blocks around them — so the result is
        exactly that of a full pass (``full=True``; a test compares them frame by frame).
        Sampling the metrics every metre of an extra-large house visited every voxel of the
        whole map each time: 77 % of an episode's CPU (bench/bench_sc_index.py)."""
        if tsdf_fusion.frames == 0:
            return np.full(len(self.points), np.inf)
        tsdf, weight, keys, active = tsdf_fusion.voxel_arrays()
        if len(active) == 0:
            return np.full(len(self.points), np.inf)
        cfg = tsdf_fusion.cfg
        res, vs = int(cfg.block_resolution), float(cfg.voxel_size_m)
        lo = keys.min(0)
        shape = keys.max(0) - lo + 1
        lut = np.full(tuple(shape), -1, np.int64)
        lut[tuple((keys - lo).T)] = active
        far = self.cell * self.cell * 4.0  # squared "far" marker, above cap²
        block_m = res * vs
        c = self._cache
        if (full or c is None or c[0] != tsdf_fusion.uid or c[1] != block_m
                or c[2] > tsdf_fusion.frames or block_m <= self.max_eps_m):  # fmt: skip
            d2 = np.full(len(self.points), far)
            src_keys, src_bufs = keys, active
        else:
            d2 = c[3]
            changed = tsdf_fusion.blocks_changed_since(c[2])
            if len(changed) == 0:
                return self._finish(d2)
            # a crossing between a voxel and its +x/+y/+z neighbour belongs to the voxel's
            # block: the points of a changed block's -x/-y/-z neighbours change too
            moved = _dilate(_codes(changed), _UNIT_BACK)
            # samples within max_eps_m (< a block) of those points lie in them or next to them
            near = _dilate(moved, _NEIGHBOURS)
            d2[self._samples_in(near, block_m)] = far
            # ... and the points within max_eps_m of those samples, in the blocks next to them
            src = _decode(_dilate(near, _NEIGHBOURS)) - lo
            inside = ((src >= 0) & (src < shape)).all(axis=1)
            src = src[inside]
            bufs = lut[tuple(src.T)]
            ok = bufs >= 0
            src_keys = np.ascontiguousarray(src[ok] + lo, np.int64)
            src_bufs = np.ascontiguousarray(bufs[ok], np.int64)
        _min_dist(tsdf, weight, src_keys, src_bufs, res, vs, float(cfg.weight_threshold), lut,
                  lo, np.asarray(shape, np.int64), self.points, self.cell_start, self.order,
                  self.zs, self.ox, self.oy, self.cell, self.gw, self.gh, self.max_eps_m,
                  d2)  # fmt: skip
        self._cache = (tsdf_fusion.uid, block_m, tsdf_fusion.frames, d2)
        return self._finish(d2)

    def _finish(self, d2: np.ndarray) -> np.ndarray:
        cap2 = self.max_eps_m * self.max_eps_m
        return np.where(d2 < cap2, np.sqrt(np.minimum(d2, cap2)), np.inf)

    def _samples_in(self, block_codes: np.ndarray, block_m: float) -> np.ndarray:
        """Indices of the GT samples whose block (``block_m`` cubes) is one of ``block_codes``."""
        if self._blocks is None or self._blocks[0] != block_m:
            codes = _codes(np.floor(self.points / block_m).astype(np.int64))
            order = np.argsort(codes, kind="stable")
            self._blocks = (block_m, codes[order], order)
        _, sorted_codes, order = self._blocks
        a = np.searchsorted(sorted_codes, block_codes, "left")
        b = np.searchsorted(sorted_codes, block_codes, "right")
        n = b - a
        if n.sum() == 0:
            return np.zeros(0, np.int64)
        starts = np.repeat(a - np.cumsum(n) + n, n)  # a run a..b-1 per block, concatenated
        return order[starts + np.arange(n.sum())]

    def completeness(self, tsdf_fusion, weights_m2: np.ndarray, epsilons_m) -> dict[float, float]:
        """SC for each ε (≤ ``max_eps_m``): Σ w·[distance ≤ ε] / Σ w."""
        w = np.asarray(weights_m2, np.float64).reshape(-1)
        if len(w) != len(self.points) or not (np.all(w >= 0) and w.sum() > 0):
            raise ValueError("weights_m2: one non-negative weight per sample, positive sum")
        if max(epsilons_m) > self.max_eps_m + 1e-12:
            raise ValueError(f"epsilons_m: above max_eps_m {self.max_eps_m}")
        d = self.nearest(tsdf_fusion)
        return {float(e): float(w[d <= e].sum() / w.sum()) for e in epsilons_m}
