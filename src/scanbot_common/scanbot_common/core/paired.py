"""Paired statistics of two methods on the same scenes (numpy/scipy only, no ROS).

Two methods that ran on the same scenes are compared scene by scene: an episode of the baseline
A and one of the method B are a pair when they share (split, seed, pose mode, sensor). For one
metric and the n pairs::

    c = compare(a_values, b_values, higher_is_better=True)
    c.mean_diff, (c.ci_low, c.ci_high), c.wilcoxon_p, c.p_improvement, c.iqm_a, c.iqm_b

- differences are B − A per scene; ``mean_diff`` is their mean, with a percentile-bootstrap
  95 % CI (scenes resampled with replacement, 10 000 resamples, fixed seed);
- ``wilcoxon_p``: two-sided Wilcoxon signed-rank test of the differences (scipy; zero
  differences dropped, scipy's default); 1.0 when every difference is 0, nan when n < 2;
- ``p_improvement``: the share of scenes where B is better than A, ties counted as ½ ("better"
  is higher for coverage metrics and their AUCs, lower for distance/time to threshold);
- ``iqm_a`` / ``iqm_b``: interquartile mean (the mean of the middle 50 %, as rliable's IQM).

:func:`compare_episodes` does the pairing and the metric extraction from episode JSON dicts
(``EpisodeResult.to_json`` plus ``method``). Distance or time to threshold in a scene where a
method never reached the threshold is counted as the budget (``config.max_distance_m`` /
``config.max_time_s``): the value is censored, and the result counts such scenes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

#: Splits in report order (smallest houses first).
SPLIT_ORDER = ("small", "medium", "large", "xlarge")
N_BOOT = 10_000
BOOT_SEED = 0
SceneKey = tuple[str, int | str, str, str]


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class PairedComparison:
    """Paired comparison of B against A on n scenes (differences are B − A)."""

    n: int
    mean_a: float
    mean_b: float
    diffs: tuple[float, ...]
    mean_diff: float
    ci_low: float
    ci_high: float
    rel_diff_pct: float
    """100 · (mean B − mean A) / |mean A|; nan when mean A is 0."""
    wilcoxon_p: float
    p_improvement: float
    """P(B better than A) over scenes, ties ½."""
    iqm_a: float
    iqm_b: float
    higher_is_better: bool = True
    note: str = ""

    @property
    def ci_excludes_zero(self) -> bool:
        return self.ci_low > 0 or self.ci_high < 0


def bootstrap_mean_ci(
    values, n_boot: int = N_BOOT, seed: int = BOOT_SEED, level: float = 0.95
) -> tuple[float, float]:
    """Percentile-bootstrap CI of the mean: resample the values with replacement.

    Vectorised (resamples in chunks of at most ~4 M draws); (nan, nan) for no values.
    """
    v = np.asarray(values, float)
    n = len(v)
    if n == 0:
        return math.nan, math.nan
    if not 0 < level < 1:
        raise ValueError(f"level: must be in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot)
    chunk = max(1, 4_000_000 // n)
    for i in range(0, n_boot, chunk):
        m = min(chunk, n_boot - i)
        means[i : i + m] = v[rng.integers(0, n, size=(m, n))].mean(axis=1)
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return float(lo), float(hi)


def wilcoxon_p(diffs) -> tuple[float, str]:
    """Two-sided Wilcoxon signed-rank p of paired differences, and a note for edge cases."""
    d = np.asarray(diffs, float)
    if len(d) < 2:
        return math.nan, f"n = {len(d)} < 2: no test"
    if not np.any(d != 0):
        return 1.0, "all differences 0"
    from scipy.stats import wilcoxon

    return float(wilcoxon(d).pvalue), ""


def prob_improvement(a, b, higher_is_better: bool = True) -> float:
    """Share of paired scenes where b is better than a; a tie counts ½. nan for none."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) == 0:
        return math.nan
    better = b > a if higher_is_better else b < a
    return float(np.mean(better + 0.5 * (a == b)))


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % (scipy trim_mean 25 %, as rliable)."""
    v = np.asarray(values, float)
    if len(v) == 0:
        return math.nan
    from scipy.stats import trim_mean

    return float(trim_mean(v, 0.25))


def compare(
    a,
    b,
    higher_is_better: bool = True,
    n_boot: int = N_BOOT,
    seed: int = BOOT_SEED,
    level: float = 0.95,
) -> PairedComparison:
    """Paired comparison of per-scene values b (method) against a (baseline), same order."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"a and b: need two 1-D arrays of one length, got {a.shape}, {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("a and b: values must be finite (drop or censor missing ones first)")
    n = len(a)
    if n == 0:
        nan = math.nan
        return PairedComparison(0, nan, nan, (), nan, nan, nan, nan, nan, nan, nan, nan,
                                higher_is_better, "no pairs")  # fmt: skip
    d = b - a
    mean_a, mean_b = float(a.mean()), float(b.mean())
    lo, hi = bootstrap_mean_ci(d, n_boot, seed, level)
    p, note = wilcoxon_p(d)
    return PairedComparison(
        n=n,
        mean_a=mean_a,
        mean_b=mean_b,
        diffs=tuple(float(x) for x in d),
        mean_diff=float(d.mean()),
        ci_low=lo,
        ci_high=hi,
        rel_diff_pct=100 * (mean_b - mean_a) / abs(mean_a) if mean_a != 0 else math.nan,
        wilcoxon_p=p,
        p_improvement=prob_improvement(a, b, higher_is_better),
        iqm_a=iqm(a),
        iqm_b=iqm(b),
        higher_is_better=higher_is_better,
        note=note,
    )


# --------------------------------------------------------------------------- episode metrics


def _get(d, *path):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _finite(x) -> float | None:
    if x is None or isinstance(x, bool):
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Metric:
    """A per-episode scalar: its name, label, direction and how to read it from an episode."""

    name: str
    label: str
    higher_is_better: bool
    path: tuple[str, ...]
    budget_path: tuple[str, ...] = ()
    """For a censored metric: where the budget is, counted when the value is missing."""
    digits: int = 3

    @property
    def censored(self) -> bool:
        return bool(self.budget_path)

    def value(self, ep: dict) -> tuple[float | None, bool]:
        """(value, censored): None when the episode lacks the metric (an older format)."""
        v = _finite(_get(ep, *self.path))
        if v is not None or not self.censored:
            return v, False
        present = _get(ep, *self.path[:-1])
        if not isinstance(present, dict) or self.path[-1] not in present:
            return None, False  # the field itself is missing: not a "never reached"
        budget = _finite(_get(ep, *self.budget_path))
        return (budget, True) if budget is not None else (None, False)


_M = Metric
METRICS: dict[str, Metric] = {m.name: m for m in (
    _M("auc_sc_distance", "AUC SC@5 (distance)", True, ("auc", "sc_distance")),
    _M("auc_mc_distance", "AUC MC (distance)", True, ("auc", "mc_distance")),
    _M("auc_oc_distance", "AUC OC (distance)", True, ("auc", "oc_distance")),
    _M("auc_oq_distance", "AUC OQ (distance)", True, ("auc", "oq_distance")),
    _M("auc_sc_time", "AUC SC@5 (time)", True, ("auc", "sc_time")),
    _M("auc_mc_time", "AUC MC (time)", True, ("auc", "mc_time")),
    _M("auc_oc_time", "AUC OC (time)", True, ("auc", "oc_time")),
    _M("final_sc", "final SC@5", True, ("final", "sc", "0.05")),
    _M("final_sc_2.5", "final SC@2.5", True, ("final", "sc", "0.025")),
    _M("final_sc_10", "final SC@10", True, ("final", "sc", "0.1")),
    _M("final_mc", "final MC", True, ("final", "mc")),
    _M("final_oc", "final OC", True, ("final", "oc")),
    _M("final_oq", "final OQ", True, ("final", "oq")),
    _M("distance_to_threshold", "distance to SC≥0.7 & MC≥0.6 (m)", False,
       ("stats", "distance_to_threshold_m"), ("config", "max_distance_m"), 1),
    _M("time_to_threshold", "time to SC≥0.7 & MC≥0.6 (s)", False,
       ("stats", "time_to_threshold_s"), ("config", "max_time_s"), 0),
    _M("collisions", "collisions", False, ("stats", "collisions"), digits=2),
    _M("distance", "distance travelled (m)", False, ("final", "distance_m"), digits=1),
)}  # fmt: skip
#: The metric rows of the report's paired comparison.
DEFAULT_METRICS = ("auc_sc_distance", "auc_mc_distance", "auc_oc_distance", "final_sc",
                   "final_oc", "distance_to_threshold")  # fmt: skip


def sensor_of(ep: dict) -> str:
    """The sensor model of an episode; older episodes (no field) used the ideal sensor."""
    return str(_get(ep, "config", "sensor") or "ideal")


def scene_key(ep: dict) -> SceneKey:
    """(split, seed, pose mode, sensor): episodes of two methods with one key are a pair. The
    seed of a scene-file episode is the file's stem (a string)."""
    seed = ep["scene"]["seed"]
    seed = seed if isinstance(seed, str) else int(seed)
    return (ep["scene"]["split"], seed, ep["config"]["pose_mode"], sensor_of(ep))


def method_of(ep: dict) -> str:
    return ep.get("method") or ep["config"].get("method", "?")


@dataclass(frozen=True)
class MetricComparison:
    """One metric of B against A: the paired comparison and where its values came from."""

    metric: Metric
    scenes: tuple[SceneKey, ...]
    comparison: PairedComparison
    censored_a: int = 0
    """Scenes where A never reached the threshold (value = the budget)."""
    censored_b: int = 0
    missing: int = 0
    """Common scenes left out because an episode lacks the metric (an older format)."""

    @property
    def note(self) -> str:
        parts = []
        if self.censored_a or self.censored_b:
            n = self.comparison.n
            parts.append(f"never reached: baseline {self.censored_a}/{n}, method "
                         f"{self.censored_b}/{n}, counted as the budget (censored)")  # fmt: skip
        if self.missing:
            parts.append(f"{self.missing} scene(s) lack the metric (older episodes)")
        if self.comparison.note and not (self.missing and self.comparison.n == 0):
            parts.append(self.comparison.note)
        return "; ".join(parts)


@dataclass(frozen=True)
class GroupComparison:
    """Method against baseline in one split × pose mode × sensor group."""

    split: str
    pose_mode: str
    sensor: str
    baseline: str
    method: str
    rows: tuple[MetricComparison, ...] = field(default_factory=tuple)

    @property
    def n_scenes(self) -> int:
        return max((r.comparison.n + r.missing for r in self.rows), default=0)


def index_episodes(episodes: Iterable[dict]) -> dict[str, dict[SceneKey, dict]]:
    """method → scene key → episode (a later episode with the same key replaces an earlier)."""
    out: dict[str, dict[SceneKey, dict]] = {}
    for ep in episodes:
        out.setdefault(method_of(ep), {})[scene_key(ep)] = ep
    return out


def compare_metric(
    eps_a: Sequence[dict],
    eps_b: Sequence[dict],
    metric: Metric | str,
    n_boot: int = N_BOOT,
    seed: int = BOOT_SEED,
) -> MetricComparison:
    """One metric over paired episodes (eps_a[i] and eps_b[i] are the same scene)."""
    m = METRICS[metric] if isinstance(metric, str) else metric
    a, b, keys = [], [], []
    cens_a = cens_b = missing = 0
    for ea, eb in zip(eps_a, eps_b, strict=True):
        (va, ca), (vb, cb) = m.value(ea), m.value(eb)
        if va is None or vb is None:
            missing += 1
            continue
        a.append(va)
        b.append(vb)
        keys.append(scene_key(ea))
        cens_a += ca
        cens_b += cb
    c = compare(a, b, m.higher_is_better, n_boot, seed)
    return MetricComparison(m, tuple(keys), c, cens_a, cens_b, missing)


def _group_order(k):
    return (SPLIT_ORDER.index(k[0]) if k[0] in SPLIT_ORDER else 9, k[0], k[1], k[2])


def compare_episodes(
    episodes: Iterable[dict],
    baseline: str = "frontier",
    methods: Sequence[str] | None = None,
    metrics: Sequence[str | Metric] = DEFAULT_METRICS,
    n_boot: int = N_BOOT,
    seed: int = BOOT_SEED,
) -> list[GroupComparison]:
    """Every method (default: all but the baseline) against the baseline, per split × pose ×
    sensor group with common scenes; groups without a common scene are left out."""
    idx = index_episodes(episodes)
    if baseline not in idx:
        return []
    base = idx[baseline]
    if methods is None:
        methods = sorted(m for m in idx if m != baseline)
    out = []
    for method in methods:
        other = idx.get(method, {})
        groups: dict[tuple[str, str, str], list[SceneKey]] = {}
        for k in sorted(set(base) & set(other), key=lambda k: tuple(map(str, k))):
            groups.setdefault((k[0], k[2], k[3]), []).append(k)
        for g in sorted(groups, key=_group_order):
            keys = groups[g]
            ea, eb = [base[k] for k in keys], [other[k] for k in keys]
            rows = tuple(compare_metric(ea, eb, m, n_boot, seed) for m in metrics)
            out.append(GroupComparison(g[0], g[1], g[2], baseline, method, rows))
    out.sort(key=lambda c: (_group_order((c.split, c.pose_mode, c.sensor)), c.method))
    return out


def metric_names() -> list[str]:
    return list(METRICS)
