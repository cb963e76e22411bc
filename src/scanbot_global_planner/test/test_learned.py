"""The learned global policy: network shapes and masking, model files, the same decision from
the runner's observation and from the node's published quality map, candidates."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from scanbot_global_planner.core.candidates import FEATURES, CandidateConfig, find_candidates
from scanbot_global_planner.core.decision_env import FastDecisionEnv
from scanbot_global_planner.core.frontier import FrontierPolicy
from scanbot_global_planner.core.interface import GlobalObservation
from scanbot_global_planner.core.learned import (
    LearnedConfig,
    LearnedPolicy,
    NetConfig,
    RankNet,
    batch_inputs,
    decision_input,
    find_model_dir,
    load_model,
    save_model,
)
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_sim_bridge.core.example_scenes import two_rooms


@pytest.fixture(scope="module")
def env():
    return FastDecisionEnv(ViewTable.build(two_rooms(), table_camera()))


def _net(seed=0):
    torch.manual_seed(seed)
    return RankNet(NetConfig()).eval()


def test_network_shapes_and_masked_candidates(env):
    obs = env.reset()
    cands = find_candidates(obs, CandidateConfig())
    assert cands.count >= 1 and cands.features.shape == (16, len(FEATURES))
    di = decision_input(obs, cands, NetConfig(), None)
    net = _net()
    logits, value, h = net(**batch_inputs([di, di]), h=net.initial_state(2))
    assert logits.shape == (2, 16) and value.shape == (2,) and h.shape == (2, 128)
    assert torch.isinf(logits[0, ~torch.from_numpy(cands.mask)]).all()
    assert torch.isfinite(logits[0, torch.from_numpy(cands.mask)]).all()
    n_params = sum(p.numel() for p in net.parameters())
    assert 1e5 < n_params < 1e6, n_params


def test_the_frontier_policy_is_candidate_zero(env):
    obs = env.reset()
    goal = FrontierPolicy().select(obs)
    cands = find_candidates(obs, CandidateConfig())
    assert cands.info[0]["kind"] == "frontier"
    assert tuple(cands.xy[0]) == pytest.approx(goal.xy_m)


def test_model_files_round_trip(tmp_path, env):
    net = _net(3)
    cfg = LearnedConfig()
    save_model(tmp_path / "m", net, cfg, {"note": "test"})
    back, cfg2, card = load_model(tmp_path / "m")
    assert cfg2 == cfg and card == {"note": "test"}
    obs = env.reset()
    di = decision_input(obs, find_candidates(obs, cfg.candidates), cfg.net, None)
    a = net(**batch_inputs([di]), h=net.initial_state())[0]
    b = back(**batch_inputs([di]), h=back.initial_state())[0]
    torch.testing.assert_close(a, b)
    with pytest.raises(FileNotFoundError, match="model.pt"):
        load_model(tmp_path)
    assert find_model_dir(str(tmp_path / "m")) == tmp_path / "m"
    with pytest.raises(FileNotFoundError, match="not found"):
        find_model_dir("no/such/model/dir")


def test_node_observation_gives_the_runners_decision(env):
    """The node only has the published uint8 map; the policy rebuilds the rest."""
    env.reset()
    env.step((3.9, 1.5))
    runner_obs = env.observe()
    q = env.qmap
    node_obs = GlobalObservation(runner_obs.occupancy, runner_obs.pose_xy_yaw, q.to_uint8(),
                                 q.names, runner_obs.failed_goals_xy)  # fmt: skip
    net = _net(1)
    a, b = LearnedPolicy(net, LearnedConfig()), LearnedPolicy(net, LearnedConfig())
    ca, la, da = a.scores(runner_obs)
    cb, lb, db = b.scores(node_obs)
    np.testing.assert_array_equal(ca.mask, cb.mask)
    np.testing.assert_allclose(ca.xy, cb.xy)
    np.testing.assert_allclose(da.obs, db.obs, atol=0.5 / 255 + 1e-6)
    torch.testing.assert_close(la, lb, atol=1e-3, rtol=1e-3)


def test_policy_memory_resets_and_goals_are_candidates(env):
    obs = env.reset()
    pol = LearnedPolicy(_net(2), LearnedConfig())
    g1 = pol.select(obs)
    assert g1 is not None and g1.source == "learned" and pol.visited == [g1.xy_m]
    cands = find_candidates(obs, CandidateConfig())
    assert any(math.dist(g1.xy_m, xy) < 1e-9 for xy in cands.xy[cands.mask])
    pol.reset(0)
    assert pol.visited == [] and pol.previous_goal is None
    assert torch.count_nonzero(pol.h) == 0


def test_quality_viewpoints_face_the_unseen_side_of_an_object():
    from scanbot_common.core.grid import GridMap
    from scanbot_perception.config import QualityMapConfig
    from scanbot_perception.core.quality_map import QualityMap

    cfg = QualityMapConfig(map_size_m=9.0, crop_pool=3, global_pool=9)
    m = QualityMap(cfg)
    m.set_categories({1: "sofa"})
    # a sofa face at x = 1 seen only from the west (scanner at x = −0.5): bin 4 (point → scanner
    # points to −x) is good, every other sector unseen
    ys = np.linspace(-0.3, 0.3, 13)
    pts = np.column_stack([np.full_like(ys, 1.0), ys, np.full_like(ys, 0.6)])
    floor = np.column_stack([np.repeat(np.linspace(-3, 3, 61), 61),
                             np.tile(np.linspace(-3, 3, 61), 61), np.zeros(3721)])  # fmt: skip
    m.update(np.vstack([pts, floor]), np.r_[np.ones(13, int), np.zeros(3721, int)], (-0.5, 0.0))
    occ = m.occupancy()
    occ = GridMap(occ.data, occ.resolution_m, occ.origin_xy_m)
    obs = GlobalObservation(occ, (-0.5, 0.0, 0.0), m.pooled_uint8(3), m.names,
                            quality_origin_xy_m=m.origin_xy_m, quality_cell_m=0.15)  # fmt: skip
    cfg_c = CandidateConfig(max_frontiers=0, max_coverage=0, max_quality=8)
    c = find_candidates(obs, cfg_c)
    kinds = {c.info[k]["kind"] for k in np.flatnonzero(c.mask)}
    assert kinds == {"quality"}
    # the best-lit side (west, bin 4) is never proposed; the east side (bin 0) is
    xs = c.xy[c.mask][:, 0]
    assert (xs > 1.0).any(), "a viewpoint east of the sofa"
    assert not ((xs < 0.0) & (np.abs(c.xy[c.mask][:, 1]) < 0.3)).any()
    with pytest.raises(ValueError):
        dataclasses.replace(cfg_c, quality_target=0.0)


# ---------------------------------------------------------------------- gain features


def _gain_obs(data, res=0.05, pose=(0.5, 0.5, 0.0)):
    from scanbot_common.core.grid import GridMap

    return GlobalObservation(GridMap(np.asarray(data, np.int8), res, (0.0, 0.0)), pose)


def test_path_lengths_go_around_a_wall_and_are_inf_without_a_path():
    from scanbot_global_planner.core.candidates import _goal_cells, path_lengths

    cfg = CandidateConfig()
    occ = np.zeros((120, 120), np.int8)  # 6 m × 6 m free, walls all around
    occ[:3], occ[-3:], occ[:, :3], occ[:, -3:] = 100, 100, 100, 100
    occ[3:90, 58:62] = 100  # a wall x = 2.9–3.1 m from the south wall to y = 4.5 m
    obs = _gain_obs(occ, pose=(1.5, 1.0, 0.0))
    goals = _goal_cells(obs, cfg)
    d = path_lengths(goals, (1.5, 1.0), np.array([[1.5, 3.0], [4.5, 1.0]]))
    assert d[0] == pytest.approx(2.0, abs=0.25)  # straight north
    # around the wall's end (y ≈ 4.5 + clearance): far longer than the 3 m straight line
    assert 8.0 < d[1] < 10.0, d
    occ[3:-3, 58:62] = 100  # the wall now closes the room: no path east
    goals = _goal_cells(_gain_obs(occ, pose=(1.5, 1.0, 0.0)), cfg)
    d = path_lengths(goals, (1.5, 1.0), np.array([[1.5, 3.0], [4.5, 1.0]]))
    assert np.isfinite(d[0]) and np.isinf(d[1])


def test_visible_unknown_counts_the_area_in_sight_and_stops_at_walls():
    from scanbot_global_planner.core.candidates import visible_unknown

    grid = _gain_obs(np.full((200, 200), -1, np.int8)).occupancy  # 10 m × 10 m unknown
    a = visible_unknown(grid, np.array([[5.0, 5.0]]), 2.0, 180)[0]
    assert a == pytest.approx(math.pi * 2.0**2, rel=0.05)
    data = np.full((200, 200), -1, np.int8)
    data[:, 100:102] = 100  # a wall at x = 5.0–5.1 m: the east half is out of sight
    grid = _gain_obs(data).occupancy
    a_wall = visible_unknown(grid, np.array([[4.9, 5.0]]), 2.0, 180)[0]
    assert a_wall == pytest.approx(a / 2, rel=0.1)
    data[80:120, 80:100] = 0  # known free around the goal: less unknown in sight
    grid = _gain_obs(data).occupancy
    assert visible_unknown(grid, np.array([[4.9, 5.0]]), 2.0, 180)[0] < 0.8 * a_wall


def test_gain_features_are_appended_and_the_network_must_take_them(env):
    from scanbot_global_planner.core.candidates import GAIN_FEATURES, feature_names

    obs = env.reset()
    cfg = CandidateConfig(gain_features=True)
    plain = find_candidates(obs, CandidateConfig())
    cands = find_candidates(obs, cfg)
    n = len(FEATURES)
    assert feature_names(cfg) == FEATURES + GAIN_FEATURES
    assert cands.features.shape == (16, n + len(GAIN_FEATURES))
    np.testing.assert_array_equal(cands.features[:, :n], plain.features)
    f = cands.features[cands.mask]
    # a path is never shorter than the straight line (up to the path search's 0.1 m cells)
    assert (f[:, n] >= f[:, 2] - 0.03).all()
    assert ((f[:, n + 1] >= 0) & (f[:, n + 1] <= 1)).all()
    with pytest.raises(ValueError, match="candidate features"):
        LearnedConfig(NetConfig(), cfg)
    LearnedConfig(NetConfig(num_features=n + len(GAIN_FEATURES)), cfg)


def test_a_network_with_more_features_starts_as_the_one_it_is_initialised_from(env):
    from scanbot_global_planner.core.learned import init_from

    obs = env.reset()
    old = _net(1)
    cfg = CandidateConfig(gain_features=True)
    new = RankNet(NetConfig(num_features=len(FEATURES) + 3)).eval()
    assert init_from(new, old) == []
    c_new = find_candidates(obs, cfg)
    c_old = find_candidates(obs, CandidateConfig())
    with torch.no_grad():
        lo, _, _ = old(**batch_inputs([decision_input(obs, c_old, old.cfg, None)]),
                       h=old.initial_state())  # fmt: skip
        ln, _, _ = new(**batch_inputs([decision_input(obs, c_new, new.cfg, None)]),
                       h=new.initial_state())  # fmt: skip
    m = torch.from_numpy(c_old.mask)
    torch.testing.assert_close(ln[0, m], lo[0, m])
    # a scorer of another shape cannot be initialised from it
    with pytest.raises(ValueError, match="scorer"):
        init_from(RankNet(NetConfig(scorer_hidden=64)), old)


def test_policy_memory_round_trips_for_every_global_policy():
    """What the global_policy node checkpoints for a respawn: restored, the policy answers the
    next observation as the original would; malformed memory is refused by name."""
    import json

    from scanbot_global_planner.core.frontier import FrontierPolicy
    from scanbot_global_planner.core.random_roi import RandomRoiPolicy

    f = FrontierPolicy()
    f.visited = [(1.0, 2.0), (3.0, 4.5)]
    g = FrontierPolicy()
    g.restore_memory(json.loads(json.dumps(f.memory())))
    assert g.visited == f.visited
    r = RandomRoiPolicy(seed=7)
    r.rng.uniform(size=5)
    s = RandomRoiPolicy(seed=0)
    s.restore_memory(json.loads(json.dumps(r.memory())))
    assert s.rng.uniform() == r.rng.uniform()
    torch.manual_seed(0)
    a = LearnedPolicy(RankNet(NetConfig()), LearnedConfig(), seed=3)
    a.visited, a.previous_goal = [(1.0, 1.0)], (1.0, 1.0)
    a.h = torch.randn_like(a.h)
    torch.rand(3, generator=a.rng)
    b = LearnedPolicy(a.net, LearnedConfig(), seed=0)
    b.restore_memory(json.loads(json.dumps(a.memory())))
    assert b.visited == a.visited and b.previous_goal == a.previous_goal
    assert torch.equal(b.h, a.h)
    assert torch.equal(torch.rand(4, generator=b.rng), torch.rand(4, generator=a.rng))
    for bad, name in (({"visited": [[1.0]]}, "visited"), ({"rng": {}}, "rng")):
        with pytest.raises(ValueError, match=name):
            (f if name == "visited" else s).restore_memory(bad)
    with pytest.raises(ValueError, match="h"):
        b.restore_memory({**a.memory(), "h": [0.0] * 3})
