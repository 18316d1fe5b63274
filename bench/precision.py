"""agent.precision=bf16 against fp32 and Stable-Baselines3 DDPG, steps/s in one run.

    make bench                      # builds bench/.venv-bench (torch, this project, SB3, shimmy)
    bench/.venv-bench/bin/python bench/precision.py [--pairs 3] [--quick]

Each row runs `ddpg train` with agent.precision=fp32, then =bf16, then SB3 DDPG at the same
settings, in fresh processes, alternating (`--pairs` rounds), on one torch thread; SPS over
the same window of env steps as bench/throughput.py (whose runners this reuses). Rows: the
paper's settings (400-300, batch 64, batch norm on and off) and CleanRL's (256-256, batch
256), Pendulum-v1. Prints the table with bf16/fp32 and bf16/SB3 and writes
bench/results/precision.json, naming the CPU and its bf16 units.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from throughput import alternate, machine, print_rows, run_ours, run_sb3, window, write_result

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "precision.json"
ROWS = [
    {"env": "pendulum", "bn": True, "batch": 64, "hidden": "400,300", "settings": "paper"},
    {"env": "pendulum", "bn": False, "batch": 64, "hidden": "400,300", "settings": "paper"},
    {"env": "pendulum", "bn": False, "batch": 256, "hidden": "256,256", "settings": "CleanRL"},
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3200)
    parser.add_argument("--quick", action="store_true", help="the first row only")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    from ddpg_cli.agent.update import bf16_units

    units = bf16_units()
    if units is None:
        print("this CPU has no bf16 matrix units: agent.precision=bf16 runs fp32 here (measured anyway)")
    t0 = time.perf_counter()
    results = []
    for row in ROWS[:1] if args.quick else ROWS:
        bf16_row = {**row, "overrides": ["agent.precision=bf16"]}
        fp32, bf16, sb3 = alternate(
            row,
            args.pairs,
            {
                "fp32": lambda r=row: run_ours(r, args.steps, 1),
                "bf16": lambda r=bf16_row: run_ours(r, args.steps, 1),
                "SB3": lambda r=row: run_sb3(r, args.steps, 1),
            },
        )
        med = {k: statistics.median(v) for k, v in (("fp32", fp32), ("bf16", bf16), ("sb3", sb3))}
        results.append(
            {
                **row,
                "steps": args.steps,
                "window": list(window(row["env"], args.steps)),
                "fp32_sps": fp32,
                "bf16_sps": bf16,
                "sb3_sps": sb3,
                **{f"{k}_median": v for k, v in med.items()},
                "bf16_over_fp32": med["bf16"] / med["fp32"],
                "bf16_over_sb3": med["bf16"] / med["sb3"],
                "fp32_over_sb3": med["fp32"] / med["sb3"],
            }
        )
    columns = (
        "settings",
        "batch norm",
        "fp32 SPS",
        "bf16 SPS",
        "SB3 SPS",
        "bf16/fp32",
        "bf16/SB3",
        "fp32/SB3",
    )
    rows = [
        [
            f"{r['settings']} ({r['hidden']}, batch {r['batch']})",
            "on" if r["bn"] else "off",
            f"{r['fp32_median']:.0f}",
            f"{r['bf16_median']:.0f}",
            f"{r['sb3_median']:.0f}",
            f"{r['bf16_over_fp32']:.2f}x",
            f"{r['bf16_over_sb3']:.2f}x",
            f"{r['fp32_over_sb3']:.2f}x",
        ]
        for r in results
    ]
    print_rows(
        f"agent.precision, Pendulum-v1, 1 thread, medians of {args.pairs} ({units or 'no bf16 units'})",
        columns,
        rows,
    )
    out = {
        "machine": {**machine(), "bf16_units": units},
        "pairs": args.pairs,
        "wall_time_s": time.perf_counter() - t0,
        "rows": results,
    }
    write_result(args.out, out)


if __name__ == "__main__":
    main()
