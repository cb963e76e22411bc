"""PPO fine-tuning units: advantages, rollouts, the clipped update, the resumable run."""

import csv

import numpy as np
import pytest
import torch

from scanbot_global_planner.core.decision_env import FastDecisionEnv
from scanbot_global_planner.core.learned import (
    LearnedConfig,
    NetConfig,
    RankNet,
    load_model,
    save_model,
)
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_global_planner.training.ppo import (
    Episode,
    PPOConfig,
    collect,
    gae,
    ppo_update,
    rloo,
)
from scanbot_sim_bridge.core.example_scenes import two_rooms


@pytest.fixture(scope="module")
def env():
    return FastDecisionEnv(ViewTable.build(two_rooms(), table_camera()))


def _net(seed=0):
    torch.manual_seed(seed)
    return RankNet(NetConfig()).eval()


def test_gae_by_hand_and_time_limit_bootstrap():
    ep = Episode([], np.zeros(2, np.int64), np.zeros(2, np.float32),
                 np.array([0.5, 0.25], np.float32), np.array([-0.1, -0.2], np.float32), 0.0)  # fmt: skip
    gae(ep, gamma=1.0, lam=1.0)  # λ = 1: returns are the plain reward sums
    np.testing.assert_allclose(ep.returns, [-0.3, -0.2], atol=1e-7)
    np.testing.assert_allclose(ep.advantages, [-0.8, -0.45], atol=1e-7)
    ep.bootstrap = 1.0  # cut by the decision cap: the last value is added in
    gae(ep, gamma=0.9, lam=0.5)
    d1 = -0.2 + 0.9 * 1.0 - 0.25
    d0 = -0.1 + 0.9 * 0.25 - 0.5
    np.testing.assert_allclose(ep.advantages, [d0 + 0.45 * d1, d1], atol=1e-6)


def test_collect_samples_valid_candidates_and_bootstraps_only_when_cut(env):
    net, lcfg = _net(), LearnedConfig()
    rng = np.random.default_rng(0)
    env.cfg = env.cfg.__class__(max_distance_m=env.cfg.max_distance_m, max_decisions=4)
    ep = collect(env, net, lcfg, rng, 3)
    assert 1 <= len(ep.actions) <= 3
    assert np.isfinite(ep.logp).all() and (ep.logp <= 0).all()
    assert (ep.rewards <= 0).all() and 0 < ep.auc <= 1
    if len(ep.actions) == 3 and not env.done:
        assert ep.bootstrap != 0.0  # cut by the cap: the critic's value of what is left
    with pytest.raises(ValueError, match="decision cap"):
        collect(env, net, lcfg, rng, 4)  # the env's own cap would cut it unbootstrapped
    env.cfg = env.cfg.__class__(max_distance_m=env.cfg.max_distance_m, max_decisions=201)
    long = collect(env, net, lcfg, rng, 200)  # runs to the budget or out of goals
    assert long.bootstrap == 0.0


def test_the_update_raises_a_good_action_and_warmup_moves_the_critic_only(env):
    net, lcfg = _net(1), LearnedConfig()
    rng = np.random.default_rng(2)
    ep = collect(env, net, lcfg, rng, 3)
    gae(ep, 1.0, 0.95)
    ep.advantages = np.zeros_like(ep.advantages)
    ep.advantages[0] = 1.0  # the first action was good, the rest neutral
    ep.returns = np.full_like(ep.returns, -0.5)
    cfg = PPOConfig(epochs=3, batch_episodes=1, lr=1e-3, target_kl=10.0, entropy_coef=0.0)
    before = {n: p.detach().clone() for n, p in net.named_parameters()}
    ppo_update(net, torch.optim.Adam(net.parameters(), lr=1e-3), [ep], cfg, rng, True)
    for n, p in net.named_parameters():
        assert torch.equal(p, before[n]) != n.startswith("critic."), n
    from scanbot_global_planner.core.learned import batch_inputs
    from scanbot_global_planner.training.train import _expand

    def logp0():
        with torch.no_grad():
            logits, _, _ = net(**batch_inputs([_expand(ep.inputs[0])]), h=net.initial_state())
        return float(torch.log_softmax(logits[0], 0)[ep.actions[0]])

    lp = logp0()
    ppo_update(net, torch.optim.Adam(net.parameters(), lr=1e-3), [ep], cfg, rng, False)
    assert logp0() > lp


def test_ppo_run_checkpoints_resumes_and_keeps_the_initial_model_as_best(env, tmp_path,
                                                                        monkeypatch):  # fmt: skip
    from scanbot_global_planner.training import ppo
    from scanbot_global_planner.training import train as tr

    monkeypatch.setattr(tr, "cached_table", lambda split, seed, cache: env.table)
    init = save_model(tmp_path / "init", _net(3), LearnedConfig(), {"name": "test"})
    base = dict(out=str(tmp_path / "run"), init_model=str(init), train="small:0",
                val="small:90000", episodes_per_update=2, max_decisions=3, epochs=1,
                critic_warmup=1, val_every=1)  # fmt: skip
    best = ppo.train_ppo(PPOConfig(updates=2, **base), progress=lambda s: None)
    assert (best / "model.pt").is_file() and (tmp_path / "run" / "curves.png").is_file()
    ppo.train_ppo(PPOConfig(updates=3, **base), progress=lambda s: None)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [r["update"] for r in rows] == ["0", "1", "2"]
    assert [r["critic_only"] for r in rows] == ["1", "0", "0"]
    assert all(r["val_auc"] != "" for r in rows)
    _, _, card = load_model(best)
    assert card["val_auc_fast"] >= float(rows[0]["val_auc_init"])
    with pytest.raises(SystemExit, match="another configuration"):
        ppo.train_ppo(PPOConfig(updates=4, lr=0.5, **base), progress=lambda s: None)
    with pytest.raises(ValueError, match="clip"):
        PPOConfig(clip=0.0)
    # the auxiliary tasks are on by default: heads added to the model, their losses logged
    net, lcfg, _ = load_model(tmp_path / "run" / "last")
    assert lcfg.net.aux_heads and hasattr(net, "pcp") and hasattr(net, "spr")
    actor = [r for r in rows if r["critic_only"] == "0"]
    assert all(float(r["pcp_loss"]) > 0 and float(r["spr_loss"]) > 0 for r in actor)


def test_a_run_from_before_the_aux_tasks_resumes_without_them(env, tmp_path, monkeypatch):
    import json

    from scanbot_global_planner.training import ppo
    from scanbot_global_planner.training import train as tr

    monkeypatch.setattr(tr, "cached_table", lambda split, seed, cache: env.table)
    init = save_model(tmp_path / "init", _net(4), LearnedConfig(), {"name": "test"})
    base = dict(out=str(tmp_path / "run"), init_model=str(init), train="small:0",
                val="small:90000", episodes_per_update=2, max_decisions=3, epochs=1,
                critic_warmup=0, val_every=5)  # fmt: skip
    ppo.train_ppo(PPOConfig(updates=1, pcp_coef=0, spr_coef=0, **base), progress=lambda s: None)
    ck = tmp_path / "run" / "checkpoint.pt"
    state = torch.load(ck, weights_only=True)
    old = json.loads(state["config"])
    del old["pcp_coef"], old["spr_coef"]  # as a checkpoint written before the fields existed
    state["config"] = json.dumps(old)
    torch.save(state, ck)
    with pytest.raises(SystemExit, match="another configuration"):  # it ran without them
        ppo.train_ppo(PPOConfig(updates=2, **base), progress=lambda s: None)
    ppo.train_ppo(PPOConfig(updates=2, pcp_coef=0, spr_coef=0, **base), progress=lambda s: None)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [r["update"] for r in rows] == ["0", "1"]
    assert not load_model(tmp_path / "run" / "last")[1].net.aux_heads


def test_rloo_gives_each_episode_its_return_minus_the_others_mean():
    def ep(rewards, bootstrap=0.0):
        n = len(rewards)
        return Episode([], np.zeros(n, np.int64), np.zeros(n, np.float32), np.zeros(n, np.float32),
                       np.array(rewards, np.float32), bootstrap)  # fmt: skip

    group = [ep([-0.1, -0.1]), ep([-0.4]), ep([-0.3, 0.0, -0.3], bootstrap=0.5)]
    rloo(group)
    # totals −0.2, −0.4, −0.6: each against the mean of the other two
    np.testing.assert_allclose(group[0].advantages, [-0.2 + 0.5] * 2, atol=1e-6)
    np.testing.assert_allclose(group[1].advantages, [-0.4 + 0.4], atol=1e-6)
    np.testing.assert_allclose(group[2].advantages, [-0.6 + 0.3] * 3, atol=1e-6)
    np.testing.assert_allclose(group[2].returns, [-0.1, 0.2, 0.2], atol=1e-6)  # to go + bootstrap
    with pytest.raises(ValueError, match="≥ 2"):
        rloo(group[:1])
    with pytest.raises(ValueError, match="group_size"):
        PPOConfig(advantage="rloo")
    with pytest.raises(ValueError, match="divisor"):
        PPOConfig(episodes_per_update=6, group_size=4)


def test_the_threshold_reward_charges_exactly_the_distance_below_the_threshold(env):
    """Same start, same actions (same rng): the rewards differ by −w·(distance to the threshold
    or the whole budget) / budget in sum, and by nothing once the threshold is reached."""
    net, lcfg = _net(4), LearnedConfig()
    env.cfg = env.cfg.__class__(max_distance_m=env.cfg.max_distance_m, max_decisions=201)
    budget = env.cfg.max_distance_m
    for target in (0.3, 0.99):  # reached on the way / never
        plain = collect(env, net, lcfg, np.random.default_rng(5), 200, start_seed=7)
        d_plain = env.distance_to(target)
        w = collect(env, net, lcfg, np.random.default_rng(5), 200, start_seed=7,
                    threshold_weight=2.0, target_sc=target)  # fmt: skip
        np.testing.assert_array_equal(plain.actions, w.actions)
        below = budget if d_plain is None else d_plain
        assert float((plain.rewards - w.rewards).sum()) == pytest.approx(2.0 * below / budget,
                                                                         abs=1e-5)  # fmt: skip
        assert (plain.rewards - w.rewards >= -1e-7).all()
    assert d_plain is None  # the second target is out of reach in this scene


def test_a_grouped_run_with_the_threshold_reward_trains_and_logs(env, tmp_path, monkeypatch):
    from scanbot_global_planner.training import ppo
    from scanbot_global_planner.training import train as tr

    monkeypatch.setattr(tr, "cached_table", lambda split, seed, cache: env.table)
    init = save_model(tmp_path / "init", _net(6), LearnedConfig(), {"name": "test"})
    cfg = PPOConfig(out=str(tmp_path / "run"), init_model=str(init), train="small:0",
                    val="small:90000", episodes_per_update=4, group_size=2, advantage="rloo",
                    threshold_weight=1.0, max_decisions=3, epochs=1, critic_warmup=0,
                    val_every=1, updates=1)  # fmt: skip
    ppo.train_ppo(cfg, progress=lambda s: None)
    (row,) = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert row["critic_only"] == "0" and int(row["episodes"]) in (2, 4)
    assert row["val_auc"] != "" and float(row["decisions"]) >= 2
    assert (tmp_path / "run" / "validated" / "0000" / "model.pt").is_file()


def test_rollouts_are_the_same_on_one_worker_and_on_a_pool_of_two(env, tmp_path):
    """An update's rollout groups are jobs with their own seeds: the episodes do not depend on
    the number of workers (process pool) that collect them."""
    from scanbot_common.backends import run_jobs, worker_pool
    from scanbot_global_planner.training.ppo import rollout_group, rollout_jobs

    env.table.save(tmp_path / "small_0.npz")  # the workers load it as small:0's table
    net, lcfg = _net(6), LearnedConfig()
    cfg = PPOConfig(cache=str(tmp_path), episodes_per_update=4, group_size=2, max_decisions=3,
                    advantage="rloo", pcp_coef=0, spr_coef=0)  # fmt: skip

    def collect_all(workers):
        jobs = rollout_jobs(0, cfg, net, lcfg, [("small", 0)], np.random.default_rng(7))
        with worker_pool(workers) as pool:
            return [r["episodes"] for r in run_jobs(jobs, rollout_group, workers, pool=pool,
                                                    progress=False)]  # fmt: skip

    one, two = collect_all(1), collect_all(2)
    assert len(one) == len(two) == 2 and all(len(g) == 2 for g in one)
    for ga, gb in zip(one, two, strict=True):
        for a, b in zip(ga, gb, strict=True):
            np.testing.assert_array_equal(a.actions, b.actions)
            np.testing.assert_allclose(a.rewards, b.rewards)
            np.testing.assert_allclose(a.logp, b.logp, atol=1e-6)
