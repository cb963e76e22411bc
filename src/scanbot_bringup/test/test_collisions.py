"""GT-pose in-process episodes drive without a single collision.

The baseline evaluation's GT collisions had two causes (docs/perception.md, the obstacle band;
docs/navigation.md, Costmap): a lamp shade hanging from 1.28 m, above the obstacle band's old
top at the camera height (1.25 m) and below the robot's top (1.3 m), so only its 4 cm pole was
mapped (small house, random ROIs), and a wall past the edge of the 36 m quality map, where
nothing is ever mapped (medium house, frontier/oracle/random). Here one small and one medium
house from the validation range (90000–99999, not evaluation scenes), each with a lamp shade
between the camera and the robot's top, driven by the methods that collided.
"""

import pytest

from scanbot_bringup.core.episode import EpisodeConfig, run_episode
from scanbot_sim_bridge.config import CameraConfig, RobotConfig
from scanbot_sim_bridge.core.scene import generate_scene

CASES = [
    # lamp 20: shade 1.29–1.59 m over a 4 cm pole, in a living-room corner
    pytest.param("small", 90001, "random", id="small-90001-random"),
    # lamp 53: shade 1.28–1.58 m. The house reaches 18.6 m east of the start, past a 36 m
    # map's edge (the ROS graph's quality_map default); the runner sizes its map to the house,
    # so the map-edge fix is covered by test_costmap, not here.
    pytest.param("medium", 90003, "frontier", id="medium-90003-frontier"),
]
BUDGET_M = 40.0


def _hanging_shades(scene) -> int:
    """Boxes whose bottom lies between the camera and the robot's top (hit, not under it)."""
    cam, top = CameraConfig().height_m, RobotConfig().height_m
    return sum(cam <= b[2] < top for o in scene.objects for b in o.boxes_m)


@pytest.mark.parametrize("split, seed, policy", CASES)
def test_gt_episode_has_no_collision(split, seed, policy):
    assert _hanging_shades(generate_scene(split, seed)) >= 1
    cfg = EpisodeConfig(
        split=split,
        seed=seed,
        global_policy=policy,
        local_policy="none",
        pose_mode="gt",
        max_distance_m=BUDGET_M,
    )
    r = run_episode(cfg)
    assert r.final["distance_m"] >= 0.5 * BUDGET_M, "the episode should drive"
    assert r.stats["collisions"] == 0, (
        f"{split} {seed} {policy}: {r.stats['collisions']} collision steps"
    )
