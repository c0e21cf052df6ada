"""plaid_cli.stats: exact Welch intervals, IQM with stratified bootstrap intervals and the
probability of improvement, each checked against an independent computation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as st

from plaid_cli import stats


def test_welch_interval_matches_scipy_welch_t_test():
    a, b = [0.91, 0.87, 0.95], [0.80, 0.86, 0.70, 0.78]
    diff, lo, hi = stats.welch_interval(a, b)
    ci = st.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert diff == pytest.approx(np.mean(a) - np.mean(b))
    assert (lo, hi) == (pytest.approx(ci.low), pytest.approx(ci.high))


def test_two_seeds_a_side_use_the_fractional_df_exactly():
    # unequal spreads, 2 vs 2: df = 1.23, where a table interpolated in 1/df was 14 % wide
    a, b = [0.50, 0.52], [0.40, 0.60]
    diff, lo, hi = stats.welch_interval(a, b)
    va, vb = np.var(a, ddof=1) / 2, np.var(b, ddof=1) / 2
    df = (va + vb) ** 2 / (va**2 + vb**2)
    assert 1 < df < 1.5
    half = st.t.ppf(0.975, df) * np.sqrt(va + vb)
    assert (lo, hi) == (pytest.approx(diff - half), pytest.approx(diff + half))
    assert stats.welch_interval([1.0], [1.0, 2.0]) is None
    assert stats.welch_interval([1.0, 1.0], [2.0, 2.0]) == (-1.0, -1.0, -1.0)
    with pytest.raises(ValueError, match="positive"):
        stats.t_quantile(0)


def test_iqm_cuts_a_quarter_at_each_end_of_all_scores():
    # 2 tasks x 4 runs: 8 scores, the middle 4 averaged; one wild run moves the mean only
    scores = [[0.1, 0.5, 0.6, 0.7], [0.8, 0.9, 0.95, -10.0]]
    pooled = sorted(x for t in scores for x in t)
    assert stats.iqm(scores) == pytest.approx(np.mean(pooled[2:6]))
    assert stats.iqm([[1, 2, 3, 4, 5, 6, 7, 8]]) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="same number of runs"):
        stats.iqm([[1, 2], [3]])


def test_the_bootstrap_is_stratified_by_task_and_fixed():
    # task A scores 0 on both runs, task B 1: resampling runs within each task always
    # gives two 0s and two 1s (IQM 0.5); a bootstrap pooling the tasks would not
    est, lo, hi = stats.iqm_interval([[0.0, 0.0], [1.0, 1.0]])
    assert (est, lo, hi) == (0.5, 0.5, 0.5)
    scores = [[0.90, 0.70, 0.85], [0.60, 0.95, 0.50], [0.80, 0.82, 0.40]]
    first = stats.iqm_interval(scores)
    assert stats.iqm_interval(scores) == first  # the same every time
    assert first[1] <= first[0] <= first[2] and first[1] < first[2]
    # a bootstrap pooling the tasks would draw e.g. four 1s: the stratification is what
    # keeps the first interval a single point
    pooled = np.array([0.0, 0.0, 1.0, 1.0])[np.random.default_rng(0).integers(0, 4, (200, 4))]
    assert len(set(st.trim_mean(pooled, 0.25, axis=1))) > 1


def test_probability_of_improvement_is_mann_whitney_per_task():
    x = [[1.0, 2.0], [0.9, 0.9]]
    y = [[2.0, 3.0], [0.9, 0.1]]
    per_task = [st.mannwhitneyu(xt, yt).statistic / (len(xt) * len(yt)) for xt, yt in zip(x, y)]
    assert per_task[0] == pytest.approx(0.125)  # one tie of four pairs
    p = stats.probability_of_improvement(x, y)
    assert p == pytest.approx(np.mean(per_task))
    assert p + stats.probability_of_improvement(y, x) == pytest.approx(1.0)
    assert stats.probability_of_improvement([[1, 1]], [[0, 0]]) == 1.0
    assert stats.probability_of_improvement([[1, 1]], [[1, 1]]) == 0.5
    with pytest.raises(ValueError, match="tasks"):
        stats.probability_of_improvement([[1], [2]], [[1]])


def test_the_improvement_interval_brackets_the_estimate():
    x = [[0.90, 0.85, 0.88], [0.70, 0.75, 0.60]]
    y = [[0.80, 0.86, 0.82], [0.72, 0.50, 0.55]]
    p, lo, hi = stats.improvement_interval(x, y)
    assert p == stats.probability_of_improvement(x, y)
    assert 0 <= lo <= p <= hi <= 1 and lo < hi
    assert stats.improvement_interval(x, y) == (p, lo, hi)
    # every X run above every Y run on every task: no resample can say otherwise
    assert stats.improvement_interval([[2, 3]], [[0, 1]]) == (1.0, 1.0, 1.0)
