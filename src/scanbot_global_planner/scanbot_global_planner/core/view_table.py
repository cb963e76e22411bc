"""Precomputed visibility of one scene: what every lattice viewpoint adds to the quality map.

The training environment's *fast* backend (:mod:`.decision_env`) needs the observations of the
real pipeline at thousands of decisions per minute; rendering and fusing frames for each one
(the in-process runner: ~1.6 s of CPU per global decision) cannot give that. So, once per scene:

1. **Lattice**: the robot-reachable floor (GT clearance ≥ ``robot_radius_m``, connected to the
   start) every ``lattice_m``, × ``headings`` level headings; 8-connected lattice neighbours
   whose connecting segment stays reachable are the graph a step's path runs on.
2. **Views**: each (node, heading) is rendered with the scene's exact ray caster, with the
   episode's camera (intrinsics, mounting, depth range), turned into the frame cloud exactly as
   :class:`~scanbot_perception.core.pipeline.PerceptionPipeline` does
   (:func:`~scanbot_perception.core.cloud.depth_to_cloud` with its ``CloudConfig``), and passed
   through the real quality-map core (:meth:`QualityMap.contributions`): the stored sparse
   update is what that frame adds to any map, by construction.
3. **Surface samples**: the GT surface samples (the SC metric's, same density) the view sees —
   the SC-based rewards and the teacher. ``sample_visibility = 'zbuffer'`` (default): a sample
   in the camera's frustum and range whose depth is within ``sample_match_m`` of the rendered
   depth at its pixel — what the TSDF reconstructs (it interpolates the surface between depth
   returns, so SC@5 counts such a sample). 'returns' (tables before version 2): within
   ``sample_match_m`` of a depth return of every ``sample_pixel_stride``-th pixel — it misses
   samples between sampled returns wherever the returns are sparser than the match radius (far
   and grazing surfaces): measured along a frontier episode's real trajectory on validation
   house small/90007 it read SC 0.737 where the TSDF's SC@5 read 0.802, 0.51 against 0.66 on
   surfaces 3–4 m from the path, and so taught the teacher to undervalue far views
   (docs/training.md).

The sensor here is noise-free (the 'ideal' preset's exact depth); the full backend and every
evaluation keep the configured sensor. Measured costs and agreement: docs/benchmarks.md.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from scanbot_common.core.transforms import se2_to_matrix
from scanbot_perception.config import CloudConfig, QualityMapConfig, map_size_for_extent
from scanbot_perception.core.cloud import depth_to_cloud, transform_points
from scanbot_perception.core.quality_map import QualityMap
from scanbot_sim_bridge.config import WorldConfig, sensor_preset
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.generator import GENERATOR_VERSION
from scanbot_sim_bridge.core.raycast import RayCaster
from scanbot_sim_bridge.core.scene import Scene, generate_scene, scene_extent_m

TABLE_VERSION = 2
#: versions :meth:`ViewTable.load` reads (1: before ``sample_visibility``, always 'returns')
READABLE_VERSIONS = (1, 2)
VISIBILITY = ("zbuffer", "returns")
_EIGHT = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))


@dataclass(frozen=True)
class ViewTableConfig:
    lattice_m: float = 0.25
    """Spacing of the viewpoint lattice (metres; a multiple of the 0.05 m GT grid)."""
    headings: int = 8
    """Level headings per node, evenly spaced from 0 (world +x); 8 = the lattice directions."""
    robot_radius_m: float = 0.35
    """A node's GT clearance must be at least this (the navigator blocks cells within robot
    radius 0.3 m + margin of an obstacle)."""
    sample_density_per_m2: float = 100.0
    """GT surface samples per m² (the evaluation's SC samples use 100)."""
    sample_match_m: float = 0.05
    """The SC@5 cm threshold: 'zbuffer', a sample is seen when the rendered depth at its pixel
    is this close to its own; 'returns', when a depth return lands this close."""
    sample_pixel_stride: int = 2
    """'returns' only: every n-th pixel in u and v is matched against the samples."""
    sample_visibility: str = "zbuffer"
    """How a view's seen samples are found: 'zbuffer' (projected into the rendered depth) or
    'returns' (near a depth return; tables before version 2)."""
    render_batch: int = 64

    def __post_init__(self):
        steps = self.lattice_m / gt.GT_RESOLUTION_M
        if not (self.lattice_m > 0 and abs(steps - round(steps)) < 1e-6):
            raise ValueError(f"lattice_m: a positive multiple of 0.05 m, got {self.lattice_m}")
        if self.headings < 1 or 8 % self.headings:
            raise ValueError(f"headings: 1, 2, 4 or 8, got {self.headings}")
        for name in ("robot_radius_m", "sample_density_per_m2", "sample_match_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        if self.sample_pixel_stride < 1 or self.render_batch < 1:
            raise ValueError("sample_pixel_stride and render_batch must be ≥ 1")
        if self.sample_visibility not in VISIBILITY:
            raise ValueError(
                f"sample_visibility: one of {VISIBILITY}, got {self.sample_visibility!r}"
            )


def table_camera(sensor: str = "realistic") -> WorldConfig:
    """The world whose camera the table renders with: the evaluation sensor's geometry and
    depth range (its noise is left out: the table is exact)."""
    cam, _ = sensor_preset(sensor)
    base = WorldConfig()
    return replace(base, camera=replace(base.camera, min_range_m=cam.min_range_m,
                                        max_range_m=cam.max_range_m))  # fmt: skip


def cached_table(
    split: str,
    seed: int,
    cache_dir,
    cfg: ViewTableConfig | None = None,
    sensor: str = "realistic",
) -> ViewTable:
    """The view table of a generated scene, built once and kept in ``cache_dir`` as
    ``<split>_<seed>.npz`` (rebuilt when its version, config or camera differ)."""
    cfg = cfg or ViewTableConfig()
    world = table_camera(sensor)
    path = Path(cache_dir) / f"{split}_{seed}.npz"
    if path.exists():
        try:
            t = ViewTable.load(path)
            want = json.loads(json.dumps({"config": asdict(cfg), "camera": asdict(world.camera)}))
            if t.meta["config"] == want["config"] and t.meta["camera"] == want["camera"]:
                return t
        except (ValueError, KeyError, OSError):
            pass  # stale or unreadable: rebuild
    t = ViewTable.build(generate_scene(split, seed), world, cfg)
    t.meta["scene"] = {"split": split, "seed": int(seed), "generator": GENERATOR_VERSION}
    t.save(path)
    return t


def quality_map_config_for(scene: Scene) -> QualityMapConfig:
    """The quality-map config an episode of ``scene`` uses (map sized from the scene)."""
    return QualityMapConfig().sized(map_size_for_extent(scene_extent_m(scene)))


def zbuffer_samples(points, tree, T_map_camera, depth, intr, reach_m, tol_m) -> np.ndarray:
    """Sorted int32 indices of the ``points`` (N, 3) a depth image sees: within ``reach_m`` of
    the camera, in front of it and inside the image, with a finite depth at their pixel that is
    within ``tol_m`` of their own z-depth (the optical frame's z)."""
    t = T_map_camera[:3, 3]
    near = np.asarray(tree.query_ball_point(t, reach_m), dtype=np.int64)
    if len(near) == 0:
        return np.zeros(0, np.int32)
    pc = (points[near] - t) @ T_map_camera[:3, :3]  # map → optical frame
    z = pc[:, 2]
    front = z > 1e-6
    near, pc, z = near[front], pc[front], z[front]
    u = np.rint(intr.fx * pc[:, 0] / z + intr.cx).astype(np.int64)
    v = np.rint(intr.fy * pc[:, 1] / z + intr.cy).astype(np.int64)
    inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    near, z, u, v = near[inside], z[inside], u[inside], v[inside]
    d = depth[v, u]
    seen = np.isfinite(d) & (np.abs(d - z) <= tol_m)
    return np.sort(near[seen]).astype(np.int32)


class ViewTable:
    """Sparse per-view quality-map updates and seen GT samples of one scene.

    Views are indexed ``node * headings + heading``. Arrays (CSR layout):
    ``node_xy`` (N, 2) float64 metres; ``view_ptr`` (V+1,) into ``flat`` (int32 indices into
    the (C−1, n, n) quality-map layers) and ``value`` (float16); ``view_cell`` (V, 2) the
    camera's map cell; ``sample_ptr`` (V+1,) into ``sample_idx`` (int32 GT sample indices);
    ``sample_w`` (S,) float32 sample areas (m²); the lattice graph as ``edge_u``, ``edge_v``,
    ``edge_len`` (metres).
    """

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict):
        self.a = arrays
        self.meta = meta
        self.cfg = ViewTableConfig(**meta["config"])
        self.node_xy = arrays["node_xy"]
        self.headings = self.cfg.headings
        self.num_nodes = len(self.node_xy)
        self.start_node = int(meta["start_node"])
        self.qcfg = QualityMapConfig().sized(float(meta["map_size_m"]))
        self.start_xy = tuple(meta["start_xy"])
        self.categories = {int(k): v for k, v in meta["categories"].items()}
        n = self.num_nodes
        g = coo_matrix((arrays["edge_len"], (arrays["edge_u"], arrays["edge_v"])), shape=(n, n))
        self.graph = (g + g.T).tocsr()
        self.sample_w = arrays["sample_w"].astype(np.float64)
        self._tree = cKDTree(self.node_xy)

    # ------------------------------------------------------------------ access

    def view(self, node: int, heading: int) -> tuple[np.ndarray, np.ndarray]:
        v = node * self.headings + heading
        p = self.a["view_ptr"]
        return self.a["flat"][p[v] : p[v + 1]], self.a["value"][p[v] : p[v + 1]]

    def view_samples(self, node: int, heading: int) -> np.ndarray:
        v = node * self.headings + heading
        p = self.a["sample_ptr"]
        return self.a["sample_idx"][p[v] : p[v + 1]]

    def view_cell(self, node: int, heading: int) -> tuple[int, int]:
        r, c = self.a["view_cell"][node * self.headings + heading]
        return int(r), int(c)

    def nearest_node(self, xy) -> int:
        return int(self._tree.query(np.asarray(xy, dtype=np.float64)[:2])[1])

    def new_quality_map(self) -> QualityMap:
        q = QualityMap(self.qcfg, self.start_xy)
        q.set_categories(self.categories)
        return q

    @property
    def nbytes(self) -> int:
        return int(sum(v.nbytes for v in self.a.values()))

    # ------------------------------------------------------------------ files

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # a temporary file of this process's own: two processes building the same table (a
        # training run and `tables`) each write a whole file and the last rename wins
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, meta=np.array(json.dumps(self.meta)), **self.a)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> ViewTable:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("version") not in READABLE_VERSIONS:
                raise ValueError(f"{path}: view table version {meta.get('version')}, "
                                 f"expected one of {READABLE_VERSIONS}; delete it to rebuild")  # fmt: skip
            meta["config"].setdefault("sample_visibility", "returns")  # version 1
            arrays = {k: z[k] for k in z.files if k != "meta"}
        return cls(arrays, meta)

    # ------------------------------------------------------------------ build

    @classmethod
    def build(
        cls,
        scene: Scene,
        world: WorldConfig | None = None,
        cfg: ViewTableConfig | None = None,
        cloud: CloudConfig | None = None,
    ) -> ViewTable:
        """Render and fuse every lattice view of ``scene`` (seconds to a minute per house)."""
        cfg = cfg or ViewTableConfig()
        world = world or WorldConfig()
        cloud = cloud or CloudConfig()
        t0 = time.perf_counter()
        reach = gt.reachable_grid(scene, cfg.robot_radius_m)
        step = int(round(cfg.lattice_m / reach.resolution_m))
        free = reach.data == 0
        # lattice aligned on the start cell, so the start is a node
        s_rc = reach.world_to_cell(np.array([scene.start.x_m, scene.start.y_m]))[0]
        rr, cc = np.nonzero(free)
        on = ((rr - s_rc[0]) % step == 0) & ((cc - s_rc[1]) % step == 0)
        node_rc = np.stack([rr[on], cc[on]], axis=1)
        if len(node_rc) == 0:
            raise ValueError("scene: no reachable lattice node (is the start blocked?)")
        node_xy = reach.cell_to_world(node_rc)
        index = {(int(r), int(c)): i for i, (r, c) in enumerate(node_rc)}
        eu, ev, el = [], [], []
        for i, (r, c) in enumerate(node_rc):
            for dr, dc in _EIGHT[:4]:  # each undirected edge once
                j = index.get((int(r) + dr * step, int(c) + dc * step))
                if j is None:
                    continue
                # the segment between the nodes must stay on reachable cells
                k = np.arange(1, step)
                if not free[r + dr * k, c + dc * k].all():
                    continue
                eu.append(i)
                ev.append(j)
                el.append(math.hypot(dr, dc) * cfg.lattice_m)
        start_node = index.get((int(s_rc[0]), int(s_rc[1])))
        if start_node is None:  # start too close to an obstacle: the nearest node
            start_node = int(np.argmin(np.hypot(*(node_xy - [scene.start.x_m,
                                                              scene.start.y_m]).T)))  # fmt: skip

        qcfg = quality_map_config_for(scene)
        qmap = QualityMap(qcfg, (scene.start.x_m, scene.start.y_m))
        categories = scene.categories()
        qmap.set_categories(categories)
        samples = gt.surface_samples(scene, cfg.sample_density_per_m2, seed=0)
        tree = cKDTree(samples.points)
        caster = RayCaster(scene)
        cam = world.camera
        intr = cam.intrinsics()
        T_base_camera = cam.T_base_camera()
        yaws = 2.0 * math.pi * np.arange(cfg.headings) / cfg.headings
        poses = [
            se2_to_matrix(float(x), float(y), float(yaw)) @ T_base_camera
            for x, y in node_xy
            for yaw in yaws
        ]
        flats, values, cells, sidx = [], [], [], []
        st = cfg.sample_pixel_stride
        rays_s = intr.rays()[::st, ::st]
        # the farthest a depth return can lie from the camera (z-depth × the corner ray)
        reach_m = cam.max_range_m * float(np.linalg.norm(intr.rays()[[0, -1]][:, [0, -1]],
                                                       axis=-1).max()) + cfg.sample_match_m  # fmt: skip
        for b0 in range(0, len(poses), cfg.render_batch):
            batch = np.stack(poses[b0 : b0 + cfg.render_batch])
            depth, ids = caster.render(batch, intr, cam.min_range_m, cam.max_range_m)
            for T, d, i in zip(batch, depth, ids, strict=True):
                fc = depth_to_cloud(d, intr, cloud.min_depth_m, cloud.max_depth_m, i,
                                    cloud.pixel_stride)  # fmt: skip
                pts = transform_points(T, fc.points)
                up = qmap.contributions(pts, fc.instance, (T[0, 3], T[1, 3]), unique=True)
                flats.append(up.flat.astype(np.int32))
                values.append(up.value.astype(np.float16))
                cells.append(up.agent_cell)
                if cfg.sample_visibility == "zbuffer":
                    sidx.append(zbuffer_samples(samples.points, tree, T, d, intr, reach_m,
                                                cfg.sample_match_m))  # fmt: skip
                    continue
                ds = d[::st, ::st]
                ok = np.isfinite(ds)
                hit = transform_points(T, (rays_s[ok] * ds[ok][:, None]).astype(np.float32))
                dist, j = tree.query(hit, distance_upper_bound=cfg.sample_match_m)
                sidx.append(np.unique(j[np.isfinite(dist)]).astype(np.int32))
        arrays = {
            "node_xy": node_xy,
            "view_ptr": np.concatenate([[0], np.cumsum([len(f) for f in flats])]).astype(np.int64),
            "flat": np.concatenate(flats),
            "value": np.concatenate(values),
            "view_cell": np.asarray(cells, dtype=np.int32),
            "sample_ptr": np.concatenate([[0], np.cumsum([len(s) for s in sidx])]).astype(
                np.int64
            ),
            "sample_idx": np.concatenate(sidx),
            "sample_w": samples.weights_m2.astype(np.float32),
            "edge_u": np.asarray(eu, np.int32),
            "edge_v": np.asarray(ev, np.int32),
            "edge_len": np.asarray(el, np.float64),
        }
        meta = {
            "version": TABLE_VERSION,
            "config": asdict(cfg),
            "camera": asdict(cam),
            "cloud": asdict(cloud),
            "map_size_m": qcfg.map_size_m,
            "start_xy": [scene.start.x_m, scene.start.y_m],
            "start_node": int(start_node),
            "categories": {str(k): v for k, v in categories.items()},
            "build_s": round(time.perf_counter() - t0, 2),
        }
        return cls(arrays, meta)
