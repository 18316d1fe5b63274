"""The paper's Fig. 3 from a sweep (`ddpg plot`): the critic's estimated Q against the return
observed on test episodes, from each run's q.csv.gz (q_estimates.py).

fig3.png: a panel per task, for one group (target_bn, DDPG, where the sweep has it): the
density of (observed return, estimated Q) over its runs' final evaluations, with the unity
line. q_estimates.md / .json: per task and group, the bias (mean Q - mean return), the bias
relative to the returns' size (over mean |return|) and Pearson's r, at the final evaluation
and over every evaluation of training. Both use the steps whose cut-off tail weight gamma^h
is at most q_estimates.TAIL_MAX (the time limit moves their return by at most that share).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ddpg_cli.q_estimates import TAIL_MAX, compare, read_rows
from ddpg_cli.runs import Run

PANEL_GROUP = "target_bn"


def run_rows(run: Run) -> tuple[list[dict], list[dict]]:
    """A run's kept rows (tail <= TAIL_MAX): at its final evaluation, and over all of them."""
    rows = [r for r in read_rows(run.path) if r["tail"] <= TAIL_MAX]
    if not rows:
        return [], []
    last = max(r["frame"] for r in rows)
    return [r for r in rows if r["frame"] == last], rows


def collect(table: dict[str, dict[str, list[Run]]]) -> dict[tuple[str, str], dict]:
    """(task, group) -> its runs' final and all kept rows, and how many runs recorded any."""
    out = {}
    for task in sorted(table):
        for group, runs in table[task].items():
            final: list[dict] = []
            every: list[dict] = []
            recorded = 0
            for run in runs:
                f, a = run_rows(run)
                recorded += bool(a)
                final += f
                every += a
            if recorded:
                out[task, group] = {"final": final, "all": every, "runs": recorded, "of": len(runs)}
    return out


def table_rows(data: dict[tuple[str, str], dict]) -> list[dict]:
    rows = []
    for (task, group), d in data.items():
        rows.append(
            {
                "task": task,
                "group": group,
                "runs": d["runs"],
                "of": d["of"],
                "final": compare(d["final"], TAIL_MAX),
                "training": compare(d["all"], TAIL_MAX),
            }
        )
    return rows


def _f(x: float, digits: int) -> str:
    return "-" if x is None or math.isnan(x) else f"{x:.{digits}f}"


def markdown(rows: list[dict]) -> list[str]:
    lines = [
        "# The critic's estimates against the observed returns (the paper's Fig. 3)",
        "",
        "| task | group | runs recorded | final eval: steps | bias | bias / mean abs return | r | "
        "training: steps | bias | bias / mean abs return | r |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = []
        for when in ("final", "training"):
            c = r[when]
            cells += [str(c["n"]), _f(c["bias"], 1), _f(c["bias_rel"], 2), _f(c["r"], 2)]
        lines.append(f"| {r['task']} | {r['group']} | {r['runs']} of {r['of']} | {' | '.join(cells)} |")
    lines += [
        "",
        "Q: the critic's Q(s_t, a_t) (the first critic; eval mode; divided by agent.reward_scale) "
        "on each test episode's sampled steps (eval.q_stride); return: the observed discounted "
        f"return from t to the episode's end. Only steps whose cut-off weight gamma^h is at most "
        f"{TAIL_MAX} (h steps left at the time limit; 0 after a termination): at gamma 0.99 and "
        "a 333-step episode, its first 35 steps. bias: mean Q - mean return (positive: the "
        "critic overestimates); r: Pearson's correlation of Q and return. final eval: each run's "
        "last evaluation; training: every evaluation, pooled.",
    ]
    return lines


def draw(data: dict[tuple[str, str], dict], out: Path) -> bool:
    """fig3.png: a panel per task of PANEL_GROUP's final evaluations (or, where a task has no
    such group, of its first group); False when no run recorded any estimate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({t for t, _ in data})
    panels = []
    for task in tasks:
        groups = sorted(g for t, g in data if t == task)
        group = PANEL_GROUP if PANEL_GROUP in groups else groups[0]
        if data[task, group]["final"]:
            panels.append((task, group))
    if not panels:
        return False
    cols = min(len(panels), 4)
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows), squeeze=False)
    for ax, (task, group) in zip(axes.flat, panels, strict=False):
        d = data[task, group]
        ret = np.array([r["ret"] for r in d["final"]])
        q = np.array([r["q"] for r in d["final"]])
        lo, hi = float(min(ret.min(), q.min())), float(max(ret.max(), q.max()))
        pad = 0.05 * (hi - lo or 1.0)
        lims = (lo - pad, hi + pad)
        ax.hexbin(ret, q, gridsize=30, extent=(*lims, *lims), cmap="Greens", mincnt=1, bins="log")
        ax.plot(lims, lims, color="black", lw=1, ls="--", label="Q = return")
        ax.set_xlim(lims)
        ax.set_ylim(lims)
        c = compare(d["final"], TAIL_MAX)
        stats = f"r {_f(c['r'], 2)}, bias {_f(c['bias'], 1)}"
        n = d["runs"]
        ax.set_title(f"{task}\n{group}, {n} run{'' if n == 1 else 's'}: {stats}", fontsize=9)
        ax.set_xlabel("observed discounted return")
        ax.set_ylabel("estimated Q")
        ax.legend(fontsize=8, loc="upper left")
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    import textwrap

    title = "the critic's estimate against the return observed (final evaluations; density)"
    fig.suptitle(textwrap.fill(title, 45 * cols), fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return True


def _strict(x):
    """NaN as null: strict JSON."""
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_strict(v) for v in x]
    return x


def write(table: dict[str, dict[str, list[Run]]], out_dir: Path) -> list[Path]:
    """fig3.png, q_estimates.md and q_estimates.json where any run recorded estimates."""
    data = collect(table)
    if not data:
        return []
    rows = table_rows(data)
    (out_dir / "q_estimates.md").write_text("\n".join(markdown(rows)) + "\n")
    (out_dir / "q_estimates.json").write_text(json.dumps(_strict(rows), indent=1) + "\n")
    wrote = [out_dir / "q_estimates.md"]
    if draw(data, out_dir / "fig3.png"):
        wrote.insert(0, out_dir / "fig3.png")
    return wrote
