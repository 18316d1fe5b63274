"""Training throughput of `ddpg train` against Stable-Baselines3 DDPG, and this machine's limit.

    make bench                      # builds bench/.venv-bench (torch, this project, SB3, shimmy)
    bench/.venv-bench/bin/python bench/throughput.py [--pairs 3] [--quick]

For each row both trainers run the same task with the same settings (networks, batch, one
update per env step, warm-up, thread count) in fresh processes, alternating ours / SB3 /
ours / SB3 ... (`--pairs` each); a third table times buffer=prioritized against the uniform
buffer the same way (ours only). A run's steps/s (SPS) is measured over the same window of
env steps in both: from the end of the first episode after warm-up to the end of the run,
so start-up, warm-up, evaluation and checkpoints are outside it.

The limit of a row is what one core could do if the update had no overhead at all:
1 / (env step + actor at batch 1 + the update's matrix products), each timed alone in one
process with the same settings. The products are those agent.update=fused calls in one
update (recorded with a dispatch mode: every mm / addmm with its shapes, strides and
dtypes), replayed back to back on fresh tensors; the rest of an update (batch norm,
elementwise, Adam, sampling, dispatch) is the overhead the limit leaves out. The limit is
measured once in every pair, between ours and SB3, so that a drifting machine moves both;
the table shows our SPS as a fraction of the pairs' median limit, and the fused update's
own time beside it. Results: bench/results/throughput.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "throughput.json"
EPISODE = {"pendulum": 200, "cartpole_swingup": 1000}
WARMUP = 1000


def thread_env(threads: int) -> dict[str, str]:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = str(threads)
    env.setdefault("MUJOCO_GL", "egl")
    return env


def window(env_name: str, steps: int) -> tuple[int, int]:
    """Env steps [start, end] over which SPS is measured."""
    start = WARMUP + EPISODE[env_name]
    if steps - start < EPISODE[env_name]:
        raise SystemExit(f"--steps must be >= {start + EPISODE[env_name]} for {env_name}")
    end = start + (steps - start) // EPISODE[env_name] * EPISODE[env_name]
    return start, end


# ---- the runs -----------------------------------------------------------------------------
def run_ours(row: dict, steps: int, threads: int) -> float:
    """`ddpg train` as a user runs it; SPS from metrics.csv's episode-end wall times."""
    start, end = window(row["env"], steps)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            str(Path(sys.executable).parent / "ddpg"),
            "train",
            f"env={row['env']}",
            f"train.frames={end}",
            f"agent.warmup_frames={WARMUP}",
            f"agent.batch_size={row['batch']}",
            f"network.hidden_sizes=[{row['hidden']}]",
            f"network.batch_norm={str(row['bn']).lower()}",
            f"threads={threads}",
            "device=cpu",
            f"eval.every={10 * end}",
            "eval.episodes=1",
            f"checkpoint.every={10 * end}",
            "checkpoint.buffer=false",
            "logger.progress=false",
            "logger.tensorboard=false",
            f"hydra.run.dir={tmp}",
            *row.get("overrides", []),
        ]
        done = subprocess.run(cmd, env=thread_env(threads), capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
        from ddpg_cli.metrics import read_csv
        from ddpg_cli.runs import row_frame

        rows = read_csv(Path(tmp) / "metrics.csv")
        at = {row_frame(r): float(r["wall_time"]) for r in rows if r["kind"] == "train"}
    return (end - start) / (at[end] - at[start])


def run_sb3(row: dict, steps: int, threads: int) -> float:
    start, end = window(row["env"], steps)
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        "sb3",
        "--env",
        row["env"],
        "--batch",
        str(row["batch"]),
        "--hidden",
        row["hidden"],
        "--steps",
        str(end),
        "--threads",
        str(threads),
    ]
    out = subprocess.run(cmd, check=True, env=thread_env(threads), capture_output=True, text=True).stdout
    times = json.loads(out.strip().splitlines()[-1])
    return (end - start) / (times[str(end)] - times[str(start)])


def sb3_worker(args) -> None:
    """Stable-Baselines3 DDPG with the same settings; prints {step: time} at the window ends."""
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DDPG
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    torch.set_num_threads(args.threads)
    if args.env == "pendulum":
        env = gym.make("Pendulum-v1")
    else:
        import shimmy
        from gymnasium.wrappers import FlattenObservation

        gym.register_envs(shimmy)
        env = FlattenObservation(gym.make("dm_control/cartpole-swingup-v0"))
    start, end = window(args.env, args.steps)
    stamps: dict[str, float] = {}

    class Stamp(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in (start, end):
                stamps[str(self.num_timesteps)] = time.perf_counter()
            return True

    act_dim = env.action_space.shape[0]
    model = DDPG(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=WARMUP,
        batch_size=args.batch,
        tau=1e-3,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        device="cpu",
        seed=0,
        action_noise=OrnsteinUhlenbeckActionNoise(np.zeros(act_dim), 0.2 * np.ones(act_dim)),
        policy_kwargs={"net_arch": [int(h) for h in args.hidden.split(",")]},
    )
    model.learn(end, callback=Stamp())
    print(json.dumps(stamps))


# ---- the limit ----------------------------------------------------------------------------
def median_us(fn, n: int, repeats: int = 5) -> float:
    """Microseconds a call of `fn` takes: the median over `repeats` loops of `n` calls."""
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        per.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(per)


def limit_worker(args) -> None:
    """Env step, actor at batch 1 and sample+update, each timed alone (median us)."""
    import numpy as np
    import torch
    from hydra import compose, initialize_config_dir

    from ddpg_cli.agent.ddpg import build_agent
    from ddpg_cli.agent.replay import make_buffer
    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register, typed
    from ddpg_cli.envs import make_env
    from ddpg_cli.runtime import setup_torch

    register()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"env={args.env}",
                f"agent.batch_size={args.batch}",
                f"network.hidden_sizes=[{args.hidden}]",
                f"network.batch_norm={args.bn}",
                "agent.update=fused",
                "buffer.capacity=100000",
            ],
        )
    cfg = typed(cfg)
    setup_torch(args.threads)
    env = make_env(cfg.env, 0)
    obs_shape, act_dim = env.observation_space.shape, env.action_space.shape[0]
    rng = np.random.default_rng(0)

    buffer = make_buffer(cfg.buffer, obs_shape, act_dim, 0, gamma=float(cfg.agent.gamma))
    obs, _ = env.reset(seed=0)
    state = {"obs": obs}

    def env_step() -> None:
        action = rng.uniform(-1, 1, act_dim).astype(np.float32)
        nxt, reward, term, trunc, _ = env.step(action)
        buffer.add(state["obs"], action, reward, nxt, term, term or trunc)
        state["obs"] = env.reset()[0] if term or trunc else nxt

    env_us = median_us(env_step, 2000)  # also fills the buffer
    agent = build_agent(cfg, obs_shape, act_dim, torch.device("cpu"))
    act_us = median_us(lambda: agent.act(state["obs"]), 2000)
    device = torch.device("cpu")
    median_us(lambda: agent.update(buffer.sample(args.batch, device)), 100, 1)  # warm
    update_us = median_us(lambda: agent.update(buffer.sample(args.batch, device)), 300)
    products = update_products(lambda: agent.update(buffer.sample(args.batch, device)))
    median_us(products, 50, 1)  # warm
    matmul_us = median_us(products, 300)
    print(
        json.dumps(
            {
                "env_us": env_us,
                "act_us": act_us,
                "update_us": update_us,
                "matmul_us": matmul_us,
                "matmuls": len(products.calls),  # type: ignore[attr-defined]
            }
        )
    )


def update_products(update):
    """The matrix products one call of `update` makes, as a function that runs just them
    (same ops, shapes, strides and dtypes, on fresh tensors)."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    aten = torch.ops.aten
    products = {aten.mm.default, aten.mm.out, aten.addmm.default, aten.addmm.out, aten.bmm.default}
    products |= {aten.baddbmm.default}

    def spec(a):
        return ("tensor", a.shape, a.stride(), a.dtype) if isinstance(a, torch.Tensor) else a

    def fresh(a):
        if not (isinstance(a, tuple) and a and a[0] == "tensor"):
            return a
        _, shape, stride, dtype = a
        size = 1 + sum((n - 1) * st for n, st in zip(shape, stride, strict=True))
        return torch.randn(size).to(dtype).as_strided(shape, stride)

    class Record(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.calls: list = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            if func in products:
                self.calls.append((func, [spec(a) for a in args], {k: spec(v) for k, v in kwargs.items()}))
            return func(*args, **kwargs)

    record = Record()
    with record:
        update()
    calls = [
        (f, [fresh(a) for a in args], {k: fresh(v) for k, v in kw.items()}) for f, args, kw in record.calls
    ]

    def run() -> None:
        for f, args, kw in calls:
            f(*args, **kw)

    run.calls = calls  # type: ignore[attr-defined]
    return run


def measure_limit(row: dict, threads: int) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        "limit",
        "--env",
        row["env"],
        "--batch",
        str(row["batch"]),
        "--hidden",
        row["hidden"],
        "--bn",
        str(row["bn"]).lower(),
        "--threads",
        str(threads),
    ]
    out = subprocess.run(cmd, check=True, env=thread_env(threads), capture_output=True, text=True).stdout
    parts = json.loads(out.strip().splitlines()[-1])
    parts["limit_sps"] = 1e6 / (parts["env_us"] + parts["act_us"] + parts["matmul_us"])
    parts["fused_floor_sps"] = 1e6 / (parts["env_us"] + parts["act_us"] + parts["update_us"])
    return parts


# ---- the tables ---------------------------------------------------------------------------
def alternate(row: dict, pairs: int, runs: dict) -> list[list[float]]:
    """`pairs` rounds of each of `runs` (name -> callable returning SPS), A B A B ..."""
    out: list[list[float]] = [[] for _ in runs]
    for i in range(pairs):
        for sps, run in zip(out, runs.values(), strict=True):
            sps.append(run())
        got = ", ".join(f"{name} {sps[-1]:.0f} SPS" for name, sps in zip(runs, out, strict=True))
        print(
            f"  {row['env']} bn={row['bn']} batch={row['batch']} [{row['hidden']}] "
            f"pair {i + 1}/{pairs}: {got}",
            flush=True,
        )
    return out


def measure(rows: list[dict], pairs: int, steps: int, threads: int) -> list[dict]:
    out = []
    for row in rows:
        limits: list[dict] = []

        def limit_sps(r=row, store=limits) -> float:
            store.append(measure_limit(r, threads))
            return store[-1]["limit_sps"]

        ours, _, sb3 = alternate(
            row,
            pairs,
            {
                "ours": lambda r=row: run_ours(r, steps, threads),
                "limit": limit_sps,
                "SB3": lambda r=row: run_sb3(r, steps, threads),
            },
        )
        keys = ("env_us", "act_us", "update_us", "matmul_us", "limit_sps", "fused_floor_sps")
        limit = {k: statistics.median(p[k] for p in limits) for k in keys}
        limit["matmuls"] = limits[0]["matmuls"]
        limit["limit_sps_each"] = [p["limit_sps"] for p in limits]
        ours_med, sb3_med = statistics.median(ours), statistics.median(sb3)
        out.append(
            {
                **row,
                "threads": threads,
                "steps": steps,
                "window": list(window(row["env"], steps)),
                "ours_sps": ours,
                "sb3_sps": sb3,
                "ours_median": ours_med,
                "sb3_median": sb3_med,
                "ratio": ours_med / sb3_med,
                **limit,
                "fraction_of_limit": ours_med / limit["limit_sps"],
            }
        )
    return out


def measure_buffers(rows: list[dict], pairs: int, steps: int, threads: int) -> list[dict]:
    """Ours with buffer=uniform against ours with buffer=prioritized, alternating."""
    out = []
    for row in rows:
        per_row = {**row, "overrides": ["buffer=prioritized"]}
        uniform, prioritized = alternate(
            row,
            pairs,
            {
                "uniform": lambda r=row: run_ours(r, steps, threads),
                "prioritized": lambda r=per_row: run_ours(r, steps, threads),
            },
        )
        u, p = statistics.median(uniform), statistics.median(prioritized)
        out.append(
            {
                **row,
                "threads": threads,
                "steps": steps,
                "uniform_sps": uniform,
                "prioritized_sps": prioritized,
                "uniform_median": u,
                "prioritized_median": p,
                "slowdown": 1.0 - p / u,
            }
        )
    return out


def print_rows(title: str, columns: tuple[str, ...], rows: list[list[str]]) -> None:
    """A rich table: the first column left-aligned (names), the others right (numbers)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for i, col in enumerate(columns):
        table.add_column(col, justify="right" if i else "left")
    for row in rows:
        table.add_row(*row)
    Console(width=140).print(table)


def print_table(title: str, results: list[dict]) -> None:
    columns = (
        "env",
        "batch norm",
        "ours SPS",
        "SB3 SPS",
        "ratio",
        "env us",
        "act us",
        "update us",
        "of it matmul us",
        "limit SPS",
        "of limit",
    )
    rows = [
        [
            r["env"],
            "on" if r["bn"] else "off",
            f"{r['ours_median']:.0f}",
            f"{r['sb3_median']:.0f}",
            f"{r['ratio']:.2f}x",
            f"{r['env_us']:.0f}",
            f"{r['act_us']:.0f}",
            f"{r['update_us']:.0f}",
            f"{r['matmul_us']:.0f} ({r['matmuls']})",
            f"{r['limit_sps']:.0f}",
            f"{r['fraction_of_limit']:.2f}",
        ]
        for r in results
    ]
    print_rows(title, columns, rows)


def print_buffer_table(title: str, results: list[dict]) -> None:
    columns = ("env", "batch norm", "uniform SPS", "prioritized SPS", "slower by")
    rows = [
        [
            r["env"],
            "on" if r["bn"] else "off",
            f"{r['uniform_median']:.0f}",
            f"{r['prioritized_median']:.0f}",
            f"{100 * r['slowdown']:.1f}%",
        ]
        for r in results
    ]
    print_rows(title, columns, rows)


def machine() -> dict:
    import torch

    info = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
    }
    try:
        import stable_baselines3

        info["stable_baselines3"] = stable_baselines3.__version__
    except ImportError:
        pass
    info["cpu"] = cpu_model()
    return info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3, help="ours/SB3 pairs per row (>= 3)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="pendulum only, shorter runs")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--worker", choices=["sb3", "limit"], help=argparse.SUPPRESS)
    parser.add_argument("--env", default="pendulum", help=argparse.SUPPRESS)
    parser.add_argument("--batch", type=int, default=64, help=argparse.SUPPRESS)
    parser.add_argument("--hidden", default="400,300", help=argparse.SUPPRESS)
    parser.add_argument("--bn", default="true", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker == "sb3":
        return sb3_worker(args)
    if args.worker == "limit":
        return limit_worker(args)
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise SystemExit(
            "stable-baselines3 is not installed here: run `make bench`, or "
            "bench/.venv-bench/bin/python bench/throughput.py"
        ) from None
    envs = ["pendulum"] if args.quick else ["pendulum", "cartpole_swingup"]
    steps = {"pendulum": 2400 if args.quick else 3200, "cartpole_swingup": 4000}
    t0 = time.perf_counter()
    paper, cleanrl = [], []
    for env in envs:
        paper += measure(
            [{"env": env, "bn": bn, "batch": 64, "hidden": "400,300"} for bn in (True, False)],
            args.pairs,
            steps[env],
            args.threads,
        )
    for env in envs:
        cleanrl += measure(
            [{"env": env, "bn": False, "batch": 256, "hidden": "256,256"}],
            args.pairs,
            steps[env],
            args.threads,
        )
    per = []
    for env in envs:
        per += measure_buffers(
            [{"env": env, "bn": True, "batch": 64, "hidden": "400,300"}], args.pairs, steps[env], args.threads
        )
    print_table(f"paper settings: 400-300, batch 64, 1 update/step, {args.threads} thread(s)", paper)
    print_table(f"CleanRL settings: 256-256, batch 256, 1 update/step, {args.threads} thread(s)", cleanrl)
    print_buffer_table("buffer=prioritized against uniform: paper settings, ours only", per)
    result = {
        "machine": machine(),
        "pairs": args.pairs,
        "wall_time_s": time.perf_counter() - t0,
        "paper_settings": paper,
        "cleanrl_settings": cleanrl,
        "prioritized": per,
    }
    write_result(args.out, result)


def write_result(path: Path, result: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
