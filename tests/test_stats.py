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
