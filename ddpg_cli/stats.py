"""Aggregate statistics over runs, as Agarwal et al. (NeurIPS 2021) recommend.

Scores are matrices of shape (runs, tasks): one final score per seed and task. Intervals
are percentile intervals of a stratified bootstrap: each resample draws, independently for
every task, as many runs as that task has, with replacement, and recomputes the statistic.

- `iqm`: the interquartile mean, the mean of the middle 50% of all scores (scipy's
  `trim_mean(x, 0.25)` over the flattened matrix, as rliable computes it);
- `probability_of_improvement`: P(X > Y) over pairs of runs of two groups, ties counted
  half, averaged over tasks (the Mann-Whitney U statistic, normalised);
- `bootstrap_ci`: the interval of any of these.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

Scores = np.ndarray  # (runs, tasks); a task with fewer runs is padded with NaN


def as_matrix(columns: Sequence[Sequence[float]]) -> Scores:
    """Per-task lists of run scores (lengths may differ) as one NaN-padded (runs, tasks) matrix."""
    rows = max((len(c) for c in columns), default=0)
    out = np.full((rows, len(columns)), np.nan)
    for j, col in enumerate(columns):
        out[: len(col), j] = col
    return out


def iqm(scores: Scores) -> float:
    """Mean of the middle 50% of all (finite) scores: int(n/4) cut from each end."""
    x = np.sort(scores[np.isfinite(scores)].ravel())
    if x.size == 0:
        return float("nan")
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """Average over tasks of P(X > Y) + P(X = Y) / 2 for a run of X and a run of Y."""
    per_task = []
    for j in range(x.shape[1]):
        a, b = x[:, j][np.isfinite(x[:, j])], y[:, j][np.isfinite(y[:, j])]
        if a.size == 0 or b.size == 0:
            continue
        greater = (a[:, None] > b[None, :]).mean()
        ties = (a[:, None] == b[None, :]).mean()
        per_task.append(greater + 0.5 * ties)
    return float(np.mean(per_task)) if per_task else float("nan")


def _resample(scores: Scores, rng: np.random.Generator) -> Scores:
    out = np.full_like(scores, np.nan)
    for j in range(scores.shape[1]):
        col = scores[:, j][np.isfinite(scores[:, j])]
        if col.size:
            out[: col.size, j] = rng.choice(col, size=col.size, replace=True)
    return out


def bootstrap_ci(
    stat: Callable[..., float], *groups: Scores, reps: int = 2000, level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point estimate, low, high) of `stat(*groups)`; each group is resampled on its own,
    stratified by task."""
    rng = np.random.default_rng(seed)
    point = stat(*groups)
    draws = np.array([stat(*(_resample(g, rng) for g in groups)) for _ in range(reps)])
    draws = draws[np.isfinite(draws)]
    if draws.size == 0:
        return point, float("nan"), float("nan")
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(draws, [tail, 100 - tail])
    return point, float(low), float(high)
