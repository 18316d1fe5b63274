"""Sample efficiency of a preset against published state-SAC scores at 100k frames.

    .venv/bin/python bench/learning.py                       # preset=tuned, 4 tasks x 5 seeds
    .venv/bin/python bench/learning.py --tasks cartpole_swingup --seeds 3 --steps 50000

Runs `ddpg train -m preset=<preset> env=<tasks> seed=0..N-1` with joblib (`--jobs` at a time),
then `ddpg plot` on the sweep, and prints and writes a table of each task's median final
eval return (deterministic, `--episodes` episodes, dm_control state observations) against its
reference. Results go to `--out` (docs/results/learning/ by default): results.json, table.md,
plot.png, scores.md, and each run's metrics.csv / config under runs/.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

from machine import cpu_model

from ddpg_cli.runs import export_runs

ROOT = Path(__file__).resolve().parent.parent
# state SAC at 100k environment steps (CURL, Laskin et al. 2020, Table 1)
REFERENCE = {
    "cartpole_swingup": 835,
    "reacher_easy": 746,
    "cheetah_run": 616,
    "walker_walk": 891,
    "finger_spin": 811,
    "ball_in_cup_catch": 746,
}

# issue 13's targets: median final eval at 100k frames, state observations
TARGETS = {"cartpole_swingup": 835, "reacher_easy": 750, "cheetah_run": 450, "walker_walk": 700}


def ddpg(*args: str) -> list[str]:
    return [str(Path(sys.executable).parent / "ddpg"), *args]


def final_evals(sweep: Path) -> dict[str, list[float]]:
    """Task -> the last eval return of each finished run."""
    from ddpg_cli.runs import find_runs

    out: dict[str, list[float]] = {}
    for run in find_runs(sweep):
        task = run.task_overrides().get("env")
        if task is not None and run.final_eval is not None:
            out.setdefault(task, []).append(run.final_eval)
    return out


def versions() -> dict[str, str]:
    from importlib.metadata import version

    return {p: version(p) for p in ("ddpg", "torch", "dm-control", "mujoco", "gymnasium", "hydra-core")} | {
        "python": sys.version.split()[0]
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="tuned")
    parser.add_argument("--tasks", default="cartpole_swingup,reacher_easy,cheetah_run,walker_walk")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "learning")
    parser.add_argument(
        "--sweep-dir", type=Path, default=None, help="reuse a finished sweep instead of training"
    )
    parser.add_argument("overrides", nargs="*", help="extra ddpg train overrides")
    args = parser.parse_args()
    tasks = args.tasks.split(",")
    sweep = args.sweep_dir or (
        ROOT / "outputs" / "multirun" / "learning" / time.strftime("%Y-%m-%d_%H-%M-%S")
    )
    command = [
        "train",
        "-m",
        f"preset={args.preset}",
        f"env={','.join(tasks)}",
        f"seed={','.join(str(s) for s in range(args.seeds))}",
        f"train.frames={args.steps}",
        f"eval.every={args.eval_every}",
        f"eval.episodes={args.episodes}",
        f"checkpoint.every={args.steps}",
        "logger.progress=false",
        "logger.tensorboard=false",
        "hydra/launcher=joblib",
        f"hydra.launcher.n_jobs={args.jobs}",
        f"hydra.sweep.dir={sweep}",
        *args.overrides,
    ]
    t0 = time.perf_counter()
    if args.sweep_dir is None:
        print("running: ddpg", " ".join(command), flush=True)
        subprocess.run(ddpg(*command), check=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    finals = final_evals(sweep)

    args.out.mkdir(parents=True, exist_ok=True)
    subprocess.run(ddpg("plot", str(sweep), f"out={args.out}", "group_by=preset"), check=True, cwd=ROOT)
    rows = []
    for task in tasks:
        got = finals.get(task, [])
        med = statistics.median(got) if got else float("nan")
        ref = REFERENCE.get(task)
        rows.append(
            {
                "task": task,
                "runs": len(got),
                "median": med,
                "returns": got,
                "reference": ref,
                "target": TARGETS.get(task),
                "met": bool(got) and TARGETS.get(task) is not None and med >= TARGETS[task],
            }
        )
    lines = [
        "| task | frames | runs | median final eval | runs' finals | target | target met | state SAC @100k |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        finals_txt = ", ".join(f"{v:.0f}" for v in r["returns"])
        lines.append(
            f"| {r['task']} | {args.steps:,} | {r['runs']} | {r['median']:.1f} | "
            f"{finals_txt} | {r['target']} | {'yes' if r['met'] else 'no'} | {r['reference']} |"
        )
    table = "\n".join(lines)
    print(table)
    (args.out / "table.md").write_text(table + "\n")
    (args.out / "results.json").write_text(
        json.dumps(
            {
                "command": "ddpg " + " ".join(command),
                "preset": args.preset,
                "steps": args.steps,
                "seeds": args.seeds,
                "episodes": args.episodes,
                "wall_time_s": wall,
                "date": date.today().isoformat(),
                "versions": versions(),
                # the machine that trained; a reused sweep's runs may come from several
                "cpu": cpu_model() if args.sweep_dir is None else None,
                "rows": rows,
            },
            indent=2,
        )
        + "\n"
    )
    runs = args.out / "runs"
    shutil.rmtree(runs, ignore_errors=True)
    export_runs(sorted(p for p in sweep.iterdir() if (p / "metrics.csv").exists()), runs)
    print(f"wall time {wall:.0f} s; wrote {args.out}")


if __name__ == "__main__":
    main()
