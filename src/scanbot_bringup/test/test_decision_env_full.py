"""The fast decision backend against the full one (the in-process runner) on a short scripted
trajectory: the same goals reach the same places and build nearly the same quality map."""

import math

import numpy as np
import pytest

from scanbot_bringup.core.decision_env_full import FullDecisionEnv, backend_agreement
from scanbot_bringup.core.episode import EpisodeConfig
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_sim_bridge.core.example_scenes import two_rooms


@pytest.fixture(scope="module")
def backends(tmp_path_factory):
    scene = two_rooms()
    path = scene.save(tmp_path_factory.mktemp("scene") / "two_rooms.json")
    table = ViewTable.build(scene, table_camera("ideal"))
    fast = FastDecisionEnv(table, DecisionEnvConfig(max_distance_m=40.0))
    full = FullDecisionEnv(EpisodeConfig(scene_file=str(path), sensor="ideal",
                                         local_policy="none", max_distance_m=40.0))  # fmt: skip
    yield table, fast, full
    full.close()


def test_fast_and_full_backends_agree_on_a_short_trajectory(backends):
    table, fast, full = backends
    fast.reset()
    full.reset()
    start = table.node_xy[table.start_node]
    far = table.node_xy[int(np.argmax(np.linalg.norm(table.node_xy - start, axis=1)))]
    mid = table.node_xy[int(np.argmin(np.linalg.norm(table.node_xy - (start + far) / 2, axis=1)))]
    for goal in (far, mid):
        a, b = fast.step(goal), full.step(goal)
        assert a.info["reached"] and b.info["reached"], (a.info, b.info)
        for out in (a, b):  # the PCP labels come with both backends
            assert out.info["turns_left"] >= 0 and out.info["turns_right"] >= 0
        # the lattice path and the navigator's differ a little, not in kind
        assert math.isclose(a.info["step_m"], b.info["step_m"], rel_tol=0.35, abs_tol=0.5)
        x, y, _ = b.obs.pose_xy_yaw
        assert math.dist((x, y), goal) < 0.6
    iou, dq, _ = backend_agreement(fast.qmap, full.ep.qmap)
    # measured 0.963 / 0.046 / 0.03 (the bench's targets on houses: IoU ≥ 0.95, |Δ| ≤ 0.05)
    assert iou >= 0.9, iou
    assert dq <= 0.08, dq
    assert abs(fast.sc - full.last_sc) <= 0.08, (fast.sc, full.last_sc)
