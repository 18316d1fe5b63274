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
