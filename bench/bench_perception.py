"""Perception cost per frame at the default camera, and the end-to-end rate of the two nodes.

1. Drives the simulated robot through a generated house (scanbot_sim_bridge core, default
   128×128 90° camera at 10 Hz, with exactly the evaluation's sensor model
   ``sensor_preset("realistic")``: 0.35–4 m range, Kinect-class depth noise, grazing-angle and
   edge dropouts, wheel odometry with 1 % / 2 % distance / turn bias; docs/sim.md, "Sensor
   models") and times each core per frame:
   back-projection (+ normals), pose (KISS-ICP on odometry), TSDF integration, object map,
   quality map update and policy observation.
2. Starts ``slam_fusion`` and ``quality_map`` as separate processes (the installed
   executables), replays the frames over DDS at 10 Hz and 20 Hz and counts what comes out.

Run: ``source install/setup.bash && python bench/bench_perception.py [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402

from scanbot_common.core import transforms  # noqa: E402
from scanbot_sim_bridge.config import WorldConfig, sensor_preset  # noqa: E402
from scanbot_sim_bridge.core import ground_truth as gt  # noqa: E402
from scanbot_sim_bridge.core.scene import generate_scene  # noqa: E402
from scanbot_sim_bridge.core.world import SimWorld  # noqa: E402

#: The sensor model of the benchmark runs: the evaluation's default (see sensor_preset).
SENSOR = "realistic"
_CAMERA, _NOISE = sensor_preset(SENSOR)
#: Every parameter of that model as recorded with the results (camera range, noise fields;
#: the noise seed of each drive is its scene seed).
NOISE = {
    "sensor": SENSOR,
    "camera.min_range_m": _CAMERA.min_range_m,
    "camera.max_range_m": _CAMERA.max_range_m,
    **{f"noise.{k}": v for k, v in asdict(_NOISE).items() if k != "seed"},
}
CAMERA_RATE_HZ = 10.0


@dataclass
class Recorded:
    stamp_s: float
    T_map_base: np.ndarray  # ground truth
    T_odom_base: np.ndarray  # noisy wheel odometry
    depth_m: np.ndarray
    instance_ids: np.ndarray


def _path(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list | None:
    """8-connected shortest path on a boolean grid (Dijkstra via scipy), cells (row, col)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    h, w = free.shape
    idx = -np.ones(free.shape, np.int64)
    cells = np.argwhere(free)
    idx[free] = np.arange(len(cells))
    rows, cols, wts = [], [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        r2, c2 = cells[:, 0] + dr, cells[:, 1] + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        ok[ok] = free[r2[ok], c2[ok]]
        rows.append(idx[cells[ok, 0], cells[ok, 1]])
        cols.append(idx[r2[ok], c2[ok]])
        wts.append(np.full(ok.sum(), math.hypot(dr, dc)))
    g = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(len(cells), len(cells))).tocsr()  # fmt: skip
    s, t = idx[start], idx[goal]
    if s < 0 or t < 0:
        return None
    dist, pred = dijkstra(g, directed=False, indices=s, return_predecessors=True)
    if not np.isfinite(dist[t]):
        return None
    out, k = [], t
    while k != s and k >= 0:
        out.append(tuple(cells[k]))
        k = pred[k]
    return out[::-1]


def drive(
    split: str,
    seed: int,
    length_m: float,
    max_frames: int | None = None,
    spin_every_m: float | None = None,
):
    """Drive between random reachable goals until ``length_m`` (GT) is travelled; with
    ``spin_every_m``, turn a full circle in place (0.75 rad/s, the missions' look-around) after
    every that many metres — the wheels' turning drift is what missions accumulate most.

    Returns (scene, world, frames). The world has the camera and noise of
    ``sensor_preset(SENSOR, seed)`` (the evaluation's realistic sensor). The driver steers on
    ground truth (it stands in for the navigator); the recorded odometry and depth are the
    noisy ones.
    """
    scene = generate_scene(split, seed)
    camera, noise = sensor_preset(SENSOR, seed=seed)
    world = SimWorld(scene, WorldConfig(camera=camera, noise=noise))
    rc = world.config.robot
    reach = gt.reachable_grid(scene, rc.radius_m + 0.1)
    free = reach.data == 0
    _, clear = gt.clearance_m(scene)
    safe = free & (clear >= rc.radius_m + 0.25)
    safe = safe if safe.sum() > 200 else free
    rng = np.random.default_rng(seed)
    frames: list[Recorded] = []
    steps_per_frame = max(1, round(rc.sim_rate_hz / CAMERA_RATE_HZ))
    travelled, step, since_spin = 0.0, 0, 0.0
    frames.append(_record(world))
    cells = np.argwhere(safe)
    while travelled < length_m and (max_frames is None or len(frames) < max_frames):
        here = tuple(reach.world_to_cell(world.T_map_base[:2, 3][None])[0])
        if not free[here]:
            break
        goal = tuple(cells[rng.integers(len(cells))])
        if math.dist(goal, here) * reach.resolution_m < 2.0:
            continue
        path = _path(free, here, goal)
        if not path or len(path) < 10:
            continue
        pts = reach.cell_to_world(np.array(path))
        k = 0
        for _ in range(int(4 * len(path) * reach.resolution_m / 0.25 * rc.sim_rate_hz)):
            x, y, yaw = transforms.matrix_to_se2(world.T_map_base)
            while k < len(pts) - 1 and math.dist(pts[k], (x, y)) < 0.35:
                k += 1
            dx, dy = pts[k] - (x, y)
            err = transforms.wrap_angle(math.atan2(dy, dx) - yaw)
            v = 0.25 * max(0.0, math.cos(err)) if abs(err) < 0.6 else 0.0
            w = float(np.clip(2.0 * err, -0.5, 0.5))
            before = world.T_map_base[:2, 3].copy()
            world.step(v, w)
            moved = float(np.linalg.norm(world.T_map_base[:2, 3] - before))
            travelled += moved
            since_spin += moved
            step += 1
            if step % steps_per_frame == 0:
                frames.append(_record(world))
            if spin_every_m is not None and since_spin >= spin_every_m:
                since_spin = 0.0
                for _ in range(int(round(2 * math.pi / 0.75 * rc.sim_rate_hz))):
                    world.step(0.0, 0.75)
                    step += 1
                    if step % steps_per_frame == 0:
                        frames.append(_record(world))
            if (k == len(pts) - 1 and math.dist(pts[k], (x, y)) < 0.15) or travelled >= length_m:
                break
            if max_frames is not None and len(frames) >= max_frames:
                break
    return scene, world, frames


def _record(world: SimWorld) -> Recorded:
    f = world.render()
    return Recorded(world.time_s, world.T_map_base, world.T_odom_base, f.depth_m, f.instance_ids)


# ------------------------------------------------------------------ per-component timing


def time_components(frames, world, categories):
    from scanbot_perception.config import ObjectMapConfig, PoseConfig, QualityMapConfig, TSDFConfig
    from scanbot_perception.core.cloud import depth_normals, depth_to_cloud, transform_points
    from scanbot_perception.core.object_map import ObjectMap
    from scanbot_perception.core.pose import PoseEstimator
    from scanbot_perception.core.quality_map import QualityMap
    from scanbot_perception.core.tsdf import TSDFFusion

    intr, T_bc = world.intrinsics, world.T_base_camera
    pcfg, qcfg, ocfg = PoseConfig(), QualityMapConfig(), ObjectMapConfig()
    est = PoseEstimator(pcfg, T_bc)
    tsdf = {v: TSDFFusion(TSDFConfig(voxel_size_m=v)) for v in (0.05, 0.02)}
    om = ObjectMap(ocfg)
    qm = QualityMap(qcfg, tuple(frames[0].T_odom_base[:2, 3]))
    qm.set_categories(categories)
    t = {k: [] for k in ("backproject", "pose", "tsdf_5cm", "tsdf_2cm", "object_map",
                         "quality_map", "observation")}  # fmt: skip
    for f in frames:
        c0 = time.perf_counter()
        icp = depth_to_cloud(f.depth_m, intr, pcfg.min_range_m, pcfg.max_range_m, f.instance_ids)
        normals = depth_normals(f.depth_m, intr)[icp.pixels[:, 0], icp.pixels[:, 1]]
        c1 = time.perf_counter()
        e = est.update(f.T_odom_base, icp.points, normals)
        c2 = time.perf_counter()
        T_mc = e.T_map_base @ T_bc
        tsdf[0.05].integrate(f.depth_m, intr, T_mc)
        c3 = time.perf_counter()
        tsdf[0.02].integrate(f.depth_m, intr, T_mc)
        c4 = time.perf_counter()
        om.update(icp.points, normals, icp.instance, T_mc)
        c5 = time.perf_counter()
        fc = depth_to_cloud(f.depth_m, intr, qcfg.min_depth_m, qcfg.max_depth_m, f.instance_ids)
        qm.update(transform_points(T_mc, fc.points), fc.instance, tuple(e.T_map_base[:2, 3]))
        c6 = time.perf_counter()
        qm.observation()
        c7 = time.perf_counter()
        for k, a, b in [("backproject", c0, c1), ("pose", c1, c2), ("tsdf_5cm", c2, c3),
                        ("tsdf_2cm", c3, c4), ("object_map", c4, c5), ("quality_map", c5, c6),
                        ("observation", c6, c7)]:  # fmt: skip
            t[k].append((b - a) * 1000)
    ext = {}
    for v, fu in tsdf.items():
        a = time.perf_counter()
        n = len(fu.surface_points())
        b = time.perf_counter()
        m = len(fu.mesh().triangles)
        c = time.perf_counter()
        ext[f"{int(v * 100)}cm"] = {
            "surface_ms": (b - a) * 1000, "surface_points": n, "mesh_ms": (c - b) * 1000,
            "triangles": m, "blocks": fu.blocks_used, "capacity_used": fu.capacity_used,
        }  # fmt: skip
    skip = min(5, len(frames) // 4)  # JIT and page-fault warm-up
    stats = {k: {"mean_ms": float(np.mean(v[skip:])), "p95_ms": float(np.percentile(v[skip:], 95))}
             for k, v in t.items()}  # fmt: skip
    return stats, ext


# ------------------------------------------------------------------ end to end, two processes


def end_to_end(frames, world, categories, rate_hz: float, tmp: Path) -> dict:
    import json

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2
    from std_msgs.msg import String, UInt8MultiArray

    from scanbot_common import conversions as cv
    from scanbot_common import dds, qos
    from scanbot_common.testing import allocate_domain_id

    prefix = HERE.parent / "install" / "scanbot_perception" / "lib" / "scanbot_perception"
    with allocate_domain_id() as domain:
        env = dds.node_environment(domain_id=domain)
        os.environ.update(env)
        x, y, z = world.T_base_camera[:3, 3]
        procs = [
            subprocess.Popen(
                [str(prefix / "slam_fusion"), "--ros-args", "-p", f"camera_xyz_m:=[{x},{y},{z}]",
                 "-p", f"output_dir:={tmp}"], env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ),
            subprocess.Popen([str(prefix / "quality_map")], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        ]  # fmt: skip
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node("bench_driver", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            pubs = {
                "depth": node.create_publisher(Image, "/camera/depth/image_raw", qos.SENSOR),
                "inst": node.create_publisher(Image, "/camera/instances/image_raw", qos.SENSOR),
                "info": node.create_publisher(CameraInfo, "/camera/depth/camera_info", qos.SENSOR),
                "odom": node.create_publisher(Odometry, "/odom", qos.COMMAND),
                "cat": node.create_publisher(String, "/camera/instances/categories", qos.LATCHED),
            }
            poses, qmaps, diag = [], [], {}
            sent: dict[int, float] = {}
            latency = []

            def on_pose(m):
                s = cv.time_to_ns(m.header.stamp)
                poses.append(s)
                if s in sent:
                    latency.append(time.perf_counter() - sent[s])

            node.create_subscription(Odometry, "/scanbot/pose", on_pose, qos.COMMAND)
            node.create_subscription(
                PointCloud2, "/scanbot/frame_cloud", lambda m: None, qos.SENSOR
            )
            node.create_subscription(
                UInt8MultiArray, "/scanbot/quality_map", qmaps.append, qos.LATCHED
            )

            def on_diag(m):
                for st in m.status:
                    diag[st.name] = {v.key: v.value for v in st.values}

            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.COMMAND)
            pubs["cat"].publish(
                String(data=json.dumps({str(k): v for k, v in categories.items()}))
            )
            info = cv.intrinsics_to_camera_info(world.intrinsics, "camera_depth_optical_frame")
            # wait until both nodes are up (their diagnostics arrive)
            deadline = time.monotonic() + 30
            while len(diag) < 2 and time.monotonic() < deadline:
                pubs["info"].publish(info)
                ex.spin_once(timeout_sec=0.1)
            if len(diag) < 2:
                raise RuntimeError("nodes did not come up within 30 s")
            period = 1.0 / rate_hz
            t0 = time.perf_counter()
            for i, f in enumerate(frames):
                stamp = int((f.stamp_s + 1.0) * 1e9)
                pubs["odom"].publish(
                    cv.transform_to_odometry(f.T_odom_base, "odom", "base_link", stamp)
                )
                pubs["info"].publish(info)
                pubs["inst"].publish(cv.ids_to_instance_image(f.instance_ids, "cam", stamp))
                sent[stamp] = time.perf_counter()
                pubs["depth"].publish(cv.metres_to_depth_image(f.depth_m, "cam", stamp))
                while time.perf_counter() < t0 + (i + 1) * period:
                    ex.spin_once(timeout_sec=0.002)
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
            wall = time.perf_counter() - t0
            q_frames = next(
                (int(v["frames"]) for k, v in diag.items() if k.endswith("quality_map")), 0
            )
            return {
                "rate_hz": rate_hz,
                "frames_sent": len(frames),
                "poses_out": len(set(poses)),
                "quality_map_frames": q_frames,
                "quality_map_messages": len(qmaps),
                "pose_latency_ms_mean": float(np.mean(latency) * 1000) if latency else None,
                "pose_latency_ms_p95": float(np.percentile(latency, 95) * 1000)
                if latency
                else None,
                "wall_s": wall,
            }
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
            ex.shutdown()
            node.destroy_node()
            ctx.try_shutdown()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames (smoke run)")
    args = ap.parse_args()
    n = 40 if args.quick else 200
    scene, world, frames = drive("medium", 900, 1e9, max_frames=n)
    cats = scene.categories()
    stats, extraction = time_components(frames, world, cats)
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        e2e = [end_to_end(frames, world, cats, r, Path(tmp)) for r in (10.0, 20.0)]
    cam = world.config.camera
    rows = "\n".join(f"| {k} | {v['mean_ms']:.1f} | {v['p95_ms']:.1f} |" for k, v in stats.items())
    chain = sum(
        stats[k]["mean_ms"]
        for k in ("backproject", "pose", "tsdf_5cm", "object_map", "quality_map")
    )
    ex_rows = "\n".join(
        f"| {k} | {v['surface_ms']:.0f} | {v['surface_points']} | {v['mesh_ms']:.0f} | "
        f"{v['triangles']} | {v['blocks']} ({100 * v['capacity_used']:.0f} %) |"
        for k, v in extraction.items()
    )
    e2e_rows = "\n".join(
        f"| {r['rate_hz']:.0f} | {r['frames_sent']} | {r['poses_out']} | {r['quality_map_frames']} | "
        f"{r['pose_latency_ms_mean'] or float('nan'):.0f} / {r['pose_latency_ms_p95'] or float('nan'):.0f} |"
        for r in e2e
    )
    md = f"""### Perception (scanbot_perception)

Per frame at the default camera ({cam.width_px}×{cam.height_px}, {cam.hfov_deg:.0f}° HFOV), {len(frames)}
frames of a drive through generated house medium/900 (the evaluation's realistic sensor,
`sensor_preset("realistic")`: depth noise, dropouts, 0.35–4 m range, biased odometry), one process:

| stage | mean ms | p95 ms |
|---|---|---|
{rows}

Chain (back-projection + pose + TSDF 5 cm + object map + quality map): **{chain:.1f} ms/frame**
→ {1000 / chain:.0f} Hz on one core. TSDF 2 cm and the policy observation are listed apart (not per frame
in the node). Extraction after the drive:

| TSDF voxel | surface ms | points | mesh ms | triangles | blocks used (of capacity) |
|---|---|---|---|---|---|
{ex_rows}

End to end, `slam_fusion` and `quality_map` as separate processes over Fast DDS (shipped profile),
frames replayed at a fixed rate:

| depth rate Hz | frames sent | poses out | fused into quality map | pose latency mean / p95 ms |
|---|---|---|---|---|
{e2e_rows}
"""
    write("perception", {"components_ms": stats, "extraction": extraction, "end_to_end": e2e,
                         "frames": len(frames), "camera": [cam.width_px, cam.height_px, cam.hfov_deg],
                         "noise": NOISE}, md,
          "python bench/bench_perception.py" + (" --quick" if args.quick else ""))  # fmt: skip
    print(md)


if __name__ == "__main__":
    main()
