"""The fast decision environment: its view table equals the real pipeline, its steps follow
the lattice geodesic, its rewards sum to the area under the SC curve."""

import math

import numpy as np
import pytest

from scanbot_common.core.transforms import se2_to_matrix
from scanbot_global_planner.core.decision_env import (
    DecisionEnvConfig,
    FastDecisionEnv,
    heading_bin,
)
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_perception.config import CloudConfig
from scanbot_perception.core.cloud import depth_to_cloud, transform_points
from scanbot_sim_bridge.core.example_scenes import two_rooms
from scanbot_sim_bridge.core.raycast import RayCaster


@pytest.fixture(scope="module")
def table():
    return ViewTable.build(two_rooms(), table_camera())


def test_a_stored_view_is_exactly_what_the_pipeline_adds(table):
    scene = two_rooms()
    cam = table_camera().camera
    intr, T_bc = cam.intrinsics(), cam.T_base_camera()
    caster = RayCaster(scene)
    cloud = CloudConfig()
    for node, heading in ((table.start_node, 0), (table.num_nodes // 2, 3), (0, 6)):
        x, y = table.node_xy[node]
        T = se2_to_matrix(float(x), float(y), 2 * math.pi * heading / table.headings) @ T_bc
        depth, ids = caster.render(T, intr, cam.min_range_m, cam.max_range_m)
        fc = depth_to_cloud(depth[0], intr, cloud.min_depth_m, cloud.max_depth_m, ids[0])
        live = table.new_quality_map()
        live.update(transform_points(T, fc.points), fc.instance, (T[0, 3], T[1, 3]))
        stored = table.new_quality_map()
        flat, value = table.view(node, heading)
        stored.max_flat(flat.astype(np.int64), value.astype(np.float32))
        # float16 storage: quality values within 1e-3, counts and flags exact
        np.testing.assert_allclose(stored.layers, live.layers, atol=1e-3)
        assert (stored.layers > 0).sum() == (live.layers > 0).sum()


def test_table_round_trips_through_its_file(table, tmp_path):
    path = table.save(tmp_path / "t.npz")
    back = ViewTable.load(path)
    assert back.num_nodes == table.num_nodes and back.start_node == table.start_node
    for k, v in table.a.items():
        np.testing.assert_array_equal(back.a[k], v)


def test_a_view_sees_the_samples_its_depth_image_shows(table):
    """'zbuffer' visibility: every sample a view counts lies on a surface the depth image
    returned (near a full-resolution return), samples near a return of the old
    'returns' matching are counted too, and nothing behind a surface is."""
    from scipy.spatial import cKDTree

    from scanbot_global_planner.core.view_table import zbuffer_samples
    from scanbot_sim_bridge.core import ground_truth as gt

    scene = two_rooms()
    cam = table_camera().camera
    intr, T_bc = cam.intrinsics(), cam.T_base_camera()
    samples = gt.surface_samples(scene, table.cfg.sample_density_per_m2, seed=0)
    tree = cKDTree(samples.points)
    caster = RayCaster(scene)
    rays = intr.rays()
    for node, heading in ((table.start_node, 0), (table.num_nodes // 2, 3), (0, 6)):
        x, y = table.node_xy[node]
        T = se2_to_matrix(float(x), float(y), 2 * math.pi * heading / table.headings) @ T_bc
        depth = caster.render(T, intr, cam.min_range_m, cam.max_range_m)[0][0]
        ok = np.isfinite(depth)
        hits = transform_points(T, (rays[ok] * depth[ok][:, None]).astype(np.float32))
        seen = zbuffer_samples(samples.points, tree, T, depth, intr, 10.0, 0.05)
        np.testing.assert_array_equal(seen, table.view_samples(node, heading))
        assert len(seen) > 50
        gap, _ = cKDTree(hits).query(samples.points[seen])
        assert gap.max() < 0.1  # on a returned surface (returns ~1–3 cm apart here)
        near_return = np.flatnonzero(cKDTree(hits).query(samples.points)[0] <= 0.02)
        assert np.isin(near_return, seen).mean() > 0.95
    assert len(zbuffer_samples(samples.points, tree, T, np.full_like(depth, np.nan), intr,
                               10.0, 0.05)) == 0  # no returns: nothing seen  # fmt: skip


def test_a_version_1_table_reads_as_return_matching(table, tmp_path):
    import json

    path = table.save(tmp_path / "t.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    meta["version"] = 1
    del meta["config"]["sample_visibility"]
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    assert ViewTable.load(path).cfg.sample_visibility == "returns"
    meta["version"] = 0
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match="version 0"):
        ViewTable.load(path)
    with pytest.raises(ValueError, match="sample_visibility"):
        type(table.cfg)(sample_visibility="rays")


def test_heading_bins_of_lattice_moves():
    assert [heading_bin(dr, dc, 8) for dr, dc in
            ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))] == list(
        range(8))  # fmt: skip


def test_a_step_follows_the_geodesic_and_the_rewards_sum_to_the_area(table):
    env = FastDecisionEnv(table, DecisionEnvConfig(max_distance_m=30.0))
    obs = env.reset()
    assert env.heading == 0 and env.rotation_rad == pytest.approx(2 * math.pi)
    sc0 = env.sc
    assert 0 < sc0 < 1 and obs.policy_input.shape == (42, 80, 80)
    total = 0.0
    goal = (3.9, 1.5)  # in the second room (beside the bed), through the door
    gain = env.peek_gain(goal)
    assert env.sc == sc0, "peeking must not move the robot or mark anything"
    out = env.step(goal)
    total += out.reward
    assert (
        out.info["reached"] and math.dist(env.pose()[:2], goal) <= 0.25 * math.sqrt(2) / 2 + 1e-9
    )
    # a path through the 1 m door is longer than the straight line
    assert out.info["step_m"] >= math.dist((1.5, 1.5), goal) - 0.2
    assert (env.sc - sc0) * env.total_w == pytest.approx(gain[0], rel=1e-6)
    assert gain[1] == pytest.approx(out.info["step_m"])
    out = env.step((0.6, 2.4))  # back to the first room
    total += out.reward
    total += env.finish()
    assert total == pytest.approx(-(1.0 - env.auc()), abs=1e-9)
    # the distance to an SC level: 0 for the start's, the first curve point at or above it
    assert env.distance_to(sc0) == 0.0 and env.distance_to(1.01) is None
    d_mid = env.distance_to((sc0 + env.sc) / 2)
    assert 0 < d_mid <= env.distance_m
    assert min(d for d, s in env.curve if s >= (sc0 + env.sc) / 2) == d_mid


def test_unreachable_goals_fail_without_moving(table):
    env = FastDecisionEnv(table)
    env.reset()
    before = env.pose()
    out = env.step((50.0, 50.0))
    assert not out.info["reached"] and env.pose() == before
    assert out.obs.failed_goals_xy == ((50.0, 50.0),)


def test_the_budget_truncates_a_step_on_the_way(table):
    env = FastDecisionEnv(table, DecisionEnvConfig(max_distance_m=2.0))
    env.reset()
    out = env.step((3.9, 1.5))
    assert out.truncated and env.distance_m == pytest.approx(2.0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step((1.0, 1.0))


def test_random_starts_are_seeded(table):
    env = FastDecisionEnv(table)
    env.reset(3, random_start=True)
    a = (env.node, env.heading)
    env.reset(3, random_start=True)
    assert (env.node, env.heading) == a
    env.reset()
    assert env.node == table.start_node
