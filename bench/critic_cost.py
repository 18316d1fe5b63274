"""What one update costs on one core, for the critics a CrossQ / XQC preset would use, beside
the runner's best preset (td3_obs_norm) in the same run: microseconds per update (medians of
alternating blocks), the multiply-adds of the networks' forward passes per update, and what
100k frames at one update per frame would take (XQC's budget and ratio).

    .venv/bin/python bench/critic_cost.py [--rounds 5] [--updates 40] [--out FILE]

Rows (cheetah_run's 17-dim states, 6-dim actions):
- the paper's target_bn (400-300, batch 64, fused), and the same with the text's batch norm
  in the critic too and the joint pass (autograd): the cost of the paper's axis done right;
- td3_obs_norm: the runner's best (256 x 256, two critics, batch 100, fused update);
- the same with agent.update=autograd, the engine the next two run, so their ratio is
  against the same engine;
- preset=crossq: two 2048 x 2048 critics with batch renormalisation, the joint pass (512
  rows), no target networks;
- preset=xqc: two 4 x 512 categorical critics (101 atoms) with batch and weight
  normalisation, the joint pass, the target critics on the joint batch too, a 4 x 256 actor.
Prints a table and writes bench/results/critic_cost.json (with the CPU).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch
from machine import versions

ROOT = Path(__file__).resolve().parent.parent
OBS, ACT = 17, 6  # cheetah_run
CASES = {
    "paper, target_bn (fused)": ["variant=target_bn"],
    "paper, bn_scope=all, joint (autograd)": [
        "variant=target_bn",
        "network.bn_scope=all",
        "agent.bootstrap_bn=joint",
        "agent.update=autograd",
    ],
    "td3_obs_norm (fused)": ["preset=td3_obs_norm"],
    "td3_obs_norm (autograd)": ["preset=td3_obs_norm", "agent.update=autograd"],
    "crossq": ["preset=crossq"],
    "xqc": ["preset=xqc"],
}


def agent_of(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    from ddpg_cli.agent.ddpg import DDPG
    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register, typed

    register()
    with initialize_config_dir(config_dir=conf_dir(), version_base="1.3"):
        cfg = typed(compose(config_name="train", overrides=overrides))
    torch.manual_seed(0)
    return cfg, DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu"))


def macs_per_update(cfg) -> int:
    """Multiply-adds of the forward passes one update makes (the backward costs about twice
    as much again): each critic on the batch (twice the rows in the joint pass) and each
    target critic's, the actor on s' and, every actor_delay updates, on s with the critic."""
    actor_sizes = list(cfg.network.hidden_sizes)
    critic_sizes = list(cfg.network.critic_hidden_sizes or actor_sizes)
    n, critics = int(cfg.agent.batch_size), int(cfg.agent.critics)
    outputs = int(cfg.network.critic_bins) or 1

    def mlp(sizes: list[int]) -> int:
        return sum(a * b for a, b in zip(sizes, sizes[1:], strict=False))

    critic, actor = mlp([OBS + ACT, *critic_sizes, outputs]), mlp([OBS, *actor_sizes, ACT])
    joint = str(cfg.agent.bootstrap_bn) == "joint"
    rows = 2 * n if joint else n
    per = critics * critic * rows  # the online critics
    per += critics * critic * rows * bool(cfg.agent.target_networks)  # the target critics
    per += actor * n  # mu'(s')
    per += (actor + critic) * n / int(cfg.agent.actor_delay)  # the actor's step
    return int(per)


def measure(overrides: list[str], rounds: int, updates: int) -> dict:
    cfg, agent = agent_of(overrides)
    g = torch.Generator().manual_seed(0)
    n = int(cfg.agent.batch_size)
    batch = {
        "obs": torch.randn(n, OBS, generator=g),
        "action": torch.rand(n, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(n, generator=g),
        "next_obs": torch.randn(n, OBS, generator=g),
        "terminated": torch.zeros(n),
        "discount": torch.full((n,), 0.99**3),
    }
    for _ in range(5):
        agent.update(batch)
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(updates):
            agent.update(batch)
        times.append((time.perf_counter() - t0) / updates * 1e6)
    return {"us_per_update": statistics.median(times), "macs": macs_per_update(cfg), "batch": n}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "critic_cost.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = {}
    for _ in range(2):  # two passes over the cases, alternating; the median of both
        for name, overrides in CASES.items():
            r = measure(overrides, args.rounds, args.updates)
            rows.setdefault(name, {"macs": r["macs"], "batch": r["batch"], "us": []})["us"].append(
                r["us_per_update"]
            )
    peer = statistics.median(rows["td3_obs_norm (autograd)"]["us"])
    print(f"one thread; {versions()['cpu']} ({versions()['cpu_capability']})")
    print(f"{'update':40} {'batch':>5} {'MMAC':>8} {'us/update':>10} {'x autograd td3':>15} {'h / 100k':>9}")
    out = {"machine": versions(), "rows": {}}
    for name, r in rows.items():
        us = statistics.median(r["us"])
        hours = us * 1e5 / 1e6 / 3600
        print(f"{name:40} {r['batch']:5d} {r['macs'] / 1e6:8.1f} {us:10.0f} {us / peer:15.2f} {hours:9.2f}")
        out["rows"][name] = {**r, "us_per_update": us, "ratio": us / peer, "hours_per_100k_updates": hours}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
