"""Training units: the teacher's labels, a DAgger rollout, imitation updates, data files."""

import numpy as np
import pytest
import torch

from scanbot_global_planner.core.candidates import find_candidates
from scanbot_global_planner.core.decision_env import FastDecisionEnv
from scanbot_global_planner.core.learned import LearnedConfig, NetConfig, RankNet
from scanbot_global_planner.core.view_table import ViewTable, table_camera
from scanbot_global_planner.training.teacher import TeacherConfig, teacher_target, teacher_values
from scanbot_global_planner.training.train import (
    TrainConfig,
    load_data,
    parse_scenes,
    rollout,
    save_data,
    train_epoch,
)
from scanbot_sim_bridge.core.example_scenes import two_rooms


@pytest.fixture(scope="module")
def env():
    return FastDecisionEnv(ViewTable.build(two_rooms(), table_camera()))


def test_teacher_values_are_the_gain_rate_and_its_target_a_distribution(env):
    obs = env.reset()
    cands = find_candidates(obs, LearnedConfig().candidates)
    cfg = TeacherConfig(lambda_m=1.0)
    v = teacher_values(env, cands, cfg)
    assert np.isneginf(v[~cands.mask]).all()
    for k in np.flatnonzero(cands.mask):
        gain, length = env.peek_gain(cands.xy[k])
        assert v[k] == pytest.approx(gain / (length + 1.0) - 1e-6 * length)
    p = teacher_target(v, cfg)
    assert p.sum() == pytest.approx(1.0) and (p[~cands.mask] == 0).all()
    assert int(np.argmax(p)) == int(np.argmax(v))
    assert teacher_target(np.full(4, -np.inf), cfg) is None
    # colder temperature → sharper
    assert teacher_target(v, TeacherConfig(temperature=0.01)).max() >= p.max()


def test_two_step_teacher_is_the_best_rate_of_a_goal_and_its_best_follow_up(env):
    """Lookahead 2 equals brute force: go to k for real, peek every other candidate from
    there, and take the best rate of the two legs (or of stopping at k)."""
    obs = env.reset()
    cands = find_candidates(obs, LearnedConfig().candidates)
    cfg = TeacherConfig(lambda_m=1.0, lookahead=2)
    v = teacher_values(env, cands, cfg)
    one = teacher_values(env, cands, TeacherConfig(lambda_m=1.0))
    assert np.isneginf(v[~cands.mask]).all()
    assert (v[np.isfinite(one)] >= one[np.isfinite(one)] - 1e-9).all()
    checked = 0
    for k in np.flatnonzero(np.isfinite(v))[:3]:
        env.reset()
        g1, l1 = env.peek_gain(cands.xy[k])
        env.step(cands.xy[k])
        best = g1 / (l1 + 1.0)
        for j in np.flatnonzero(cands.mask):
            if j == k:
                continue
            g = env.peek_gain(cands.xy[j])
            if g is not None:
                best = max(best, (g1 + g[0]) / (l1 + g[1] + 2.0))
        assert v[k] == pytest.approx(best - 1e-6 * l1, rel=1e-9, abs=1e-12)
        checked += 1
    assert checked >= 2
    with pytest.raises(ValueError, match="lookahead"):
        TeacherConfig(lookahead=3)


def test_rollout_labels_every_decision_and_imitation_learns_the_labels(env):
    torch.manual_seed(0)
    net = RankNet(NetConfig()).eval()
    lcfg = LearnedConfig()
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(3):
        steps, st = rollout(env, net, lcfg, TeacherConfig(), 1.0, rng, 6, True)
        assert 1 <= len(steps) <= 6 and 0 < st["auc"] <= 1
        for s in steps:
            assert s.inp.obs.dtype == np.uint8 and s.target.shape == (16,)
        episodes.append(steps)
    cfg = TrainConfig(batch_episodes=2, lr=3e-3)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    first = train_epoch(net, opt, episodes, cfg, rng)
    for _ in range(15):
        last = train_epoch(net, opt, episodes, cfg, rng)
    assert last < first * 0.8, (first, last)


def test_data_file_round_trip(env, tmp_path):
    net = RankNet(NetConfig()).eval()
    rng = np.random.default_rng(1)
    eps = [rollout(env, net, LearnedConfig(), TeacherConfig(), 0.0, rng, 3, True)[0]
           for _ in range(2)]  # fmt: skip
    save_data(tmp_path / "d.npz", eps)
    back = load_data(tmp_path / "d.npz")
    assert [len(e) for e in back] == [len(e) for e in eps]
    np.testing.assert_array_equal(back[0][0].inp.obs, eps[0][0].inp.obs)
    np.testing.assert_array_equal(back[-1][-1].target, eps[-1][-1].target)


def test_training_never_takes_an_evaluation_seed():
    assert parse_scenes("small:0-2;medium:5", "train") == [
        ("small", 0), ("small", 1), ("small", 2), ("medium", 5)]  # fmt: skip
    with pytest.raises(ValueError, match="eval"):
        parse_scenes("small:100000", "train")
    with pytest.raises(ValueError, match="validation"):
        parse_scenes("small:90000", "train")
    with pytest.raises(ValueError, match="split"):
        parse_scenes("tiny:1", "train")


def test_training_checkpoints_resumes_and_refuses_another_configuration(
    env, tmp_path, monkeypatch
):
    import csv

    from scanbot_global_planner.training import train as tr

    monkeypatch.setattr(tr, "cached_table", lambda split, seed, cache: env.table)
    base = dict(out=str(tmp_path / "run"), train="small:0", val="small:90000",
                episodes_per_iteration=2, max_decisions=3, epochs=1)  # fmt: skip
    best = tr.train(TrainConfig(iterations=1, **base), progress=lambda s: None)
    assert (best / "model.pt").is_file() and (tmp_path / "run" / "curves.png").is_file()
    tr.train(TrainConfig(iterations=2, **base), progress=lambda s: None)  # extends the run
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [r["iteration"] for r in rows] == ["0", "1"]
    assert int(rows[1]["episodes"]) > int(rows[0]["episodes"]), "DAgger aggregates the data"
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert state["iteration"] == 1
    with pytest.raises(SystemExit, match="another configuration"):
        tr.train(TrainConfig(iterations=3, lr=0.5, **base), progress=lambda s: None)
    # the log carries the threshold distance against frontier on the same validation scenes
    assert rows[1]["val_dist_rel"] != "" and float(rows[1]["val_dist_rel"]) > -1.0


def test_fine_tuning_starts_from_a_model_and_the_two_step_teacher(env, tmp_path, monkeypatch):
    from scanbot_global_planner.core.learned import load_model
    from scanbot_global_planner.training import train as tr

    monkeypatch.setattr(tr, "cached_table", lambda split, seed, cache: env.table)
    base = dict(train="small:0", val="small:90000", episodes_per_iteration=1, max_decisions=2,
                epochs=1, iterations=1)  # fmt: skip
    first = tr.train(TrainConfig(out=str(tmp_path / "a"), **base), progress=lambda s: None)
    start, _, _ = load_model(first)
    seen = {}
    real_train_epoch = tr.train_epoch

    def spy(net, *a, **k):  # the weights fine-tuning starts from, before its first update
        seen.setdefault("init", {n: p.detach().clone() for n, p in net.state_dict().items()})
        return real_train_epoch(net, *a, **k)

    monkeypatch.setattr(tr, "train_epoch", spy)
    tr.train(TrainConfig(out=str(tmp_path / "b"), init_model=str(first), teacher_lookahead=2,
                         **base), progress=lambda s: None)  # fmt: skip
    for n, p in start.state_dict().items():
        assert torch.equal(seen["init"][n], p), n
    with pytest.raises(ValueError, match="teacher_lookahead"):
        TrainConfig(teacher_lookahead=3)


def test_tracked_teacher_sees_what_the_robot_passed_and_chooses_as_the_teacher(env):
    """The real-pipeline teacher, fed the poses of a lattice drive, holds the same seen samples
    as the fast environment that drove it and picks the teacher's best candidate from there."""
    import math

    from scanbot_global_planner.training.teacher import TrackedTeacherPolicy

    t = env.table
    ref = FastDecisionEnv(t)
    obs = ref.reset()
    H = t.headings
    x0, y0 = t.node_xy[t.start_node]
    poses = [(x0, y0, 2 * math.pi * k / H) for k in range(H)]  # the start look-around
    cands = find_candidates(obs, LearnedConfig().candidates)
    goal = cands.xy[int(np.flatnonzero(cands.mask)[-1])]
    views, _, _ = ref.motion(ref.snap(goal))
    poses += [(*t.node_xy[n], 2 * math.pi * h / H) for n, h in views]
    obs = ref.step(goal).obs

    cfg = TeacherConfig(lambda_m=1.0, lookahead=2)
    tracked = TrackedTeacherPolicy(FastDecisionEnv(t), cfg, LearnedConfig().candidates,
                                   lambda: poses, lambda o: o)  # fmt: skip
    assert not tracked.env.seen.any()  # nothing seen before the first pose arrives
    g = tracked.select(obs)
    np.testing.assert_array_equal(tracked.env.seen, ref.seen)
    assert tracked.env.node == ref.node
    cands = find_candidates(obs, LearnedConfig().candidates)
    v = teacher_values(ref, cands, cfg)
    assert g is not None and g.xy_m == tuple(float(c) for c in cands.xy[int(np.argmax(v))])
    assert g.score == pytest.approx(float(np.max(v)))
    n_seen = int(ref.seen.sum())
    tracked.select(obs)  # no new poses: nothing more seen
    assert int(tracked.env.seen.sum()) == n_seen


def test_teacher_to_a_target_charges_the_distance_to_where_the_target_is_reached(env):
    """leg_to_target equals walking the views one by one; with the target met or off the
    teacher is the plain one; below it, each value is the capped gain per metre to the crossing."""
    from scanbot_global_planner.training.teacher import leg_to_target

    obs = env.reset()
    t = env.table
    cands = find_candidates(obs, LearnedConfig().candidates)
    k = int(np.flatnonzero(cands.mask)[-1])
    views, before, length = env.motion(env.snap(cands.xy[k]))
    # brute force: the area seen after each view, in order
    seen, area = env.seen.copy(), []
    for v, h in views:
        s = t.view_samples(v, h)
        seen[s] = True
        area.append(float(t.sample_w[seen & ~env.seen].sum()))
    total = area[-1]
    assert total > 0
    g, d, s = leg_to_target(t, views, before, length, env.seen, None)
    assert g == pytest.approx(total) and d == length and not env.seen[s].any()
    need = 0.5 * total
    j = next(i for i, a in enumerate(area) if a >= need - 1e-9)
    g, d, _ = leg_to_target(t, views, before, length, env.seen, need)
    assert g == pytest.approx(need) and d == pytest.approx(before[j])
    assert d <= length

    plain = teacher_values(env, cands, TeacherConfig(lambda_m=1.0))
    met = TeacherConfig(lambda_m=1.0, target_sc=env.sc * 0.5)  # already above it
    np.testing.assert_array_equal(teacher_values(env, cands, met), plain)
    capped = TeacherConfig(lambda_m=1.0, target_sc=min(1.0, env.sc + 0.02))
    need = capped.target_sc * env.total_w - env.seen_w
    v = teacher_values(env, cands, capped)
    for i in np.flatnonzero(np.isfinite(plain)):
        m = env.motion(env.snap(cands.xy[i]))
        g, d, _ = leg_to_target(t, m[0], m[1], m[2], env.seen, need)
        assert g <= need + 1e-9
        assert v[i] == pytest.approx(g / (d + 1.0) - 1e-6 * m[2])
        if g < need:  # a leg that does not reach the target: the plain rate
            assert v[i] == pytest.approx(plain[i])
    two = teacher_values(env, cands, TeacherConfig(lambda_m=1.0, lookahead=2,
                                                   target_sc=capped.target_sc))  # fmt: skip
    assert (two[np.isfinite(v)] >= v[np.isfinite(v)] - 1e-9).all()  # stopping is one option
    with pytest.raises(ValueError, match="target_sc"):
        TeacherConfig(target_sc=1.5)


def test_dagger_policy_labels_the_learners_decisions_and_mixes_by_beta(env):
    """The real-pipeline DAgger policy records the learner's inputs with the tracked teacher's
    target on the same candidates; β = 1 acts as the teacher, β = 0 (argmax) as the learner."""
    import math

    from scanbot_global_planner.core.learned import LearnedPolicy
    from scanbot_global_planner.training.teacher import DaggerPolicy, TrackedTeacherPolicy

    t = env.table
    ref = FastDecisionEnv(t)
    obs = ref.reset()
    x0, y0 = t.node_xy[t.start_node]
    poses = [(x0, y0, 2 * math.pi * k / t.headings) for k in range(t.headings)]
    torch.manual_seed(0)
    lcfg = LearnedConfig()
    net = RankNet(NetConfig()).eval()
    goals = {}
    for beta in (1.0, 0.0):
        learned = LearnedPolicy(net, lcfg)
        teacher = TrackedTeacherPolicy(FastDecisionEnv(t), TeacherConfig(), lcfg.candidates,
                                       lambda: poses, learned.prepare)  # fmt: skip
        pol = DaggerPolicy(learned, teacher, beta, np.random.default_rng(0), sample=False)
        pol.reset(0)
        g = pol.select(obs)
        assert g is not None and len(pol.steps) == 1
        di, target = pol.steps[0]
        cands = find_candidates(obs, lcfg.candidates)
        np.testing.assert_array_equal(di.mask, cands.mask)
        assert target.sum() == pytest.approx(1.0) and (target[~cands.mask] == 0).all()
        v = teacher_values(teacher.env, cands, TeacherConfig())
        goals[beta] = (g.xy_m, tuple(cands.xy[int(np.argmax(v))]))
        assert learned.visited == [g.xy_m] and learned.previous_goal == g.xy_m
    assert goals[1.0][0] == pytest.approx(goals[1.0][1])  # β = 1: the teacher's best
    # β = 0, argmax: the learner's own choice
    assert goals[0.0][0] == LearnedPolicy(net, lcfg).select(obs).xy_m
    learned = LearnedPolicy(net, lcfg)
    with pytest.raises(ValueError, match="beta"):
        DaggerPolicy(learned, None, 1.5, np.random.default_rng(0))
