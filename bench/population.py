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

    .venv/bin/python bench/population.py --breakdown [--k 5] [--pairs 3] [--out FILE]

Where a population's update time goes: one stacked update of K=1 and of K members (paper
settings, Pendulum-v1, random-action replay), each in a fresh process pinned to one core,
alternating K=1 / K (`--pairs` each, medians),
the update alone and its matrix products alone (those it calls, recorded and replayed on
fresh tensors as bench/throughput.py's limit does). What a population saves is the part of
the rest that does not grow with K: (K * rest(1) - rest(K)) / (K - 1). Writes
bench/results/population_breakdown.json.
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
BREAKDOWN = ROOT / "bench" / "results" / "population_breakdown.json"
TASKS = {  # frames per episode, frames to run, warm-up frames
    "pendulum": (200, 5000, 1000),
    "cartpole_balance": (1000, 12000, 3000),
}


def run(
    task: str, k: int, tmp: Path, overrides: tuple[str, ...] = (), timing=TASKS, source: Path | None = None
) -> float:
    """Frames/s of one `ddpg train` (a population when k > 1) over the measured window;
    `source`: the ddpg_cli of that checkout instead of the installed one (same venv)."""
    return run_timed(task, k, tmp, overrides, timing, source)[0]


def run_timed(
    task: str,
    k: int,
    tmp: Path,
    overrides: tuple[str, ...] = (),
    timing=TASKS,
    source: Path | None = None,
    core: int = 0,
) -> tuple[float, float]:
    """`run`'s frames/s over the window, and the whole process's CPU seconds (user + system,
    from wait4: what descheduling by other processes does not stretch); pinned to `core`."""
    episode, frames, warmup = timing[task]
    run_dir = tmp / f"{task}-k{k}-{len(list(tmp.iterdir()))}"
    script = (
        [str(Path(sys.executable).parent / "ddpg")]
        if source is None
        else [sys.executable, "-m", "ddpg_cli.cli"]
    )
    cmd = [
        *script,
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
        cmd = ["taskset", "-c", str(core), *cmd]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    if source is not None:  # and run from there: `python -m` puts the working directory first
        env["PYTHONPATH"] = str(source)
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, env=env, cwd=source, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        if status:
            err.seek(0)
            raise SystemExit(f"{' '.join(cmd)} failed:\n{err.read().decode()[-2000:]}")
    metrics = (run_dir / "seed=0" if k > 1 else run_dir) / "metrics.csv"
    rows = [r for r in csv.DictReader(metrics.open()) if r["kind"] == "train"]
    start = next(r for r in rows if int(r["frame"]) >= warmup + episode)
    end = rows[-1]
    seconds = float(end["wall_time"]) - float(start["wall_time"])
    return k * (int(end["frame"]) - int(start["frame"])) / seconds, usage.ru_utime + usage.ru_stime


def breakdown_worker(k: int, precision: str) -> None:
    """One stacked update of k members and its products, timed alone (median us); JSON out."""
    import numpy as np
    from hydra import compose, initialize_config_dir
    from throughput import median_us, update_products

    from ddpg_cli.agent.ddpg import STATS
    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register, typed
    from ddpg_cli.population import Population
    from ddpg_cli.train import EpisodeStats

    register()
    overrides = ["env=pendulum", f"population.size={k}", "threads=1", "device=cpu"]
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = typed(compose("train", overrides=[*overrides, f"agent.precision={precision}"]))
    with tempfile.TemporaryDirectory() as tmp:
        pop = Population(cfg, Path(tmp))
        rng = np.random.default_rng(0)
        for t in pop.members:
            t.episode_now = EpisodeStats.begin(0, len(STATS), t.device)
            obs, _ = t.collector.env.reset(seed=0)
            for _ in range(2000):
                a = rng.uniform(-1, 1, t.collector.act_dim).astype(np.float32)
                nxt, r, term, trunc, _ = t.collector.env.step(a)
                t.collector.buffer.add(obs, a, r, nxt, term, term or trunc)
                obs = t.collector.env.reset()[0] if term or trunc else nxt

        def update() -> None:
            pop.update_all(0.0)

        median_us(update, 50, 1)  # warm
        update_us = median_us(update, 200)
        products = update_products(update)
        median_us(products, 50, 1)
        products_us = median_us(products, 200)
    print(json.dumps({"k": k, "update_us": update_us, "products_us": products_us}))


def breakdown(k: int, precisions: list[str], pairs: int, out_path: Path) -> None:
    import torch

    out: dict = {
        "machine": {"cpu": cpu_model(), "python": platform.python_version(), "torch": torch.__version__},
        "task": "pendulum",
        "k": k,
        "pairs": pairs,
        "rows": [],
        "summary": {},
    }
    print(f"CPU: {out['machine']['cpu']}; torch {torch.__version__}; one thread, one core; {pairs} pairs")
    print("| precision | K | update (us) | per member | matrix products (us) | rest (us) | rest per member |")
    print("|---|---|---|---|---|---|---|")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}

    def measure(size: int, precision: str) -> dict:
        cmd = [sys.executable, __file__, "--breakdown-worker", str(size), "--precision", precision]
        if shutil.which("taskset"):
            cmd = ["taskset", "-c", "0", *cmd]
        proc = subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
        return json.loads(proc.stdout.strip().splitlines()[-1])

    for precision in precisions:
        runs: dict[int, list[dict]] = {1: [], k: []}
        for _ in range(pairs):  # alternating, so that a drifting machine moves both
            for size in (1, k):
                runs[size].append(measure(size, precision))
        med = {}
        for size, rows in runs.items():
            row = {key: statistics.median(r[key] for r in rows) for key in ("update_us", "products_us")}
            row |= {"k": size, "precision": precision, "rest_us": row["update_us"] - row["products_us"]}
            row["each"] = rows
            med[size] = row
            out["rows"].append(row)
            print(
                f"| {precision} | {size} | {row['update_us']:.0f} | {row['update_us'] / size:.0f} | "
                f"{row['products_us']:.0f} | {row['rest_us']:.0f} | {row['rest_us'] / size:.0f} |"
            )
        one, many = med[1], med[k]
        fixed = (k * one["rest_us"] - many["rest_us"]) / (k - 1)
        speedup = k * one["update_us"] / many["update_us"]
        out["summary"][precision] = {
            "fixed_overhead_us": fixed,
            "fixed_share_of_k1_update": fixed / one["update_us"],
            "update_speedup_per_member": speedup,
        }
        print(
            f"{precision}: the part of a K=1 update that does not grow with K: {fixed:.0f} us "
            f"({fixed / one['update_us']:.0%}); at K={k} a member's update is {speedup:.2f}x as fast"
        )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {out_path}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--no-bf16", action="store_true", help="skip the bf16 population")
    parser.add_argument("--out", type=Path, default=None, help="where the JSON goes")
    parser.add_argument("--breakdown", action="store_true", help="where the update's time goes")
    parser.add_argument("--breakdown-worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--precision", default="fp32", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.breakdown_worker:
        breakdown_worker(args.breakdown_worker, args.precision)
        return
    from ddpg_cli.agent.update import bf16_units

    units = bf16_units()
    bf16 = not args.no_bf16 and units is not None
    if args.breakdown:
        breakdown(args.k, ["fp32", *(["bf16"] if bf16 else [])], args.pairs, args.out or BREAKDOWN)
        return
    args.out = args.out or RESULTS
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
