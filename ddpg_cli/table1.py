"""The paper's Table 1 and its three claims, from a sweep of its variants (`ddpg plot`).

Table 1 (table1.md): every task a row; for each of the paper's columns, lowd (`target_bn`,
DDPG), pix (`pixels`) and cntrl (`dpg_bn`, no target network), "av", the IQM of the runs'
normalised final scores with rliable's 95% stratified-bootstrap interval, and "best", the
highest normalised evaluation any run reached; beside them the paper's own value where the
project has it (PAPER). The paper normalises against a planner, this project against the
task's best possible return (scores.max_return): random 0 in both.

Verdicts (verdicts.md), per task and over all tasks, as probabilities of improvement of
final normalised scores with intervals: (a) target networks beat none (target_bn over dpg_bn,
target over dpg), (b) batch norm helps (target_bn over target, dpg_bn over dpg); and (c)
pixels as a fraction of low-dim: IQM(pixels) / IQM(target_bn), both at the last frame count
both have (pixel runs may be shorter), with the ratio's interval. A claim holds when P's
interval lies above 0.5, is reversed when it lies below, and is not shown otherwise; a cell
with fewer than 3 runs a task gives no verdict, and "all tasks" means those where both
variants have 3 runs (while any has). A per-task verdict where neither variant's IQM interval
lies above the random level says so ("neither above random"): P then compares noise, and the
task stays out of the row over all tasks (which names it). Over all tasks a verdict also says
how robust it is: each leave-one-task-out interval, "holds, resting on <task>" where dropping
that task puts the lower bound at or below 0.5, and the tasks where the pair holds alone.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ddpg_cli.runs import Run
from ddpg_cli.scores import normaliser
from ddpg_cli.stats import MIN_RUNS

# The paper's Table 1 "av" values (random 0, planner 1) for the tasks this project stands
# in for them: (the paper's task, lowd, cntrl, pix). Tasks it has no value for show "-".
PAPER = {
    "cartpole-balance": ("cartpole balance", 0.951, -0.468, 0.335),
    "cartpole-swingup": ("cartpole swing-up", 0.844, 0.244, 0.482),
    "pendulum-swingup": ("pendulum", 0.946, 0.099, 0.663),
    "Pendulum-v1": ("pendulum", 0.946, 0.099, 0.663),
}
COLUMNS = (("lowd", "target_bn"), ("pix", "pixels"), ("cntrl", "dpg_bn"))
CLAIMS = (
    ("a", "target networks beat none", (("target_bn", "dpg_bn"), ("target", "dpg"))),
    ("b", "batch norm helps", (("target_bn", "target"), ("dpg_bn", "dpg"))),
)
ALL = "all tasks"


def applies(groups: set[str]) -> bool:
    """Whether a plot's groups are the paper's variants (DDPG and one to compare it with)."""
    return "target_bn" in groups and bool(groups & {"dpg_bn", "pixels", "target", "dpg"})


def verdict(low: float, high: float, runs: int, least: int = MIN_RUNS) -> str:
    """holds / reversed / not shown from P(A > B)'s interval, or no verdict on fewer than
    `least` runs a task."""
    if runs < least:
        return f"too few runs ({runs} per task)"
    if low > 0.5:
        return "holds"
    if high < 0.5:
        return "reversed (B is better)"
    return "not shown (the interval includes 0.5)"


READINGS = {"last": "the last evaluation", "last5": "the mean of the last five evaluations"}
"""How a run's final score is read: every verdict is given under both."""


def score_at(run: Run, frame: int | None = None, reading: str = "last") -> float | None:
    """The run's final eval return at `frame` (None: its end) as `reading` reads it: its last
    evaluation at or before it, or the mean of its last five there."""
    values = [v for f, v in run.evals if frame is None or f <= frame]
    if not values:
        return None
    return values[-1] if reading == "last" else float(np.mean(values[-5:]))


class Scores:
    """Normalised scores of a plot's runs: table[task][group] -> runs, randoms as plot's."""

    def __init__(self, table: dict[str, dict[str, list[Run]]], randoms: dict[str, float], reading="last"):
        self.table, self.tasks, self.reading = table, sorted(table), reading
        self._norm = {}
        for task in self.tasks:
            env = next(iter(table[task].values()))[0].config.env
            self._norm[task] = normaliser(env, randoms[f"{task}:{env.action_repeat}"])

    def normalise(self, task: str, value: float) -> float:
        return self._norm[task](value)

    def runs(self, task: str, group: str) -> list[Run]:
        return [r for r in self.table[task].get(group, []) if r.evals]

    def finals(self, task: str, group: str, frame: int | None = None) -> list[float]:
        runs = self.runs(task, group)
        values = [score_at(r, frame, self.reading) for r in runs]
        return [self.normalise(task, v) for v in values if v is not None and self._norm[task]]

    def best(self, task: str, group: str) -> float | None:
        bests = [r.best_eval for r in self.runs(task, group) if r.best_eval is not None]
        return self.normalise(task, max(bests)) if bests and self._norm[task] else None


def _cell(point: float, low: float, high: float) -> str:
    return f"{point:.2f} [{low:.2f}, {high:.2f}]"


def table_rows(s: Scores, reps: int) -> list[dict]:
    from ddpg_cli import stats

    rows = []
    for task in s.tasks:
        paper = PAPER.get(task)
        row: dict = {"task": task, "paper_task": paper[0] if paper else None}
        for column, group in COLUMNS:
            scores = s.finals(task, group)
            if scores:
                point, low, high = stats.exact_iqm_ci(scores)
                row[column] = {
                    "iqm": point,
                    "low": low,
                    "high": high,
                    "best": s.best(task, group),
                    "runs": len(scores),
                }
                row[column]["frames"] = max(r.evals[-1][0] for r in s.runs(task, group))
            else:
                row[column] = None
            row[f"paper_{column}"] = paper[1 + ("lowd", "cntrl", "pix").index(column)] if paper else None
        rows.append(row)
    return rows


def robust_verdict(
    low: float, high: float, runs: int, left_one_out: dict[str, tuple[float, float]], least: int = MIN_RUNS
) -> str:
    """verdict(), and for one over several tasks whether it stands with any one task left out:
    "holds, resting on <task>" where leaving that task out puts the lower bound at or below
    0.5 (the mirror for "reversed")."""
    said = verdict(low, high, runs, least)
    if said == "holds":
        carriers = [t for t, (lo, _) in left_one_out.items() if lo <= 0.5]
    elif said.startswith("reversed"):
        carriers = [t for t, (_, hi) in left_one_out.items() if hi >= 0.5]
    else:
        return said
    return f"{said}, resting on {', '.join(carriers)}" if carriers else said


def _improvement(s, a: str, b: str, tasks: list[str], reps: int) -> tuple[float, float, float, int]:
    """P(A > B) over `tasks` with the exact stratified-bootstrap interval (stats)."""
    from ddpg_cli import stats

    x = stats.complete([s.finals(t, a) for t in tasks])
    y = stats.complete([s.finals(t, b) for t in tasks])
    return (*stats.exact_improvement_ci(x, y), min(x.shape[0], y.shape[0]))


def _task_row(s, a: str, b: str, task: str, reps: int, above: dict) -> dict:
    """P(A > B) on one task, with whether each group's IQM interval lies above random (from
    `above`, filled as groups are met: a group is in two pairs): a P between two groups that
    both stay at the random level compares noise."""
    from ddpg_cli import stats

    p, low, high, runs = _improvement(s, a, b, [task], reps)
    for g in (a, b):
        if (task, g) not in above:
            above[task, g] = stats.exact_iqm_ci(s.finals(task, g))[1] > 0
    learnt = {g: above[task, g] for g in (a, b)}
    said = verdict(low, high, runs)
    if not any(learnt.values()):
        said += "; neither above random"
    row = {"where": task, "tasks": [task], "p": p, "low": low, "high": high, "runs": runs}
    return row | {"above_random": learnt, "verdict": said}


def _all_row(s, a: str, b: str, per_task: list[dict], reps: int, least: int = MIN_RUNS) -> dict | None:
    """P(A > B) over the tasks where both have enough runs (stats.sampled) and either group
    is above random, with each leave-one-task-out interval and the tasks it holds on alone;
    a verdict where each task has `least` runs or more (pooled_min_runs)."""
    from ddpg_cli import stats

    common = [r["where"] for r in per_task]
    every = stats.sampled({t: min(len(s.finals(t, a)), len(s.finals(t, b))) for t in common})
    flat = [r["where"] for r in per_task if r["where"] in every and not any(r["above_random"].values())]
    tasks = [t for t in every if t not in flat]
    if not tasks:
        return None
    p, low, high, runs = _improvement(s, a, b, tasks, reps)
    loo = {}
    if len(tasks) >= 3:
        loo = {t: _improvement(s, a, b, [u for u in tasks if u != t], reps)[1:3] for t in tasks}
    alone = [r["where"] for r in per_task if r["where"] in tasks and r["verdict"] == "holds"]
    row = {"where": ALL, "tasks": tasks, "p": p, "low": low, "high": high, "runs": runs}
    lows = [lo for lo, _ in loo.values()]
    return row | {
        "above_random": None,
        "left_out": flat,
        "left_one_out": {t: list(v) for t, v in loo.items()},
        "loo_low_range": [min(lows), max(lows)] if lows else None,
        "holds_alone_on": alone,
        "verdict": robust_verdict(low, high, runs, loo, least),
    }


def claim_rows(s: Scores, reps: int, pooled_min_runs: int = MIN_RUNS) -> list[dict]:
    """(a) and (b): P(A > B) per task and over the tasks both groups have (those where
    neither is above random left out, and named). A task's own verdict needs MIN_RUNS runs;
    the one over all tasks needs `pooled_min_runs` runs a task."""
    out = []
    above: dict[tuple[str, str], bool] = {}  # (task, group): its IQM interval above random
    for key, text, pairs in CLAIMS:
        for a, b in pairs:
            common = [t for t in s.tasks if s.finals(t, a) and s.finals(t, b)]
            per_task = [_task_row(s, a, b, t, reps, above) for t in common]
            rows = per_task
            if len(common) > 1:
                over = _all_row(s, a, b, per_task, reps, pooled_min_runs)
                rows = ([over] if over else []) + per_task
            out += [{"claim": key, "text": text, "a": a, "b": b, **r} for r in rows]
    return out


def pixel_rows(s: Scores, reps: int) -> list[dict]:
    """(c): IQM(pixels) / IQM(target_bn) at the frames both reach, per task and overall."""
    from ddpg_cli import stats

    frames = {}
    for task in s.tasks:
        both = [s.runs(task, "pixels"), s.runs(task, "target_bn")]
        if all(both):
            frames[task] = min(r.evals[-1][0] for runs in both for r in runs)
    out = []
    every = stats.sampled(
        {t: min(len(s.finals(t, "pixels", f)), len(s.finals(t, "target_bn", f))) for t, f in frames.items()}
    )
    for where in [ALL, *frames] if len(frames) > 1 else list(frames):
        tasks = every if where == ALL else [where]
        px = stats.complete([s.finals(t, "pixels", frames[t]) for t in tasks])
        ld = stats.complete([s.finals(t, "target_bn", frames[t]) for t in tasks])
        ild = stats.iqm(ld)
        # a fraction of a score at or below the random level says nothing: none then
        ratio, low, high = stats.ratio_ci(px, ld, reps) if ild > 0 else (None, None, None)
        ipx, px_low, px_high = stats.iqm_ci(px, reps)
        out.append(
            {
                "where": where,
                "tasks": tasks,
                "frames": [frames[t] for t in tasks],
                "ratio": ratio,
                "low": low,
                "high": high,
                "pixels_iqm": ipx,
                "pixels_low": px_low,
                "pixels_high": px_high,
                "lowd_iqm": ild,
                "runs": min(px.shape[0], ld.shape[0]),
                "above_random": bool(px_low > 0),
            }
        )
    return out


def _f(x, digits: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def table_markdown(rows: list[dict]) -> list[str]:
    lines = [
        "| task | lowd av [95% CI] | lowd best | pix av [95% CI] | pix best | cntrl av [95% CI] | "
        "cntrl best | paper lowd / pix / cntrl (av) | runs (lowd / pix / cntrl) | frames (lowd / pix) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells, runs = [], []
        for column, _ in COLUMNS:
            c = r[column]
            cells += [_cell(c["iqm"], c["low"], c["high"]), _f(c["best"])] if c else ["-", "-"]
            runs.append(str(c["runs"]) if c else "0")
        paper = " / ".join(_f(r[f"paper_{c}"], 3) for c, _ in COLUMNS)
        name = f"{r['task']} (paper: {r['paper_task']})" if r["paper_task"] else r["task"]
        frames = " / ".join(f"{r[c]['frames']:,}" if r[c] else "-" for c in ("lowd", "pix"))
        lines.append(f"| {name} | {' | '.join(cells)} | {paper} | {' / '.join(runs)} | {frames} |")
    return lines


def _category(said: str | None) -> str:
    """A verdict's kind: holds, reversed, not shown, too few (None: no verdict under it)."""
    if said is None:
        return "none"
    for kind in ("holds", "reversed", "not shown", "too few"):
        if said.startswith(kind):
            return kind
    return said


def both_readings(last: str | None, last5: str | None) -> str:
    """The verdict under both readings: a claim holds only where it holds under both (the
    last evaluation, the mean of the last five); where they differ in kind, it depends on
    the reading."""
    if last == last5 and last is not None:
        return last
    shown = f"last: {last or 'no verdict'}; last five: {last5 or 'no verdict'}"
    if _category(last) == _category(last5):
        return f"{_category(last)} under both ({shown})"
    return f"depends on the reading ({shown})"


READING_KEYS = ("tasks", "left_out", "p", "low", "high", "runs", "loo_low_range", "holds_alone_on", "verdict")


def claims_under_both(table, randoms, reps: int, pooled_min_runs: int = MIN_RUNS) -> list[dict]:
    """claim_rows under each reading, side by side (side_by_side)."""
    return side_by_side({r: claim_rows(Scores(table, randoms, r), reps, pooled_min_runs) for r in READINGS})


def side_by_side(by_reading: dict[str, list[dict]]) -> list[dict]:
    """A row per claim, pair and place: its fields under each reading (`last`, `last5`) and
    `verdict` from both (both_readings)."""
    keyed: dict[tuple, dict] = {}
    for reading, rows in by_reading.items():
        for row in rows:
            key = (row["claim"], row["a"], row["b"], row["where"])
            out = keyed.setdefault(key, {k: row[k] for k in ("claim", "text", "a", "b", "where")})
            out[reading] = {k: row.get(k) for k in READING_KEYS}
    for out in keyed.values():
        said = [out.get(r, {}).get("verdict") for r in READINGS]
        out["verdict"] = both_readings(*said)
    return list(keyed.values())


def _reading_cells(r: dict | None, overall: bool) -> str:
    """One reading's P [CI] and leave-one-task-out range (over all tasks)."""
    if r is None:
        return "- | -"
    cell = f"{r['p']:.2f} [{r['low']:.2f}, {r['high']:.2f}]"
    if not overall:
        return f"{cell} | -"
    span = r["loo_low_range"]
    loo = f"[{span[0]:.2f}, {span[1]:.2f}]" if span else "- (fewer than 3 tasks)"
    alone = r["holds_alone_on"]
    return f"{cell} | {loo}; alone on {len(alone)} of {len(r['tasks'])}" + (
        f" ({', '.join(alone)})" if alone else ""
    )


def verdict_markdown(claims: list[dict], pixels: list[dict]) -> list[str]:
    lines = [
        "| claim | A | B | where | runs per task | last eval: P(A > B) [95% CI] | last eval: "
        "leave-one-task-out lower bounds; holds alone | last five: P(A > B) [95% CI] | last five: "
        "leave-one-task-out lower bounds; holds alone | verdict (both readings) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in claims:
        overall = r["where"] == ALL
        where = r["where"]
        if overall:
            parts = []
            for reading in READINGS:
                if reading in r:
                    got = r[reading]
                    text = ", ".join(got["tasks"])
                    if got["left_out"]:
                        text += f"; left out, neither above random: {', '.join(got['left_out'])}"
                    parts.append(text)
            where = f"{ALL} ({parts[0]})" if len(set(parts)) == 1 else f"{ALL} (last: {parts[0]}"
            if len(set(parts)) > 1:
                where += f"; last five: {parts[-1]})"
        runs = next(r[k]["runs"] for k in READINGS if k in r)
        cells = " | ".join(_reading_cells(r.get(k), overall) for k in READINGS)
        lines.append(
            f"| ({r['claim']}) {r['text']} | {r['a']} | {r['b']} | {where} | {runs} | {cells} | "
            f"{r['verdict']} |"
        )
    if pixels:
        lines += [
            "",
            "| (c) pixels as a fraction of low-dim | frames | runs per task | IQM(pixels) / "
            "IQM(target_bn) | 95% CI | pixels' IQM [95% CI] | low-dim's IQM |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in pixels:
            where = f"{ALL} ({', '.join(r['tasks'])})" if r["where"] == ALL else r["where"]
            level = "" if r["above_random"] else " (not above random)"
            ratio = (
                f"{r['ratio']:.2f} | [{r['low']:.2f}, {r['high']:.2f}]"
                if r["ratio"] is not None
                else "- (low-dim not above random) | -"
            )
            lines.append(
                f"| {where} | {', '.join(f'{f:,}' for f in r['frames'])} | {r['runs']} | {ratio} | "
                f"{_cell(r['pixels_iqm'], r['pixels_low'], r['pixels_high'])}{level} | {r['lowd_iqm']:.2f} |"
            )
    return lines


def write(
    table: dict[str, dict[str, list[Run]]],
    randoms: dict[str, float],
    out_dir: Path,
    reps: int = 2000,
    pooled_min_runs: int = MIN_RUNS,
) -> list[Path]:
    """table1.md, verdicts.md and table1.json in `out_dir` (`reps` bootstrap resamples per
    interval; `pooled_min_runs`: the runs a task the verdicts over all tasks need); the paths
    written."""
    s = Scores(table, randoms)
    rows, pixels = table_rows(s, reps), pixel_rows(s, reps)
    claims = claims_under_both(table, randoms, reps, pooled_min_runs)
    thin = min((c["runs"] for r in rows for c in (r[k] for k, _ in COLUMNS) if c), default=0)
    note = (
        "Normalised: (R - R_random) / (R_max - R_random), R_max = 1000 for dm_control; the "
        "paper's: random 0, planner 1. av: IQM of the runs' final (last) evaluations, with the "
        "95% percentile interval of the task's bootstrap, every resample enumerated (exact, no "
        "resampling noise); best: the highest evaluation any run reached (at any time)."
    )
    if thin <= 3:
        note += (
            " With 3 runs a task (or fewer) a resample repeating one run has probability 1/27 or "
            "more, above 2.5%, so such an interval is exactly the runs' range [min, max]: it "
            "cannot be wider than the seeds are."
        )
    (out_dir / "table1.md").write_text(
        "# Table 1 form\n\n" + "\n".join(table_markdown(rows)) + f"\n\n{note}\n"
    )
    (out_dir / "verdicts.md").write_text(
        "# The paper's claims\n\nP(A > B): the probability that a run of A ends above a run of B "
        "(final normalised score), averaged over the tasks named; 95% percentile interval of the "
        "stratified bootstrap, every resample enumerated (exact: another bootstrap seed cannot "
        "move it). Each claim under two readings of a run's final score: its last evaluation, "
        "and the mean of its last five; the verdict is a reading's where both agree, \"depends "
        'on the reading" where they differ in kind. A claim holds when the interval lies above '
        f"0.5; fewer than {MIN_RUNS} runs a task give no verdict on that task, "
        + pooled_text(pooled_min_runs)
        + ' On one task, "neither above '
        "random\": neither group's IQM interval lies above the random level, so P compares noise; "
        "such tasks stay out of the row over all tasks, which names them. Over all tasks, the "
        "leave-one-task-out lower bounds are the lowest and highest lower bound with one task "
        'dropped; "holds, resting on T" where dropping T puts the lower bound at or below 0.5; '
        "holds alone on: the tasks where the pair holds on its own.\n\n"
        + "\n".join(verdict_markdown(claims, pixels))
        + "\n"
    )
    data = {"table": rows, "claims": claims, "pixels": pixels}
    (out_dir / "table1.json").write_text(json.dumps(data, indent=1, default=_plain) + "\n")
    return [out_dir / "table1.md", out_dir / "verdicts.md"]


def pooled_text(least: int) -> str:
    """verdicts.md's sentence on the runs behind the row over all tasks."""
    if least >= MIN_RUNS:
        return f"and all tasks are those where both have {MIN_RUNS} runs."
    return (
        f"and the row over all tasks gives one on {least} runs a task or more (pooled_min_runs="
        f"{least}): its stratified bootstrap repeats one run in every one of T tasks with "
        "probability (n^(1-n))^T for n runs a task, 2^-T for 2, where a task's own interval on "
        "2 runs is their range."
    )


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x))
