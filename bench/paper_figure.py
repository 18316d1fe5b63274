"""The small paper figure as committed: runs, `ddpg plot`, Table 1 beside the paper's, verdicts.

    .venv/bin/python bench/paper_figure.py --out docs/results/paper_variants_small \\
        --runs outputs/multirun/paper_variants_small/<date>/*/  [--pixel-frames 25000]

Copies each run's config and metrics (never checkpoints) into OUT/runs, runs `ddpg plot` on
them (plot.png, scores.md, stats.md), then writes OUT/table1.md and OUT/verdicts.md:

- Table 1 form: the IQM of each variant's normalised final score per task, with its 95%
  stratified-bootstrap interval, beside the paper's Table 1 value for the task it stands for
  (the paper normalises against a planner, this project against the task's maximum return);
- the paper's three claims as probabilities of improvement with intervals: (a) target
  networks beat none (target_bn over dpg_bn, target over dpg), (b) batch norm helps (target_bn
  over target, dpg_bn over dpg), (c) pixels reach a fraction of low-dim: the pixel runs' and
  target_bn's normalised scores at the same frame count (`--pixel-frames`): it holds when
  the pixel runs' IQM interval lies above the random level (0), and P(target_bn > pixels)
  says whether low-dim is better.

A claim holds when the whole interval of P(A > B) lies above 0.5, fails when it lies below,
and is not shown otherwise.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ddpg_cli import stats  # noqa: E402
from ddpg_cli.plot import max_return, random_returns  # noqa: E402
from ddpg_cli.runs import export_runs, find_runs  # noqa: E402

# The paper's Table 1 (normalised: random 0, planner 1): lowd = DDPG, cntrl = no target
# network with batch norm, pix = DDPG from pixels.
PAPER = {
    "cartpole-balance": ("cartpole balance", 0.951, -0.468, 0.335),
    "cartpole-swingup": ("cartpole swing-up", 0.844, 0.244, 0.482),
    "Pendulum-v1": ("pendulum (the paper's own MuJoCo swing-up task)", 0.946, 0.099, 0.663),
    "pendulum-swingup": ("pendulum", 0.946, 0.099, 0.663),
}
CLAIMS = [
    ("a", "target networks beat none", [("target_bn", "dpg_bn"), ("target", "dpg")]),
    ("b", "batch norm helps", [("target_bn", "target"), ("dpg_bn", "dpg")]),
]


def verdict(low: float, high: float) -> str:
    if low > 0.5:
        return "holds"
    if high < 0.5:
        return "does NOT hold (the reverse is shown)"
    return "not shown (the interval includes 0.5)"


def score_at(run, frame: int) -> float | None:
    values = [v for s, v in run.evals if s == frame]
    return values[0] if values else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "paper_variants_small")
    parser.add_argument("--pixel-frames", type=int, default=25_000)
    args = parser.parse_args()

    dest = args.out / "runs"
    shutil.rmtree(dest, ignore_errors=True)
    export_runs(sorted(args.runs), dest)
    ddpg = str(Path(sys.executable).parent / "ddpg")
    subprocess.run([ddpg, "plot", str(dest), f"out={args.out}"], check=True, cwd=ROOT)
    result = json.loads((args.out / "stats.json").read_text())
    runs = find_runs(dest)
    # the random baselines `ddpg plot` just measured and cached, keyed as plot keys them
    randoms = random_returns(runs, args.out / "random_returns.json", episodes=10)
    by = {}
    for run in runs:
        by.setdefault((run.task, run.value("variant")), []).append(run)

    def normalised(run, value: float) -> float:
        env = run.config.env
        rand = randoms[f"{run.task}:{env.action_repeat}"]
        return (value - rand) / (max_return(env) - rand)

    lines = [
        "| task | ours: target_bn (DDPG) | paper lowd | ours: dpg_bn (no target, BN) | "
        "paper cntrl | ours: pixels | paper pix | frames (low-dim / pixels) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in sorted({t for t, _ in by}):
        name, lowd, cntrl, pix = PAPER.get(task, (task, np.nan, np.nan, np.nan))
        cells, frames = [], []
        for variant in ("target_bn", "dpg_bn", "pixels"):
            group = by.get((task, variant), [])
            scores = [normalised(r, r.final_eval) for r in group if r.final_eval is not None]
            if not scores:
                cells.append("-")
                frames.append("-")
                continue
            point, low, high = stats.iqm_ci(stats.complete([scores]))
            cells.append(f"{point:.2f} [{low:.2f}, {high:.2f}] (n={len(scores)})")
            frames.append(f"{max(r.evals[-1][0] for r in group):,}")
        lines.append(
            f"| {task} (paper: {name}) | {cells[0]} | {lowd} | {cells[1]} | {cntrl} | "
            f"{cells[2]} | {pix} | {frames[0]} / {frames[2]} |"
        )
    table = "\n".join(lines)

    out = [
        "## Verdicts on the paper's claims",
        "",
        "P(A > B): the probability that a run of A ends above a run of B (final normalised "
        "score), averaged over the tasks both have; 95% stratified bootstrap interval.",
        "",
        "| claim | A | B | tasks | P(A > B) | 95% CI | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    found = {(r["a"], r["b"]): r for r in result["improvement"]}
    for key, text, pairs in CLAIMS:
        for a, b in pairs:
            if (a, b) not in found:
                continue
            r = found[(a, b)]
            out.append(
                f"| ({key}) {text} | {a} | {b} | {r['tasks']} | {r['p']:.2f} | "
                f"[{r['low']:.2f}, {r['high']:.2f}] | {verdict(r['low'], r['high'])} |"
            )
            for task in r["tasks"].split(", "):  # and task by task
                xs = [normalised(x, x.final_eval) for x in by.get((task, a), [])]
                ys = [normalised(y, y.final_eval) for y in by.get((task, b), [])]
                p, lo, hi = stats.improvement_ci(stats.complete([xs]), stats.complete([ys]))
                out.append(
                    f"| ({key}) on {task} alone | {a} | {b} | {task} | {p:.2f} | "
                    f"[{lo:.2f}, {hi:.2f}] | {verdict(lo, hi)} |"
                )
    pix_tasks = sorted({t for t, v in by if v == "pixels"})
    for task in pix_tasks:
        f = args.pixel_frames
        px = [normalised(r, v) for r in by[(task, "pixels")] if (v := score_at(r, f)) is not None]
        ld = [normalised(r, v) for r in by.get((task, "target_bn"), []) if (v := score_at(r, f)) is not None]
        if not px or not ld:
            continue
        p, lo, hi = stats.improvement_ci(stats.complete([ld]), stats.complete([px]))
        ild = stats.iqm(stats.complete([ld]))
        ipx, px_lo, px_hi = stats.iqm_ci(stats.complete([px]))
        # a fraction of low-dim needs pixels above the random level (0) first
        reach = (
            f"holds: pixels above random, {ipx / ild:.2f} of low-dim's IQM"
            if px_lo > 0 and ild > 0
            else "not shown: pixels have not left the random level"
        )
        out.append(
            f"| (c) pixels reach a fraction of low-dim, at {f:,} frames | target_bn | "
            f"pixels | {task} | {p:.2f} | [{lo:.2f}, {hi:.2f}] | {reach} (pixels' IQM "
            f"{ipx:.2f} [{px_lo:.2f}, {px_hi:.2f}], low-dim's {ild:.2f}); low-dim better: "
            f"{verdict(lo, hi)} |"
        )
    text = (
        "## Table 1 form (normalised final score: IQM over seeds, 95% stratified bootstrap "
        "interval)\n\n" + table + "\n\nOurs: (R - R_random) / (R_max - R_random), R_max = "
        "1000 for dm_control and 0 for Pendulum-v1; the paper's: random 0, planner 1. "
        "Pendulum-v1 stands in for the paper's own pendulum task.\n\n" + "\n".join(out) + "\n"
    )
    (args.out / "table1.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
