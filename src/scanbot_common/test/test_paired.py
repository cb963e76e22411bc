"""Paired statistics: hand-computed cases, scipy as the reference, and symmetry properties."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from scanbot_common.core.paired import (
    METRICS,
    bootstrap_mean_ci,
    compare,
    compare_episodes,
    compare_metric,
    iqm,
    prob_improvement,
    scene_key,
    wilcoxon_p,
)


def test_hand_computed_case():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 2.0, 5.0, 3.0]  # differences 1, 0, 2, -1
    c = compare(a, b, higher_is_better=True)
    assert c.n == 4
    assert c.mean_a == 2.5 and c.mean_b == 3.0
    assert c.diffs == (1.0, 0.0, 2.0, -1.0)
    assert c.mean_diff == 0.5
    assert c.rel_diff_pct == pytest.approx(20.0)
    assert c.p_improvement == pytest.approx((1 + 0.5 + 1 + 0) / 4)
    assert c.ci_low <= 0.5 <= c.ci_high
    assert c.ci_low >= -1.0 and c.ci_high <= 2.0  # resampled means stay within the range
    assert c.wilcoxon_p == pytest.approx(stats.wilcoxon([1.0, 0.0, 2.0, -1.0]).pvalue)
    # lower is better (distance to threshold): B beats A only where b < a
    lower = compare(a, b, higher_is_better=False)
    assert lower.p_improvement == pytest.approx((0 + 0.5 + 0 + 1) / 4)
    assert lower.mean_diff == c.mean_diff and lower.wilcoxon_p == c.wilcoxon_p


def test_wilcoxon_matches_scipy_and_edge_cases():
    rng = np.random.default_rng(3)
    d = rng.normal(0.1, 1.0, 12)
    assert wilcoxon_p(d) == (pytest.approx(stats.wilcoxon(d).pvalue), "")
    # exact two-sided p of 10 positive differences: 2 / 2**10
    assert wilcoxon_p(np.arange(1.0, 11.0))[0] == pytest.approx(2 / 1024)
    p, note = wilcoxon_p([0.0, 0.0, 0.0])
    assert p == 1.0 and "all differences 0" in note
    p, note = wilcoxon_p([0.3])
    assert math.isnan(p) and "< 2" in note
    p, note = wilcoxon_p([])
    assert math.isnan(p) and note
    one = compare([0.5], [0.7])
    assert one.n == 1 and math.isnan(one.wilcoxon_p) and one.note
    assert one.mean_diff == pytest.approx(0.2) and one.ci_low == one.ci_high == pytest.approx(0.2)
    same = compare([0.5, 0.6, 0.7], [0.5, 0.6, 0.7])
    assert same.wilcoxon_p == 1.0 and same.p_improvement == 0.5
    assert (same.ci_low, same.ci_high) == (0.0, 0.0)
    none = compare([], [])
    assert none.n == 0 and math.isnan(none.mean_diff) and math.isnan(none.p_improvement)


def test_bootstrap_ci():
    rng = np.random.default_rng(7)
    d = rng.normal(0.2, 0.5, 30)
    lo, hi = bootstrap_mean_ci(d)
    assert (lo, hi) == bootstrap_mean_ci(d)  # fixed seed: reproducible
    assert lo < d.mean() < hi
    ref = stats.bootstrap((d,), np.mean, n_resamples=10_000, method="percentile",
                          random_state=np.random.default_rng(1)).confidence_interval  # fmt: skip
    half = 1.96 * d.std(ddof=1) / math.sqrt(len(d))
    assert lo == pytest.approx(ref.low, abs=0.1 * half)
    assert hi == pytest.approx(ref.high, abs=0.1 * half)
    assert bootstrap_mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    assert all(math.isnan(x) for x in bootstrap_mean_ci([]))
    # large n goes through the chunked path and gives the same kind of answer
    big = rng.normal(0.0, 1.0, 5000)
    lo, hi = bootstrap_mean_ci(big, n_boot=2000)
    assert lo < big.mean() < hi and hi - lo == pytest.approx(2 * 1.96 / math.sqrt(5000), rel=0.2)
    with pytest.raises(ValueError):
        bootstrap_mean_ci(d, level=1.5)


def test_iqm_and_prob_improvement():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm([0, 0, 1, 1, 1, 1, 100, 100]) == pytest.approx(1.0)  # outliers trimmed
    x = np.random.default_rng(0).normal(size=20)
    assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))
    assert math.isnan(iqm([]))
    assert prob_improvement([1, 1, 1, 1], [2, 1, 0, 1]) == pytest.approx(0.5)
    assert prob_improvement([1, 1], [2, 3], higher_is_better=False) == 0.0


def test_rejects_bad_input():
    with pytest.raises(ValueError):
        compare([1.0, 2.0], [1.0])
    with pytest.raises(ValueError):
        compare([1.0, math.nan], [1.0, 2.0])


values = st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=25)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_swapping_a_and_b_negates(data):
    a = data.draw(values)
    b = data.draw(st.lists(st.floats(-100, 100, allow_nan=False), min_size=len(a),
                           max_size=len(a)))  # fmt: skip
    hib = data.draw(st.booleans())
    ab = compare(a, b, hib, n_boot=500)
    ba = compare(b, a, hib, n_boot=500)
    tol = 1e-9 * (1 + max(abs(x) for x in a + b))
    assert ba.mean_diff == pytest.approx(-ab.mean_diff, abs=tol)
    assert ba.ci_low == pytest.approx(-ab.ci_high, abs=tol)
    assert ba.ci_high == pytest.approx(-ab.ci_low, abs=tol)
    assert ba.p_improvement == pytest.approx(1 - ab.p_improvement)
    assert ab.ci_low <= ab.ci_high
    assert min(ab.diffs) - tol <= ab.ci_low and ab.ci_high <= max(ab.diffs) + tol
    assert 0 <= ab.p_improvement <= 1
    if ab.n >= 2:
        assert ba.wilcoxon_p == pytest.approx(ab.wilcoxon_p)
        assert 0 <= ab.wilcoxon_p <= 1
    assert ab.iqm_a == ba.iqm_b and ab.iqm_b == ba.iqm_a


@settings(max_examples=30, deadline=None)
@given(values, st.floats(-50, 50, allow_nan=False))
def test_shift_moves_the_ci(a, shift):
    b = [x + shift for x in a]
    c = compare(a, b, n_boot=300)
    assert c.ci_low == pytest.approx(shift, abs=1e-6) and c.ci_high == pytest.approx(
        shift, abs=1e-6
    )
    expect = 1.0 if shift > 1e-9 else 0.0 if shift < -1e-9 else None
    if expect is not None and all(y != x for x, y in zip(a, b)):
        assert c.p_improvement == expect


# --------------------------------------------------------------------------- episodes


def _ep(seed, method, dist_to_thr="absent", sensor=None, auc=None, pose="gt", sc=0.8):
    stats_ = {"collisions": 0}
    if dist_to_thr != "absent":
        stats_["distance_to_threshold_m"] = dist_to_thr
    cfg = {"pose_mode": pose, "max_distance_m": 60.0, "max_time_s": 900.0}
    if sensor is not None:
        cfg["sensor"] = sensor
    ep = {"method": method, "scene": {"split": "small", "seed": seed}, "config": cfg,
          "final": {"sc": {"0.05": sc}, "mc": 0.9, "oc": 0.3, "oq": 0.1}, "stats": stats_}  # fmt: skip
    if auc is not None:
        ep["auc"] = {"sc_distance": auc}
    return ep


def test_censored_distance_to_threshold():
    m = METRICS["distance_to_threshold"]
    assert m.value(_ep(1, "x", 20.0)) == (20.0, False)
    assert m.value(_ep(1, "x", math.nan)) == (60.0, True)  # never reached: the budget
    assert m.value(_ep(1, "x", None)) == (60.0, True)
    assert m.value(_ep(1, "x")) == (None, False)  # field absent: missing, not censored
    a = [_ep(s, "frontier", d) for s, d in ((1, 20.0), (2, math.nan), (3, 30.0))]
    b = [_ep(s, "learned", d) for s, d in ((1, 10.0), (2, 40.0), (3, None))]
    r = compare_metric(a, b, "distance_to_threshold")
    assert r.comparison.diffs == (-10.0, -20.0, 30.0)
    assert (r.censored_a, r.censored_b) == (1, 1)
    assert "censored" in r.note and "1/3" in r.note
    assert r.comparison.p_improvement == pytest.approx(2 / 3)  # lower is better


def test_pairing_by_scene_and_sensor():
    eps = [
        _ep(1, "frontier", auc=0.5), _ep(2, "frontier", auc=0.6),
        _ep(1, "frontier", auc=0.2, sensor="realistic"),
        _ep(1, "learned", auc=0.7, sensor="ideal"), _ep(2, "learned", auc=0.5),
        _ep(3, "learned", auc=0.9),  # no baseline episode: not paired
        _ep(1, "learned", auc=0.4, sensor="realistic"),
        _ep(1, "other", sc=0.5),  # an older episode: no AUC
    ]  # fmt: skip
    assert scene_key(eps[0]) == ("small", 1, "gt", "ideal")  # no sensor field → ideal
    comps = compare_episodes(eps, "frontier", metrics=("auc_sc_distance", "final_sc"))
    got = {(c.method, c.sensor): c for c in comps}
    assert set(got) == {("learned", "ideal"), ("learned", "realistic"), ("other", "ideal")}
    ideal = got[("learned", "ideal")].rows[0]
    assert ideal.scenes == (("small", 1, "gt", "ideal"), ("small", 2, "gt", "ideal"))
    assert ideal.comparison.diffs == pytest.approx((0.2, -0.1))
    assert got[("learned", "realistic")].rows[0].comparison.diffs == pytest.approx((0.2,))
    old = got[("other", "ideal")]
    assert old.rows[0].comparison.n == 0 and old.rows[0].missing == 1
    assert "lack the metric" in old.rows[0].note
    assert old.rows[1].comparison.diffs == pytest.approx((-0.3,))
    assert compare_episodes(eps, "nobody") == []
    only = compare_episodes(eps, "frontier", methods=["learned"], metrics=["final_sc"])
    assert {c.method for c in only} == {"learned"}


def test_distance_travelled_is_a_lower_is_better_metric():
    m = METRICS["distance"]
    ep = _ep(1, "x")
    ep["final"]["distance_m"] = 42.5
    assert m.value(ep) == (42.5, False) and not m.higher_is_better
    assert m.value(_ep(1, "x")) == (None, False), "an episode without it is skipped"
