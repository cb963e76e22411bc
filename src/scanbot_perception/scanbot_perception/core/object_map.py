"""Instance-labelled object map: observed 2 cm surface voxels with their best observation.

For each voxel the map keeps the observation with the highest quality
q = exp(−ψ²/(η²ψ_t)) · exp(−(d − d_best)²/(η² d_max)) (evaluation.md, OQ), where d is the
camera→point range and ψ the angle between the surface normal and the ray back to the camera.
The voxel's instance is that of its best observation. This is the input of the local policy's
voxel grids and of the OC/OQ metrics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanbot_common.core.voxel_keys import inset_along_ray, surface_voxel_index
from scanbot_perception.config import ObjectMapConfig
from scanbot_perception.core.cloud import transform_points

_BITS = 21
_OFF = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


def pack_keys(ijk: np.ndarray) -> np.ndarray:
    """(N, 3) int voxel indices (|i| < 2^20) → (N,) int64 keys."""
    ijk = np.asarray(ijk, dtype=np.int64) + _OFF
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    keys = np.asarray(keys, dtype=np.int64)
    return (
        np.stack([(keys >> (2 * _BITS)) & _MASK, (keys >> _BITS) & _MASK, keys & _MASK], axis=1)
        - _OFF
    )


def observation_quality(
    distance_m: np.ndarray, angle_rad: np.ndarray, cfg: ObjectMapConfig
) -> np.ndarray:
    """q(v) of evaluation.md for ranges d (metres) and incidence angles ψ (radians)."""
    eta2 = cfg.eta**2
    return (
        np.exp(-(np.asarray(angle_rad) ** 2) / (eta2 * cfg.psi_t_rad))
        * np.exp(
            -((np.asarray(distance_m) - cfg.best_distance_m) ** 2) / (eta2 * cfg.max_distance_m)
        )
    ).astype(np.float32)


@dataclass(frozen=True)
class ObjectVoxels:
    """The voxels of one instance: ``centres`` (M, 3) metres (map frame), best ``distance_m``,
    ``angle_rad`` and ``quality`` (M,), and how often each was seen (``hits``)."""

    centres: np.ndarray
    distance_m: np.ndarray
    angle_rad: np.ndarray
    quality: np.ndarray
    hits: np.ndarray


class ObjectMap:
    """Growable arrays indexed by a dict of voxel keys; an update is O(points in the frame)."""

    def __init__(self, cfg: ObjectMapConfig, initial_capacity: int = 1 << 14):
        self.cfg = cfg
        self._index: dict[int, int] = {}
        self.size = 0
        cap = int(initial_capacity)
        self.keys = np.zeros(cap, np.int64)
        self.instance = np.zeros(cap, np.int64)
        self.distance_m = np.zeros(cap, np.float32)
        self.angle_rad = np.zeros(cap, np.float32)
        self.quality = np.zeros(cap, np.float32)
        self.hits = np.zeros(cap, np.int32)

    def clear(self) -> None:
        """Every voxel dropped, in place (re-integration after a loop closure)."""
        self.__init__(self.cfg)

    def __len__(self) -> int:
        return self.size

    def _grow(self, need: int) -> None:
        cap = len(self.keys)
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ("keys", "instance", "distance_m", "angle_rad", "quality", "hits"):
            old = getattr(self, name)
            arr = np.zeros(new, old.dtype)
            arr[: self.size] = old[: self.size]
            setattr(self, name, arr)

    def frame_voxels(
        self,
        points_cam: np.ndarray,
        normals_cam: np.ndarray,
        instance: np.ndarray,
        T_map_camera: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """The voxels one frame touches, best observation each: (keys, quality, distance,
        angle, instance, hits) (M,) arrays sorted by key; the map is not changed. Arguments
        as :meth:`update`."""
        cfg = self.cfg
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        n = np.asarray(normals_cam, dtype=np.float64).reshape(-1, 3)
        inst = np.asarray(instance, dtype=np.int64).reshape(-1)
        if not (len(p) == len(n) == len(inst)):
            raise ValueError(f"points/normals/instance: lengths {len(p)}, {len(n)}, {len(inst)}")
        d = np.linalg.norm(p, axis=1)
        ok = (
            (inst > 0)
            & np.isfinite(d)
            & np.isfinite(n).all(axis=1)
            & (d > cfg.min_range_m)
            & (d < cfg.max_range_m)
        )
        p, n, inst, d = p[ok], n[ok], inst[ok], d[ok]
        cos = np.abs(np.sum(n * (-p / d[:, None]), axis=1))
        psi = np.arccos(np.clip(cos, 0.0, 1.0))
        q = observation_quality(d, psi, cfg)
        # keyed just inside the surface, as the ground truth is (scanbot_common voxel_keys)
        world = transform_points(T_map_camera, inset_along_ray(p))
        keys = pack_keys(surface_voxel_index(world, cfg.voxel_size_m))
        # best observation per voxel within the frame: sort by key, then by quality descending
        order = np.lexsort((-q, keys))
        keys, q, d, psi, inst = keys[order], q[order], d[order], psi[order], inst[order]
        first = np.ones(len(keys), bool)
        first[1:] = keys[1:] != keys[:-1]
        counts = np.diff(np.flatnonzero(np.r_[first, True]))
        return keys[first], q[first], d[first], psi[first], inst[first], counts

    def is_new(self, keys: np.ndarray) -> np.ndarray:
        """(M,) bool: which voxel keys the map does not hold yet."""
        get = self._index.get
        return np.fromiter((get(k, -1) < 0 for k in np.asarray(keys).tolist()), dtype=bool,
                           count=len(keys))  # fmt: skip

    def update(
        self,
        points_cam: np.ndarray,
        normals_cam: np.ndarray,
        instance: np.ndarray,
        T_map_camera: np.ndarray,
    ) -> int:
        """Add the labelled points of one frame; returns the number of voxels touched.

        ``points_cam``: (N, 3) metres in the camera frame; ``normals_cam``: (N, 3) unit normals
        (NaN = unknown: the point is skipped); ``instance``: (N,) ids, 0 = none (skipped).
        """
        keys, q, d, psi, inst, counts = self.frame_voxels(
            points_cam, normals_cam, instance, T_map_camera
        )
        if not len(keys):
            return 0
        rows = np.fromiter(
            (self._index.get(k, -1) for k in keys.tolist()), dtype=np.int64, count=len(keys)
        )
        new = rows < 0
        n_new = int(new.sum())
        if n_new:
            self._grow(self.size + n_new)
            rows[new] = np.arange(self.size, self.size + n_new)
            self._index.update(zip(keys[new].tolist(), rows[new].tolist(), strict=True))
            self.keys[rows[new]] = keys[new]
            self.quality[rows[new]] = -1.0
            self.size += n_new
        better = q > self.quality[rows]
        r = rows[better]
        self.quality[r] = q[better]
        self.distance_m[r] = d[better]
        self.angle_rad[r] = psi[better]
        self.instance[r] = inst[better]
        self.hits[rows] += counts.astype(np.int32)
        return len(keys)

    # ------------------------------------------------------------------ queries

    def instances(self) -> np.ndarray:
        """Sorted ids of the instances with at least one voxel."""
        return np.unique(self.instance[: self.size])

    _FIELDS = ("keys", "instance", "distance_m", "angle_rad", "quality", "hits")

    def state(self) -> dict[str, np.ndarray]:
        """The map's arrays (its voxels only), for a checkpoint; ``from_state`` rebuilds it."""
        return {f"object_{n}": getattr(self, n)[: self.size].copy() for n in self._FIELDS}

    @classmethod
    def from_state(cls, cfg: ObjectMapConfig, state) -> ObjectMap:
        arrays = {n: np.asarray(state[f"object_{n}"]) for n in cls._FIELDS}
        size = len(arrays["keys"])
        if any(len(a) != size for a in arrays.values()):
            raise ValueError("object map state: arrays of different lengths")
        m = cls(cfg, initial_capacity=max(size, 1 << 14))
        for n, a in arrays.items():
            getattr(m, n)[:size] = a
        m.size = size
        m._index = {int(k): i for i, k in enumerate(arrays["keys"].tolist())}
        if len(m._index) != size:
            raise ValueError("object map state: repeated voxel keys")
        return m

    def centres(self) -> np.ndarray:
        """(M, 3) float64 voxel centres of every voxel (map frame, metres)."""
        return (unpack_keys(self.keys[: self.size]) + 0.5) * self.cfg.voxel_size_m

    def voxels(self, instance_id: int) -> ObjectVoxels:
        sel = np.flatnonzero(self.instance[: self.size] == int(instance_id))
        return ObjectVoxels(
            (unpack_keys(self.keys[sel]) + 0.5) * self.cfg.voxel_size_m,
            self.distance_m[sel].copy(),
            self.angle_rad[sel].copy(),
            self.quality[sel].copy(),
            self.hits[sel].copy(),
        )

    def summary(self) -> dict[int, dict[str, float]]:
        """Per instance: voxel count and mean best quality."""
        out = {}
        inst = self.instance[: self.size]
        for i in self.instances().tolist():
            sel = inst == i
            out[int(i)] = {
                "voxels": int(sel.sum()),
                "mean_quality": float(self.quality[: self.size][sel].mean()),
            }
        return out
