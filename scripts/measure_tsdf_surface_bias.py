"""Where the TSDF's extracted surface sits against the true one: the analytic test room of the
perception tests (src/scanbot_perception/test/synthetic.py), one noise-free 80 × 60 view from
1 m height, 3 cm voxels; per surface (a wall seen head-on, one seen obliquely, the floor) the
median signed distance of the surface points from the true plane, along its normal towards the
camera (docs/perception.md, "TSDF").

    python scripts/measure_tsdf_surface_bias.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src/scanbot_perception/test"))
from synthetic import MOUNT, base_pose, render  # noqa: E402

from scanbot_common.core.camera import CameraIntrinsics  # noqa: E402
from scanbot_perception.config import TSDFConfig  # noqa: E402
from scanbot_perception.core.tsdf import TSDFFusion  # noqa: E402

ROOM = ((-3.0, -2.5, 0.0), (3.0, 2.5, 2.5))


def main() -> None:
    intr = CameraIntrinsics.from_fov(80, 60, 60.0)
    T = base_pose(-1.0, -0.5, 0.6) @ MOUNT  # 0.6 rad to the left of +x, 1 m up
    depth, _ = render(intr, T, ROOM, [], 8.0)
    tsdf = TSDFFusion(TSDFConfig(voxel_size_m=0.03, block_count=4000))
    tsdf.integrate(depth, intr, T)
    p = tsdf.surface_points()
    planes = {  # name: (axis, plane coordinate, sign of the normal towards the room)
        "wall x = 3 (ahead, to the left)": (0, 3.0, -1.0),
        "wall y = 2.5 (to the left, oblique)": (1, 2.5, -1.0),
        "floor z = 0 (grazing)": (2, 0.0, 1.0),
    }
    for name, (axis, c, sign) in planes.items():
        near = np.abs(p[:, axis] - c) < 0.1
        others = [a for a in range(3) if a != axis]
        inner = np.all([(p[:, a] > ROOM[0][a] + 0.15) & (p[:, a] < ROOM[1][a] - 0.15)
                        for a in others], axis=0)  # fmt: skip
        d = sign * (p[near & inner, axis] - c)
        print(
            f"{name:34s} n={int((near & inner).sum()):5d} median {100 * np.median(d):+.1f} cm"
            f"  mean {100 * d.mean():+.1f} cm"
        )


if __name__ == "__main__":
    main()
