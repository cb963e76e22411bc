"""sim_render: write a top-down PNG of a scene (walls, objects by category, free space, rooms,
start) and a few camera frames (depth + instances) from reachable poses.

    sim_render --split small --seed 0 --out runs/render          # generated scene
    sim_render --scene house.json --frames 6 --out runs/render     # a scene file
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from scanbot_common.core.grid import FREE
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_sim_bridge.config import CameraConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.generator import CATEGORIES, ROBOT_RADIUS_M
from scanbot_sim_bridge.core.raycast import RayCaster
from scanbot_sim_bridge.core.scene import Scene, generate_scene


def category_colours() -> dict[str, tuple]:
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return {c: cmap(i % 20) for i, c in enumerate(CATEGORIES)}


def top_down(scene: Scene, path: Path, px_per_m: float = 40.0) -> Path:
    """Top-down map: free space (reachable for the robot radius darker), walls, objects."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    x0, y0, x1, y1 = scene.bounds_m
    w_in, h_in = (x1 - x0) * px_per_m / 100, (y1 - y0) * px_per_m / 100
    fig, ax = plt.subplots(figsize=(max(4.0, w_in + 2.5), max(3.0, h_in)), dpi=100)
    free = gt.free_space_grid(scene)
    reach = gt.reachable_grid(scene, ROBOT_RADIUS_M)
    img = np.ones(free.data.shape + (3,))
    img[free.data == FREE] = (0.86, 0.93, 0.86)
    img[reach.data == FREE] = (0.70, 0.87, 0.70)
    ox, oy = free.origin_xy_m
    ext = (ox, ox + free.width * free.resolution_m, oy, oy + free.height * free.resolution_m)
    ax.imshow(img, origin="lower", extent=ext, interpolation="nearest")
    for b in scene.walls_m:
        lintel = b[2] > 0
        ax.add_patch(
            Rectangle(
                (b[0], b[1]), b[3] - b[0], b[4] - b[1],
                facecolor="0.75" if lintel else "0.15", edgecolor="none",
            )
        )  # fmt: skip
    colours = category_colours()
    used = {}
    for o in scene.objects:
        col = colours.get(o.category, (0.5, 0.5, 0.5, 1))
        used[o.category] = col
        for b in sorted(o.boxes_m, key=lambda b: b[5]):
            ax.add_patch(
                Rectangle((b[0], b[1]), b[3] - b[0], b[4] - b[1], facecolor=col,
                          edgecolor="k", linewidth=0.2)
            )  # fmt: skip
    for r in scene.rooms:
        cx, cy = (r.rect_m[0] + r.rect_m[2]) / 2, (r.rect_m[1] + r.rect_m[3]) / 2
        ax.text(cx, cy, f"{r.type}\n#{r.id}", ha="center", va="center", fontsize=6, alpha=0.7)
    s = scene.start
    ax.add_patch(plt.Circle((s.x_m, s.y_m), ROBOT_RADIUS_M, color="r", alpha=0.6))
    ax.arrow(s.x_m, s.y_m, 0.6 * np.cos(s.yaw_rad), 0.6 * np.sin(s.yaw_rad), color="r", width=0.04)
    for cat, col in sorted(used.items()):
        ax.plot([], [], "s", color=col, label=cat)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.3, y1 + 0.3)
    ax.set_aspect("equal")
    area = scene.navigable_area_m2
    area = gt.navigable_area_m2(scene) if area is None else area
    ax.set_title(
        f"{scene.split} seed {scene.seed} · {area:.1f} m² navigable · "
        f"{len(scene.rooms)} rooms · {len(scene.objects)} objects",
        fontsize=8,
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def camera_frames(scene: Scene, out: Path, n: int, camera: CameraConfig, seed: int = 0):
    """``n`` frames from random reachable poses: depth (viridis) | instances (by id)."""
    if n <= 0:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reach = gt.reachable_grid(scene, ROBOT_RADIUS_M)
    cells = np.argwhere(reach.data == FREE)
    rng = np.random.default_rng(seed)
    pick = cells[rng.integers(len(cells), size=n)]
    xy = reach.cell_to_world(pick)
    poses = np.stack(
        [se2_to_matrix(x, y, rng.uniform(-np.pi, np.pi)) @ camera.T_base_camera() for x, y in xy]
    )
    depth, ids = RayCaster(scene).render(
        poses, camera.intrinsics(), camera.min_range_m, camera.max_range_m
    )
    paths = []
    cmap = matplotlib.colormaps["tab20"]
    for k in range(n):
        fig, axes = plt.subplots(1, 2, figsize=(8, 4), dpi=100)
        axes[0].imshow(depth[k], cmap="viridis", vmin=0, vmax=camera.max_range_m * 0.6)
        axes[0].set_title(
            f"depth (m), NaN white · pose ({xy[k][0]:.1f}, {xy[k][1]:.1f})", fontsize=8
        )
        rgb = np.ones(ids[k].shape + (3,))
        m = ids[k] > 0
        rgb[m] = cmap(ids[k][m] % 20)[:, :3]
        rgb[~m & np.isfinite(depth[k])] = 0.8
        axes[1].imshow(rgb)
        names = sorted({scene.object(int(i)).category for i in np.unique(ids[k][m])})
        axes[1].set_title("instances: " + ", ".join(names[:6]), fontsize=8)
        for a in axes:
            a.axis("off")
        fig.tight_layout()
        p = out / f"frame_{k:02d}.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="sim_render", description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="small")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", default="", help="scene JSON file (instead of --split/--seed)")
    ap.add_argument("--out", default="runs/render")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--hfov-deg", type=float, default=90.0)
    args = ap.parse_args(argv)
    try:
        scene = Scene.load(args.scene) if args.scene else generate_scene(args.split, args.seed)
        cam = CameraConfig(width_px=args.width, height_px=args.height, hfov_deg=args.hfov_deg)
    except ValueError as e:
        print(f"sim_render: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scene.save(out / "scene.json")
    written = [top_down(scene, out / "top_down.png")]
    written += camera_frames(scene, out, max(0, args.frames), cam, seed=args.seed)
    for p in [out / "scene.json", *written]:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
