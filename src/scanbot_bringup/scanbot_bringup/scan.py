"""``scanbot scan``: an autonomous scan of a simulated house as the real multi-process ROS graph.

Starts ``launch/sim.launch.yaml`` with the launcher on a private DDS domain (simulator,
SLAM/fusion, quality map, navigator, global and local policy, recorder, mission), shows the
mission's progress, ends when the mission does, then evaluates the run against the scene's
ground truth and leaves in the run directory:

    mesh_instances.ply, mesh_categories.ply   TSDF mesh coloured by instance / category
    quality_map.png (+ .npz)                  the 2D quality map's channels
    trajectory.png                            top-down ground-truth and estimated trajectory
    metrics.json                              MC, SC@2.5/5/10 cm, distance, time, termination
    bag/                                      the rosbag2 recording of the run (one MCAP file)
    logs/<node>.log                           every node's whole output (and launcher.log)

On a terminal the graph's output is one live status line (``--console status``; warnings and
errors above it); elsewhere every node's lines as they come (``--console plain``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

#: The graph's pose modes (slam_fusion ``pose.mode``) → the in-process evaluation's names.
EVAL_POSE_MODE = {"external": "gt", "odometry_icp": "slam", "odometry_model": "slam_model"}


def run_bags(run_dir: Path) -> list[Path]:
    """The bags of a run in recording order: ``bag``, then those of respawned recorders
    (``bag.2``, ``bag.3``, …), which go on where the killed one stopped."""
    extra = sorted((p for p in Path(run_dir).glob("bag.*") if p.suffix[1:].isdigit()),
                   key=lambda p: int(p.suffix[1:]))  # fmt: skip
    return [p for p in [Path(run_dir) / "bag", *extra] if p.is_dir()]


def merge_bags(run_dir: Path, log=print) -> int:
    """Merge every bag of a run into one MCAP file each (``consolidate_bag``); a bag the merge
    refuses (it would lose messages: a damaged segment) is kept as its segments, which every
    reader and the metrics read as well, and said so. Returns how many were refused."""
    from scanbot_bringup.core.bag import consolidate_bag

    refused = 0
    for bag in run_bags(run_dir):
        try:
            consolidate_bag(bag)
        except RuntimeError as exc:
            refused += 1
            log(f"WARNING: bag kept as 1 s segments, not merged: {exc}")
    return refused


#: a ground-truth step longer than this is the simulator's reset putting the robot back at the
#: start between two scans of one graph (a 0.5 m/s base at 25 Hz moves 2 cm), not travel
TELEPORT_M = 1.0


def run_metrics(run_dir: Path, split: str, seed: int, scan: int | None = None) -> dict:
    """Metrics of a finished graph run from its bag and saved mesh, against the scene's GT.

    ``scan``: only that scan of a multi-scan run (``scanbot soak``): the messages recorded
    after the mission's state with that ``scan`` number and before the next one's."""
    import open3d as o3d
    from rclpy.serialization import deserialize_message

    from scanbot_bringup.core import metrics
    from scanbot_bringup.core.bag import read_bag
    from scanbot_common import conversions as cv
    from scanbot_common.core.transforms import matrix_to_se2, wrap_angle
    from scanbot_sim_bridge.core import ground_truth as gt
    from scanbot_sim_bridge.core.scene import generate_scene

    scene = generate_scene(split, seed)
    out: dict = {"split": split, "seed": seed, "pose_source": "graph"}
    grid = cloud = objects = None
    gt_poses, est_poses, mission = [], [], None
    goals: dict[str, list] = {"roi": [], "nbv": []}
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import OccupancyGrid, Odometry
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    current = 1  # the scan the messages belong to (the mission's state says when it changes)
    for topic, _, _, raw in (m for bag in run_bags(run_dir) for m in read_bag(bag)):
        if topic == "/scanbot/mission":
            state = json.loads(deserialize_message(bytes(raw), String).data)
            current = int(state.get("scan", 1))
            if scan is None or current == scan:
                mission = state
            continue
        if scan is not None and current != scan:
            continue
        if topic == "/scanbot/occupancy":
            grid = raw
        elif topic == "/scanbot/map_cloud":
            cloud = raw
        elif topic == "/scanbot/object_map":
            objects = raw
        elif topic == "/sim/ground_truth/odom":
            gt_poses.append(matrix_to_se2(cv.odometry_to_transform(
                deserialize_message(bytes(raw), Odometry)).T))  # fmt: skip
        elif topic == "/scanbot/pose":
            est_poses.append(matrix_to_se2(cv.odometry_to_transform(
                deserialize_message(bytes(raw), Odometry)).T))  # fmt: skip
        elif topic in ("/scanbot/roi_goal", "/scanbot/nbv_goal"):
            pos = deserialize_message(bytes(raw), PoseStamped).pose.position
            goals["roi" if topic.endswith("roi_goal") else "nbv"].append([pos.x, pos.y])
    out["goals"] = goals
    if grid is not None:
        occ = cv.occupancy_to_grid(deserialize_message(bytes(grid), OccupancyGrid))
        out["mc"] = metrics.map_completeness(occ, gt.free_space_grid(scene))
    # SC as in the in-process runner: the TSDF surface points (the last /scanbot/map_cloud);
    # the saved mesh's vertices when the bag has no map cloud
    mesh_path = run_dir / ("mesh_instances.ply" if (scan or 1) == 1 else
                           f"scan_{scan}/mesh_instances.ply")  # fmt: skip
    recon = None
    if cloud is not None:
        recon, _ = cv.cloud_to_points(deserialize_message(bytes(cloud), PointCloud2))
        out["sc_reconstruction"] = "TSDF surface points (/scanbot/map_cloud)"
    elif mesh_path.exists():
        recon = np.asarray(o3d.io.read_triangle_mesh(str(mesh_path)).vertices)
        out["sc_reconstruction"] = "TSDF mesh vertices"
    if recon is not None:
        s = gt.surface_samples(scene, 100.0, seed=0)
        out["sc"] = {str(k): v for k, v in metrics.scene_completeness(
            s.points, s.weights_m2, recon).items()}  # fmt: skip
    tg = np.asarray(gt_poses)
    if len(tg) > 1:
        step = np.hypot(np.diff(tg[:, 0]), np.diff(tg[:, 1]))
        moved = step <= TELEPORT_M
        dist = float(np.sum(step[moved]))
        rot = float(np.sum(np.abs([wrap_angle(a) for a in np.diff(tg[:, 2])[moved]])))
        out.update(distance_m=dist, rotation_rad=rot, time_s=metrics.travel_time_s(dist, rot))
    if mission is not None:
        out["mission"] = mission
    if objects is not None:
        arr = cv.cloud_to_structured(deserialize_message(bytes(objects), PointCloud2))
        vox = gt.object_voxels(scene)
        centres = np.stack([arr["x"], arr["y"], arr["z"]], axis=1)
        obj = metrics.object_scores(vox.centers, vox.instance, centres, arr["instance"],
                                    arr["quality"], vox.voxel_size_m)  # fmt: skip
        out.update(oc=obj.oc, oq=obj.oq)
    else:
        out["omitted"] = ["oc", "oq"]  # no object map in the bag
    out["_trajectories"] = (tg, np.asarray(est_poses))
    return out


def _slam_args(split: str, seed: int) -> dict[str, str]:
    """Graph arguments of SLAM poses as the in-process runner has them: the odometry anchored
    at the scene's start pose (the map frame of the GT)."""
    from scanbot_sim_bridge.core.scene import generate_scene

    start = generate_scene(split, seed).start
    return {"odom_origin": f"[{start.x_m}, {start.y_m}, {start.yaw_rad}]"}


def _sensor_args(split: str, seed: int, sensor: str, pose_mode: str) -> dict[str, str]:
    """Graph arguments of the sensor model exactly as the in-process runner applies it
    (``episode.sensor_world``): every depth and odometry noise parameter and the camera's
    range; the noise seeded by the scene seed."""
    from dataclasses import asdict

    from scanbot_bringup.core.episode import EpisodeConfig, sensor_world

    world = sensor_world(EpisodeConfig(split=split, seed=seed, sensor=sensor,
                                       pose_mode=EVAL_POSE_MODE[pose_mode]))  # fmt: skip
    args = {k: str(v) for k, v in asdict(world.noise).items() if k != "seed"}
    args["camera_min_range_m"] = str(world.camera.min_range_m)
    args["camera_max_range_m"] = str(world.camera.max_range_m)
    return args


def _map_args(split: str, seed: int) -> dict[str, str]:
    """Graph arguments of the quality map's size for the scene (the in-process runner's): the
    smallest 12 m multiple ≥ 36 m that covers the house from its start, and its global_pool."""
    from scanbot_bringup.core.fusion import map_size_for_scene
    from scanbot_perception.config import QualityMapConfig
    from scanbot_sim_bridge.core.scene import generate_scene

    cfg = QualityMapConfig().sized(map_size_for_scene(generate_scene(split, seed)))
    return {"map_size_m": f"{cfg.map_size_m:.1f}", "map_global_pool": str(cfg.global_pool)}


def add_scan_arguments(p: argparse.ArgumentParser) -> None:
    """The options of a graph scan (``scanbot scan`` and ``scanbot soak`` share them)."""
    p.add_argument("--graph", default="sim", choices=["sim", "robot"],
                   help="sim: sim.launch.yaml; robot: robot.launch.yaml as a Fetch runs it, "
                        "fed by the simulator under the Fetch's topic names at 640 x 480 "
                        "(estimated poses only; the default planners)")  # fmt: skip
    p.add_argument("--split", default="small")
    p.add_argument("--seed", type=int, default=100_000)
    p.add_argument("--pose-mode", default="external",
                   choices=["external", "odometry_icp", "odometry_model"],
                   help="external = ground-truth pose; odometry_icp = KISS-ICP on odometry; "
                        "odometry_model = frame-to-model tracking against the TSDF, fused with "
                        "odometry (both with the in-process SLAM mode's odometry noise)")  # fmt: skip
    p.add_argument("--sensor", default="realistic", choices=["realistic", "ideal"],
                   help="depth and odometry noise model (scanbot_sim_bridge sensor_preset)")  # fmt: skip
    p.add_argument("--global-policy", default="frontier", choices=["frontier", "random", "learned"],
                   help="the global_policy node's policy (learned: --model)")  # fmt: skip
    p.add_argument(
        "--model",
        default="",
        metavar="DIR",
        help="the learned policy's model directory (default: models/global_policy)",
    )
    p.add_argument(
        "--local-policy",
        default="greedy",
        choices=["greedy", "learned"],
        help="the local_policy node's policy (learned: --local-model)",
    )
    p.add_argument("--local-model", default="", metavar="DIR",
                   help="the learned local policy's model directory (default: "
                        "models/local_policy)")  # fmt: skip
    p.add_argument("--clock-jump-at-s", type=float, default=0.0,
                   help="a clock fault: at this sim time the clock jumps (0 = never)")  # fmt: skip
    p.add_argument("--clock-jump-s", type=float, default=0.0,
                   help="by this much (negative: back in time)")  # fmt: skip
    p.add_argument("--real-time-factor", type=float, default=1.0)
    p.add_argument("--max-distance-m", type=float, default=60.0)
    p.add_argument("--timeout-s", type=float, default=3600.0, help="wall-clock limit")
    p.add_argument("--domain-id", type=int, default=None, help="default: a free private one")
    p.add_argument(
        "--console",
        choices=("auto", "status", "plain"),
        default="auto",
        help="auto: one live status line on a terminal, plain lines otherwise",
    )


def resolve_models(a, p: argparse.ArgumentParser) -> tuple[str, str]:
    """The absolute model directories the learned policies of ``a`` need ("" = not used)."""
    model = ""
    if a.global_policy == "learned":
        from scanbot_global_planner.core.learned import find_model_dir

        try:
            model = str(find_model_dir(a.model).resolve())
        except FileNotFoundError as exc:
            p.error(f"--model: {exc}")
    local_model = ""
    if a.local_policy == "learned":
        from scanbot_local_planner.core.learned_nbv import find_model_dir as local_model_dir

        try:
            local_model = str(local_model_dir(a.local_model).resolve())
        except FileNotFoundError as exc:
            p.error(f"--local-model: {exc}")
    return model, local_model


#: what the robot graph's recorder adds when the simulator stands in for the Fetch: the ground
#: truth and the object map the evaluation reads (a robot has neither in its bag)
ROBOT_GRAPH_EVAL_TOPICS = ("/sim/ground_truth/odom:nav_msgs/msg/Odometry",
                           "/scanbot/object_map:sensor_msgs/msg/PointCloud2@30.0")  # fmt: skip


def _camera_mount_args(sim_graph) -> dict[str, str]:
    """robot.launch.yaml's camera_xyz / camera_rpy for the camera fetch_sim.launch.yaml
    simulates (its tilt and height), as a robot's URDF would give them."""
    from scipy.spatial.transform import Rotation

    from scanbot_sim_bridge.config import CameraConfig

    g = sim_graph.args
    T = CameraConfig(hfov_deg=float(g["hfov_deg"]), tilt_deg=float(g["tilt_deg"])).T_base_camera()
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")  # slam_fusion's mount convention
    return {"camera_xyz": "[" + ", ".join(f"{v:.6f}" for v in T[:3, 3]) + "]",
            "camera_rpy": "[" + ", ".join(f"{v:.6f}" for v in rpy) + "]"}  # fmt: skip


def robot_graph(a, run_dir: Path):
    """robot.launch.yaml — the graph a Fetch runs, its topic names, 640 × 480 head camera,
    control on odometry + map→odom — fed by fetch_sim.launch.yaml (the simulator under the
    Fetch's names and resolution), the odometry anchored at the scene's start pose."""
    from dataclasses import replace

    from scanbot_bringup.graph import Graph, find_pkg_share, load_graph

    share = find_pkg_share("scanbot_bringup") / "launch"
    sim = load_graph(share / "fetch_sim.launch.yaml", {
        "split": a.split, "seed": str(a.seed), "real_time_factor": str(a.real_time_factor)})  # fmt: skip
    robot = load_graph(share / "robot.launch.yaml", {
        "run_dir": str(run_dir), "pose_mode": a.pose_mode,
        "max_distance_m": str(a.max_distance_m), **_slam_args(a.split, a.seed),
        **_camera_mount_args(sim)})  # fmt: skip
    sensor = _sensor_args(a.split, a.seed, a.sensor, a.pose_mode)  # the evaluation's sensor
    camera = {
        "camera_min_range_m": "camera.min_range_m",
        "camera_max_range_m": "camera.max_range_m",
    }
    sim_nodes = tuple(replace(n, params=(*n.params, *((camera.get(k, f"noise.{k}"), v)
                                                       for k, v in sensor.items())))
                      for n in sim.nodes)  # fmt: skip
    nodes = []
    for n in robot.nodes:
        if n.name == "recorder":
            params = tuple((k, [*v, *ROBOT_GRAPH_EVAL_TOPICS] if k == "topics" else v)
                           for k, v in n.params)  # fmt: skip
            n = replace(n, params=params)
        nodes.append(n)
    return Graph((*sim_nodes, *nodes), {**sim.args, **robot.args}, "robot + fetch_sim")


def build_graph(a, run_dir: Path, model: str, local_model: str, scans: int = 1):
    """sim.launch.yaml with the arguments of the scan ``a`` (and ``scans`` in one graph);
    with ``a.graph == "robot"`` the robot graph fed by the simulator (:func:`robot_graph`)."""
    from scanbot_bringup.graph import find_pkg_share, load_graph

    if getattr(a, "graph", "sim") == "robot":
        return robot_graph(a, run_dir)
    return load_graph(
        find_pkg_share("scanbot_bringup") / "launch" / "sim.launch.yaml",
        {"split": a.split, "seed": str(a.seed), "run_dir": str(run_dir),
         "pose_mode": a.pose_mode, "real_time_factor": str(a.real_time_factor),
         **(_slam_args(a.split, a.seed) if a.pose_mode != "external" else {}),
         **_sensor_args(a.split, a.seed, a.sensor, a.pose_mode),
         **_map_args(a.split, a.seed),
         "global_policy": a.global_policy, "model_path": model,
         "local_policy": a.local_policy, "local_model_path": local_model,
         "max_distance_m": str(a.max_distance_m), "scans": str(scans),
         "clock_jump_at_s": str(a.clock_jump_at_s), "clock_jump_s": str(a.clock_jump_s)},
    )  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scanbot scan", description=__doc__.splitlines()[0])
    add_scan_arguments(p)
    p.add_argument("--out", default="", help="run directory (default runs/<time>)")
    a = p.parse_args(argv)
    from scanbot_bringup.launcher import Launcher
    from scanbot_bringup.report import plot_trajectory
    from scanbot_common.dds import allocate_domain_id

    model, local_model = resolve_models(a, p)
    if a.graph == "robot" and (a.pose_mode == "external" or model or local_model
                               or a.clock_jump_at_s):  # fmt: skip
        p.error(
            "--graph robot: the robot graph has no ground-truth pose, learned-policy or "
            "clock-fault options: use --pose-mode odometry_model or odometry_icp"
        )
    run_dir = Path(a.out or f"runs/{time.strftime('%Y%m%d_%H%M%S')}").resolve()
    if (run_dir / "bag").exists():
        p.error(f"{run_dir} already holds a run; choose another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    graph = build_graph(a, run_dir, model, local_model)
    print(f"scan: {a.split} house, seed {a.seed}, run directory {run_dir}", flush=True)
    from scanbot_bringup.console import make_console

    def launch(domain: int):
        return Launcher(graph, domain, use_sim_time=True, log_dir=run_dir / "logs",
                        console=make_console(a.console)).run(a.timeout_s)  # fmt: skip

    if a.domain_id is None:
        with allocate_domain_id() as domain:
            res = launch(domain)
    else:
        res = launch(a.domain_id)
    if not res.ok:
        print(f"scan FAILED: {res.reason} (every node's log: {run_dir / 'logs'})", file=sys.stderr)
        return 1
    # the recorder wrote crash-safe 1 s segments; one file is what Foxglove and mcap open
    print("scan: merging the bag's segments into one MCAP file", flush=True)
    t0 = time.perf_counter()
    merge_bags(run_dir, lambda text: print(f"scan: {text}", file=sys.stderr, flush=True))
    t1 = time.perf_counter()
    print(f"scan: bag merged in {t1 - t0:.1f} s; computing the metrics", flush=True)
    m = run_metrics(run_dir, a.split, a.seed)
    print(f"scan: metrics in {time.perf_counter() - t1:.1f} s", flush=True)
    tg, te = m.pop("_trajectories")
    ep = {"episode": run_dir.name, "scene": {"split": a.split, "seed": a.seed},
          "config": {"pose_mode": EVAL_POSE_MODE[a.pose_mode],
                     "sensor": a.sensor},
          "trajectory_gt": tg.tolist(), "trajectory_est": te.tolist(),
          "final": {"sc": m.get("sc", {"0.05": float("nan")}), "mc": m.get("mc", float("nan")),
                    "distance_m": m.get("distance_m", 0.0)},
          "termination": (m.get("mission") or {}).get("termination"),
          "goals": m.get("goals", {})}  # fmt: skip
    plot_trajectory(ep, run_dir / "trajectory.png")
    (run_dir / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    sc = m.get("sc", {}).get("0.05", float("nan"))
    print(f"scan done: MC {m.get('mc', float('nan')):.3f}, SC@5cm {sc:.3f}, "
          f"{m.get('distance_m', 0.0):.1f} m; outputs in {run_dir}:")  # fmt: skip
    for f in sorted(run_dir.iterdir()):
        print(f"  {f.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
