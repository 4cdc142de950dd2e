"""The statistics every number of the platform goes through: one module, scipy underneath.

The unit of replication is the training seed. A method's score on a split is one number per
run (its mean over the episodes, averaged over evaluation draws); intervals and tests are over
those run scores. Episodes enter only through pairing: two methods are compared on the episodes
both were evaluated on. With a single run there is nothing to say about seeds, and the interval
over episodes is returned marked as such (``Interval.over``), never silently.

- ``t_interval``: Student-t 95 % interval of a mean (scipy.stats.t).
- ``iqm``, ``stratified_bootstrap``, ``probability_of_improvement``: the aggregates of Agarwal et
  al. (2021, "Deep RL at the edge of the statistical precipice", the rliable library) computed
  with scipy: the interquartile mean, percentile bootstrap intervals that resample runs within
  each task, and P(X > Y) + P(X = Y) / 2 over runs. (rliable itself installs here but does not
  import: its pin arch<8 breaks on pandas 3.)
- ``welch``, ``tost``, ``holm``, ``compare``: a difference between two methods with Welch's
  t-test over seed means, the two one-sided tests for equivalence within a margin, and Holm's
  step-down correction when several claims are tested together.
- ``permutation``, ``mann_whitney``: tests over seeds that assume no distribution, beside Welch
  (whose t approximation leans on normality that 3 seeds a side cannot show): the exact
  permutation test over every relabelling of the seeds (Monte Carlo, its error stated, past
  PERMUTATION_EXACT of them), and Mann-Whitney's U (exact for few seeds).
- ``welch_power``, ``detectable_difference``, ``seeds_needed``, ``sensitivity``: what a Welch
  test over seeds can find, for reading an inconclusive verdict and planning the next study
  (Welch's own power, integrated over the sample variances; see ``welch_power``).
"""

from __future__ import annotations

import importlib
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np


class _OnFirstUse:
    """A module imported when first used: scipy.stats takes ~1 s to import, and most processes
    that import this module (every training run, through evaluate.py) use it at the end or
    never."""

    def __init__(self, name: str):
        self._name, self._module = name, None

    def __getattr__(self, attr: str):
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attr)


stats = _OnFirstUse("scipy.stats")
optimize = _OnFirstUse("scipy.optimize")

CONFIDENCE = 0.95
ALPHA = 0.05
POWER = 0.8  # the power sensitivity and planning figures are given at
MOST_SEEDS = 10_000  # seeds_needed looks no further
BOOTSTRAP_REPS = 2000
# Up to this many, every bootstrap resample is counted instead of drawing BOOTSTRAP_REPS: 5
# seeds have 3,125, so a study's few seeds get an interval without Monte Carlo noise.
BOOTSTRAP_EXACT = 100_000
PERMUTATION_EXACT = 100_000  # relabellings enumerated at most (10 vs 10 seeds: 184,756)
PERMUTATION_RESAMPLES = 100_000  # past that, random relabellings (p's error ~0.0016 at most)


@dataclass(frozen=True)
class Interval:
    """A mean with its interval; ``over`` says what the ``n`` values are ("seeds", "episodes")."""

    mean: float
    low: float
    high: float
    n: int
    over: str

    @property
    def half(self) -> float:
        return (self.high - self.low) / 2

    def to_dict(self) -> dict:
        return {**asdict(self), "half": self.half}


def t_interval(values: Sequence[float], over: str = "seeds", confidence=CONFIDENCE) -> Interval:
    """The Student-t interval of the mean; with one value the interval is that value (n=1)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise ValueError("t_interval: no values")
    mean = float(v.mean())
    if v.size == 1:
        return Interval(mean, mean, mean, 1, over)
    sem = float(v.std(ddof=1) / math.sqrt(v.size))
    if sem == 0.0:
        return Interval(mean, mean, mean, int(v.size), over)
    low, high = stats.t.interval(confidence, v.size - 1, loc=mean, scale=sem)
    return Interval(mean, float(low), float(high), int(v.size), over)


def episode_intervals(
    infos: Sequence[dict], keys: Sequence[str] = ("spl", "success", "sna")
) -> dict[str, Interval]:
    """Per metric, its mean over episodes (one dict of values per episode) with its interval."""
    return {k: t_interval([float(i[k]) for i in infos], over="episodes") for k in keys}


def column_halfwidths(values: np.ndarray, band: str, confidence=CONFIDENCE) -> np.ndarray:
    """Per column of ``values`` (runs x steps, NaN where a run has no point): the half-width of
    the band over the runs present, "std" (1 sd) or "ci95" (Student-t); 0 where one run is."""
    n = np.sum(~np.isnan(values), axis=0)
    sd = np.zeros(values.shape[1])
    many = n > 1
    if many.any():
        sd[many] = np.nanstd(values[:, many], axis=0, ddof=1)
    if band == "std":
        return sd
    t = stats.t.ppf(0.5 + confidence / 2, np.maximum(n - 1, 1))
    return np.where(many, t * sd / np.sqrt(np.maximum(n, 1)), 0.0)


def iqm(values, axis=None):
    """Interquartile mean: the mean of the middle 50 % (scipy's 25 % trimmed mean)."""
    return stats.trim_mean(np.asarray(values, dtype=np.float64), 0.25, axis=axis)


def stratified_bootstrap(
    tasks: Sequence[Sequence[float]],
    statistic: Callable = iqm,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
    confidence=CONFIDENCE,
) -> Interval:
    """``statistic`` of all runs pooled, with a percentile bootstrap interval that resamples
    runs within each task (rliable's stratified bootstrap): one list of run scores per task.
    Exact (every resample counted) when there are at most BOOTSTRAP_EXACT of them.
    ``statistic(x, axis)`` reduces along ``axis`` (numpy style)."""
    samples = [np.asarray(t, dtype=np.float64) for t in tasks]
    point = float(statistic(np.concatenate(samples), axis=None))
    n = int(sum(s.size for s in samples))
    if all(s.size < 2 for s in samples):
        return Interval(point, point, point, n, "runs")
    if math.prod(s.size**s.size for s in samples) <= BOOTSTRAP_EXACT:
        values = statistic(_every_resample(samples), axis=-1)
        tail = 100 * (1 - confidence) / 2
        low, high = np.percentile(values, [tail, 100 - tail])
        return Interval(point, float(low), float(high), n, "runs")
    result = stats.bootstrap(
        samples,
        lambda *xs, axis=-1: statistic(np.concatenate(xs, axis=axis), axis=axis),
        n_resamples=reps,
        confidence_level=confidence,
        method="percentile",
        vectorized=True,
        random_state=np.random.default_rng(seed),
    )
    ci = result.confidence_interval
    return Interval(point, float(ci.low), float(ci.high), n, "runs")


def _every_resample(samples: list[np.ndarray]) -> np.ndarray:
    """Every bootstrap resample of runs within each task, each once (they are equally likely):
    n^n per task of n runs, all combinations over the tasks, as rows of the pooled runs."""
    blocks = []
    for s in samples:
        index = np.array(list(itertools.product(range(s.size), repeat=s.size)), dtype=np.int64)
        blocks.append(s[index])  # (n^n, n)
    rows = blocks[0]
    for block in blocks[1:]:  # the combinations of this task's resamples with the others'
        rows = np.concatenate(
            [np.repeat(rows, len(block), axis=0), np.tile(block, (len(rows), 1))], axis=1
        )
    return rows


def probability_of_improvement(
    x: Sequence[float], y: Sequence[float], reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> Interval:
    """P(X > Y) + P(X = Y) / 2 for a random run of each method (the Mann-Whitney U / nm),
    with a stratified bootstrap interval (runs of each method resampled separately)."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)

    def prob(a: np.ndarray, b: np.ndarray, axis=-1) -> np.ndarray:
        greater = (a[..., :, None] > b[..., None, :]).mean(axis=(-2, -1))
        ties = (a[..., :, None] == b[..., None, :]).mean(axis=(-2, -1))
        return greater + 0.5 * ties

    point = float(prob(a, b))
    if a.size < 2 or b.size < 2:  # the bootstrap needs two runs to resample on each side
        return Interval(point, point, point, int(a.size + b.size), "runs")
    result = stats.bootstrap(
        (a, b),
        prob,
        n_resamples=reps,
        method="percentile",
        vectorized=True,
        random_state=np.random.default_rng(seed),
    )
    ci = result.confidence_interval
    return Interval(point, float(ci.low), float(ci.high), int(a.size + b.size), "runs")


@dataclass(frozen=True)
class Test:
    """A difference of means with its interval, a p-value and the degrees of freedom."""

    difference: Interval
    p: float
    df: float


def welch(a: Sequence[float], b: Sequence[float], confidence=CONFIDENCE) -> Test:
    """mean(a) - mean(b) with Welch's t interval and two-sided p-value (scipy.stats.ttest_ind)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2:
        raise ValueError(f"welch: needs 2 runs per side, got {a.size} and {b.size}")
    diff = float(a.mean() - b.mean())
    if a.var(ddof=1) + b.var(ddof=1) == 0:  # identical runs within each side: no spread
        p = 1.0 if diff == 0 else 0.0
        return Test(Interval(diff, diff, diff, int(a.size + b.size), "seeds"), p, math.inf)
    result = stats.ttest_ind(a, b, equal_var=False)
    ci = result.confidence_interval(confidence)
    interval = Interval(diff, float(ci.low), float(ci.high), int(a.size + b.size), "seeds")
    return Test(interval, float(result.pvalue), float(result.df))


def paired_t(d: Sequence[float], over: str = "episodes", confidence=CONFIDENCE) -> Test:
    """The mean of paired differences ``d`` with its t interval and two-sided p-value."""
    d = np.asarray(d, dtype=np.float64)
    interval = t_interval(d, over, confidence)
    if d.size < 2:
        return Test(interval, math.nan, 0.0)
    if np.all(d == d[0]):
        return Test(interval, 1.0 if d[0] == 0 else 0.0, float(d.size - 1))
    return Test(interval, float(stats.ttest_1samp(d, 0.0).pvalue), float(d.size - 1))


@dataclass(frozen=True)
class Permutation:
    """The permutation test of mean(a) - mean(b) over seeds: two-sided p, whether every
    relabelling was counted, how many were, and p's standard error (0 when exact)."""

    p: float
    exact: bool
    relabellings: int
    error: float

    def to_dict(self) -> dict:
        return asdict(self)


def permutation(a: Sequence[float], b: Sequence[float], seed: int = 0) -> Permutation:
    """Two-sided permutation test of the difference of means: of every way to split the runs
    into groups of these sizes, the share whose difference is at least as far from 0 as the one
    observed (scipy.stats.permutation_test). Exact up to PERMUTATION_EXACT relabellings (3 vs 3
    seeds have 20, so p is at least 0.1: what 3 seeds a side can show at all), else a Monte
    Carlo estimate from PERMUTATION_RESAMPLES of them, with its standard error."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 1 or b.size < 1 or a.size + b.size < 3:
        raise ValueError(f"permutation: needs 3 runs in all, got {a.size} and {b.size}")
    total = math.comb(a.size + b.size, a.size)
    exact = total <= PERMUTATION_EXACT
    result = stats.permutation_test(
        (a, b),
        lambda x, y, axis: np.mean(x, axis=axis) - np.mean(y, axis=axis),
        permutation_type="independent",
        vectorized=True,
        n_resamples=math.inf if exact else PERMUTATION_RESAMPLES,
        alternative="two-sided",
        rng=np.random.default_rng(seed),
    )
    p = float(result.pvalue)
    n = total if exact else PERMUTATION_RESAMPLES
    return Permutation(p, exact, n, 0.0 if exact else math.sqrt(p * (1 - p) / n))


def mann_whitney(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided Mann-Whitney U test's p over the runs' scores, exact for few runs: scipy's
    exact U distribution without ties; with ties (SR means are multiples of 1 / episodes) the
    U statistic over every relabelling, where scipy would fall back to a normal
    approximation that can go below what so few runs allow."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 1 or b.size < 1:
        raise ValueError(f"mann_whitney: needs a run per side, got {a.size} and {b.size}")
    pooled = np.concatenate([a, b])
    if np.ptp(pooled) == 0:
        return 1.0  # every run scored the same: no order to test
    ties = np.unique(pooled).size < pooled.size
    if not ties or math.comb(pooled.size, a.size) > PERMUTATION_EXACT:
        return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    centre = a.size * b.size / 2

    def u(x, y, axis):
        return stats.mannwhitneyu(x, y, axis=axis).statistic - centre

    result = stats.permutation_test((a, b), u, permutation_type="independent",
                                    vectorized=True, n_resamples=math.inf)  # fmt: skip
    return float(result.pvalue)


def tost(a: Sequence[float], b: Sequence[float] | None, margin: float) -> float:
    """The p-value of the two one-sided tests that |mean(a) - mean(b)| < ``margin``.

    With ``b`` a sequence: Welch's tests over two groups; with ``b=None``: ``a`` holds paired
    differences and the tests are one-sample. Equivalence is concluded when p < alpha, which is
    the same as the 1 - 2 alpha interval lying inside +-margin.
    """
    if margin <= 0:
        raise ValueError(f"tost: margin must be positive, got {margin}")
    a = np.asarray(a, dtype=np.float64)
    if b is None:
        if a.size < 2 or np.all(a == a[0]):
            return 0.0 if a.size >= 2 and abs(a[0]) < margin else 1.0
        lower = stats.ttest_1samp(a, -margin, alternative="greater").pvalue
        upper = stats.ttest_1samp(a, margin, alternative="less").pvalue
        return float(max(lower, upper))
    b = np.asarray(b, dtype=np.float64)
    if a.var(ddof=1) + b.var(ddof=1) == 0:
        return 0.0 if abs(a.mean() - b.mean()) < margin else 1.0
    lower = stats.ttest_ind(a + margin, b, equal_var=False, alternative="greater").pvalue
    upper = stats.ttest_ind(a - margin, b, equal_var=False, alternative="less").pvalue
    return float(max(lower, upper))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error controlled at alpha)."""
    p = np.asarray(pvalues, dtype=np.float64)
    order = np.argsort(p)
    m = p.size
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def _check_power_inputs(
    sd: float, alpha: float, power: float | None = None, seeds: tuple[int, ...] = ()
) -> None:
    if any(n < 2 for n in seeds):
        raise ValueError(f"needs 2 seeds per side, got {' and '.join(map(str, seeds))}")
    if not (math.isfinite(sd) and sd > 0):
        raise ValueError(f"sd must be a positive number, got {sd}")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if power is not None and not alpha < power < 1:
        raise ValueError(f"power must be in (alpha, 1) = ({alpha:g}, 1), got {power}")


_GRID = (np.arange(64) + 0.5) / 64  # quantiles at which welch_power integrates (see there)


@lru_cache(maxsize=512)
def _welch_critical(n_a: int, n_b: int, alpha: float) -> tuple[np.ndarray, float]:
    """For scores of SD 1: the |difference of means| beyond which Welch's test rejects, at
    each grid pair of sample variances (64 x 64), and the SD of the difference of means. Both
    scale with the SD, so power depends on difference / SD only and this is computed once per
    (seeds, alpha): the root-finding below evaluates the power ~20 times."""
    va = stats.chi2.ppf(_GRID, n_a - 1)[:, None] / (n_a - 1) / n_a  # s_a^2 / n_a
    vb = stats.chi2.ppf(_GRID, n_b - 1)[None, :] / (n_b - 1) / n_b
    df = (va + vb) ** 2 / (va**2 / (n_a - 1) + vb**2 / (n_b - 1))  # Welch-Satterthwaite
    critical = stats.t.ppf(1 - alpha / 2, df) * np.sqrt(va + vb)
    critical.flags.writeable = False
    return critical, math.sqrt(1 / n_a + 1 / n_b)


def _power(shift: float, n_a: int, n_b: int, alpha: float) -> float:
    """welch_power of a true difference of ``shift`` SDs (inputs already checked)."""
    critical, spread = _welch_critical(n_a, n_b, alpha)
    shift = abs(shift)
    rejects = stats.norm.sf((critical - shift) / spread) + stats.norm.cdf(
        (-critical - shift) / spread
    )
    return float(rejects.mean())


def welch_power(
    difference: float, sd: float, n_a: int, n_b: int | None = None, alpha: float = ALPHA
) -> float:
    """The probability that Welch's two-sided test at ``alpha`` finds a true ``difference``
    between two groups of ``n_a`` and ``n_b`` seeds whose scores spread by ``sd`` each (the
    same in both: a planning value, e.g. the pooled SD of earlier runs; with unequal spreads
    the true power is lower).

    Welch's critical value depends on the two sample variances through its degrees of
    freedom, so the t-test's power (non-central t with fixed degrees of freedom) overstates it
    with few seeds: 0.80 against 0.30 at 2 seeds a side and alpha 0.005, 0.80 against 0.77 at
    5 and 0.025. With normal scores the difference of means is independent of the sample
    variances, so the power is the normal probability of passing each pair of sample
    variances' critical value, averaged over their scaled chi-square laws: here on a grid of
    64 x 64 quantile midpoints (within 0.005 of a Monte Carlo of scipy's Welch test with
    40,000 draws in the cases tests/test_stats.py checks).
    """
    n_b = n_a if n_b is None else n_b
    _check_power_inputs(sd, alpha, seeds=(n_a, n_b))
    return _power(difference / sd, n_a, n_b, alpha)


def detectable_difference(
    sd: float, n_a: int, n_b: int | None = None, power: float = POWER, alpha: float = ALPHA
) -> float:
    """The smallest true difference Welch's test finds with probability ``power`` (same units
    as ``sd``)."""
    n_b = n_a if n_b is None else n_b
    _check_power_inputs(sd, alpha, power, seeds=(n_a, n_b))
    high = 1.0  # in SDs
    while _power(high, n_a, n_b, alpha) < power:
        high *= 2
    found = optimize.brentq(lambda d: _power(d, n_a, n_b, alpha) - power, 0.0, high, xtol=1e-13)
    return float(sd * found)


def seeds_needed(
    difference: float,
    sd: float,
    power: float = POWER,
    alpha: float = ALPHA,
    most: int = MOST_SEEDS,
) -> int | None:
    """The fewest seeds per side with which Welch's test finds a true ``difference`` with
    probability ``power``; None if even ``most`` do not."""
    _check_power_inputs(sd, alpha, power)
    if difference == 0:
        return None
    shift = difference / sd
    high = 2  # power grows with the seeds: double until it is reached, then bisect
    while _power(shift, high, high, alpha) < power:
        if high >= most:
            return None
        high = min(2 * high, most)
    low = max(2, high // 2)
    while low < high:
        mid = (low + high) // 2
        if _power(shift, mid, mid, alpha) >= power:
            high = mid
        else:
            low = mid + 1
    return low


def sensitivity(
    a: Sequence[float], b: Sequence[float], alpha: float = ALPHA, power: float = POWER
) -> tuple[float | None, float | None]:
    """(the seed SD pooled over runs ``a`` and ``b``, the smallest true difference Welch's
    test over as many seeds finds with ``power`` if both spread by it); (None, None) with
    fewer than 2 runs a side or no spread at all."""
    if len(a) < 2 or len(b) < 2:
        return None, None
    sd = pooled_sd([a, b])
    if sd == 0:
        return None, None
    return sd, detectable_difference(sd, len(a), len(b), power, alpha)


def pooled_sd(groups: Sequence[Sequence[float]]) -> float:
    """The standard deviation within groups, pooled over them (each with 2 values or more)."""
    kept = [np.asarray(g, dtype=np.float64) for g in groups if len(g) >= 2]
    if not kept:
        raise ValueError("pooled_sd: needs a group with 2 values or more")
    dof = sum(g.size - 1 for g in kept)
    return float(math.sqrt(sum((g.size - 1) * g.var(ddof=1) for g in kept) / dof))


@dataclass
class Comparison:
    """Method A minus method B on the episodes both were evaluated on (points, i.e. x100)."""

    metric: str
    margin: float
    n_a: int
    n_b: int
    episodes: int  # episodes in common, per run
    difference: Interval  # over seeds (Welch) or, with one run on a side, over episodes
    p: float
    p_equivalence: float
    significant: bool
    equivalent: bool
    a_runs: list[float] = field(default_factory=list)  # per-run scores of A, B (points)
    b_runs: list[float] = field(default_factory=list)
    pairs: list[dict] = field(default_factory=list)  # same-seed pairs: seed, difference
    # Over seeds, beside Welch (None with one run on a side: the test is over episodes then).
    permutation: Permutation | None = None
    p_mann_whitney: float | None = None

    @property
    def scope(self) -> str:
        """What the verdict is about: the methods (over seeds), or only these checkpoints (one
        run on a side: the test is over episodes and says nothing about other seeds)."""
        return "methods" if self.difference.over == "seeds" else "these checkpoints"

    @property
    def verdict(self) -> str:
        """Significance and equivalence in words, as a reviewer would read them."""
        return self.describe(".3g")

    def describe(self, p_format: str, p_note: str = "") -> str:
        """The verdict with p written as ``p_format`` (and ``p_note`` after it)."""
        first = "significant" if self.significant else "not significant"
        second = "equivalent" if self.equivalent else "not equivalent"
        about = "" if self.scope == "methods" else " (for these checkpoints only)"
        p = f"p = {self.p:{p_format}}{p_note}" if math.isfinite(self.p) else "no test: one episode"
        return f"{first} ({p}); {second} within ±{self.margin:g}{about}"

    def to_dict(self) -> dict:
        out = asdict(self)
        out["difference"] = self.difference.to_dict()
        out["p_permutation"] = self.permutation.p if self.permutation else None
        out["p"] = self.p if math.isfinite(self.p) else None  # JSON has no NaN: "no test"
        out["verdict"] = self.verdict
        out["scope"] = self.scope
        return out


def compare(
    a: Sequence[tuple[int, Mapping[str, float]]],
    b: Sequence[tuple[int, Mapping[str, float]]],
    metric: str = "spl",
    margin: float = 2.0,
    alpha: float = ALPHA,
    scale: float = 100.0,
) -> Comparison:
    """Compare two groups of runs: each run is (training seed, {episode id: score}).

    Scores are paired on episodes: every run is scored on the episodes all runs of both groups
    share. With at least 2 runs per side the difference and its interval come from Welch's test
    over the run means, equivalence from Welch's TOST; with one run on a side, from per-episode
    differences of the group means (``difference.over == "episodes"``). Same-seed pairs are
    reported too, each with its paired interval over episodes (a forest plot's rows).
    """
    if not a or not b:
        raise ValueError("compare: both groups need at least one evaluated run")
    common = set.intersection(*(set(scores) for _, scores in (*a, *b)))
    if not common:
        raise ValueError("compare: the runs share no evaluated episode")
    episodes = sorted(common)

    def matrix(group) -> np.ndarray:  # runs x episodes, in points
        return scale * np.array([[s[e] for e in episodes] for _, s in group], dtype=np.float64)

    ma, mb = matrix(a), matrix(b)
    a_runs, b_runs = ma.mean(axis=1), mb.mean(axis=1)
    perm = mw = None
    if len(a) >= 2 and len(b) >= 2:
        test = welch(a_runs, b_runs)
        p_eq = tost(a_runs, b_runs, margin)
        perm, mw = permutation(a_runs, b_runs), mann_whitney(a_runs, b_runs)
    else:
        test = paired_t(ma.mean(axis=0) - mb.mean(axis=0), over="episodes")
        p_eq = tost(ma.mean(axis=0) - mb.mean(axis=0), None, margin)
    seeds_b = {seed: i for i, (seed, _) in enumerate(b)}
    pairs = []
    for i, (seed, _) in enumerate(a):
        if seed in seeds_b:
            pair = paired_t(ma[i] - mb[seeds_b[seed]], over="episodes")
            p = pair.p if math.isfinite(pair.p) else None  # one shared episode: no test
            pairs.append({"seed": seed, "difference": pair.difference.to_dict(), "p": p})
    significant = bool(test.p < alpha) if math.isfinite(test.p) else False
    return Comparison(
        metric=metric,
        margin=margin,
        n_a=len(a),
        n_b=len(b),
        episodes=len(episodes),
        difference=test.difference,
        p=test.p,
        p_equivalence=p_eq,
        significant=significant,
        equivalent=bool(p_eq < alpha),
        a_runs=a_runs.tolist(),
        b_runs=b_runs.tolist(),
        pairs=pairs,
        permutation=perm,
        p_mann_whitney=mw,
    )
