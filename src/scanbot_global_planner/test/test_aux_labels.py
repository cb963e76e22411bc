"""The auxiliary tasks' labels (PCP turn classes, SPR quality-increase ratio) and heads."""

import math

import numpy as np
import pytest
import torch

from scanbot_global_planner.core.aux_labels import (
    PCP_CLASSES,
    QualityIncrease,
    lattice_turns,
    pcp_class,
)
from scanbot_global_planner.core.candidates import find_candidates
from scanbot_global_planner.core.decision_env import FastDecisionEnv
from scanbot_global_planner.core.learned import (
    LearnedConfig,
    NetConfig,
    RankNet,
    batch_inputs,
    decision_input,
    init_from,
)
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_global_planner.training.ppo import PPOConfig, collect, gae, ppo_update
from scanbot_perception.core.quality_map import QUALITY0
from scanbot_sim_bridge.core.example_scenes import two_rooms


@pytest.fixture(scope="module")
def table():
    return ViewTable.build(two_rooms(), table_camera())


def test_pcp_classes_bin_turn_counts_as_the_reference():
    assert PCP_CLASSES == 3
    assert [pcp_class(n) for n in range(9)] == [0, 0, 1, 1, 2, 2, 2, 2, 2]
    assert pcp_class(-1) == 0


def test_lattice_turns_count_the_reference_events():
    H = 8  # 45° per heading step
    # straight east, 1 m: no turn
    assert lattice_turns([(1, 0), (2, 0)], [0.5, 1.0], 0, H) == (0, 0)
    # forward, then 90° to the left in place (two 45° views), forward: one left event
    views = [(1, 0), (1, 1), (1, 2), (2, 2)]
    assert lattice_turns(views, [0.5, 0.5, 0.5, 1.0], 0, H) == (1, 0)
    # the same to the right
    views = [(1, 0), (1, 7), (1, 6), (2, 6)]
    assert lattice_turns(views, [0.5, 0.5, 0.5, 1.0], 0, H) == (0, 1)
    # a turn before any forward move is not an event (reference §4.5)
    assert lattice_turns([(0, 1), (0, 2), (1, 2)], [0.0, 0.0, 0.5], 0, H) == (0, 0)
    # one 45° step is two 20° primitives: counted once
    assert lattice_turns([(1, 0), (1, 1), (2, 1)], [0.5, 0.5, 1.0], 0, H) == (1, 0)


def test_quality_increase_takes_the_value_before_the_decision():
    layers = np.zeros((4, 2, 2), np.float32)  # channels 2, 3 = quality
    layers[2, 0, 0] = 0.5
    spr = QualityIncrease(layers, range(2, 4))
    n2 = 4
    f = np.array([2 * n2 + 0, 2 * n2 + 1, 3 * n2 + 0, 0 * n2 + 0])  # the last not quality
    v = np.array([0.4, 0.6, 0.0, 9.0], np.float32)
    spr.before_frame(f, v)
    np.maximum.at(layers.reshape(-1), f, v)
    # a second frame raises an entry the first already raised: still one entry, raised once
    spr.before_frame(np.array([2 * n2 + 1]), np.array([0.9], np.float32))
    layers.reshape(-1)[2 * n2 + 1] = 0.9
    # seen: (2,0,0) 0.4 ≤ 0.5 not raised, (2,0,1) raised; (3,0,0) value 0 not seen
    assert spr.ratio() == pytest.approx(1 / 2)
    assert QualityIncrease(layers, range(2, 4)).ratio() == 0.0


def test_fast_env_steps_carry_the_labels_computed_by_hand(table):
    env = FastDecisionEnv(table)
    env.reset()
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(6):
        goal = table.node_xy[int(rng.integers(table.num_nodes))]
        node = env.snap(goal)
        m = env.motion(node)
        h0 = env.heading
        layers0 = env.qmap.layers.copy()
        out = env.step(goal)
        info = out.info
        assert 0.0 <= info["quality_increase_ratio"] <= 1.0
        if m is None:
            assert (info["turns_left"], info["turns_right"]) == (0, 0)
            continue
        views, before, _ = m
        if out.truncated:
            break
        assert (info["turns_left"], info["turns_right"]) == lattice_turns(
            views, before, h0, table.headings)  # fmt: skip
        # SPR by brute force: the quality entries any view of the path saw (> 0), raised?
        lo = QUALITY0 * table.new_quality_map().n ** 2
        hi = (QUALITY0 + env.qmap.cfg.num_direction_bins) * env.qmap.n**2
        seen = set()
        for v, h in views:
            flat, value = table.view(v, h)
            keep = (flat >= lo) & (flat < hi) & (value > 0)
            seen.update(int(i) for i in flat[keep])
        idx = np.array(sorted(seen), np.int64)
        raised = env.qmap.layers.reshape(-1)[idx] > layers0.reshape(-1)[idx]
        want = float(raised.sum()) / len(idx) if len(idx) else 0.0
        assert info["quality_increase_ratio"] == pytest.approx(want)
        checked += 1
    assert checked >= 2


def _inputs(env, lcfg):
    obs = env.reset()
    cands = find_candidates(obs, lcfg.candidates, [])
    return batch_inputs([decision_input(obs, cands, lcfg.net, None)])


def test_the_aux_heads_do_not_change_a_decision(table):
    env = FastDecisionEnv(table)
    lcfg = LearnedConfig()
    torch.manual_seed(0)
    plain = RankNet(NetConfig()).eval()
    torch.manual_seed(0)
    with_aux = RankNet(NetConfig(aux_heads=True)).eval()
    copied = RankNet(NetConfig(aux_heads=True)).eval()
    assert sorted(init_from(copied, plain)) == sorted(
        k for k in copied.state_dict() if k.startswith(("pcp.", "spr."))
    )
    inp = _inputs(env, lcfg)
    h = plain.initial_state()
    ref = plain(**inp, h=h)
    for net in (with_aux, copied):
        got = net(**inp, h=h)
        for a, b in zip(ref, got, strict=True):
            torch.testing.assert_close(a, b)
    logits, _, h2, x, s = with_aux.forward_parts(**inp, h=h)
    assert with_aux.pcp_logits(x[:, 0]).shape == (1, 2, PCP_CLASSES)
    r = with_aux.spr_ratio(s, h2)
    assert r.shape == (1,) and 0.0 <= float(r.detach()) <= 1.0


def test_the_aux_losses_fall_when_trained_and_warmup_keeps_the_trunk(table):
    env = FastDecisionEnv(table)
    torch.manual_seed(2)
    net = RankNet(NetConfig(aux_heads=True)).eval()
    lcfg = LearnedConfig(net=net.cfg)
    env.cfg = env.cfg.__class__(max_distance_m=env.cfg.max_distance_m, max_decisions=13)
    rng = np.random.default_rng(0)
    eps = [collect(env, net, lcfg, rng, 12) for _ in range(3)]
    for ep in eps:
        gae(ep, 1.0, 0.95)
        assert ep.pcp.shape == (len(ep.actions), 2) and ep.spr.shape == (len(ep.actions),)
        assert ((ep.pcp >= 0) & (ep.pcp < PCP_CLASSES)).all()
        assert ((ep.spr >= 0) & (ep.spr <= 1)).all()
    cfg = PPOConfig(epochs=1, batch_episodes=3, lr=3e-3, pcp_coef=1.0, spr_coef=1.0)
    trunk0 = net.gru.weight_hh.detach().clone()
    first = ppo_update(net, torch.optim.Adam(net.parameters(), lr=cfg.lr), eps, cfg, rng, True)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    for _ in range(30):
        last = ppo_update(net, opt, eps, cfg, rng, critic_only=True)
    torch.testing.assert_close(net.gru.weight_hh, trunk0)  # warm-up: the trunk did not move
    assert last["pcp_loss"] < first["pcp_loss"] and last["spr_loss"] < first["spr_loss"]
    assert math.isfinite(last["pcp_acc"]) and last["pcp_acc"] >= first["pcp_acc"]
    # off: the losses are not computed
    off = ppo_update(net, opt, eps, PPOConfig(epochs=1, pcp_coef=0, spr_coef=0), rng, True)
    assert off["pcp_loss"] == 0.0 and off["spr_loss"] == 0.0


def test_without_aux_labels_the_steps_are_the_same_and_carry_none(table):
    from scanbot_global_planner.core.decision_env import DecisionEnvConfig

    on, off = FastDecisionEnv(table), FastDecisionEnv(table, DecisionEnvConfig(aux_labels=False))
    on.reset(), off.reset()
    goal = table.node_xy[table.num_nodes // 2]
    a, b = on.step(goal), off.step(goal)
    assert a.reward == b.reward and a.info["sc"] == b.info["sc"]
    assert "quality_increase_ratio" in a.info and "turns_left" in a.info
    assert not {"quality_increase_ratio", "turns_left", "turns_right"} & set(b.info)
    with pytest.raises(ValueError, match="aux_labels"):
        collect(off, RankNet(NetConfig()).eval(), LearnedConfig(), np.random.default_rng(0), 3)
