"""The pybullet twin of a scene: walls, floor, ceiling, objects and the robot as bodies.

Used to render with pybullet's tiny renderer (depth + segmentation) and to check the robot body
against the world with pybullet's own collision detection, independently of :mod:`.robot`.
Each instance owns a private DIRECT physics client.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pybullet as pb

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_sim_bridge.config import RobotConfig
from scanbot_sim_bridge.core.scene import Scene

NEAR_M, FAR_M = 0.01, 30.0


class PyBulletWorld:
    def __init__(self, scene: Scene, robot: RobotConfig | None = None):
        self.scene = scene
        self.robot_cfg = robot or RobotConfig()
        self.cid = pb.connect(pb.DIRECT)
        if self.cid < 0:
            raise RuntimeError("pybullet: could not open a DIRECT client")
        pb.setGravity(0, 0, 0, physicsClientId=self.cid)
        self.body_to_instance: dict[int, int] = {}
        self.static_bodies: list[int] = []
        x0, y0, x1, y1 = scene.bounds_m
        H = scene.wall_height_m
        slabs = [
            (x0 - 1, y0 - 1, -0.1, x1 + 1, y1 + 1, 0.0),
            (x0 - 1, y0 - 1, H, x1 + 1, y1 + 1, H + 0.1),
        ]
        self._add_boxes(scene.walls_m, 0, (0.8, 0.8, 0.75, 1))
        self.floor_id = self._add_boxes(slabs[:1], 0, (0.6, 0.5, 0.4, 1))
        self._add_boxes(slabs[1:], 0, (0.9, 0.9, 0.9, 1))
        for o in scene.objects:
            self._add_boxes(o.boxes_m, o.id, (0.3, 0.5, 0.8, 1))
        rc = self.robot_cfg
        col = pb.createCollisionShape(
            pb.GEOM_CYLINDER, radius=rc.radius_m, height=rc.height_m, physicsClientId=self.cid
        )
        self.robot_id = pb.createMultiBody(
            baseMass=1.0, baseCollisionShapeIndex=col, basePosition=[0, 0, 0],
            physicsClientId=self.cid,
        )  # fmt: skip

    def _add_boxes(self, boxes, instance_id: int, rgba) -> int:
        """One static body per box (pybullet's shape arrays crash with per-link colours)."""
        bid = -1
        for box in np.asarray(boxes, dtype=np.float64).reshape(-1, 6):
            half = ((box[3:] - box[:3]) / 2).tolist()
            centre = ((box[3:] + box[:3]) / 2).tolist()
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=self.cid)
            vis = pb.createVisualShape(
                pb.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=self.cid
            )
            bid = pb.createMultiBody(
                baseMass=0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                basePosition=centre, physicsClientId=self.cid,
            )  # fmt: skip
            self.body_to_instance[bid] = int(instance_id)
            self.static_bodies.append(bid)
        return bid

    # ------------------------------------------------------------------ robot
    def set_robot_pose(self, x: float, y: float, yaw: float) -> None:
        """Place the robot cylinder (its base 1 cm above the floor, so it never touches it)."""
        z = self.robot_cfg.height_m / 2 + 0.01
        q = pb.getQuaternionFromEuler([0, 0, yaw])
        pb.resetBasePositionAndOrientation(self.robot_id, [x, y, z], q, physicsClientId=self.cid)

    def robot_min_distance_m(self, query_m: float = 0.05) -> float:
        """Smallest signed distance between the robot body and the world (negative = inside),
        found by pybullet's collision detection; ``query_m`` if nothing is that close."""
        best = query_m
        for bid in self.static_bodies:
            for c in pb.getClosestPoints(self.robot_id, bid, query_m, physicsClientId=self.cid):
                best = min(best, c[8])
        return best

    # ------------------------------------------------------------------ camera
    def render(
        self,
        T_world_camera: np.ndarray,
        intr: CameraIntrinsics,
        min_range_m: float = 0.0,
        max_range_m: float = 10.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) float32 depth (metres along the optical axis, NaN outside the range) and
        (H, W) int32 instance ids, from pybullet's tiny renderer."""
        T = np.asarray(T_world_camera, dtype=np.float64)
        W, H = intr.width, intr.height
        # OpenGL eye frame: x right, y up, z backwards = optical frame with y, z flipped
        T_world_eye = T @ np.diag([1.0, -1.0, -1.0, 1.0])
        view = np.linalg.inv(T_world_eye)
        n, f = NEAR_M, FAR_M
        P = np.zeros((4, 4))
        P[0, 0] = 2 * intr.fx / W
        # the tiny renderer samples pixel (u, v) at NDC 2u/W − 1 (measured against the ray caster)
        P[0, 2] = -(2 * intr.cx / W - 1)
        P[1, 1] = 2 * intr.fy / H
        P[1, 2] = 1 - 2 * intr.cy / H
        P[2, 2] = -(f + n) / (f - n)
        P[2, 3] = -2 * f * n / (f - n)
        P[3, 2] = -1.0
        # the camera sits inside the robot's cylinder: park the body out of sight meanwhile
        pos, orn = pb.getBasePositionAndOrientation(self.robot_id, physicsClientId=self.cid)
        pb.resetBasePositionAndOrientation(
            self.robot_id, [0, 0, -50], orn, physicsClientId=self.cid
        )
        _, _, _, zbuf, seg = pb.getCameraImage(
            W, H, viewMatrix=view.T.reshape(-1).tolist(), projectionMatrix=P.T.reshape(-1).tolist(),
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self.cid,
        )  # fmt: skip
        pb.resetBasePositionAndOrientation(self.robot_id, pos, orn, physicsClientId=self.cid)
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(H, W)
        seg = np.asarray(seg, dtype=np.int64).reshape(H, W)
        depth = f * n / (f - (f - n) * zbuf)
        lut = np.zeros(max(self.body_to_instance) + 2, np.int32)
        for b, i in self.body_to_instance.items():
            lut[b] = i
        ids = np.where(seg >= 0, lut[np.clip(seg, 0, len(lut) - 1)], 0).astype(np.int32)
        bad = (seg < 0) | (depth < min_range_m) | (depth > max_range_m) | ~np.isfinite(depth)
        depth = depth.astype(np.float32)
        depth[bad] = np.nan
        ids[bad] = 0
        return depth, ids

    def close(self) -> None:
        if self.cid >= 0:
            # the client may already be gone at interpreter exit; nothing left to release then
            with contextlib.suppress(pb.error):
                pb.disconnect(physicsClientId=self.cid)
            self.cid = -1

    def __del__(self):
        if getattr(self, "cid", -1) >= 0:
            self.close()
