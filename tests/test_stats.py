"""The aggregate statistics of `ddpg plot` against scipy's own, and their bootstrap."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import mannwhitneyu, trim_mean

from ddpg_cli import stats


def test_iqm_is_scipys_trimmed_mean_of_all_scores():
    rng = np.random.default_rng(0)
    for runs, tasks in ((5, 3), (3, 2), (10, 1), (4, 4)):
        m = rng.normal(size=(runs, tasks)) ** 3  # skewed: the trimmed mean is not the mean
        assert stats.iqm(m) == pytest.approx(trim_mean(m.ravel(), 0.25))
    assert stats.iqm(np.array([[1.0], [2.0], [100.0], [3.0]])) == pytest.approx(2.5)


def test_padding_with_nan_leaves_the_statistics_of_the_real_scores():
    m = stats.as_matrix([[1.0, 2.0, 3.0], [10.0]])
    assert m.shape == (3, 2) and np.isnan(m[1:, 1]).all()
    assert stats.iqm(m) == pytest.approx(trim_mean([1.0, 2.0, 3.0, 10.0], 0.25))


def test_probability_of_improvement_is_the_normalised_mann_whitney_u():
    rng = np.random.default_rng(1)
    x, y = rng.normal(0.3, 1, size=(6, 2)), rng.normal(0, 1, size=(5, 2))
    expect = np.mean([mannwhitneyu(x[:, j], y[:, j]).statistic / (6 * 5) for j in range(2)])
    assert stats.probability_of_improvement(x, y) == pytest.approx(expect)
    same = np.ones((3, 1))
    assert stats.probability_of_improvement(same, same) == 0.5  # ties count half
    assert stats.probability_of_improvement(same + 1, same) == 1.0


def test_bootstrap_is_stratified_by_task_and_reproducible():
    # two tasks on very different scales: a resample that mixed them would move the column means
    m = np.column_stack([np.arange(5.0), 1000 + np.arange(5.0)])
    seen = []

    def record(s):
        seen.append(s.copy())
        return float(np.nanmean(s))

    stats.bootstrap_ci(record, m, reps=200, seed=3)
    for s in seen[1:]:
        assert np.isin(s[:, 0], m[:, 0]).all() and np.isin(s[:, 1], m[:, 1]).all()
    a = stats.bootstrap_ci(stats.iqm, m, reps=500, seed=3)
    assert a == stats.bootstrap_ci(stats.iqm, m, reps=500, seed=3)
    point, low, high = a
    assert low <= point <= high


def test_more_runs_give_a_narrower_interval():
    rng = np.random.default_rng(2)
    widths = []
    for runs in (5, 50):
        _, low, high = stats.bootstrap_ci(stats.iqm, rng.normal(size=(runs, 2)), reps=500)
        widths.append(high - low)
    assert widths[1] < widths[0] / 2
