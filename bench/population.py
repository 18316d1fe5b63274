"""Total frames/s of `population.size=K` against K=1 (a plain run), on one core.

    .venv/bin/python bench/population.py [--pairs 3] [--k 5] [--tasks pendulum cartpole_balance]
        [--no-bf16] [--out FILE]

The paper's settings (preset=paper, variant=target_bn: batch norm, target networks, 400-300
networks, batch 64, one update per agent step), one torch thread, `taskset` to one core when
available. Each pair runs a plain `ddpg train` and then a population of K in fresh
processes, alternating, so both see the same machine. Frames/s is measured from metrics.csv
over the same window of frames in both (from the end of the first episode after warm-up to
the end of the run: start-up, warm-up and the final evaluation are outside it), and a
population's is K times its members' (they step in lockstep). Where the CPU has bf16
matrix units, each pair also runs the population at agent.precision=bf16 (not the paper's
setting; its ratio is against the same fp32 plain run). Writes
bench/results/population.json and prints the table with the ratios (population / plain).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "population.json"
TASKS = {  # frames per episode, frames to run, warm-up frames
    "pendulum": (200, 5000, 1000),
    "cartpole_balance": (1000, 12000, 3000),
}


def run(task: str, k: int, tmp: Path, overrides: tuple[str, ...] = (), timing=TASKS) -> float:
    """Frames/s of one `ddpg train` (a population when k > 1) over the measured window."""
    episode, frames, warmup = timing[task]
    run_dir = tmp / f"{task}-k{k}-{len(list(tmp.iterdir()))}"
    cmd = [
        str(Path(sys.executable).parent / "ddpg"),
        "train",
        f"env={task}",
        f"train.frames={frames}",
        f"agent.warmup_frames={warmup}",
        "threads=1",
        "device=cpu",
        f"eval.every={10 * frames}",
        "eval.episodes=1",
        f"checkpoint.every={10 * frames}",
        "checkpoint.buffer=false",
        "logger.progress=false",
        "logger.tensorboard=false",
        f"hydra.run.dir={run_dir}",
        *([f"population.size={k}"] if k > 1 else []),
        *overrides,
    ]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "0", *cmd]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
    metrics = (run_dir / "seed=0" if k > 1 else run_dir) / "metrics.csv"
    rows = [r for r in csv.DictReader(metrics.open()) if r["kind"] == "train"]
    start = next(r for r in rows if int(r["frame"]) >= warmup + episode)
    end = rows[-1]
    seconds = float(end["wall_time"]) - float(start["wall_time"])
    return k * (int(end["frame"]) - int(start["frame"])) / seconds


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--no-bf16", action="store_true", help="skip the bf16 population")
    parser.add_argument("--out", type=Path, default=RESULTS, help="where the JSON goes")
    args = parser.parse_args()
    from ddpg_cli.agent.update import bf16_units

    units = bf16_units()
    bf16 = not args.no_bf16 and units is not None
    out: dict = {
        "machine": {"cpu": cpu_model(), "python": platform.python_version()},
        "k": args.k,
        "pairs": args.pairs,
        "rows": {},
    }
    import torch

    out["machine"]["torch"] = torch.__version__
    print(f"CPU: {out['machine']['cpu']}; torch {torch.__version__}; one thread; K={args.k}")
    out["bf16_units"] = units
    head = f"| task | plain frames/s | population of {args.k}, total frames/s | ratio |"
    print(head + (" bf16 population, total frames/s | ratio |" if bf16 else ""))
    print("|---|---|---|---|" + ("---|---|" if bf16 else ""))
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for task in args.tasks:
            plain, pop, pop16 = [], [], []
            for _ in range(args.pairs):
                plain.append(run(task, 1, tmp))
                pop.append(run(task, args.k, tmp))
                if bf16:
                    pop16.append(run(task, args.k, tmp, ("agent.precision=bf16",)))
            row: dict = {"plain_fps": plain}
            line = f"| {task} | {statistics.median(plain):.0f} |"
            for name, fps in (("", pop), ("bf16_", pop16)):
                if not fps:
                    continue
                ratios = [p / s for p, s in zip(fps, plain, strict=True)]
                row |= {
                    f"population_{name}fps": fps,
                    f"{name}ratios": ratios,
                    f"{name}median_ratio": statistics.median(ratios),
                }
                pairs = ", ".join(f"{r:.2f}" for r in ratios)
                line += f" {statistics.median(fps):.0f} | {statistics.median(ratios):.2f}x (pairs: {pairs}) |"
            out["rows"][task] = row
            print(line)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
