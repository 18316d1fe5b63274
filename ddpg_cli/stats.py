"""Aggregate statistics over runs (Agarwal et al., NeurIPS 2021), computed by `rliable`.

Scores are matrices of shape (runs, tasks): one final score per seed and task. Intervals
are rliable's percentile intervals of a stratified bootstrap: each resample draws,
independently for every task, as many runs as that task has, with replacement.

- `iqm`: the interquartile mean, the 25%-trimmed mean of all scores;
- `probability_of_improvement`: P(X > Y) over pairs of runs of two groups, ties counted
  half, averaged over tasks (the normalised Mann-Whitney U);
- `performance_profiles`: for each threshold tau, the fraction of runs scoring above it.

rliable is the `stats` extra (pip install 'ddpg[stats]'); `missing()` says when it is absent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import contextmanager

import numpy as np

Scores = np.ndarray  # (runs, tasks)

REPS = 2000
"""Bootstrap resamples per interval."""

MIN_RUNS = 3
"""Fewer runs a task than this and a bootstrap interval says next to nothing (plot.thin_intervals
names such rows; table1 gives them no verdict; sampled() leaves such tasks out of a matrix
across tasks while others have enough)."""


def missing() -> str | None:
    """None when rliable imports, else the one line to show instead of statistics."""
    try:
        import rliable.library  # noqa: F401
    except ImportError as err:
        return f"aggregate statistics need rliable ({err}): pip install 'ddpg[stats]'"
    return None


def sampled(runs: dict[str, int]) -> list[str]:
    """Of tasks and their run counts, those an across-task matrix should hold: the tasks with
    MIN_RUNS runs or more, while any has that many (complete() cuts every task to the fewest
    runs any has, so one thin task would thin them all); every task otherwise (the matrix is
    then thin, which plot.thin_intervals and table1's verdicts say)."""
    full = [task for task, n in runs.items() if n >= MIN_RUNS]
    return full or list(runs)


def complete(columns: Sequence[Sequence[float]]) -> Scores:
    """Per-task lists of run scores as a (runs, tasks) matrix, each task cut to the fewest
    runs any task has (rliable's stratified bootstrap needs a full matrix)."""
    rows = min((len(c) for c in columns), default=0)
    return np.array([list(c)[:rows] for c in columns], dtype=float).reshape(len(columns), rows).T


def iqm(scores: Scores) -> float:
    from rliable import metrics

    return float(metrics.aggregate_iqm(scores))


def probability_of_improvement(x: Scores, y: Scores) -> float:
    from rliable import metrics

    return float(metrics.probability_of_improvement(x, y))


@contextmanager
def seeded(seed: int):
    """rliable's stratified bootstrap draws its resamples from numpy's global generator:
    seed it for the call and put it back after."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _interval(scores, func, reps: int, seed: int) -> tuple[float, float, float]:
    from rliable import library

    with seeded(seed):
        points, intervals = library.get_interval_estimates({"x": scores}, func, reps=reps)
    low, high = np.asarray(intervals["x"]).ravel()
    return float(np.asarray(points["x"]).ravel()[0]), float(low), float(high)


def iqm_ci(scores: Scores, reps: int = REPS, seed: int = 0) -> tuple[float, float, float]:
    """(IQM, low, high) with a 95% stratified-bootstrap interval."""
    return _interval(scores, lambda s: np.array([iqm(s)]), reps, seed)


def improvement_ci(x: Scores, y: Scores, reps: int = REPS, seed: int = 0) -> tuple[float, float, float]:
    """(P(X > Y), low, high), X and Y resampled independently, each stratified by task."""
    return _interval((x, y), lambda a, b: np.array([probability_of_improvement(a, b)]), reps, seed)


def ratio_ci(x: Scores, y: Scores, reps: int = REPS, seed: int = 0) -> tuple[float, float, float]:
    """(IQM(X) / IQM(Y), low, high), X and Y resampled independently, each stratified by task."""
    return _interval((x, y), lambda a, b: np.array([iqm(a) / iqm(b)]), reps, seed)


def performance_profiles(
    scores: Mapping[str, Scores], taus: np.ndarray, reps: int = REPS, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per group: the fraction of its runs (over all tasks) scoring above each tau, and the
    (2, len(taus)) band of its 95% interval."""
    from rliable import library

    with seeded(seed):
        return library.create_performance_profile(dict(scores), taus, reps=reps)


def draw_profiles(scores: Mapping[str, Scores], path, reps: int = REPS) -> None:
    """performance profiles of normalised scores as a figure, one line per group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    values = np.concatenate([s.ravel() for s in scores.values()])
    taus = np.linspace(min(0.0, float(values.min())), max(1.0, float(values.max())), 101)
    labelled = {f"{group} ({s.size} runs)": s for group, s in scores.items()}
    profiles, cis = performance_profiles(labelled, taus, reps)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_utils.plot_performance_profiles(
        profiles,
        taus,
        performance_profile_cis=cis,
        ax=ax,
        xlabel=r"normalised score $\tau$",
        ylabel=r"fraction of runs with score $> \tau$",
    )
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("performance profiles (95% stratified-bootstrap bands)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the stratified bootstrap, enumerated --------------------------------------------------
# With n runs a task a resample of one task is a multiset of its runs: C(2n - 1, n) of them
# (126 for n = 5), each with its multinomial probability n! / (prod c_i!) / n^n. Enumerating them
# gives the bootstrap's exact distribution, so its percentile interval has no resampling noise.


def resamples(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every resample of n runs from n, as (counts: (m, n) how often each run is drawn,
    probs: (m,) their probabilities, summing to 1)."""
    from itertools import combinations_with_replacement
    from math import factorial

    rows = []
    for combo in combinations_with_replacement(range(n), n):
        rows.append(np.bincount(combo, minlength=n))
    counts = np.array(rows, dtype=np.int64).reshape(-1, n)
    denom = factorial(n) / float(n) ** n
    probs = np.array([denom / np.prod([factorial(int(c)) for c in row]) for row in counts])
    return counts, probs


def quantile(values: np.ndarray, probs: np.ndarray, q: float) -> float:
    """The smallest value whose cumulative probability reaches q (the discrete inverse CDF)."""
    order = np.argsort(values, kind="stable")
    cdf = np.cumsum(probs[order])
    k = int(np.searchsorted(cdf, q - 1e-12))
    return float(values[order][min(k, len(order) - 1)])


def _interval_of(values: np.ndarray, probs: np.ndarray) -> tuple[float, float]:
    return quantile(values, probs, 0.025), quantile(values, probs, 0.975)


def exact_iqm_ci(scores: Sequence[float]) -> tuple[float, float, float]:
    """(IQM, low, high) of one task's runs, the 95% interval from the bootstrap's exact
    distribution (every resample enumerated). With 3 runs or fewer a resample of one run
    repeated has probability >= 1/27 > 2.5%, so the interval is exactly the runs' range."""
    x = np.asarray(scores, dtype=float)
    counts, probs = resamples(len(x))
    values = np.array([iqm(np.repeat(x, c)[:, None]) for c in counts])
    return (iqm(x[:, None]), *_interval_of(values, probs))


def _improvement_counts(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One task's P(X > Y) under every pair of resamples, as integers k = 2 n_x n_y P (ties
    count half), and the distribution of k: (values 0..2 n_x n_y, probabilities)."""
    s = 2 * (x[:, None] > y[None, :]) + (x[:, None] == y[None, :])  # 2, 1 (tie), 0
    cx, px = resamples(len(x))
    cy, py = resamples(len(y))
    k = cx @ s @ cy.T  # (mx, my): sum_ij c_i d_j s_ij
    dist = np.zeros(2 * len(x) * len(y) + 1)
    np.add.at(dist, k.ravel(), np.outer(px, py).ravel())
    return np.arange(len(dist)), dist


def exact_improvement_ci(x: Scores, y: Scores) -> tuple[float, float, float]:
    """(P(X > Y), low, high) over tasks (the columns of x and y, runs in rows), the 95%
    interval from the exact distribution of the stratified bootstrap rliable's
    `improvement_ci` samples: X and Y resampled independently within each task, P averaged
    over tasks. Per task P is an integer over 2 n_x n_y, so the average's distribution is
    the convolution of the tasks' (no resampling noise: the same interval every time)."""
    nx, ny, tasks = x.shape[0], y.shape[0], x.shape[1]
    total = np.array([1.0])
    for t in range(tasks):
        _, dist = _improvement_counts(x[:, t], y[:, t])
        total = np.convolve(total, dist)
    values = np.arange(len(total)) / (2.0 * nx * ny * tasks)
    return (probability_of_improvement(x, y), *_interval_of(values, total))
