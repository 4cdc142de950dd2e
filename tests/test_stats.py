"""trainer.stats against independent computations (numpy by hand, scipy, statsmodels)."""

import itertools
import math

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.weightstats import ttost_ind, ttost_paired

from trainer import stats

A = [0.62, 0.55, 0.71, 0.66, 0.58]
B = [0.50, 0.57, 0.49]


def by_hand_t(values):
    v = np.array(values, dtype=float)
    sem = v.std(ddof=1) / math.sqrt(len(v))
    half = sps.t.ppf(0.975, len(v) - 1) * sem
    return v.mean(), half


@pytest.mark.parametrize("n", [2, 3, 5])
def test_t_interval_is_student_t(n):
    mean, half = by_hand_t(A[:n])
    got = stats.t_interval(A[:n])
    assert got.mean == pytest.approx(mean) and got.half == pytest.approx(half)
    assert got.n == n and got.over == "seeds"
    # With 3 seeds the t interval is 2.2x the normal one the old code used.
    if n == 3:
        normal = 1.96 * np.std(A[:3], ddof=1) / math.sqrt(3)
        assert got.half / normal == pytest.approx(sps.t.ppf(0.975, 2) / 1.96)
        assert got.half / normal > 2.19  # 4.30 / 1.96


def test_t_interval_of_one_value_has_no_width():
    got = stats.t_interval([0.4], over="episodes")
    assert (got.mean, got.low, got.high, got.n, got.over) == (0.4, 0.4, 0.4, 1, "episodes")
    with pytest.raises(ValueError, match="no values"):
        stats.t_interval([])


def test_welch_matches_the_welch_satterthwaite_formulas():
    a, b = np.array(A), np.array(B)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    p = 2 * sps.t.sf(abs(t), df)
    half = sps.t.ppf(0.975, df) * math.sqrt(va + vb)
    got = stats.welch(A, B)
    assert got.df == pytest.approx(df) and got.p == pytest.approx(p)
    assert got.difference.mean == pytest.approx(a.mean() - b.mean())
    assert got.difference.half == pytest.approx(half)
    with pytest.raises(ValueError, match="needs 2 runs per side"):
        stats.welch([0.5], B)


@pytest.mark.parametrize("margin", [0.05, 0.2])
def test_tost_matches_statsmodels(margin):
    expected = ttost_ind(np.array(A), np.array(B), -margin, margin, usevar="unequal")[0]
    assert stats.tost(A, B, margin) == pytest.approx(expected)
    d = np.array(A) - np.array(A[::-1]) * 0.9
    expected = ttost_paired(d, np.zeros_like(d), -margin, margin)[0]
    assert stats.tost(d, None, margin) == pytest.approx(expected)


def test_holm_matches_statsmodels():
    p = [0.01, 0.04, 0.03, 0.20, 0.001]
    assert stats.holm(p) == pytest.approx(multipletests(p, method="holm")[1].tolist())


def test_iqm_is_the_mean_of_the_middle_half():
    values = [9.0, 1.0, 5.0, 3.0, 7.0, 2.0, 8.0, 4.0]
    middle = sorted(values)[2:6]
    assert stats.iqm(values) == pytest.approx(np.mean(middle))


def test_stratified_bootstrap_resamples_within_tasks():
    tasks = [[0.1, 0.4, 0.35, 0.2, 0.3], [0.8, 0.7, 0.9, 0.75]]
    got = stats.stratified_bootstrap(tasks, reps=4000, seed=1)
    assert got.mean == pytest.approx(stats.iqm(tasks[0] + tasks[1]))
    rng = np.random.default_rng(7)
    boot = []
    for _ in range(4000):
        pooled = np.concatenate([rng.choice(t, size=len(t)) for t in tasks])
        boot.append(sps.trim_mean(pooled, 0.25))
    low, high = np.percentile(boot, [2.5, 97.5])
    assert got.low == pytest.approx(low, abs=0.03) and got.high == pytest.approx(high, abs=0.03)
    # Within tasks: every resample keeps 5 runs of the low task and 4 of the high one, so the
    # pooled IQM can never reach the high task's values alone.
    assert got.high < 0.7


def test_probability_of_improvement_is_mann_whitney_u_over_nm():
    u = sps.mannwhitneyu(A, B).statistic
    got = stats.probability_of_improvement(A, B, reps=500)
    assert got.mean == pytest.approx(u / (len(A) * len(B)))
    assert 0 <= got.low <= got.mean <= got.high <= 1
    assert stats.probability_of_improvement([1.0, 2.0], [1.0, 2.0]).mean == pytest.approx(0.5)


def runs(scores: list[list[float]], seeds=None, episodes="abcdefgh"):
    seeds = seeds or list(range(len(scores)))
    pairs = zip(seeds, scores, strict=True)
    return [(s, dict(zip(episodes, run, strict=False))) for s, run in pairs]


RNG = np.random.default_rng(3)
GROUP_A = [list(RNG.uniform(0.4, 1.0, 8)) for _ in range(3)]
GROUP_B = [list(RNG.uniform(0.2, 0.9, 8)) for _ in range(3)]


@pytest.mark.parametrize("na,nb", [(2, 2), (3, 3), (3, 2)])
def test_compare_is_welch_over_run_means_paired_on_episodes(na, nb):
    got = stats.compare(runs(GROUP_A[:na]), runs(GROUP_B[:nb]), margin=5)
    a = [100 * np.mean(r) for r in GROUP_A[:na]]
    b = [100 * np.mean(r) for r in GROUP_B[:nb]]
    result = sps.ttest_ind(a, b, equal_var=False)
    assert got.p == pytest.approx(result.pvalue)
    assert got.difference.mean == pytest.approx(np.mean(a) - np.mean(b))
    assert got.difference.low == pytest.approx(result.confidence_interval().low)
    assert got.difference.over == "seeds" and (got.n_a, got.n_b) == (na, nb)
    expected_eq = ttost_ind(np.array(a), np.array(b), -5, 5, usevar="unequal")[0]
    assert got.p_equivalence == pytest.approx(expected_eq)
    assert got.equivalent == (expected_eq < 0.05) and got.significant == (result.pvalue < 0.05)
    assert [p["seed"] for p in got.pairs] == list(range(min(na, nb)))
    d = 100 * (np.array(GROUP_A[0]) - np.array(GROUP_B[0]))
    assert got.pairs[0]["difference"]["mean"] == pytest.approx(d.mean())
    assert got.pairs[0]["difference"]["half"] == pytest.approx(by_hand_t(d)[1])


def test_compare_with_one_run_a_side_is_over_episodes_and_says_so():
    got = stats.compare(runs(GROUP_A[:1]), runs(GROUP_B[:1]), margin=2)
    d = 100 * (np.array(GROUP_A[0]) - np.array(GROUP_B[0]))
    assert got.difference.over == "episodes" and got.difference.n == 8
    assert got.difference.mean == pytest.approx(d.mean())
    assert got.difference.half == pytest.approx(by_hand_t(d)[1])
    assert got.p == pytest.approx(sps.ttest_1samp(d, 0).pvalue)
    assert "within ±2" in got.verdict


def test_compare_pairs_only_shared_episodes():
    a = runs([[1.0, 1.0, 1.0]], episodes="abc")
    b = runs([[0.0, 0.0]], episodes="bc")
    got = stats.compare(a, b)
    assert got.episodes == 2 and got.difference.mean == pytest.approx(100.0)
    with pytest.raises(ValueError, match="share no evaluated episode"):
        stats.compare(runs([[1.0]], episodes="a"), runs([[1.0]], episodes="b"))
    with pytest.raises(ValueError, match="at least one evaluated run"):
        stats.compare([], b)


def test_one_run_against_several_is_over_episodes_and_says_it_is_about_checkpoints():
    got = stats.compare(runs(GROUP_A[:1]), runs(GROUP_B[:3]), margin=2)
    assert got.difference.over == "episodes" and got.scope == "these checkpoints"
    assert "(for these checkpoints only)" in got.verdict
    poi = stats.probability_of_improvement(got.a_runs, got.b_runs)  # 1 vs 3: no bootstrap
    assert poi.low == poi.mean == poi.high


def test_welch_power_is_how_often_welch_s_test_rejects():
    """A Monte Carlo of scipy's Welch test itself, where its random degrees of freedom make
    it weaker than the t-test's textbook power (few seeds, a small alpha, unequal groups)."""
    from statsmodels.stats.power import TTestIndPower

    rng = np.random.default_rng(0)
    reps = 40_000
    cases = ((2, 2, 0.005, 17.94), (5, 5, 0.025, 2.33), (5, 9, 0.05, 1.0), (3, 3, 0.05, 3.3))
    for n_a, n_b, alpha, difference in cases:
        a = rng.normal(difference, 1.0, (reps, n_a))
        b = rng.normal(0.0, 1.0, (reps, n_b))
        rejected = sps.ttest_ind(a, b, axis=1, equal_var=False).pvalue < alpha
        assert stats.welch_power(difference, 1.0, n_a, n_b, alpha) == pytest.approx(
            rejected.mean(), abs=0.01
        ), (n_a, n_b, alpha, difference)
        assert stats.welch_power(-difference, 1.0, n_a, n_b, alpha) == pytest.approx(
            stats.welch_power(difference, 1.0, n_a, n_b, alpha)
        )
    # 2 seeds a side: Student's t-test finds 17.94 SD 80 % of the time, Welch's 30 %.
    a, b = rng.normal(17.94, 1.0, (reps, 2)), rng.normal(0.0, 1.0, (reps, 2))
    student = sps.ttest_ind(a, b, axis=1).pvalue < 0.005
    assert student.mean() == pytest.approx(0.80, abs=0.01)
    assert stats.welch_power(17.94, 1.0, 2, 2, 0.005) < 0.35
    assert TTestIndPower().power(1.0, 40, 0.05) == pytest.approx(
        stats.welch_power(1.0, 1.0, 40), abs=1e-3
    )  # many seeds: the two tests agree
    with pytest.raises(ValueError, match="2 seeds per side"):
        stats.welch_power(1.0, 1.0, 1)


def test_with_many_seeds_welch_s_power_is_the_t_test_s_and_the_textbook_sample_sizes():
    from statsmodels.stats.power import TTestIndPower

    assert stats.welch_power(1.5, 3.0, 64) == pytest.approx(
        TTestIndPower().power(0.5, 64, 0.05), abs=1e-3
    )
    # Cohen's sample sizes: 64 a side for d = 0.5, 17 for d = 1, at 80 % and alpha 0.05.
    assert stats.seeds_needed(0.5, 1.0) == 64 and stats.seeds_needed(1.0, 1.0) == 17
    assert stats.seeds_needed(0.0, 1.0) is None and stats.seeds_needed(1e-3, 1.0) is None
    found = stats.detectable_difference(7.0, 5)
    assert stats.welch_power(found, 7.0, 5) == pytest.approx(0.8, abs=1e-6)


def test_power_figures_refuse_what_they_cannot_use():
    with pytest.raises(ValueError, match="sd must be a positive number"):
        stats.seeds_needed(3.0, float("nan"))
    with pytest.raises(ValueError, match="alpha must be in"):
        stats.welch_power(1.0, 1.0, 3, 3, alpha=1.5)
    with pytest.raises(ValueError, match="power must be in"):
        stats.detectable_difference(1.0, 3, power=0.01)
    assert stats.sensitivity([50.0], [40.0, 45.0]) == (None, None)  # one seed a side
    assert stats.sensitivity([50.0, 50.0], [40.0, 40.0]) == (None, None)  # no spread
    sd, found = stats.sensitivity([50.0, 54.0], [40.0, 44.0])
    assert sd == pytest.approx(math.sqrt(8.0)) and found == pytest.approx(
        stats.detectable_difference(sd, 2, 2)
    )


def test_pooled_sd_is_the_within_group_spread():
    groups = [[1.0, 2.0, 3.0], [10.0, 14.0], [7.0]]  # a single value adds nothing
    by_hand = math.sqrt((2 * 1.0 + 1 * 8.0) / 3)
    assert stats.pooled_sd(groups) == pytest.approx(by_hand)
    with pytest.raises(ValueError, match="2 values or more"):
        stats.pooled_sd([[1.0], [2.0]])


def _enumerated_p(a, b) -> float:
    """The two-sided permutation p by hand: every split of the runs into groups of a's and b's
    sizes, the share whose |difference of means| reaches the observed one."""
    pooled = np.concatenate([a, b])
    observed = abs(np.mean(a) - np.mean(b))
    hits = total = 0
    for chosen in itertools.combinations(range(pooled.size), len(a)):
        mask = np.zeros(pooled.size, bool)
        mask[list(chosen)] = True
        d = abs(pooled[mask].mean() - pooled[~mask].mean())
        hits += d >= observed - 1e-9
        total += 1
    return hits / total


@pytest.mark.parametrize("n", [3, 5])
def test_the_permutation_test_is_every_relabelling_of_the_seeds(n):
    rng = np.random.default_rng(n)
    for shift in (0.0, 0.8, 3.0):
        a, b = rng.normal(shift, 1, n), rng.normal(0, 1, n)
        got = stats.permutation(a, b)
        assert got.exact and got.error == 0 and got.relabellings == math.comb(2 * n, n)
        assert got.p == pytest.approx(_enumerated_p(a, b))
    # Three seeds a side, fully separated: the smallest p they allow, 2 of 20 relabellings.
    assert stats.permutation([71.6, 73.0, 74.7], [81.4, 80.7, 82.1]).p == pytest.approx(0.1)


def test_past_the_exact_limit_the_permutation_p_is_within_its_stated_error(monkeypatch):
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.9, 1, 8), rng.normal(0, 1, 8)  # 12,870 relabellings
    exact = stats.permutation(a, b)
    monkeypatch.setattr(stats, "PERMUTATION_EXACT", 1_000)
    monkeypatch.setattr(stats, "PERMUTATION_RESAMPLES", 20_000)
    sampled = stats.permutation(a, b)
    assert not sampled.exact and sampled.relabellings == 20_000
    assert sampled.error == pytest.approx(math.sqrt(sampled.p * (1 - sampled.p) / 20_000))
    assert abs(sampled.p - exact.p) < 4 * sampled.error


def test_mann_whitney_is_scipy_s_exact_u_test():
    assert stats.mann_whitney([1, 2, 3], [4, 5, 6]) == pytest.approx(0.1)  # 2 of 20 orders
    assert stats.mann_whitney([1, 5, 3], [4, 2, 6]) == pytest.approx(0.7)
    assert stats.mann_whitney([2, 2], [2, 2]) == 1.0
    # Tied scores (SR means are multiples of 1 / episodes): still exact, never below 2 of 20.
    assert stats.mann_whitney([1, 1, 2], [3, 4, 5]) == pytest.approx(0.1)


def test_compare_reports_the_permutation_and_mann_whitney_tests_beside_welch():
    episodes = [str(i) for i in range(10)]

    def runs(base):
        return [(s, {e: base + 0.01 * s + 0.001 * int(e) for e in episodes}) for s in range(3)]

    result = stats.compare(runs(0.6), runs(0.5))
    assert result.permutation.p == pytest.approx(0.1) and result.permutation.exact
    assert result.p_mann_whitney == pytest.approx(0.1)
    out = result.to_dict()
    assert out["p_permutation"] == pytest.approx(0.1) and out["permutation"]["relabellings"] == 20
    one = stats.compare(runs(0.6)[:1], runs(0.5))  # over episodes: no test over seeds
    assert one.permutation is None and one.to_dict()["p_permutation"] is None


def test_few_seeds_get_the_exact_bootstrap_interval_every_resample_counted():
    tasks = [[41.0, 47.5, 52.0], [60.0, 58.5, 66.0]]
    got = stats.stratified_bootstrap(tasks)
    by_hand = []
    for i in itertools.product(range(3), repeat=3):
        for j in itertools.product(range(3), repeat=3):
            pooled = [tasks[0][k] for k in i] + [tasks[1][k] for k in j]
            by_hand.append(sps.trim_mean(pooled, 0.25))
    assert len(by_hand) == 729
    low, high = np.percentile(by_hand, [2.5, 97.5])
    assert (got.low, got.high) == (pytest.approx(low), pytest.approx(high))
    assert stats.stratified_bootstrap(tasks, seed=5) == got  # no Monte Carlo: no seed in it
    # Five seeds (3,125 resamples): the exact interval is what many random draws approach.
    five = [[0.1, 0.4, 0.35, 0.2, 0.3]]
    exact = stats.stratified_bootstrap(five)
    rng = np.random.default_rng(0)
    draws = sps.trim_mean(rng.choice(five[0], size=(200_000, 5)), 0.25, axis=1)
    assert exact.low == pytest.approx(np.percentile(draws, 2.5), abs=0.005)
    assert exact.high == pytest.approx(np.percentile(draws, 97.5), abs=0.005)
