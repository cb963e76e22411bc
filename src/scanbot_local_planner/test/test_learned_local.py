"""The learned local policy: tensors, the fast environment's labels, training, shipped weights."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from scanbot_common import conversions as cv
from scanbot_local_planner.core.greedy_nbv import GreedyNbvPolicy
from scanbot_local_planner.core.interface import LocalObservation
from scanbot_local_planner.core.learned_nbv import (
    LearnedNbvConfig,
    LearnedNbvPolicy,
    LocalNet,
    find_model_dir,
    load_model,
    save_model,
)
from scanbot_local_planner.core.local_tensors import CANDIDATE_FEATURES, TensorConfig
from scanbot_local_planner.local_policy_node import object_map_from_cloud
from scanbot_local_planner.training.local_env import LocalEnv, LocalEnvConfig
from scanbot_local_planner.training.train_local import (
    TrainLocalConfig,
    compact,
    expand,
    run_episode,
    train,
)
from scanbot_perception.slam_fusion_node import object_map_cloud


@pytest.fixture(scope="module")
def env():
    e = LocalEnv(LocalEnvConfig(scenes=(("small", 1),), sensor="ideal"))
    yield e
    e.close()


def _policy(seed=0):
    torch.manual_seed(seed)
    return LearnedNbvPolicy(LocalNet(), LearnedNbvConfig())


def test_tensor_shapes_and_vacant_objects(env):
    obs = env.reset(3)
    pol = _policy()
    t, cs = pol.tensors(obs)
    k, n_v, L = 3, 8, TensorConfig().grid_cells
    assert t.objects.shape == (k, 5, L, L, L) and t.region.shape == (3, 64, 64)
    assert t.cand.shape == (k * n_v, len(CANDIDATE_FEATURES))
    n = len(cs.objects)
    assert 1 <= n <= k and t.object_valid.sum() == n
    assert np.all(t.objects[n:] == 1.0) and not t.mask[n * n_v :].any()
    # the object's own voxels are in its cube, the region grid is one-hot
    assert t.objects[0, 0].sum() > 0 and np.allclose(t.region.sum(0), 1.0)
    assert np.all(np.abs(t.cand_uv) <= 1.0)


def test_node_and_in_process_tensors_are_equal(env):
    """The node gets the object map and the grid as messages: the same tensors result."""
    obs = env.reset(5)
    a, cs_a = _policy().tensors(obs)
    view = object_map_from_cloud(object_map_cloud(obs.object_map, "map", 0))
    grid = cv.occupancy_to_grid(cv.grid_to_occupancy(obs.occupancy))
    b, cs_b = _policy().tensors(LocalObservation(view, grid, obs.pose_xy_yaw, obs.roi_xy))
    assert len(cs_a.objects) == len(cs_b.objects) > 0
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(np.asarray(x), np.asarray(y)), f"{f.name} differs"


def test_compact_round_trip_is_exact(env):
    obs = env.reset(7)
    t, cs = _policy().tensors(obs)
    lab = env.labels(cs.pose, cs.instance)
    back = expand(compact(t, lab))
    for name in ("objects", "region", "cand", "cand_uv"):
        assert np.array_equal(back[name], getattr(t, name)), name


def test_labels_predict_the_step_exactly_with_the_ideal_sensor(env):
    obs = env.reset(11)
    pol = _policy()
    t, cs = pol.tensors(obs)
    lab = env.labels(cs.pose, cs.instance)
    ok = np.flatnonzero(lab.reachable & (lab.gain > 0))
    assert len(ok), "some candidate must be reachable and gain"
    j = int(ok[np.argmax(lab.gain[ok])])
    _, _, info = env.step(tuple(cs.pose[j]))
    assert info["reached"] and info["gain"] == lab.gain[j]
    # an unreachable view fails like a refused goal: no motion, no gain
    bad = np.flatnonzero(~lab.reachable)
    if len(bad):
        pose = env.pose
        _, _, info = env.step(tuple(cs.pose[bad[0]]))
        assert not info["reached"] and info["gain"] == 0 and env.pose == pose


def test_episodes_of_each_kind_and_bad_kind(env):
    pol = _policy()
    for kind in ("greedy", "teacher", "learned"):
        r = run_episode(env, 2, kind, pol, with_labels=True)
        assert r["steps"] <= env.cfg.max_steps and r["gained"] >= 0
        assert r["chosen_feasible"] <= r["chosen"]
    t = run_episode(env, 2, "teacher", pol, with_labels=True)
    assert t["chosen"] == t["chosen_feasible"], "the teacher only takes feasible views"
    with pytest.raises(ValueError, match="kind"):
        run_episode(env, 2, "oracle", pol)


def test_reset_is_reproducible(env):
    a = env.reset(4)
    na, pa = a.object_map.size, a.pose_xy_yaw
    b = env.reset(4)
    assert b.object_map.size == na and b.pose_xy_yaw == pa


def test_train_smoke_and_resume(tmp_path):
    cfg = TrainLocalConfig(out=str(tmp_path / "run"), train="small:1", val="small:90000",
                           iterations=1, episodes_per_iteration=2, val_episodes=2, epochs=1,
                           batch=4)  # fmt: skip
    best = train(cfg, progress=lambda s: None)
    assert (best / "model.pt").is_file()
    rows = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert len(rows) == 2
    train(dataclasses.replace(cfg, iterations=2), progress=lambda s: None)
    rows = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[-1].startswith("1,")
    with pytest.raises(SystemExit, match="another configuration"):
        train(dataclasses.replace(cfg, iterations=3, lr=0.5), progress=lambda s: None)


def test_save_load_round_trip(tmp_path):
    net = LocalNet()
    cfg = LearnedNbvConfig(min_gain_voxels=10.0)
    save_model(tmp_path / "m", net, cfg, {"note": "x"})
    net2, cfg2, card = load_model(tmp_path / "m")
    assert cfg2 == cfg and card == {"note": "x"}
    for a, b in zip(net.state_dict().values(), net2.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "nothing")


def test_config_rejects_nonsense():
    with pytest.raises(ValueError):
        LearnedNbvConfig(feasible_threshold=1.5)
    with pytest.raises(ValueError):
        TensorConfig(grid_cells=30)
    with pytest.raises(ValueError):
        LocalEnvConfig(scenes=())
    with pytest.raises(ValueError, match="prior_radius_m"):
        TrainLocalConfig(prior_radius_m=0.0)
    with pytest.raises(ValueError, match="patch_cells"):
        TrainLocalConfig(patch_cells=12)


def test_shipped_weights_run_a_local_episode(env):
    d = find_model_dir()
    card = json.loads((d / "config.json").read_text())["card"]
    assert "val_voxels_per_m" in card
    pol = LearnedNbvPolicy.from_dir(d)
    r = run_episode(env, 6, "learned", pol, with_labels=True)
    assert r["steps"] >= 1
    greedy = GreedyNbvPolicy(pol.cfg.greedy)
    obs = env.reset(6)
    assert greedy.select(obs).candidates, "the shared generator gives the greedy its candidates"


def test_a_point_of_a_reachable_cell_where_the_footprint_does_not_fit(env):
    """Regression (training crashed in set_pose): the GT cell of (x, y) is reachable but the
    point lies off its centre, closer to an obstacle than the robot radius. It is not
    reachable, its labels are computed, and a step there fails like a refused goal."""
    from scanbot_sim_bridge.core.robot import penetration_m

    env.reset(1)
    h, r = env.house, env.house.world.config.robot.radius_m
    found = None
    for px, py in h.free_xy[:: max(1, len(h.free_xy) // 4000)]:
        for dx in np.linspace(-0.025, 0.025, 6):
            for dy in np.linspace(-0.025, 0.025, 6):
                x, y = px + dx, py + dy
                if env._cell_label(x, y) == env.label and penetration_m(h.world.base.rects, x,
                                                                         y, r) > 0:  # fmt: skip
                    found = (x, y)
                    break
            if found:
                break
        if found:
            break
    assert found, "no such point in this house: pick another"
    x, y = found
    assert not env.reachable(x, y)
    lab = env.labels(np.array([[x, y, 0.0]]), np.array([1]))
    assert not lab.reachable[0]
    pose = env.pose
    _, _, info = env.step((x, y, 0.0))
    assert not info["reached"] and env.pose == pose


def test_room_evaluation_command_writes_a_resumable_report(tmp_path, capsys):
    from scanbot_local_planner.training.evaluate_local import main as evaluate_main

    model = tmp_path / "m"
    torch.manual_seed(0)
    save_model(model, LocalNet(), LearnedNbvConfig())
    args = ["--model", str(model), "--out", str(tmp_path / "ev"), "--scenes", "small:100001",
            "--rooms", "2", "--prior-views", "1-2"]  # fmt: skip
    assert evaluate_main(args) == 0
    rows = (tmp_path / "ev" / "rooms.jsonl").read_text().splitlines()
    assert len(rows) == 2 * 4, "4 methods × 2 rooms"
    report = (tmp_path / "ev" / "report.md").read_text()
    assert "Fig. 17" in report and "1-2 prior frames" in report and "precision" in report
    assert evaluate_main(args) == 0  # resumed: nothing new is run
    assert len((tmp_path / "ev" / "rooms.jsonl").read_text().splitlines()) == 8
    with pytest.raises(SystemExit):
        evaluate_main([*args[:4], "--scenes", "small:5"])  # a training seed is refused


def test_resume_accepts_a_checkpoint_from_before_a_new_config_field(tmp_path):
    """A field added to the config later (prior_views) counts as its default on resume."""
    from scanbot_common.core.model_files import resume_checkpoint, save_checkpoint

    net = LocalNet()
    opt = torch.optim.Adam(net.parameters())
    cfg = TrainLocalConfig(out=str(tmp_path))
    save_checkpoint(tmp_path / "c.pt", net, opt, 2, cfg)
    state = torch.load(tmp_path / "c.pt", weights_only=True)
    old = json.loads(state["config"])
    del old["prior_views"]
    state["config"] = json.dumps(old)
    torch.save(state, tmp_path / "c.pt")
    assert resume_checkpoint(tmp_path / "c.pt", net, opt, cfg, ("iterations",)) == 3
    with pytest.raises(SystemExit, match="another configuration"):
        resume_checkpoint(tmp_path / "c.pt", net, opt,
                          dataclasses.replace(cfg, prior_views="4-9"), ("iterations",))  # fmt: skip


def test_reset_gives_the_same_noisy_start_state_whatever_ran_before():
    """Regression: the realistic sensor's noise came from the house's one generator, so the
    same reset seed after different episodes gave different start maps."""
    e = LocalEnv(LocalEnvConfig(scenes=(("small", 1),), sensor="realistic"))
    try:
        a = e.reset(8)
        keys_a = a.object_map.keys[: a.object_map.size].copy()
        e.step(None)
        e.reset(3)  # another episode on the same house draws noise in between
        b = e.reset(8)
        assert np.array_equal(b.object_map.keys[: b.object_map.size], keys_a)
    finally:
        e.close()


def test_learned_policy_memory_round_trips_history_and_taken_views():
    """What the node checkpoints for a respawn: the view history the observation stacks and
    the core's taken views, restored exactly; a malformed history is refused by name."""
    import json

    from scanbot_local_planner.core.learned_nbv import LearnedNbvConfig, LearnedNbvPolicy, LocalNet

    a = LearnedNbvPolicy(LocalNet(), LearnedNbvConfig())
    a.history = [(1.0, 2.0, 0.5), (1.5, 2.0, -0.5)]
    a.core.taken = list(a.history)
    b = LearnedNbvPolicy(LocalNet(), LearnedNbvConfig())
    b.restore_memory(json.loads(json.dumps(a.memory())))
    assert b.history == a.history and b.core.taken == a.core.taken
    with pytest.raises(ValueError, match="history"):
        b.restore_memory({"history": [[1.0]], "taken": []})


def _grid(h=80, w=80, res=0.1, value=0):
    from scanbot_common.core.grid import GridMap

    return GridMap(np.full((h, w), value, np.int8), res, (-4.0, -4.0))


def test_candidate_patch_lies_in_the_views_frame():
    """An obstacle 1 m ahead of a view reads ahead in its patch whatever the view's heading;
    one 1 m to its left reads left; outside the map reads unknown and not connected."""
    from scanbot_local_planner.core.local_tensors import candidate_patches

    cfg = TensorConfig(patch_cells=24)
    cell = cfg.patch_m / cfg.patch_cells
    g = _grid()
    conn = np.zeros(g.data.shape, bool)
    for yaw in (0.0, np.pi / 2, 2.0):
        g.data[:] = 0
        ahead = g.world_to_cell(np.array([[np.cos(yaw), np.sin(yaw)]]))[0]
        left = g.world_to_cell(np.array([[-np.sin(yaw), np.cos(yaw)]]))[0]
        g.data[ahead[0], ahead[1]] = 100
        g.data[left[0], left[1]] = -1
        p = candidate_patches(g, np.array([[0.0, 0.0, yaw]]), conn, cfg)[0]
        assert p.shape == (4, 24, 24) and np.allclose(p[:3].sum(0), 1.0)
        occ = np.argwhere(p[2] > 0)
        unk = np.argwhere(p[1] > 0)
        u = (occ[:, 0] + 0.5) * cell - cfg.patch_back_m
        v = (occ[:, 1] + 0.5) * cell - cfg.patch_m / 2
        assert len(occ) and np.all(np.abs(u - 1.0) < 0.15) and np.all(np.abs(v) < 0.15)
        v = (unk[:, 1] + 0.5) * cell - cfg.patch_m / 2
        assert len(unk) and np.all(np.abs(v - 1.0) < 0.15)
    # a view at the map's edge facing out: what lies ahead is off the map, unknown
    g.data[:] = 0
    p = candidate_patches(g, np.array([[-3.95, 0.0, np.pi]]), conn, cfg)[0]
    assert p[1, 7:].min() == 1.0 and p[1, :5].max() == 0.0 and p[0, :5].min() == 1.0
    assert p[3].max() == 0.0


def test_optimistic_component_crosses_unknown_not_walls():
    """Unknown floor counts as passable, occupied cells and a gap narrower than the robot do
    not: a room behind unknown cells is connected, one behind a wall with a 0.3 m gap is not."""
    from scanbot_local_planner.core.local_tensors import optimistic_component

    g = _grid()
    g.data[:, 30:34] = -1  # an unknown band between x = -1 and -0.6
    g.data[:, 50] = 100  # a wall at x = 1.0 …
    g.data[38:41, 50] = 0  # … with a 0.3 m gap: too narrow for a 0.3 m radius
    conn = optimistic_component(g, (-3.0, 0.0), 0.3)
    rc = g.world_to_cell(np.array([[0.0, 0.0], [2.5, 0.0], [-3.0, 0.0]]))
    assert conn[rc[0, 0], rc[0, 1]] and conn[rc[2, 0], rc[2, 1]]
    assert not conn[rc[1, 0], rc[1, 1]]
    g.data[30:50, 50] = 0  # a 2 m opening: now connected
    conn = optimistic_component(g, (-3.0, 0.0), 0.3)
    assert conn[rc[1, 0], rc[1, 1]]
    # the robot next to an obstacle (its own cell too close): the nearest passable cell stands in
    g.data[40, 12] = 100
    assert optimistic_component(g, (-2.85, 0.05), 0.3)[rc[0, 0], rc[0, 1]]


def test_patch_network_round_trips_and_its_tensors_match_the_node(env, tmp_path):
    """A network with patches: equal tensors in the node and in-process, patches survive the
    compact storage bit for bit, the model saves and loads, a patch network refuses inputs
    without patches, and a config whose net and tensors disagree on the patch is refused."""
    from scanbot_local_planner.core.learned_nbv import LocalNetConfig, batch_tensors

    cfg = LearnedNbvConfig(
        net=LocalNetConfig(patch_cells=16), tensors=TensorConfig(patch_cells=16)
    )
    torch.manual_seed(0)
    pol = LearnedNbvPolicy(LocalNet(cfg.net), cfg)
    obs = env.reset(5)
    a, cs = pol.tensors(obs)
    assert a.patch.shape == (24, 4, 16, 16)
    n = cs.count
    assert np.allclose(a.patch[:n, :3].sum(1), 1.0) and np.all(a.patch[n:] == 1.0)
    view = object_map_from_cloud(object_map_cloud(obs.object_map, "map", 0))
    grid = cv.occupancy_to_grid(cv.grid_to_occupancy(obs.occupancy))
    b, _ = pol.tensors(LocalObservation(view, grid, obs.pose_xy_yaw, obs.roi_xy))
    assert np.array_equal(a.patch, b.patch)
    lab = env.labels(cs.pose, cs.instance)
    assert np.array_equal(expand(compact(a, lab))["patch"], a.patch)
    save_model(tmp_path / "m", pol.net, cfg)
    net2, cfg2, _ = load_model(tmp_path / "m")
    assert cfg2 == cfg
    inp = batch_tensors([a])
    with torch.no_grad():
        assert torch.equal(pol.net(**inp)[1], net2(**inp)[1])
        inp.pop("patch")
        with pytest.raises(ValueError, match="patches"):
            net2(**inp)
    with pytest.raises(ValueError, match="patch_cells"):
        LearnedNbvConfig(net=LocalNetConfig(patch_cells=16))
