"""What each of issue 31's candidates costs: state frames/s of preset=td3 with it, on one core,
against preset=td3 itself in the same run, and the minutes a 100k-frame run takes at that rate.

    .venv/bin/python bench/candidates.py [--pairs 2] [--core 0] [--task cheetah_run]

Each row is a fresh `ddpg train` process (one torch thread, pinned to `--core`), alternating
rows within each pair: preset=td3's 10,000 random frames, then 10,000 frames with updates;
frames/s over the frames after the first episode past warm-up (bench/population.py's window).
"minutes / 100k" is 100,000 frames at that rate, an upper bound (the warm-up acts faster):
issue 31 allows 30. Writes bench/results/candidates.json (with the CPU).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from machine import cpu_model
from population import run_timed

RESULTS = Path(__file__).resolve().parent / "results" / "candidates.json"
EPISODE, FRAMES, WARMUP = 1000, 21000, 10000
ROWS = {  # name: overrides on top of preset=td3
    "preset=td3": (),
    "+ obs_norm": ("network.obs_norm=true",),
    "+ obs_norm, huber": ("network.obs_norm=true", "agent.huber=1"),
    "+ obs_norm, 2 updates a frame": ("network.obs_norm=true", "agent.updates_per_step=2"),
    "+ obs_norm, 512-512 networks": ("network.obs_norm=true", "network.hidden_sizes=[512,512]"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument("--core", type=int, default=0)
    parser.add_argument("--task", default="cheetah_run")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    import torch

    timing = {args.task: (EPISODE, FRAMES, WARMUP)}
    fps: dict[str, list[float]] = {name: [] for name in ROWS}
    with tempfile.TemporaryDirectory() as tmp_name:
        for _ in range(args.pairs):
            for name, extra in ROWS.items():
                over = ("preset=td3", *extra)
                rate, _ = run_timed(args.task, 1, Path(tmp_name), over, timing, core=args.core)
                fps[name].append(rate)
    base = fps["preset=td3"]
    out: dict = {
        "machine": {"cpu": cpu_model(), "torch": torch.__version__},
        "task": args.task,
        "window_frames": FRAMES - WARMUP - EPISODE,
        "rows": {
            name: {
                "overrides": list(ROWS[name]),
                "fps": values,
                "median_fps": statistics.median(values),
                "ratio_to_td3": statistics.median([v / b for v, b in zip(values, base, strict=True)]),
                "minutes_per_100k": 100_000 / statistics.median(values) / 60,
            }
            for name, values in fps.items()
        },
    }
    print(f"CPU: {out['machine']['cpu']}; torch {torch.__version__}; one thread on core {args.core}")
    print(f"{args.task}; frames/s over {out['window_frames']} frames with updates, {args.pairs} pairs")
    print("| preset=td3 ... | frames/s (median) | per pair | / preset=td3 | minutes / 100k |")
    print("|---|---|---|---|---|")
    for name, row in out["rows"].items():
        each = ", ".join(f"{v:.0f}" for v in row["fps"])
        print(
            f"| {name} | {row['median_fps']:.0f} | {each} | {row['ratio_to_td3']:.2f} "
            f"| {row['minutes_per_100k']:.1f} |"
        )
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
