"""TSDF fusion with Open3D 0.20's tensor VoxelBlockGrid on the CPU; surface, mesh and PLY export.

Open3D's ``integrate`` and ``compute_unique_block_coordinates`` take the *extrinsic*, which is
world→camera (``T_camera_map``), the inverse of the camera pose ``T_map_camera`` our callers
pass. :meth:`TSDFFusion.integrate` does the inversion in one place.
"""

from __future__ import annotations

import itertools
import zlib
from pathlib import Path

import numba as nb
import numpy as np
import open3d as o3d
import open3d.core as o3c
from scipy.spatial import cKDTree

from scanbot_common.core import transforms
from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import TSDFConfig
from scanbot_perception.core.cloud import check_depth

UNLABELLED_RGB = (0.6, 0.6, 0.6)
_UIDS = itertools.count()


def label_colour(label: int) -> tuple[float, float, float]:
    """A stable, well-spread RGB in [0, 1] for an id (0 = grey)."""
    if label <= 0:
        return UNLABELLED_RGB
    h = zlib.crc32(int(label).to_bytes(8, "little", signed=True))
    rgb = np.array([(h >> 16) & 255, (h >> 8) & 255, h & 255], dtype=np.float64) / 255.0
    return tuple(0.2 + 0.8 * rgb)


@nb.njit(cache=True)
def voxel_at(tsdf, weight, lut, lut_off, lut_shape, res, kx, ky, kz, buf, x, y, z):
    """(tsdf, weight) of voxel (x, y, z) of block (kx, ky, kz) (stored at ``buf``), the
    coordinates allowed one step outside the block; weight −1 when that block is absent."""
    if 0 <= x < res and 0 <= y < res and 0 <= z < res:
        return tsdf[buf, z, y, x], weight[buf, z, y, x]
    bx, by, bz = (
        kx + (x // res) - lut_off[0],
        ky + (y // res) - lut_off[1],
        kz + (z // res) - lut_off[2],
    )
    if not (0 <= bx < lut_shape[0] and 0 <= by < lut_shape[1] and 0 <= bz < lut_shape[2]):
        return 0.0, -1.0
    nbuf = lut[bx, by, bz]
    if nbuf < 0:
        return 0.0, -1.0
    x, y, z = x % res, y % res, z % res
    return tsdf[nbuf, z, y, x], weight[nbuf, z, y, x]


@nb.njit(cache=True)
def _surface_of_blocks(tsdf, weight, keys, bufs, lut, lut_off, lut_shape, res, vs, thr,
                       out_p, out_n, out_b):  # fmt: skip
    """Open3D's ``extract_point_cloud`` points (see scanbot_bringup.core.sc_index) of the
    blocks ``keys``/``bufs`` with TSDF-gradient normals at the crossing's voxel; the count."""
    n = 0
    cap = len(out_p)
    for b in range(len(bufs)):
        buf = bufs[b]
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
                        if n == cap:
                            return n
                        ratio = (0.0 - t_o) / (t_i - t_o)
                        out_p[n, 0] = vs * (kx * res + xv + ratio * (i == 0))
                        out_p[n, 1] = vs * (ky * res + yv + ratio * (i == 1))
                        out_p[n, 2] = vs * (kz * res + zv + ratio * (i == 2))
                        g0 = g1 = g2 = 0.0
                        for a in range(3):
                            tp, wp = voxel_at(tsdf, weight, lut, lut_off, lut_shape, res, kx, ky, kz,
                                            buf, xv + (a == 0), yv + (a == 1), zv + (a == 2))  # fmt: skip
                            tm, wm = voxel_at(tsdf, weight, lut, lut_off, lut_shape, res, kx, ky, kz,
                                            buf, xv - (a == 0), yv - (a == 1), zv - (a == 2))  # fmt: skip
                            if wp > 0 and wm > 0:
                                d = 0.5 * (tp - tm)
                            elif wp > 0:
                                d = tp - t_o
                            elif wm > 0:
                                d = t_o - tm
                            else:
                                d = 0.0
                            if a == 0:
                                g0 = d
                            elif a == 1:
                                g1 = d
                            else:
                                g2 = d
                        norm = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                        if norm > 0:
                            out_n[n, 0], out_n[n, 1], out_n[n, 2] = g0 / norm, g1 / norm, g2 / norm
                        else:
                            out_n[n, 0] = out_n[n, 1] = out_n[n, 2] = np.nan
                        out_b[n] = b
                        n += 1
    return n


class TSDFFusion:
    """A depth-only TSDF (tsdf + weight per voxel) with a preallocated block hash map."""

    def __init__(self, cfg: TSDFConfig):
        self.cfg = cfg
        self.device = o3c.Device("CPU:0")
        self.vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3c.float32, o3c.float32),
            attr_channels=((1), (1)),
            voxel_size=cfg.voxel_size_m,
            block_resolution=cfg.block_resolution,
            block_count=cfg.block_count,
            device=self.device,
        )
        self.frames = 0
        self.uid = next(_UIDS)  # tells one grid from another (a restored one is new)
        #: keep the keys of integrated blocks for take_touched_blocks (frame-to-model
        #: tracking turns it on; off, nothing accumulates)
        self.record_touched = False
        self._touched: list[np.ndarray] = []
        #: per hashmap buffer index, the frame count right after the block's last integration
        #: (:meth:`blocks_changed_since`; a rehash moves the buffers: then every block counts
        #: as changed)
        self._gen = np.zeros(0, np.int64)
        self._intr_key = None
        self._intr_tensor = None

    def clear(self) -> None:
        """Empty the grid in place (a new ``uid``: whoever caches its surface re-reads it), for
        re-integration after a loop closure; the object stays the one everyone holds."""
        record = self.record_touched
        self.__init__(self.cfg)
        self.record_touched = record

    @property
    def blocks_used(self) -> int:
        return int(self.vbg.hashmap().size())

    @property
    def capacity_used(self) -> float:
        """Share of the preallocated blocks in use (above 1 Open3D has rehashed)."""
        return self.blocks_used / self.cfg.block_count

    def _intrinsic(self, intr: CameraIntrinsics) -> o3c.Tensor:
        key = (intr.fx, intr.fy, intr.cx, intr.cy)
        if key != self._intr_key:
            self._intr_key = key
            # Open3D's integration reads the pixel of a voxel's projection (u, v) by truncation,
            # (int)u, not by rounding: with the true principal point every voxel reads the
            # depth of the pixel up to one to its left / above, and the surface lands half a
            # pixel off (0.45° at 128 px over 90°: a yaw every registration inherited, 1–3 cm
            # of wall). Shifting the principal point by +0.5 px makes (int)(u + 0.5) the
            # nearest pixel; test_fusion.py pins it (a cross of valid pixels is centred).
            K = intr.K.copy()
            K[0, 2] += 0.5
            K[1, 2] += 0.5
            self._intr_tensor = o3c.Tensor(K, o3c.float64)
        return self._intr_tensor

    def integrate(
        self, depth_m: np.ndarray, intr: CameraIntrinsics, T_map_camera: np.ndarray
    ) -> int:
        """Fuse one (H, W) depth frame (metres, NaN invalid) seen from pose ``T_map_camera``
        (camera optical frame → map). Returns the number of blocks touched."""
        depth = check_depth(depth_m, intr)
        T_map_camera = transforms.check_transform(T_map_camera, "T_map_camera")
        cfg = self.cfg
        # only returns Open3D will integrate: a frame with none (a far open space, every pixel
        # at or beyond max_depth_m) made Open3D raise "No block is touched" — found by fuzzing
        inside = np.isfinite(depth) & (depth > 0) & (depth < cfg.max_depth_m)
        depth = np.where(inside, depth, 0.0).astype(np.float32)
        if not depth.any():
            return 0
        img = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(depth)))
        K = self._intrinsic(intr)
        # Open3D wants the extrinsic world→camera: T_camera_map = inverse of the camera pose.
        extrinsic = o3c.Tensor(transforms.invert(T_map_camera), o3c.float64)
        try:
            blocks = self.vbg.compute_unique_block_coordinates(
                img, K, extrinsic, 1.0, cfg.max_depth_m, cfg.trunc_voxel_multiplier
            )
        except RuntimeError as exc:
            if "No block is touched" in str(exc):
                return 0
            raise
        if blocks.shape[0] == 0:
            return 0
        self.vbg.integrate(
            blocks, img, K, extrinsic, 1.0, cfg.max_depth_m, cfg.trunc_voxel_multiplier
        )
        self.frames += 1
        hm = self.vbg.hashmap()
        capacity = int(hm.capacity())
        if capacity != len(self._gen):  # the first frame, or a rehash moved the buffers
            self._gen = np.full(capacity, self.frames, np.int64)
        else:
            buf, found = hm.find(blocks)
            self._gen[buf.numpy().astype(np.int64)[found.numpy()]] = self.frames
        if self.record_touched:
            self._touched.append(blocks.numpy().astype(np.int64))
        return int(blocks.shape[0])

    def blocks_changed_since(self, frames: int) -> np.ndarray:
        """(K, 3) int64 keys of the allocated blocks whose voxels changed after the grid had
        integrated ``frames`` frames (every allocated block for ``frames`` < 0; a rehash of
        the block hashmap, or a restored grid, reports every block). For readers that keep
        their own state per grid (:class:`scanbot_bringup.core.sc_index.SurfaceCoverage`);
        unlike :meth:`take_touched_blocks` any number of readers can ask."""
        hm = self.vbg.hashmap()
        active = hm.active_buf_indices().numpy().astype(np.int64)
        if len(self._gen) != int(hm.capacity()):  # not integrated since it was loaded
            self._gen = np.full(int(hm.capacity()), self.frames, np.int64)
        sel = active[self._gen[active] > frames]
        return hm.key_tensor().numpy()[sel].astype(np.int64).reshape(-1, 3)

    def save(self, path) -> None:
        """The voxel block grid as Open3D's ``.npz`` (``load`` restores it)."""
        self.vbg.save(str(path))

    @classmethod
    def load(cls, cfg: TSDFConfig, path, frames: int) -> TSDFFusion:
        """A fusion restored from ``save`` (made with ``cfg``: the caller checks that; Open3D's
        file does not say its voxel size); ValueError when the file does not load."""
        f = cls(cfg)
        try:
            f.vbg = o3d.t.geometry.VoxelBlockGrid.load(str(path))
        except RuntimeError as exc:
            raise ValueError(f"TSDF checkpoint {path}: {exc}") from None
        f.frames = int(frames)
        return f

    def surface_points(self) -> np.ndarray:
        """(N, 3) float32 zero-crossing points of the TSDF (map frame, metres)."""
        if self.frames == 0:
            return np.zeros((0, 3), np.float32)
        try:
            pcd = self.vbg.extract_point_cloud(self.cfg.weight_threshold)
        except RuntimeError as exc:
            # Open3D 0.20 raises (instead of returning an empty cloud) when no voxel passes
            # the weight threshold; anything else is a real error
            if "has shape {0}" in str(exc):
                return np.zeros((0, 3), np.float32)
            raise
        if "positions" not in pcd.point:
            return np.zeros((0, 3), np.float32)
        return pcd.point.positions.numpy().astype(np.float32)

    def take_touched_blocks(self) -> np.ndarray:
        """(K, 3) int64 keys of the blocks integrated since the last call (each once) while
        ``record_touched`` was on; clears the record. (Frame-to-model tracking re-reads only
        these.)"""
        if not self._touched:
            return np.zeros((0, 3), np.int64)
        keys = np.unique(np.concatenate(self._touched), axis=0)
        self._touched = []
        return keys

    def surface_of_blocks(self, block_keys: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """The TSDF surface of the given blocks (None = every allocated block): ((N, 3)
        points, (N, 3) unit normals — NaN where undefined —, (N, 3) int64 key of the block
        each point belongs to). The points are those :meth:`surface_points` extracts in these
        blocks (Open3D's rule, see scanbot_bringup.core.sc_index: a crossing between a voxel
        and its +x/+y/+z neighbour belongs to the voxel's block), the normals the TSDF's
        central-difference gradient at the crossing's voxel (Open3D's own ``extract_point_cloud``
        normals point the wrong way on this build: a floor's came out horizontal)."""
        empty = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3), np.int64)
        if self.frames == 0:
            return empty
        tsdf, weight, keys, active = self.voxel_arrays()
        if len(active) == 0:
            return empty
        lo = keys.min(0)
        shape = keys.max(0) - lo + 1
        lut = np.full(tuple(shape), -1, np.int64)
        lut[tuple((keys - lo).T)] = active
        if block_keys is None:
            sel_keys, sel_bufs = keys, active
        else:
            k = np.asarray(block_keys, np.int64).reshape(-1, 3) - lo
            inside = ((k >= 0) & (k < shape)).all(axis=1)
            k = k[inside]
            bufs = lut[tuple(k.T)]
            ok = bufs >= 0
            sel_keys, sel_bufs = k[ok] + lo, bufs[ok]
        if len(sel_bufs) == 0:
            return empty
        sel_keys = np.ascontiguousarray(sel_keys, np.int64)
        sel_bufs = np.ascontiguousarray(sel_bufs, np.int64)
        r = int(self.cfg.block_resolution)
        cap = len(sel_bufs) * r * r * 6
        out_p, out_n = np.empty((cap, 3)), np.empty((cap, 3))
        out_b = np.empty(cap, np.int64)
        n = _surface_of_blocks(tsdf, weight, sel_keys, sel_bufs, lut, lo,
                               np.asarray(shape, np.int64), r, float(self.cfg.voxel_size_m),
                               float(self.cfg.weight_threshold), out_p, out_n, out_b)  # fmt: skip
        return out_p[:n], out_n[:n], sel_keys[out_b[:n]]

    def voxel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The raw grid without copies: (tsdf (B, R, R, R) float32 indexed [block, z, y, x],
        weight (B, R, R, R) float32, block keys (A, 3) int of the A active blocks, with
        ``active`` rows of the first two) as ``(tsdf, weight, keys, active)`` — what
        :meth:`surface_points` extracts from (zero crossings along +x/+y/+z between voxels
        whose weights exceed ``weight_threshold``)."""
        hm = self.vbg.hashmap()
        active = hm.active_buf_indices().numpy().astype(np.int64)
        keys = hm.key_tensor().numpy()[active].astype(np.int64)
        r = self.cfg.block_resolution
        tsdf = self.vbg.attribute("tsdf").numpy().reshape(-1, r, r, r)
        weight = self.vbg.attribute("weight").numpy().reshape(-1, r, r, r)
        return tsdf, weight, keys, active

    def mesh(self) -> o3d.geometry.TriangleMesh:
        """Marching-cubes mesh of the TSDF (legacy Open3D mesh, map frame)."""
        if self.frames == 0:
            return o3d.geometry.TriangleMesh()
        try:
            return self.vbg.extract_triangle_mesh(self.cfg.weight_threshold).to_legacy()
        except RuntimeError as exc:  # as in surface_points: no voxel above the threshold
            if "has shape {0}" in str(exc):
                return o3d.geometry.TriangleMesh()
            raise


def label_points(
    points: np.ndarray, centres: np.ndarray, labels: np.ndarray, max_distance_m: float
) -> np.ndarray:
    """(N,) label of the nearest labelled centre within ``max_distance_m`` (0 if none)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(points), dtype=np.int64)
    if len(points) == 0 or len(centres) == 0:
        return out
    dist, idx = cKDTree(np.asarray(centres, dtype=np.float64)).query(
        points, distance_upper_bound=max_distance_m
    )
    hit = np.isfinite(dist)
    out[hit] = np.asarray(labels)[idx[hit]]
    return out


def export_ply(
    path: str | Path,
    fusion: TSDFFusion,
    centres: np.ndarray | None = None,
    instances: np.ndarray | None = None,
    categories: dict[int, str] | None = None,
    colour_by: str = "instance",
    geometry: str = "mesh",
    label_voxel_m: float = 0.02,
) -> Path:
    """Write the TSDF surface as a PLY, vertices coloured by instance or category.

    ``centres``/``instances``: the object map's labelled voxel centres (map frame) and ids; a
    vertex takes the label of the nearest centre within 1.5 object voxels (``label_voxel_m``)
    plus half a TSDF voxel.
    ``colour_by``: "instance" or "category" (``categories`` maps id → name). ``geometry``:
    "mesh" or "cloud".
    """
    if colour_by not in ("instance", "category"):
        raise ValueError(f"colour_by: 'instance' or 'category', got {colour_by!r}")
    if geometry not in ("mesh", "cloud"):
        raise ValueError(f"geometry: 'mesh' or 'cloud', got {geometry!r}")
    if geometry == "mesh":
        geom = fusion.mesh()
        pts = np.asarray(geom.vertices)
    else:
        pts = fusion.surface_points().astype(np.float64)
        geom = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    labels = np.zeros(len(pts), np.int64)
    if centres is not None and instances is not None and len(centres):
        radius = 1.5 * label_voxel_m + fusion.cfg.voxel_size_m / 2
        labels = label_points(pts, centres, instances, radius)
    if colour_by == "category":
        names = categories or {}
        cat_ids = {name: k + 1 for k, name in enumerate(sorted(set(names.values())))}
        labels = np.array([cat_ids.get(names.get(int(i), ""), 0) for i in labels], np.int64)
    palette = {int(i): label_colour(int(i)) for i in np.unique(labels)}
    colours = np.array([palette[int(i)] for i in labels]).reshape(-1, 3)
    if geometry == "mesh":
        geom.vertex_colors = o3d.utility.Vector3dVector(colours)
        geom.compute_vertex_normals()
        ok = o3d.io.write_triangle_mesh(str(path), geom)
    else:
        geom.colors = o3d.utility.Vector3dVector(colours)
        ok = o3d.io.write_point_cloud(str(path), geom)
    if not ok:
        raise OSError(f"export_ply: Open3D could not write {path}")
    return Path(path)
