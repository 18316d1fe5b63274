"""The two hand-written engines on the same update: the fused one (a single run, the default
for MLP networks) against the stacked one at K = 1 (a population of one member), which
computes the same numbers bit for bit (tests/test_population.py). Is one engine enough,
on speed? Same process, one thread, alternating blocks of updates; medians.

    .venv/bin/python bench/engines.py [--rounds 7] [--updates 200] [--out FILE]

Prints a table and writes bench/results/engines.json (with the CPU).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
CASES = {
    "paper (target_bn, 400-300, batch 64)": ["env=pendulum"],
    "paper without batch norm (target)": ["env=pendulum", "variant=target"],
}


def filled(trainer, rng: np.random.Generator, frames: int = 2000) -> None:
    from ddpg_cli.agent.ddpg import STATS
    from ddpg_cli.train import EpisodeStats

    trainer.episode_now = EpisodeStats.begin(0, len(STATS), trainer.device)
    obs, _ = trainer.collector.env.reset(seed=0)
    for _ in range(frames):
        a = rng.uniform(-1, 1, trainer.collector.act_dim).astype(np.float32)
        nxt, r, term, trunc, _ = trainer.collector.env.step(a)
        trainer.collector.buffer.add(obs, a, r, nxt, term, term or trunc)
        obs = trainer.collector.env.reset()[0] if term or trunc else nxt


def time_block(update, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        update(0.0)
    return (time.perf_counter() - t0) / n * 1e6


def measure(overrides: list[str], rounds: int, updates: int) -> dict:
    from hydra import compose, initialize_config_dir

    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register, typed
    from ddpg_cli.population import Population
    from ddpg_cli.train import Trainer

    register()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        plain_cfg = typed(compose("train", overrides=[*overrides, "threads=1", "device=cpu"]))
        pop_cfg = typed(
            compose("train", overrides=[*overrides, "threads=1", "device=cpu", "population.seeds=[0]"])
        )
    with tempfile.TemporaryDirectory() as tmp:
        plain = Trainer(plain_cfg, Path(tmp) / "plain")
        pop = Population(pop_cfg, Path(tmp) / "pop")
        assert plain.agent.update_kind == "fused"
        filled(plain, np.random.default_rng(0))
        filled(pop.members[0], np.random.default_rng(0))
        for engine in (plain.update_all, pop.update_all):
            time_block(engine, 50)  # warm
        fused, stacked = [], []
        for _ in range(rounds):  # alternating blocks: a drifting machine moves both
            fused.append(time_block(plain.update_all, updates))
            stacked.append(time_block(pop.update_all, updates))
    ratios = [s / f for f, s in zip(fused, stacked, strict=True)]
    return {
        "fused_us": statistics.median(fused),
        "stacked_k1_us": statistics.median(stacked),
        "stacked_over_fused": statistics.median(ratios),
        "each_fused_us": fused,
        "each_stacked_us": stacked,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "engines.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out: dict = {
        "machine": {"cpu": cpu_model(), "python": platform.python_version(), "torch": torch.__version__},
        "rounds": args.rounds,
        "updates_per_block": args.updates,
        "rows": {},
    }
    print(f"CPU: {out['machine']['cpu']}; torch {torch.__version__}; one thread; {args.rounds} rounds")
    print("| case | fused (us/update) | stacked, K=1 (us/update) | stacked / fused (median of rounds) |")
    print("|---|---|---|---|")
    for name, overrides in CASES.items():
        row = measure(overrides, args.rounds, args.updates)
        out["rows"][name] = row
        cells = f"{row['fused_us']:.0f} | {row['stacked_k1_us']:.0f} | {row['stacked_over_fused']:.2f}"
        print(f"| {name} | {cells} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
