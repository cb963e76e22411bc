"""Simulator benchmarks: scene generation per split, render time per frame, batched ray-caster
throughput and its agreement with pybullet, sim steps per second.

    python bench/bench_sim.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import write  # noqa: E402

from scanbot_common.core.transforms import se2_to_matrix  # noqa: E402
from scanbot_sim_bridge.config import CameraConfig, WorldConfig  # noqa: E402
from scanbot_sim_bridge.core import ground_truth as gt  # noqa: E402
from scanbot_sim_bridge.core.generator import GENERATOR_VERSION, ROBOT_RADIUS_M  # noqa: E402
from scanbot_sim_bridge.core.pybullet_world import PyBulletWorld  # noqa: E402
from scanbot_sim_bridge.core.raycast import RayCaster  # noqa: E402
from scanbot_sim_bridge.core.scene import SPLITS, generate_scene  # noqa: E402
from scanbot_sim_bridge.core.world import SimWorld  # noqa: E402


def best_of(fn, repeats: int) -> float:
    """Fastest wall time of ``repeats`` calls (seconds): the least disturbed by other load."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def random_poses(scene, cam: CameraConfig, n: int, seed: int) -> np.ndarray:
    reach = gt.reachable_grid(scene, ROBOT_RADIUS_M)
    cells = np.argwhere(reach.data == 0)
    rng = np.random.default_rng(seed)
    xy = reach.cell_to_world(cells[rng.integers(len(cells), size=n)])
    return np.stack(
        [se2_to_matrix(x, y, rng.uniform(-math.pi, math.pi)) @ cam.T_base_camera() for x, y in xy]
    )


def bench_generation(seeds: int) -> dict:
    out = {}
    for split in SPLITS:
        gen, gtt, areas, objs = [], [], [], []
        for seed in range(seeds):
            t = time.perf_counter()
            s = generate_scene(split, seed)
            gen.append(time.perf_counter() - t)
            t = time.perf_counter()
            gt.reachable_grid(s, ROBOT_RADIUS_M)
            gt.surface_samples(s)
            gt.object_voxels(s)
            gtt.append(time.perf_counter() - t)
            areas.append(s.navigable_area_m2)
            objs.append(len(s.objects))
        out[split] = {
            "seeds": seeds,
            "generate_s_mean": statistics.mean(gen),
            "generate_s_max": max(gen),
            "ground_truth_s_mean": statistics.mean(gtt),
            "area_m2_min": min(areas),
            "area_m2_max": max(areas),
            "objects_mean": statistics.mean(objs),
        }
    return out


def bench_render(scene, cam: CameraConfig, n: int) -> dict:
    intr = cam.intrinsics()
    poses = random_poses(scene, cam, n, seed=1)
    rc = RayCaster(scene)
    rc.render(poses[:2], intr)  # compile / load the numba cache
    t_rc = best_of(lambda: [rc.render(T, intr) for T in poses], 3) / n
    pw = PyBulletWorld(scene)
    pw.render(poses[0], intr)
    t_pb = best_of(lambda: [pw.render(T, intr) for T in poses], 2) / n
    pw.close()
    return {"raycast_ms": 1e3 * t_rc, "pybullet_ms": 1e3 * t_pb}


def bench_batched(scene, cam: CameraConfig, batch: int, threads: int, cpu_time: bool = False):
    """Frames per second of wall time (or, with ``cpu_time``, per CPU-second of this process,
    which other jobs on a shared machine hardly disturb)."""
    intr = cam.intrinsics()
    poses = random_poses(scene, cam, batch, seed=2)
    rc = RayCaster(scene)
    numba.set_num_threads(threads)
    rc.render(poses[:4], intr)
    for _ in range(3):  # warm the thread pool and caches
        rc.render(poses, intr)
    if cpu_time:
        times = []
        for _ in range(5):
            t = time.process_time()
            rc.render(poses, intr)
            times.append(time.process_time() - t)
        dt = min(times)
    else:
        dt = best_of(lambda: rc.render(poses, intr), 5)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return batch / dt


def agreement(scene, cam: CameraConfig, n: int) -> dict:
    intr = cam.intrinsics()
    poses = random_poses(scene, cam, n, seed=3)
    d_rc, i_rc = RayCaster(scene).render(poses, intr, cam.min_range_m, cam.max_range_m)
    pw = PyBulletWorld(scene)
    pb = [pw.render(T, intr, cam.min_range_m, cam.max_range_m) for T in poses]
    pw.close()
    d_pb, i_pb = np.stack([p[0] for p in pb]), np.stack([p[1] for p in pb])
    both = np.isfinite(d_rc) & np.isfinite(d_pb)
    err = np.abs(d_rc - d_pb)[both]
    return {
        "frames": n,
        "median_abs_depth_diff_m": float(np.median(err)),
        "p99_abs_depth_diff_m": float(np.percentile(err, 99)),
        "valid_mask_agreement": float((np.isfinite(d_rc) == np.isfinite(d_pb)).mean()),
        "instance_id_match": float((i_rc == i_pb).mean()),
    }


def bench_steps(scene, steps: int) -> dict:
    world = SimWorld(scene, WorldConfig())
    rng = np.random.default_rng(0)
    cmds = rng.uniform([-0.3, -1.5], [1.0, 1.5], size=(steps // 25 + 1, 2))

    def drive(render_every=0):
        for k in range(steps):
            world.step(*cmds[k // 25])
            if render_every and k % render_every == 0:
                world.render()

    world.render()
    t = best_of(drive, 2)
    t_cam = best_of(lambda: drive(5), 2)
    return {"steps_per_s": steps / t, "steps_per_s_with_camera_10hz": steps / t_cam}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer seeds and frames")
    args = ap.parse_args(argv)
    q = args.quick
    cam = CameraConfig()  # the default camera: 128×128, 90°, level, 1.25 m
    medium = generate_scene("medium", 0)
    load_start = os.getloadavg()[0]
    data = {
        "generator_version": GENERATOR_VERSION,
        "numba_threads": numba.config.NUMBA_NUM_THREADS,
    }
    data["generation"] = bench_generation(3 if q else 10)
    data["render_default_128x128"] = bench_render(medium, cam, 20 if q else 60)
    data["render_320x240"] = bench_render(medium, CameraConfig(width_px=320, height_px=240), 10)
    data["render_640x480"] = bench_render(medium, CameraConfig(width_px=640, height_px=480), 5)
    batch = 128 if q else 512
    data["raycast_batched_128x128"] = {
        "batch": batch,
        "frames_per_s_2_threads": bench_batched(medium, cam, batch, 2),
        "frames_per_s_1_thread": bench_batched(medium, cam, batch, 1),
        "frames_per_cpu_s_1_thread": bench_batched(medium, cam, batch, 1, cpu_time=True),
        "frames_per_s_2_threads_xlarge": bench_batched(generate_scene("xlarge", 0), cam, batch, 2),
        "frames_per_s_2_threads_tilt20_per_pixel": bench_batched(
            medium, CameraConfig(tilt_deg=20.0), batch, 2
        ),
    }
    data["agreement_vs_pybullet_128x128"] = agreement(medium, cam, 20 if q else 50)
    data["agreement_vs_pybullet_tilt20"] = agreement(medium, CameraConfig(tilt_deg=20.0), 20)
    data["sim_steps"] = bench_steps(medium, 2000 if q else 5000)
    data["load_average_1min"] = {"start": load_start, "end": os.getloadavg()[0]}

    g = data["generation"]
    rows = "\n".join(
        f"| {s} | {v['generate_s_mean'] * 1e3:.0f} (max {v['generate_s_max'] * 1e3:.0f}) | "
        f"{v['ground_truth_s_mean']:.2f} | {v['area_m2_min']:.0f}–{v['area_m2_max']:.0f} | "
        f"{v['objects_mean']:.0f} |"
        for s, v in g.items()
    )
    r, r3, r6 = data["render_default_128x128"], data["render_320x240"], data["render_640x480"]
    b = data["raycast_batched_128x128"]
    a, at = data["agreement_vs_pybullet_128x128"], data["agreement_vs_pybullet_tilt20"]
    st = data["sim_steps"]
    md = f"""## Simulator (`bench_sim`)

Generator {GENERATOR_VERSION}. Scene generation per split ({g["small"]["seeds"]} seeds each;
GT = reachable grid + surface samples + 2 cm object voxels):

| split | generate ms | GT s | navigable m² | objects |
|---|---|---|---|---|
{rows}

Single-frame render on `medium` seed 0 (ms/frame):

| resolution | ray caster (numba) | pybullet tiny renderer |
|---|---|---|
| 128×128 (default) | {r["raycast_ms"]:.2f} | {r["pybullet_ms"]:.2f} |
| 320×240 | {r3["raycast_ms"]:.2f} | {r3["pybullet_ms"]:.2f} |
| 640×480 | {r6["raycast_ms"]:.2f} | {r6["pybullet_ms"]:.2f} |

Batched ray caster, 128×128, batch {b["batch"]} (target ≥ 2,000 frames/s on 2 cores):
**{b["frames_per_s_2_threads"]:.0f} frames/s on 2 threads**, {b["frames_per_s_1_thread"]:.0f} on 1
(wall time); {b["frames_per_cpu_s_1_thread"]:.0f} frames per CPU-second on 1 thread;
{b["frames_per_s_2_threads_xlarge"]:.0f} on an extra-large house; tilted camera (20°, per-pixel
kernel) {b["frames_per_s_2_threads_tilt20_per_pixel"]:.0f}.

Agreement with pybullet on the same poses ({a["frames"]} level frames / 20 tilted): median
|Δdepth| {a["median_abs_depth_diff_m"] * 1e3:.3f} mm (p99 {a["p99_abs_depth_diff_m"] * 1e3:.2f} mm),
matching instance ids {a["instance_id_match"]:.4f}, valid-mask agreement
{a["valid_mask_agreement"]:.4f}; tilted: {at["median_abs_depth_diff_m"] * 1e3:.3f} mm,
{at["instance_id_match"]:.4f}.

Sim steps (50 Hz base with collision resolution, no ROS): {st["steps_per_s"]:.0f} steps/s;
with the default camera rendered at 10 Hz: {st["steps_per_s_with_camera_10hz"]:.0f} steps/s.

Machine load (1-min load average) {data["load_average_1min"]["start"]:.1f} at the start,
{data["load_average_1min"]["end"]:.1f} at the end: other jobs shared the 2 cores, so the
throughput figures are lower bounds (best of several repeats).
"""
    write("sim", data, md, "python bench/bench_sim.py" + (" --quick" if q else ""))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
