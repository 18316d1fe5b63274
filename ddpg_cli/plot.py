"""`ddpg plot DIR`: eval curves grouped by an override, and the paper's Table 1 scores.

One PNG panel per task: eval return against env frames, the mean over seeds as a line and
a band (std or min-max); the four paper variants in the paper's colours. `scores.md` and
`scores.csv` give Table 1's normalised score, (R - R_random) / (R_max - R_random), of each
run's final eval return: mean and best over seeds. R_random is measured here (uniform random
actions, a fixed number of episodes, fixed seed) and cached in DIR/random_returns.json;
R_max is 1000 for dm_control tasks (gymnasium tasks have none: raw returns only).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from rich.table import Table

from ddpg_cli import fig3, table1
from ddpg_cli.errors import UserError
from ddpg_cli.metrics import console, print_table
from ddpg_cli.runs import Run, check_keys, find_runs, replay_lost_at, skipped_line, started
from ddpg_cli.runtime import check_choice
from ddpg_cli.scores import normaliser, random_returns
from ddpg_cli.stats import MIN_RUNS

# Fig. 2: DPG with BN, no target (light grey); target (dark grey); target + BN (green);
# target from pixels (blue).
PAPER_COLOURS = {
    "dpg_bn": "#b3b3b3",
    "target": "#4d4d4d",
    "target_bn": "#2ca02c",
    "pixels": "#1f77b4",
    "dpg": "#ff7f0e",
}
PAPER_ORDER = ["dpg", "dpg_bn", "target", "target_bn", "pixels"]
# the paper's claims as P(A > B) of final scores, where both groups are present
PAPER_PAIRS = [("target_bn", "dpg_bn"), ("target", "dpg"), ("target_bn", "target"), ("dpg_bn", "dpg")]


def group_key(run: Run, keys: list[str]) -> str:
    return ",".join(f"{k}={run.value(k)}" if len(keys) > 1 else run.value(k) for k in keys)


def curve(runs: list[Run], band: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps, mean, low, high over the runs that reached each eval step."""
    by_step: dict[int, list[float]] = defaultdict(list)
    for run in runs:
        for step, value in run.evals:
            by_step[step].append(value)
    steps = np.array(sorted(by_step))
    vals = [np.array(by_step[s]) for s in steps]
    mean = np.array([v.mean() for v in vals])
    if band == "minmax":
        low, high = np.array([v.min() for v in vals]), np.array([v.max() for v in vals])
    else:
        std = np.array([v.std() for v in vals])
        low, high = mean - std, mean + std
    return steps, mean, low, high


def _order(groups: list[str]) -> list[str]:
    rank = {name: i for i, name in enumerate(PAPER_ORDER)}
    return sorted(groups, key=lambda g: (rank.get(g, len(rank)), g))


def _status_counts(runs: list[Run]) -> str:
    counts: dict[str, int] = defaultdict(int)
    for run in runs:
        counts[run.status] += 1
    return ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))


def group_colours(table: dict[str, dict[str, list[Run]]]) -> dict[str, str]:
    """One colour a group over every panel: the paper's for its variants, the others from
    matplotlib's cycle in group order, skipping the colours of the paper's variants in the
    figure, so that a group missing from one task does not shift the others' colours there."""
    from matplotlib.colors import to_hex

    groups = _order(list({g for by_group in table.values() for g in by_group}))
    taken = {PAPER_COLOURS[g] for g in groups if g in PAPER_COLOURS}
    free = itertools.cycle([c for c in (f"C{i}" for i in range(10)) if to_hex(c) not in taken])
    return {g: PAPER_COLOURS[g] if g in PAPER_COLOURS else next(free) for g in groups}


def draw(
    table: dict[str, dict[str, list[Run]]],
    out: Path,
    band: str,
    title: str,
    randoms: dict[str, float] | None = None,
) -> None:
    """plot.png: a panel per task, eval return (raw) against frames, each group's mean and
    band, a uniform random policy's level as a dashed line, the legend under each panel."""
    import matplotlib

    matplotlib.use("Agg")
    import textwrap

    import matplotlib.pyplot as plt

    tasks = sorted(table)
    cols = min(len(tasks), 3)
    rows = math.ceil(len(tasks) / cols)
    entries = max((len(t) for t in table.values()), default=0) + 1  # + the random line
    long_names = max((len(g) for t in table.values() for g in t), default=0) > 40
    legend_rows = entries if long_names else math.ceil(entries / 2)
    height = 4.4 + 0.25 * legend_rows
    fig, axes = plt.subplots(
        rows, cols, figsize=(6.4 * cols * (1.4 if long_names else 1), height * rows), squeeze=False
    )
    colours = group_colours(table)
    for ax, task in zip(axes.flat, tasks, strict=False):
        for group in _order(list(table[task])):
            runs = table[task][group]
            steps, mean, low, high = curve(runs, band)
            if len(steps) == 0:
                continue
            label = f"{group} ({_status_counts(runs)})"
            ax.plot(steps, mean, color=colours[group], label=label, lw=1.8)
            ax.fill_between(steps, low, high, color=colours[group], alpha=0.2, lw=0)
        env = next(iter(table[task].values()))[0].config.env
        rand = (randoms or {}).get(f"{task}:{env.action_repeat}")
        if rand is not None:
            ax.axhline(rand, color="black", lw=1, ls="--", alpha=0.6, label=f"random policy ({rand:.1f})")
        ax.set_title(task, fontsize=11)
        ax.set_xlabel("environment frames", fontsize=10)
        ax.set_ylabel("eval return (raw)", fontsize=10)
        ax.tick_params(labelsize=9)
        ax.grid(alpha=0.3)
        ax.legend(
            fontsize=9,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.14),
            frameon=False,
            ncol=1 if long_names else 2,
        )
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    band_text = "mean ± std over seeds" if band == "std" else "mean, min-max over seeds"
    fig.suptitle(textwrap.fill(f"{title} ({band_text})", 110), fontsize=12)
    fig.tight_layout()
    fig.savefig(out, dpi=130, bbox_inches="tight")
    plt.close(fig)


def score_rows(table, randoms: dict[str, float]) -> list[dict]:
    rows = []
    for task in sorted(table):
        for group in _order(list(table[task])):
            runs = table[task][group]
            finals = [r.final_eval for r in runs if r.final_eval is not None]
            env = runs[0].config.env
            rand = randoms[task + f":{env.action_repeat}"]
            norm = normaliser(env, rand) or (lambda _: math.nan)
            rows.append(
                {
                    "task": task,
                    "group": group,
                    "runs": len(runs),
                    "done": sum(r.status == "done" for r in runs),
                    "failed": sum(r.status == "failed" for r in runs),
                    "crashed": sum(r.status == "crashed" for r in runs),
                    "status": _status_counts(runs),
                    "frames": max((r.evals[-1][0] for r in runs if r.evals), default=0),
                    "final_mean": float(np.mean(finals)) if finals else math.nan,
                    "final_std": float(np.std(finals)) if finals else math.nan,
                    "final_best": float(np.max(finals)) if finals else math.nan,
                    "random_return": rand,
                    "norm_mean": norm(float(np.mean(finals))) if finals else math.nan,
                    "norm_best": norm(float(np.max(finals))) if finals else math.nan,
                }
            )
    return rows


def _cpu(entry: dict) -> str:
    """A provenance entry's CPU with torch's instruction set where it was recorded ("AMD EPYC
    (AVX512)"); entries from before that field name the model only."""
    cap = entry.get("cpu_capability")
    return f"{entry['cpu']} ({cap})" if cap else entry["cpu"]


def provenance_notes(table: dict[str, dict[str, list[Run]]]) -> list[str]:
    """One line for each task's group whose runs trained on more than one commit or CPU, with
    uncommitted changes, or without a provenance.json (runs from before it was written)."""
    from ddpg_cli.runs import read_provenance

    notes = []
    for task in sorted(table):
        for group in _order(list(table[task])):
            runs = table[task][group]
            entries = [read_provenance(r.path) for r in runs]
            commits = sorted({(e["commit"] or "no git")[:7] for es in entries for e in es})
            cpus = sorted({_cpu(e) for es in entries for e in es})
            dirty = sum(any(e.get("dirty") for e in es) for es in entries)
            unknown = sum(not es for es in entries)
            parts = []
            if len(commits) > 1:
                parts.append(f"{len(commits)} commits ({', '.join(commits)})")
            if len(cpus) > 1:
                parts.append(f"{len(cpus)} CPUs ({', '.join(cpus)})")
            if dirty:
                parts.append(f"{dirty} of {len(runs)} runs with uncommitted changes")
            if unknown and unknown < len(runs):
                parts.append(f"{unknown} of {len(runs)} runs record no provenance")
            if parts:
                notes.append(f"{task} / {group}: " + "; ".join(parts))
    return notes


def _f(x: float, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def write_scores(rows: list[dict], out_dir: Path, notes: list[str] | None = None) -> None:
    with (out_dir / "scores.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "| task | group | runs | frames | final return mean ± std | best | "
        "normalised mean | normalised best |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['group']} | {r['status']} | "
            f"{r['frames']} | {_f(r['final_mean'], 1)} ± {_f(r['final_std'], 1)} | "
            f"{_f(r['final_best'], 1)} | {_f(r['norm_mean'])} | {_f(r['norm_best'])} |"
        )
    lines.append("")
    lines.append(
        "Normalised: (R - R_random) / (R_max - R_random), R = final eval return, "
        "R_max = 1000 (dm_control), 0 (Pendulum-v1); R_random from uniform random "
        "actions."
    )
    if notes:
        lines += ["", "Provenance (each run's provenance.json): mixed groups, runs left out:", ""]
        lines += [f"- {note}" for note in notes]
    (out_dir / "scores.md").write_text("\n".join(lines) + "\n")


def _normalised_finals(runs: list[Run], rand: float) -> list[float]:
    norm = normaliser(runs[0].config.env, rand)
    return [norm(r.final_eval) for r in runs if r.final_eval is not None] if norm else []


def normalised_scores(table, randoms: dict[str, float]) -> dict[str, dict[str, list[float]]]:
    """group -> task -> the normalised final score of each of its runs."""
    norm: dict[str, dict[str, list[float]]] = defaultdict(dict)
    for task in sorted(table):
        for group in _order(list(table[task])):
            runs = table[task][group]
            env = runs[0].config.env
            scores = _normalised_finals(runs, randoms[task + f":{env.action_repeat}"])
            if scores:
                norm[group][task] = scores
    return norm


def group_scores(norm: dict[str, dict[str, list[float]]]) -> dict[str, tuple[list[str], np.ndarray]]:
    """group -> (its tasks, the (runs, tasks) matrix of its normalised scores): the tasks with
    enough runs while any has them (stats.sampled), each cut to the fewest runs of those."""
    from ddpg_cli import stats

    out = {}
    for group in _order(list(norm)):
        tasks = stats.sampled({t: len(norm[group][t]) for t in sorted(norm[group])})
        out[group] = (tasks, stats.complete([norm[group][t] for t in tasks]))
    return out


def statistics_rows(
    table, norm: dict[str, dict[str, list[float]]], pairs: list[tuple[str, str]], reps: int = 2000
) -> dict[str, list[dict]]:
    """rliable's IQM with stratified-bootstrap 95% intervals: of the final return per task
    and group, of the normalised final score per group across its tasks, and P(A > B) of
    normalised final scores for each pair of groups, over the tasks both have and on each."""
    from ddpg_cli import stats

    per_task: list[dict] = []
    for task in sorted(table):
        for group in _order(list(table[task])):
            finals = [r.final_eval for r in table[task][group] if r.final_eval is not None]
            if not finals:
                continue
            point, low, high = stats.iqm_ci(stats.complete([finals]), reps=reps)
            per_task.append(
                {"task": task, "group": group, "runs": len(finals), "iqm": point, "low": low, "high": high}
            )
    overall = []
    for group, (tasks, matrix) in group_scores(norm).items():
        point, low, high = stats.iqm_ci(matrix, reps=reps)
        overall.append(
            {
                "group": group,
                "tasks": ", ".join(tasks),
                "runs": matrix.shape[0],
                "iqm": point,
                "low": low,
                "high": high,
            }
        )
    improvement = []
    for a, b in pairs:
        common = sorted(set(norm.get(a, {})) & set(norm.get(b, {})))
        if not common:
            continue
        # over the tasks both have ("over": "all"; those with enough runs, stats.sampled), then,
        # where that is more than one, on each ("over": "task"), so readers of stats.json need
        # not parse the task list
        every = stats.sampled({t: min(len(norm[a][t]), len(norm[b][t])) for t in common})
        each = [("task", [t]) for t in common] if len(common) > 1 else []
        for over, tasks in [("all", every)] + each:
            x = stats.complete([norm[a][t] for t in tasks])
            y = stats.complete([norm[b][t] for t in tasks])
            point, low, high = stats.improvement_ci(x, y, reps=reps)
            improvement.append(
                {
                    "a": a,
                    "b": b,
                    "over": over,
                    "tasks": ", ".join(tasks),
                    "p": point,
                    "low": low,
                    "high": high,
                }
            )
    return {"per_task": per_task, "overall": overall, "improvement": improvement}


def draw_profiles(norm: dict[str, dict[str, list[float]]], out: Path) -> bool:
    """profile.png: rliable performance profiles of each group's normalised final scores
    (group_scores: its tasks with enough runs); False when no group has a score."""
    from ddpg_cli import stats

    scores = {g: m for g, (_, m) in group_scores(norm).items() if m.size}
    if not scores:
        return False
    stats.draw_profiles(scores, out)
    return True


def thin_intervals(result: dict[str, list[dict]], least: int = MIN_RUNS) -> list[str]:
    """The rows of stats.md whose bootstrap rests on fewer than `least` runs (per task, or
    per task across a group's tasks): resampling one or two runs per task gives an interval
    that says next to nothing (docs/results/td3_penalty_size had P = 0.67 [0.67, 0.67])."""
    thin = [f"{r['task']} / {r['group']} ({r['runs']})" for r in result["per_task"] if r["runs"] < least]
    thin += [
        f"{r['group']} across {r['tasks']} ({r['runs']} per task)"
        for r in result["overall"]
        if 0 < r["runs"] < least
    ]
    return thin


def write_statistics(result: dict[str, list[dict]], out_dir: Path, thin: list[str]) -> None:
    """stats.md and stats.json; `thin`: thin_intervals(result), named under the tables."""
    lines = [
        "# Aggregate statistics (final evaluations; rliable, 95% stratified bootstrap "
        "intervals, 2000 resamples)",
        "",
        "## IQM of the normalised final score, across each group's tasks",
        "",
        "| group | tasks | runs per task | IQM | 95% CI |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['group']} | {r['tasks']} | {r['runs']} | {_f(r['iqm'])} | [{_f(r['low'])}, {_f(r['high'])}] |"
        for r in result["overall"]
    ]
    lines += [
        "",
        "## IQM of the final return, per task",
        "",
        "| task | group | runs | IQM | 95% CI |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['task']} | {r['group']} | {r['runs']} | {_f(r['iqm'], 1)} | "
        f"[{_f(r['low'], 1)}, {_f(r['high'], 1)}] |"
        for r in result["per_task"]
    ]
    if result["improvement"]:
        lines += [
            "",
            "## Probability of improvement: P(a run of A ends above a run of B), "
            "averaged over the tasks both have, then on each task",
            "",
            "| A | B | tasks | P(A > B) | 95% CI |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['a']} | {r['b']} | {r['tasks']} | {_f(r['p'], 2)} | "
            f"[{_f(r['low'], 2)}, {_f(r['high'], 2)}] |"
            for r in result["improvement"]
        ]
    lines += [
        "",
        "IQM: mean of the middle 50% of the scores. Normalised score: "
        "(R - R_random) / (R_max - R_random), as in scores.md. Across tasks: the tasks with "
        f"{MIN_RUNS} or more runs while any has them (named in the rows), each cut to the fewest "
        "runs of those (the bootstrap needs a full matrix). "
        "profile.png: the fraction of runs above each normalised score.",
    ]
    if thin:
        lines += ["", f"Fewer than 3 runs, so no interval worth reading: {'; '.join(thin)}."]
    (out_dir / "stats.md").write_text("\n".join(lines) + "\n")
    (out_dir / "stats.json").write_text(json.dumps(result, indent=1) + "\n")


def parse_pairs(text: str | None, groups: set[str]) -> list[tuple[str, str]]:
    """`A:B,C:D` -> [(A, B), (C, D)]; None: the paper's pairs among `groups`. Groups of
    several keys (group_by=k1,k2) have commas in their names: such pairs are separated by
    `;` (`A:B;C:D`), and one pair alone needs no separator."""
    if not text:
        return [(a, b) for a, b in PAPER_PAIRS if a in groups and b in groups]
    text = str(text).strip()
    a, sep, b = text.partition(":")
    if sep and a.strip() in groups and b.strip() in groups:
        return [(a.strip(), b.strip())]
    pairs = []
    for item in text.split(";" if ";" in text else ","):
        a, sep, b = item.strip().partition(":")
        if not sep or a not in groups or b not in groups:
            raise UserError(
                f"compare: '{item.strip()}' is not A:B of two groups (pairs of groups with commas "
                f"in their names are separated by ';'); groups here: {' | '.join(sorted(groups))}"
            )
        pairs.append((a, b))
    return pairs


def print_scores(rows: list[dict]) -> None:
    table = Table(title="final eval return over seeds; normalised: random 0, max 1")
    for col in ("task", "group", "runs", "final mean ± std", "best final", "norm", "norm best final"):
        table.add_column(col, no_wrap=col in ("task", "group", "final mean ± std"))
    for r in rows:
        table.add_row(
            r["task"],
            r["group"],
            r["status"],
            f"{_f(r['final_mean'], 1)} ± {_f(r['final_std'], 1)}",
            _f(r["final_best"], 1),
            _f(r["norm_mean"], 2),
            _f(r["norm_best"], 2),
        )
    print_table(table)


def figure_title(root: Path, keys: list[str], title: str | None = None) -> str:
    """The figure's title: `title`, or else the sweep directory's own name (`ddpg plot .`
    names the folder it was run in, not an empty string), and the grouping keys."""
    return f"{title or root.resolve().name}: grouped by {','.join(keys)}"


def without_replay_lost(runs: list[Run], keep: bool) -> tuple[list[Run], list[str]]:
    """The runs to plot, and a line for each whose resume restored less replay than it had
    (provenance.json's replay_lost: not the run its command gives): left out unless `keep`."""
    lines, kept = [], []
    for run in runs:
        lost = replay_lost_at(run.path)
        if lost:
            at = ", ".join(f"{f:,}" for f in lost)
            lines.append(f"{run.path} (resumed at frame {at} with less replay than it had)")
        if keep or not lost:
            kept.append(run)
    return kept, lines


def plotted_runs(root: Path, keys: list[str], keep_replay_lost: bool) -> tuple[list[Run], list[str]]:
    """The runs under root that `ddpg plot` reads, each put-aside run said in one line: those
    that never started are skipped; those resumed with less replay than they had are left out
    unless kept. Refused (one line): a grouping key no run has, or nothing left to plot.
    Returns the runs and the replay-lost lines (for scores.md)."""
    from ddpg_cli.errors import UserError

    found, never = started(find_runs(root))
    if never:
        console.print(f"[yellow]note:[/] {skipped_line(never, root)}")
    if not found:
        raise UserError(f"no run under {root} has logged anything yet")
    check_keys(found, keys, "group_by")
    runs, lost = without_replay_lost(found, keep_replay_lost)
    what = "kept (keep_replay_lost=true)" if keep_replay_lost else "left out"
    for line in lost:
        console.print(f"[yellow]note:[/] {what}: {line}; keep_replay_lost=true keeps such runs")
    if not runs:
        raise UserError(
            f"every run under {root} was resumed without its replay; keep_replay_lost=true plots them"
        )
    return runs, [f"{what}, resumed with less replay than it had: {line}" for line in lost]


def plot(cfg) -> float:
    check_choice("band", cfg.band, ("std", "minmax"))
    pooled = int(cfg.pooled_min_runs)
    if pooled < 2:
        raise UserError(
            f"pooled_min_runs={pooled}: at least 2 (with 1 run a task every bootstrap resample "
            "is the runs themselves)"
        )
    root = Path(cfg.dir)
    keys = [k.strip() for k in str(cfg.group_by).split(",") if k.strip()]
    runs, lost = plotted_runs(root, keys, bool(cfg.keep_replay_lost))
    out_dir = Path(cfg.out) if cfg.out else root
    out_dir.mkdir(parents=True, exist_ok=True)
    table: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        table[run.task][group_key(run, keys)].append(run)
    randoms = random_returns(runs, out_dir / "random_returns.json", int(cfg.random_episodes))
    png = out_dir / "plot.png"
    draw(table, png, str(cfg.band), figure_title(root, keys, cfg.title), randoms)
    rows = score_rows(table, randoms)
    notes = provenance_notes(table)
    write_scores(rows, out_dir, notes + lost)
    print_scores(rows)
    for note in notes:
        console.print(f"[yellow]note:[/] mixed provenance: {note}")
    groups = {g for task in table.values() for g in task}
    pairs = parse_pairs(cfg.compare, groups)
    wrote = [png, out_dir / "scores.md", out_dir / "scores.csv"]
    from ddpg_cli import stats

    absent = stats.missing()
    if absent:
        console.print(f"[yellow]note:[/] no stats.md or profile.png: {absent}")
    else:
        norm = normalised_scores(table, randoms)
        result = statistics_rows(table, norm, pairs)
        thin = thin_intervals(result)
        write_statistics(result, out_dir, thin)
        if thin:
            console.print(f"[yellow]note:[/] fewer than 3 runs behind these intervals: {'; '.join(thin)}")
        wrote.append(out_dir / "stats.md")
        if draw_profiles(norm, out_dir / "profile.png"):
            wrote.append(out_dir / "profile.png")
        if keys == ["variant"] and table1.applies(groups):
            with console.status(
                "Table 1 and the claims' verdicts (bootstrap intervals, each task left out in turn)"
            ):
                wrote += table1.write(table, randoms, out_dir, pooled_min_runs=pooled)
    wrote += fig3.write(table, out_dir)
    console.print(f"wrote {', '.join(str(p) for p in wrote)}")
    return float(len(runs))
