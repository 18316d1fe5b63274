"""Issue 31's report: a frozen preset against preset=td3 on the reported seeds, from their runs.

    .venv/bin/python bench/sample_efficiency.py --new <preset> --base td3 \\
        --runs <the sweep dirs of +experiment=sample_efficiency_report, both presets> \\
        --out docs/results/learning/reported

Copies each run's config, metrics and status (never checkpoints) into
OUT/runs/<preset>/<task>_s<seed> (runs already there are kept: batches from several
sessions accumulate), runs `ddpg plot OUT/runs out=OUT group_by=preset compare=NEW:BASE`,
and writes OUT/table.md and OUT/results.json: per task, each preset's final evaluation by
seed and their median on the seeds both have, the target (issue 31's on the four
development tasks; preset=td3's median on the same seeds on a held-out task), whether it is
met, and P(NEW > BASE) on the task with its interval (from the plot's stats.json); per run,
its wall time, frames and the CPU it trained on. Runs on seeds below 100 are refused: those
are the development seeds, which every choice was made on.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

from machine import run_provenance, versions

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ddpg_cli.runs import Run, export_runs, find_runs  # noqa: E402
from ddpg_cli.stats import MIN_RUNS  # noqa: E402

# issue 31's targets: median final evaluation at 100k frames on the reported seeds (SimbaV2's level)
TARGETS = {"cartpole_swingup": 863, "reacher_easy": 950, "cheetah_run": 650, "walker_walk": 930}
FIRST_REPORTED_SEED = 100


def _task(run: Run) -> str:
    return run.task_overrides().get("env", run.task)


def collect(roots: list[Path], dest: Path) -> None:
    """Export every finished run under roots to dest/<preset>/<task>_s<seed>."""
    for root in roots:
        for run in find_runs(root):
            if run.status != "done":
                print(f"not finished, left out: {run.path} ({run.status})")
                continue
            seed = int(run.config.seed)
            if seed < FIRST_REPORTED_SEED:
                raise SystemExit(
                    f"{run.path}: seed {seed} is a development seed (0-{FIRST_REPORTED_SEED - 1}); "
                    "only reported seeds go in this report"
                )
            name = f"{_task(run)}_s{seed}"
            export_runs([run.path], dest / str(run.value("preset")), names=[name])


def rows(runs: list[Run], new: str, base: str, improvement: dict[str, dict]) -> list[dict]:
    finals: dict[str, dict[str, dict[int, float]]] = {}
    env_id: dict[str, str] = {}  # the plot's (and stats.json's) name for a task: its env.id
    for run in runs:
        if run.status == "done" and run.final_eval is not None:
            task = _task(run)
            env_id[task] = run.task
            finals.setdefault(task, {}).setdefault(str(run.value("preset")), {})[int(run.config.seed)] = (
                run.final_eval
            )
    out = []
    for task in sorted(finals, key=lambda t: (t not in TARGETS, t)):
        by_preset = finals[task]
        seeds = sorted(set(by_preset.get(new, {})) & set(by_preset.get(base, {})))
        med = {p: statistics.median(by_preset[p][s] for s in seeds) if seeds else None for p in (new, base)}
        target = TARGETS.get(task, med[base])
        p = improvement.get(env_id[task])
        out.append(
            {
                "task": task,
                "held_out": task not in TARGETS,
                "seeds": seeds,
                "finals": {
                    pr: {s: round(v, 1) for s, v in sorted(by_preset.get(pr, {}).items())}
                    for pr in (new, base)
                },
                "median": med,
                "target": target,
                "met": None if med[new] is None or target is None else med[new] >= target,
                "p_new_over_base": p,
            }
        )
    return out


def table(rows_: list[dict], new: str, base: str) -> str:
    lines = [
        f"| task | seeds | {new}: finals | median | preset={base}: finals | median | target | met | "
        f"P({new} > {base}) [95% CI] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows_:
        seeds = r["seeds"]
        cells = [", ".join(f"{r['finals'][p][s]:.0f}" for s in seeds) for p in (new, base)]
        med = {p: "-" if r["median"][p] is None else f"{r['median'][p]:.0f}" for p in (new, base)}
        target = "-" if r["target"] is None else f"{r['target']:.0f}"
        if r["held_out"]:
            target += f" (held out: preset={base})"
        met = "-" if r["met"] is None else ("**yes**" if r["met"] else "**no**")
        p = r["p_new_over_base"]
        ptxt = "-" if p is None else f"{p['p']:.2f} [{p['low']:.2f}, {p['high']:.2f}]"
        seed_txt = f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else ", ".join(map(str, seeds)) or "-"
        lines.append(
            f"| {r['task']} | {seed_txt} | {cells[0]} | {med[new]} | {cells[1]} | {med[base]} | {target} | "
            f"{met} | {ptxt} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, required=True)
    parser.add_argument("--new", required=True, help="the frozen preset's name (preset=<new>)")
    parser.add_argument("--base", default="td3")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--title", default=None)
    args = parser.parse_args()
    dest = args.out / "runs"
    collect(args.runs, dest)
    title = args.title or f"preset={args.new} against preset={args.base}, reported seeds"
    ddpg = str(Path(sys.executable).parent / "ddpg")
    subprocess.run(
        [
            ddpg,
            "plot",
            str(dest),
            f"out={args.out}",
            "group_by=preset",
            f"compare={args.new}:{args.base}",
            f"title='{title}'",
        ],
        check=True,
        cwd=ROOT,
    )
    stats = json.loads((args.out / "stats.json").read_text())
    pairs = [r for r in stats["improvement"] if (r["a"], r["b"]) == (args.new, args.base)]
    overall = [r for r in pairs if r["over"] == "all"]
    # one row per task; with a single common task the row over all of them is that task's
    per_task = {r["tasks"]: r for r in pairs if r["over"] == "task" or len(pairs) == 1}
    exported = find_runs(dest)
    result = rows(exported, args.new, args.base, per_task)
    text = table(result, args.new, args.base)
    fewest = min((len(r["seeds"]) for r in result), default=0)
    if overall and fewest < MIN_RUNS:  # across tasks each keeps the fewest runs any has (stats.md)
        text += f"\n\nP({args.new} > {args.base}) over all tasks: not given while a task has {fewest} seed(s)"
        overall = []
    if overall:
        o = overall[0]
        interval = f"{o['p']:.2f} [{o['low']:.2f}, {o['high']:.2f}]"
        text += f"\n\nP({args.new} > {args.base}) over {o['tasks']}: {interval}"
    print(text)
    (args.out / "table.md").write_text(text + "\n")
    runs = {str(run.path.relative_to(dest)): run_provenance(run) for run in exported}
    (args.out / "results.json").write_text(
        json.dumps(
            {
                "new": args.new,
                "base": args.base,
                "rows": result,
                "overall": overall[0] if overall else None,
                "runs": runs,
                "exported_on": versions(),
            },
            indent=1,
        )
        + "\n"
    )
    print(f"wrote {args.out / 'table.md'}, {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
