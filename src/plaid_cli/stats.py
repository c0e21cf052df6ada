"""Few-seed statistics for the report: Welch intervals, IQM and probability of improvement.

- :func:`welch_interval`: the difference of two means and its Welch (unequal variances)
  interval, with Student's t quantile from ``scipy.stats.t.ppf`` at the Welch-Satterthwaite
  degrees of freedom (fractional: no table, no interpolation).
- :func:`iqm` and :func:`iqm_interval`: the interquartile mean of every (run, task) score of
  a method, the middle 50 % averaged (``scipy.stats.trim_mean`` cutting 25 % at each end),
  with a percentile interval from a *stratified* bootstrap: each resample draws, for each
  task separately, as many runs as there are, with replacement (the runs of one task are
  exchangeable; the tasks are not). Agarwal et al. 2021, "Deep Reinforcement Learning at
  the Edge of the Statistical Precipice" (NeurIPS), recommend both for few-run comparisons:
  the IQM is robust to one outlying run where the mean is not, and more efficient than the
  median.
- :func:`probability_of_improvement`: P(X > Y), the chance that a run of method X scores
  above a run of method Y on a task drawn at random, averaged over the tasks (ties count
  1/2: the Mann-Whitney U statistic over N x K pairs, per task), with its stratified
  bootstrap interval (X's and Y's runs resampled independently, per task).

Bootstrap: :data:`RESAMPLES` resamples from ``numpy.random.default_rng(BOOTSTRAP_SEED)``,
so the same scores give the same interval every time (the report regenerates byte for
byte). 10,000: on the committed runs (3 seeds x 5 tasks per method) the IQM interval's
ends move by less than 0.001 between generator seeds 0-4; P(X > Y) takes values in steps
of 1 / (N K T) (1/45 at 3 vs 3 seeds over 5 tasks), and its ends can move by one step. With 2 or 3 runs per task the
bootstrap can only draw a few distinct resamples: its intervals are then a description of
the runs at hand, narrower than the truth, which is why the report also keeps the Welch
interval.

Why scipy and not ``rliable`` (the authors' library): rliable 1.2.0 (2024, a source
distribution only) requires ``arch < 8.0``, ``pandas``, ``seaborn`` and ``absl-py`` (arch
pulls statsmodels in turn), for the three functions used here; scipy is one well-kept
package, provides the exact t quantile and the trimmed mean, and the stratified
resampling is a few lines of numpy indexing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats as _st

#: two-sided confidence of every interval here
CONFIDENCE = 0.95
#: bootstrap resamples of an interval, and the seed of their generator
RESAMPLES = 10_000
BOOTSTRAP_SEED = 0

Interval = tuple[float, float, float]  # (estimate, low, high)
#: scores of one method: one sequence of run scores per task (the same tasks, in the same
#: order, for the methods compared)
Scores = Sequence[Sequence[float]]


def t_quantile(df: float, confidence: float = CONFIDENCE) -> float:
    """Student's t quantile of a two-sided ``confidence`` interval at ``df`` (> 0) degrees
    of freedom: ``scipy.stats.t.ppf((1 + confidence) / 2, df)``."""
    if not df > 0:
        raise ValueError(f"degrees of freedom must be positive, got {df}")
    return float(_st.t.ppf((1 + confidence) / 2, df))


def welch_interval(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE
                   ) -> Interval | None:
    """mean(a) - mean(b) and its Welch interval; None with fewer than 2 values a side."""
    if len(a) < 2 or len(b) < 2:
        return None
    x, y = np.asarray(a, float), np.asarray(b, float)
    diff = float(x.mean() - y.mean())
    va, vb = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return diff, diff, diff
    # Welch-Satterthwaite; a side without spread adds nothing to the denominator
    df = (va + vb) ** 2 / ((va**2 / (len(x) - 1) if va else 0.0)
                           + (vb**2 / (len(y) - 1) if vb else 0.0))
    half = t_quantile(df, confidence) * se
    return diff, diff - half, diff + half


def _matrix(scores: Scores, what: str) -> np.ndarray:
    """(runs, tasks) from one sequence of run scores per task (equal counts)."""
    counts = {len(s) for s in scores}
    if not scores or 0 in counts:
        raise ValueError(f"{what}: no scores")
    if len(counts) != 1:
        raise ValueError(f"{what}: every task needs the same number of runs, got "
                         f"{[len(s) for s in scores]}")
    return np.asarray(scores, float).T


def _resample(m: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` stratified bootstrap resamples of a (runs, tasks) matrix: (n, runs, tasks),
    the runs of each task drawn with replacement independently of the other tasks."""
    runs, tasks = m.shape
    idx = rng.integers(0, runs, size=(n, runs, tasks))
    return m[idx, np.arange(tasks)]


def _percentile(values: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = (1 - confidence) / 2 * 100
    lo, hi = np.percentile(values, [tail, 100 - tail])
    return float(lo), float(hi)


def iqm(scores: Scores) -> float:
    """The interquartile mean of all (run, task) scores: 25 % cut at each end."""
    return float(_st.trim_mean(_matrix(scores, "iqm").ravel(), 0.25))


def iqm_interval(scores: Scores, confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> Interval:
    """The IQM and its stratified bootstrap percentile interval."""
    m = _matrix(scores, "iqm")
    boot = _resample(m, np.random.default_rng(seed), resamples).reshape(resamples, -1)
    return (iqm(scores), *_percentile(_st.trim_mean(boot, 0.25, axis=1), confidence))


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) of (..., N, T) and (..., K, T) run scores, averaged over tasks."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (gt + 0.5 * eq).mean(axis=-1)


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """P(X > Y) (Agarwal et al. 2021): per task the share of run pairs where X's run
    scores higher (ties 1/2), averaged over the tasks."""
    mx, my = _matrix(x, "probability of improvement"), _matrix(y, "probability of improvement")
    if mx.shape[1] != my.shape[1]:
        raise ValueError(f"probability of improvement: {mx.shape[1]} tasks against "
                         f"{my.shape[1]}")
    return float(_improvement(mx, my))


def improvement_interval(x: Scores, y: Scores, confidence: float = CONFIDENCE,
                         resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED) -> Interval:
    """P(X > Y) and its stratified bootstrap percentile interval (X's and Y's runs drawn
    independently, per task)."""
    p = probability_of_improvement(x, y)
    rng = np.random.default_rng(seed)
    bx = _resample(_matrix(x, "x"), rng, resamples)
    by = _resample(_matrix(y, "y"), rng, resamples)
    return (p, *_percentile(_improvement(bx, by), confidence))
