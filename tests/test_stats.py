"""`ddpg plot`'s aggregate statistics: rliable's, on made-up score matrices, checked against
rliable called directly and against scipy's own definitions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import mannwhitneyu, trim_mean

from ddpg_cli import stats

pytest.importorskip("rliable")


def test_iqm_is_scipys_trimmed_mean_of_all_scores():
    rng = np.random.default_rng(0)
    for runs, tasks in ((5, 3), (3, 2), (10, 1), (4, 4)):
        m = rng.normal(size=(runs, tasks)) ** 3  # skewed: the trimmed mean is not the mean
        assert stats.iqm(m) == pytest.approx(trim_mean(m.ravel(), 0.25))
    assert stats.iqm(np.array([[1.0], [2.0], [100.0], [3.0]])) == pytest.approx(2.5)


def test_uneven_runs_are_cut_to_the_fewest_any_task_has():
    m = stats.complete([[1.0, 2.0, 3.0], [10.0, 20.0]])
    assert m.tolist() == [[1.0, 10.0], [2.0, 20.0]]
    assert stats.complete([[4.0, 5.0]]).shape == (2, 1)


def test_sampled_keeps_the_tasks_with_enough_runs_while_any_has_them():
    assert stats.MIN_RUNS == 3
    assert stats.sampled({"a": 3, "b": 1, "c": 5}) == ["a", "c"]
    assert stats.sampled({"a": 2, "b": 1}) == ["a", "b"]  # none has enough: all, and thin
    assert stats.sampled({}) == []


def test_probability_of_improvement_is_the_normalised_mann_whitney_u():
    rng = np.random.default_rng(1)
    x, y = rng.normal(0.3, 1, size=(6, 2)), rng.normal(0, 1, size=(5, 2))
    expect = np.mean([mannwhitneyu(x[:, j], y[:, j]).statistic / (6 * 5) for j in range(2)])
    assert stats.probability_of_improvement(x, y) == pytest.approx(expect)
    same = np.ones((3, 1))
    assert stats.probability_of_improvement(same, same) == 0.5  # ties count half
    assert stats.probability_of_improvement(same + 1, same) == 1.0


def test_intervals_match_rliable_called_directly():
    from rliable import library, metrics

    rng = np.random.default_rng(2)
    x = rng.gamma(2.0, size=(5, 3))  # 5 runs of 3 tasks
    y = rng.gamma(1.5, size=(4, 3))
    point, low, high = stats.iqm_ci(x, reps=100, seed=7)
    assert (point, low, high) == stats.iqm_ci(x, reps=100, seed=7)  # reproducible
    np.random.seed(7)  # rliable resamples from numpy's global generator
    ref_point, ref_ci = library.get_interval_estimates(
        {"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=100
    )
    assert point == pytest.approx(float(ref_point["x"][0]))
    assert [low, high] == pytest.approx(np.asarray(ref_ci["x"]).ravel().tolist())
    assert low < point < high
    p, p_low, p_high = stats.improvement_ci(x, y, reps=100, seed=7)
    np.random.seed(7)
    ref_point, ref_ci = library.get_interval_estimates(
        {"xy": (x, y)}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=100
    )
    assert p == pytest.approx(float(ref_point["xy"][0]))
    assert [p_low, p_high] == pytest.approx(np.asarray(ref_ci["xy"]).ravel().tolist())


def test_more_runs_give_a_narrower_interval():
    rng = np.random.default_rng(2)
    widths = []
    for runs in (5, 50):
        _, low, high = stats.iqm_ci(rng.normal(size=(runs, 2)), reps=500)
        widths.append(high - low)
    assert widths[1] < widths[0] / 2


def test_performance_profiles_are_rliables_and_drawn(tmp_path):
    from rliable import library

    rng = np.random.default_rng(3)
    scores = {"a": rng.uniform(0.5, 1.0, size=(4, 2)), "b": rng.uniform(0.0, 0.6, size=(4, 2))}
    taus = np.linspace(0, 1, 11)
    profiles, cis = stats.performance_profiles(scores, taus, reps=200)
    # the fraction of all runs above each tau
    for g, s in scores.items():
        assert profiles[g] == pytest.approx([(s > t).mean() for t in taus])
    ref, _ = library.create_performance_profile(scores, taus, reps=200)
    assert all(np.array_equal(profiles[g], ref[g]) for g in scores)
    assert cis["a"].shape == (2, len(taus))
    out = tmp_path / "profile.png"
    stats.draw_profiles(scores, out, reps=200)
    import matplotlib.image as mpimg

    image = mpimg.imread(out)
    assert image.shape[0] > 300 and image.std() > 0.05  # a drawn figure, not a blank canvas


# ---- the stratified bootstrap enumerated, against brute force ------------------------------


def _brute(n: int):
    """Every resample of n runs as a tuple of indices (n^n of them, equally likely)."""
    import itertools

    return list(itertools.product(range(n), repeat=n))


def _brute_quantiles(values: list[float]) -> tuple[float, float]:
    v = np.sort(np.array(values))
    cdf = np.arange(1, len(v) + 1) / len(v)
    return float(v[np.searchsorted(cdf, 0.025 - 1e-12)]), float(v[np.searchsorted(cdf, 0.975 - 1e-12)])


@pytest.mark.parametrize(("n", "tasks", "seed"), [(2, 3, 0), (3, 2, 1), (3, 1, 2)])
def test_the_exact_interval_of_p_is_the_one_every_resample_gives(n, tasks, seed):
    """P(X > Y) under every pair of stratified resamples (each task's X and Y drawn apart),
    counted by brute force; ties on a coarse grid of scores so that half-counts matter."""
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 4, (n, tasks)).astype(float)
    y = rng.integers(0, 4, (n, tasks)).astype(float)
    idx = np.array(_brute(n))  # (n^n, n)
    per_task = []
    for t in range(tasks):
        a = x[idx, t][:, None, :, None]  # every resample of X against every one of Y
        b = y[idx, t][None, :, None, :]
        per_task.append(((a > b) + 0.5 * (a == b)).mean(axis=(2, 3)).ravel())
    grids = np.meshgrid(*per_task, indexing="ij")
    means = list(np.mean(grids, axis=0).ravel())
    point, low, high = stats.exact_improvement_ci(x, y)
    assert point == pytest.approx(stats.probability_of_improvement(x, y))
    assert (low, high) == pytest.approx(_brute_quantiles(means))


@pytest.mark.parametrize("n", [3, 4, 5])
def test_the_exact_interval_of_one_tasks_iqm_is_the_one_every_resample_gives(n):
    x = np.random.default_rng(n).normal(size=n)
    values = [stats.iqm(x[list(i)][:, None]) for i in _brute(n)]
    point, low, high = stats.exact_iqm_ci(x)
    assert point == pytest.approx(stats.iqm(x[:, None]))
    assert (low, high) == pytest.approx(_brute_quantiles(values))
    if n == 3:  # a run drawn three times has probability 1/27 > 2.5%: the seeds' range
        assert (low, high) == (x.min(), x.max())
    if n == 5:  # the IQM is the lowest run's only when 4 of 5 draws are it: 21/3125 < 2.5%
        assert x.min() < low and high < x.max()


@pytest.mark.thorough  # rliable's 4000 resamples: about 10-25 s
def test_the_exact_interval_is_where_rliables_bootstrap_converges():
    rng = np.random.default_rng(7)
    x, y = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)) + 0.3
    exact = stats.exact_improvement_ci(x, y)
    sampled = stats.improvement_ci(x, y, reps=4000)
    assert exact[0] == pytest.approx(sampled[0])
    assert exact[1] == pytest.approx(sampled[1], abs=0.02) and exact[2] == pytest.approx(sampled[2], abs=0.02)
