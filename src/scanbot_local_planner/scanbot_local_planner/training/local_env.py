"""The fast object-centric environment of the local policy: one ROI, a few views, exact labels.

``reset(seed)`` puts the robot at a random reachable spot of a generated house (training or
validation seeds for training, evaluation seeds only for judging), fuses a few frames of prior
exploration nearby and a look-around at the spot (the state the mission is in when it asks for
NBVs at a region of interest), and makes the spot the ROI. ``step(view)`` moves the robot to a
view (x, y, yaw) or ends the episode (``None`` = STOP): frames along the straight segment every
``travel_frame_m`` and the view itself are rendered with the scene's ray caster and fused by the
real perception core (:class:`~scanbot_perception.core.fusion.Fusion`, GT poses). A view the
footprint cannot reach (GT clearance, connected to the robot) fails as the navigator's goal
would: no motion, no gain. Rewards (paper §5.1): V = new object voxels (2 cm; only voxels of
the GT objects count, so depth noise scattering off a surface is no gain), D = travelled
metres, S = a constant slack per step; ``reward = w_v·V − w_d·D − w_s``.

``labels(cs)`` is the privileged oracle behind the teacher and the supervised heads: per
candidate of a :class:`~scanbot_local_planner.core.greedy_nbv.CandidateSet`, the step rendered
exactly — the GT object voxels its travel frames and view would add (``gain``: what ``step``
would add, up to the depth noise of the frames), whether the footprint can
stand there and reach it (``reachable``), whether it sees its object (``visible``: at least
``visible_voxels`` of its voxels) — without changing the maps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from scanbot_common.core.transforms import se2_to_matrix
from scanbot_local_planner.core.interface import LocalObservation
from scanbot_perception.config import ObjectMapConfig, map_size_for_extent
from scanbot_perception.core.fusion import Fusion
from scanbot_perception.core.object_map import pack_keys
from scanbot_sim_bridge.config import WorldConfig, with_sensor
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.robot import penetration_m
from scanbot_sim_bridge.core.scene import Scene, generate_scene, scene_extent_m
from scanbot_sim_bridge.core.world import SimWorld


@dataclass(frozen=True)
class LocalEnvConfig:
    scenes: tuple[tuple[str, int], ...] = (("small", 0),)
    """(split, seed) houses episodes are drawn from (by the reset seed)."""
    sensor: str = "realistic"
    robot_radius_m: float = 0.35
    """GT clearance a view needs (the navigator blocks radius 0.3 m + margin)."""
    look_around_views: int = 8
    prior_views: tuple[int, int] = (0, 3)
    """Frames of earlier exploration fused first: a uniform count in [lo, hi]."""
    prior_radius_m: float = 3.0
    travel_frame_m: float = 0.5
    visible_voxels: int = 20
    max_steps: int = 4
    """Views per ROI (the mission's ``max_nbvs_per_roi``)."""
    w_v: float = 1.0 / 500.0
    w_d: float = 0.1
    w_s: float = 0.05
    objects_within_m: float = 4.0
    """GT objects whose centre lies this close to the ROI count as the room's objects."""

    def __post_init__(self):
        if not self.scenes:
            raise ValueError("scenes: at least one (split, seed)")
        lo, hi = self.prior_views
        if not 0 <= lo <= hi:
            raise ValueError(f"prior_views: 0 ≤ lo ≤ hi, got {self.prior_views}")
        if self.look_around_views < 1 or self.max_steps < 1 or self.visible_voxels < 1:
            raise ValueError("look_around_views, max_steps and visible_voxels must be ≥ 1")


@dataclass
class Labels:
    gain: np.ndarray
    """(K,) new object voxels the view would add (0 where it cannot be rendered)."""
    reachable: np.ndarray
    visible: np.ndarray
    rendered: np.ndarray
    """(K,) the footprint fits there (a frame exists)."""

    @property
    def feasible(self) -> np.ndarray:
        return self.reachable & self.visible


@dataclass
class _House:
    scene: Scene
    world: SimWorld
    reach: object  # GridMap, FREE where the robot centre can be
    reach_label: np.ndarray
    object_centres: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    gt_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """Sorted object-map keys of the GT object voxels: only these count as gains."""
    free_rc: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    """Reachable GT cells where the footprint fits (starts and prior views come from these)."""
    free_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    room_labels: np.ndarray | None = None


class LocalEnv:
    def __init__(self, cfg: LocalEnvConfig | None = None):
        self.cfg = cfg or LocalEnvConfig()
        self._houses: dict[tuple[str, int], _House] = {}
        self.fusion: Fusion | None = None
        self.house: _House | None = None

    # ------------------------------------------------------------------ houses

    def _house(self, split: str, seed: int) -> _House:
        key = (split, int(seed))
        if key not in self._houses:
            scene = generate_scene(split, int(seed))
            world = SimWorld(scene, with_sensor(WorldConfig(), self.cfg.sensor, int(seed)))
            reach = gt.reachable_grid(scene, self.cfg.robot_radius_m)
            lab, _ = ndimage.label(reach.data == gt.FREE, structure=np.ones((3, 3), bool))
            cents = np.array([(o.bounds()[:2] + o.bounds()[3:5]) / 2
                              for o in scene.objects]).reshape(-1, 2)  # fmt: skip
            vox = gt.object_voxels(scene, ObjectMapConfig().voxel_size_m)
            gkeys = np.unique(pack_keys(np.floor(vox.centers / vox.voxel_size_m)))
            free_rc = np.argwhere(reach.data == gt.FREE)
            xy = reach.cell_to_world(free_rc)
            r = world.config.robot.radius_m
            fits = np.array([penetration_m(world.base.rects, px, py, r) <= 0.0 for px, py in xy],
                            bool).reshape(-1)  # fmt: skip
            self._houses[key] = _House(scene, world, reach, lab, cents, gkeys, free_rc[fits],
                                       xy[fits])  # fmt: skip
            if len(self._houses) > 16:  # bounded memory over many houses
                self._houses.pop(next(iter(self._houses)))
        return self._houses[key]

    def _cell_label(self, x: float, y: float) -> int:
        h = self.house
        rc = h.reach.world_to_cell(np.array([[x, y]]))[0]
        if not h.reach.in_bounds(rc[None])[0]:
            return 0
        return int(h.reach_label[rc[0], rc[1]])

    # ------------------------------------------------------------------ sensing

    def _fuse_at(self, x: float, y: float, yaw: float) -> None:
        w = self.house.world
        w.set_pose(x, y, yaw)
        fr = w.render()
        self.fusion.add_frame(fr.depth_m, fr.instance_ids, w.intrinsics,
                              T_map_base=se2_to_matrix(x, y, yaw))  # fmt: skip

    def observation(self) -> LocalObservation:
        return LocalObservation(self.fusion.objects, self.fusion.qmap.occupancy(),
                                self.pose, self.roi)  # fmt: skip

    # ------------------------------------------------------------------ API

    def reset(self, seed: int) -> LocalObservation:
        c = self.cfg
        rng = np.random.default_rng(int(seed))
        split, hseed = c.scenes[int(rng.integers(len(c.scenes)))]
        self.house = h = self._house(split, hseed)
        self.house_key = (split, int(hseed))
        # the sensor noise of this episode from its own seed, not from the episodes before it
        # on this house: the same reset seed gives every method the same start state
        h.world.rng = np.random.default_rng([int(hseed), int(seed)])
        scene = h.scene
        self.fusion = Fusion("gt", h.world.T_base_camera, (scene.start.x_m, scene.start.y_m),
                             scene.categories(), map_size_m=map_size_for_extent(scene_extent_m(scene)))  # fmt: skip
        free_rc, xy = h.free_rc, h.free_xy
        # the robot where objects are (an ROI with ≥ 1 object within reach), else anywhere
        if len(h.object_centres):
            d = np.min(np.linalg.norm(xy[:, None] - h.object_centres[None], axis=2), axis=1)
            near = np.flatnonzero(d < 2.5)
            pick = near if len(near) else np.arange(len(xy))
        else:
            pick = np.arange(len(xy))
        x, y = xy[int(rng.choice(pick))]
        label = self._cell_label(x, y)
        same = np.flatnonzero(h.reach_label[free_rc[:, 0], free_rc[:, 1]] == label)
        prior = np.linalg.norm(xy[same] - [x, y], axis=1) < c.prior_radius_m
        prior_idx = same[prior]
        for _ in range(int(rng.integers(c.prior_views[0], c.prior_views[1] + 1))):
            px, py = xy[int(rng.choice(prior_idx))]
            self._fuse_at(float(px), float(py), float(rng.uniform(-math.pi, math.pi)))
        yaw0 = float(rng.uniform(-math.pi, math.pi))
        for k in range(c.look_around_views):
            self._fuse_at(float(x), float(y), yaw0 + 2 * math.pi * k / c.look_around_views)
        self.pose = (float(x), float(y), yaw0)
        self.roi = (float(x), float(y))
        self.label = label
        self.steps = 0
        self.distance_m = 0.0
        self.start_voxels = self.covered_voxels()
        self.done = False
        self.failed = 0
        return self.observation()

    def room_object_count(self) -> int:
        """GT objects of the room the ROI lies in (the Fig. 17 bin); 0 outside any room."""
        h = self.house
        if h.room_labels is None:
            h.room_labels = gt.room_label_grid(h.scene)
        rc = h.reach.world_to_cell(np.array([self.roi]))[0]  # the scene grid's geometry
        if not h.reach.in_bounds(rc[None])[0]:
            return 0
        room = int(h.room_labels[rc[0], rc[1]])
        return sum(1 for o in h.scene.objects if room and o.room == room)

    def room_objects(self) -> int:
        """GT objects within ``objects_within_m`` of the ROI."""
        oc = self.house.object_centres
        if not len(oc):
            return 0
        return int(np.sum(np.linalg.norm(oc - self.roi, axis=1) < self.cfg.objects_within_m))

    def reachable(self, x: float, y: float) -> bool:
        """The robot can drive to (x, y): its GT cell is connected to the robot's with the
        clearance, and the footprint there overlaps no obstacle of the simulator (which also
        knows the obstacles above the GT grid's band)."""
        return self.label > 0 and self._cell_label(x, y) == self.label and self._fits(x, y)

    def _fits(self, x: float, y: float) -> bool:
        """The footprint at (x, y) overlaps no obstacle (what ``SimWorld.set_pose`` demands)."""
        w = self.house.world
        return penetration_m(w.base.rects, x, y, w.config.robot.radius_m) <= 0.0

    def labels(self, pose: np.ndarray, instance: np.ndarray) -> Labels:
        """The oracle's labels of candidate views ``pose`` (K, 3) aimed at ``instance`` (K,)."""
        K = len(pose)
        gain = np.zeros(K)
        reach = np.zeros(K, bool)
        vis = np.zeros(K, bool)
        rendered = np.zeros(K, bool)
        om = self.fusion.objects
        for j in range(K):
            x, y, yaw = (float(v) for v in pose[j])
            if not self._fits(x, y):
                continue  # no view from there (hence not reachable either)
            reach[j] = self.reachable(x, y)
            rendered[j] = True
            keys, vinst = self._frame_keys(x, y, yaw)
            vis[j] = int(np.count_nonzero(vinst == instance[j])) >= self.cfg.visible_voxels
            if reach[j]:  # what the step would add: the travel frames and the view
                keys = np.unique(np.concatenate(
                    [keys] + [self._frame_keys(*p)[0] for p in self._travel_poses(x, y)]))  # fmt: skip
            gain[j] = float(np.count_nonzero(self._is_gt(keys[om.is_new(keys)])))
        return Labels(gain, reach, vis, rendered)

    def _frame_keys(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """(keys, instance) of the object voxels a frame at (x, y, yaw) touches."""
        w, pipe = self.house.world, self.fusion.pipeline
        w.set_pose(x, y, yaw)
        fr = w.render()
        pts, nrm, inst = pipe.object_points(fr.depth_m, w.intrinsics, fr.instance_ids)
        T = se2_to_matrix(x, y, yaw) @ w.T_base_camera
        keys, _, _, _, vinst, _ = self.fusion.objects.frame_voxels(pts, nrm, inst, T)
        return keys, vinst

    def _travel_poses(self, x: float, y: float) -> list[tuple[float, float, float]]:
        """The frames fused on the way from the robot to (x, y): every ``travel_frame_m`` on
        the straight segment, facing along it, where the footprint can stand."""
        x0, y0 = self.pose[:2]
        dist = math.hypot(x - x0, y - y0)
        heading = math.atan2(y - y0, x - x0)
        out = []
        for i in range(1, int(dist // self.cfg.travel_frame_m) + 1):
            t = i * self.cfg.travel_frame_m / dist
            px, py = x0 + t * (x - x0), y0 + t * (y - y0)
            if self.reachable(px, py):
                out.append((px, py, heading))
        return out

    def _is_gt(self, keys: np.ndarray) -> np.ndarray:
        g = self.house.gt_keys
        i = np.searchsorted(g, keys).clip(0, max(len(g) - 1, 0))
        return (g[i] == keys) if len(g) else np.zeros(len(keys), bool)

    def covered_voxels(self) -> int:
        """GT object voxels the object map holds (the numerator of OC)."""
        om = self.fusion.objects
        return int(np.count_nonzero(self._is_gt(om.keys[: om.size])))

    def step(self, view: tuple[float, float, float] | None) -> tuple[float, bool, dict]:
        """(reward, done, info) after moving to ``view`` (None = STOP)."""
        if self.done:
            raise RuntimeError("step after the episode ended: call reset")
        c = self.cfg
        if view is None:
            self.done = True
            return 0.0, True, {"stop": True, "gain": 0.0, "distance_m": 0.0}
        x, y, yaw = (float(v) for v in view)
        before = self.covered_voxels()
        dist = 0.0
        ok = self.reachable(x, y)
        if ok:
            dist = math.hypot(x - self.pose[0], y - self.pose[1])
            for p in self._travel_poses(x, y):
                self._fuse_at(*p)
            self._fuse_at(x, y, yaw)
            self.pose = (x, y, yaw)
        else:
            self.failed += 1
        gain = float(self.covered_voxels() - before)
        self.distance_m += dist
        self.steps += 1
        self.done = self.steps >= c.max_steps
        reward = c.w_v * gain - c.w_d * dist - c.w_s
        return reward, self.done, {"stop": False, "gain": gain, "distance_m": dist,
                                   "reached": ok}  # fmt: skip

    @property
    def gained_voxels(self) -> int:
        return self.covered_voxels() - self.start_voxels

    def close(self) -> None:
        for h in self._houses.values():
            h.world.close()
        self._houses.clear()
