"""The paper's goal head (GoalNet): a tanh-squashed Gaussian with correct log-probabilities,
bounded σ, goals in the egocentric window; PPO trains it, on the ranking model's trunk."""

import csv

import numpy as np
import pytest
import torch
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from scanbot_global_planner.core.decision_env import FastDecisionEnv
from scanbot_global_planner.core.learned import (
    GOAL_LOG_STD,
    GoalNet,
    LearnedConfig,
    LearnedPolicy,
    NetConfig,
    RankNet,
    batch_inputs,
    load_model,
    save_model,
)
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_global_planner.training.ppo import PPOConfig, collect, gae, ppo_update
from scanbot_global_planner.training.train import _expand, run_policy
from scanbot_sim_bridge.core.example_scenes import two_rooms

GAUSS = NetConfig(head="gaussian")


@pytest.fixture(scope="module")
def env():
    return FastDecisionEnv(ViewTable.build(two_rooms(), table_camera()))


def _goal_net(seed=0, cfg=GAUSS):
    torch.manual_seed(seed)
    return GoalNet(cfg).eval()


def test_log_prob_is_the_squashed_gaussian_of_the_sample_taken():
    net = _goal_net()
    params = torch.tensor([[0.3, -1.2, -1.0, -2.0], [0.0, 2.0, 0.0, -0.5]])
    u = torch.tensor([[0.5, -0.7], [-1.5, 2.5]])
    logp, ent = net.log_prob(params, None, u)
    mu, std = params[:, :2], params[:, 2:].exp()
    ref = TransformedDistribution(Normal(mu, std), [TanhTransform()]).log_prob(torch.tanh(u))
    torch.testing.assert_close(logp, ref.sum(1), atol=2e-4, rtol=1e-4)
    torch.testing.assert_close(ent, Normal(mu, std).entropy().sum(1))


def test_sigma_is_bounded_and_goals_stay_in_the_window(env):
    net = _goal_net(1)
    with torch.no_grad():  # an actor driven to extremes
        net.actor[-1].bias.copy_(torch.tensor([50.0, -50.0, 80.0, -80.0]))
    obs = env.reset()
    pol = LearnedPolicy(net, LearnedConfig(net=GAUSS))
    cands, params, _ = pol.scores(obs)
    lo, hi = GOAL_LOG_STD
    assert lo - 1e-6 <= float(params[2:].min()) and float(params[2:].max()) <= hi + 1e-6
    r = net.window_half_m(obs)
    assert r == pytest.approx(GAUSS.obs_cells / 2 * obs.occupancy.resolution_m * GAUSS.crop_pool)
    x, y, _ = obs.pose_xy_yaw
    rng = np.random.default_rng(0)
    for _ in range(20):
        gx, gy = net.goal_xy(net.sample(params, rng), cands, obs)
        assert abs(gx - x) <= r and abs(gy - y) <= r
    gx, gy = net.goal_xy(net.greedy(params), cands, obs)  # tanh(μ): a corner of the window
    assert gx == pytest.approx(x + r, rel=1e-4) and gy == pytest.approx(y - r, rel=1e-4)


def test_a_goal_policy_runs_saves_and_loads(env, tmp_path):
    net = _goal_net(2)
    lcfg = LearnedConfig(net=GAUSS)
    stats = run_policy(env, LearnedPolicy(net, lcfg))
    assert 0 < stats["auc"] <= 1
    d = save_model(tmp_path / "m", net, lcfg, {"name": "goal"})
    net2, cfg2, _ = load_model(d)
    assert isinstance(net2, GoalNet) and cfg2.net.head == "gaussian"
    assert run_policy(env, LearnedPolicy(net2, cfg2)) == run_policy(env, LearnedPolicy(net, lcfg))
    stoch = LearnedPolicy(net, LearnedConfig(net=GAUSS, deterministic=False), seed=3)
    obs = env.reset()
    goal = stoch.select(obs)
    assert goal is not None and len(goal.info["action"]) == 2


def test_the_update_raises_a_good_goal(env):
    net = _goal_net(3, NetConfig(head="gaussian", aux_heads=True))
    lcfg = LearnedConfig(net=net.cfg)
    rng = np.random.default_rng(4)
    ep = collect(env, net, lcfg, rng, 3, reach_weight=0.01)
    assert ep.actions.dtype == np.float32 and ep.actions.shape == (len(ep.logp), 2)
    gae(ep, 1.0, 0.95)
    ep.advantages = np.zeros_like(ep.advantages)
    ep.advantages[0] = 1.0
    cfg = PPOConfig(epochs=3, batch_episodes=1, lr=1e-3, target_kl=10.0, entropy_coef=0.0)

    def logp0():
        with torch.no_grad():
            p, _, _ = net(**batch_inputs([_expand(ep.inputs[0])]), h=net.initial_state())
        return net.action_log_prob(p[0], ep.actions[0])

    assert logp0() == pytest.approx(float(ep.logp[0]), abs=1e-4)  # the sample's own log π
    lp = logp0()
    st = ppo_update(net, torch.optim.Adam(net.parameters(), lr=1e-3), [ep], cfg, rng, False)
    assert logp0() > lp and st["pcp_loss"] > 0


def test_ppo_puts_the_goal_head_on_the_ranking_models_trunk(env, tmp_path, monkeypatch):
    from scanbot_global_planner.training import ppo
    from scanbot_global_planner.training import train as tr

    monkeypatch.setattr(tr, "cached_table", lambda split, seed, cache: env.table)
    torch.manual_seed(5)
    rank = RankNet(NetConfig()).eval()
    init = save_model(tmp_path / "init", rank, LearnedConfig(), {"name": "rank"})
    cfg = PPOConfig(out=str(tmp_path / "run"), init_model=str(init), train="small:0",
                    val="small:90000", episodes_per_update=2, max_decisions=3, epochs=1,
                    critic_warmup=1, val_every=2, updates=2, head="gaussian",
                    reach_weight=0.01)  # fmt: skip
    ppo.train_ppo(cfg, progress=lambda s: None)
    net, lcfg, _ = load_model(tmp_path / "run" / "best")  # best/ = the initial model, new head
    assert isinstance(net, GoalNet) and lcfg.net.head == "gaussian"
    torch.testing.assert_close(net.global_enc[0].weight, rank.global_enc[0].weight)
    torch.testing.assert_close(net.gru.weight_hh, rank.gru.weight_hh)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [r["update"] for r in rows] == ["0", "1"] and rows[1]["val_auc"] != ""
    with pytest.raises(ValueError, match="head"):
        PPOConfig(head="beta")
