"""Is behaviour unchanged? Three short `ddpg train` runs whose metrics.csv, under a fixed
seed, must be identical across a refactor (the wall_time and sps columns aside):

- paper: the paper preset on cartpole_balance (batch norm, OU noise, the fused update);
- tuned_per_nstep: preset=tuned with buffer=prioritized and 3-step returns on Pendulum-v1;
- resumed: the paper preset on Pendulum-v1 for 2000 frames, then `resume=` to 4000;
- pixels: variant=pixels on cartpole_balance (the conv networks, the autograd update, the
  frame replay and the render-once action repeat), 2000 frames: two episodes, with
  env.pixel_obs=stack, the observation every pixel run had before the paper's became the
  default (so the record made before it still applies);
- pixels_repeat: the same with the paper's observation (env.pixel_obs=repeat, the default).

The pixel rows run variant=pixels as it is: its record was made again when the variant took
the pixel readings (137cd6c: the actor on the critic's features, bn_output, the conv-only
decay), after the code that adds them had been found identical on all five runs (08577c5).
They pin the critic's decay at the 1e-2 the variant had then (on the conv kernels): the
variant dropped it later, and the same rows keep that record valid.

    .venv/bin/python bench/behaviour.py --write   # record this CPU's bench/results/behaviour*.json
    .venv/bin/python bench/behaviour.py           # compare against it; exit 1 on a difference
    .venv/bin/python bench/behaviour.py --only pixels --write   # record one run, keep the rest

The record names the machine it was made on (CPU, torch's CPU capability, torch): float
rounding can differ between CPUs, so a difference on another CPU is not by itself a change of
behaviour; re-record the reference there from the commit before the change. Each CPU keeps
its own record (bench/results/behaviour.json, behaviour_intel.json, and from when the
capability was kept behaviour_<vendor>_<capability>.json, e.g. behaviour_amd_avx512.json: an
AMD EPYC with AVX-512, whose pixel rows differ from behaviour.json's AMD EPYC while its state
rows match): a comparison, and `--write`, use the record made on this machine.
The record keeps each run's rows (without the timing columns), so a difference is shown as
the first row that differs. Rows are read by column name into one fixed order, so renamed
columns compare as the same (`step` is `frame`; an eval row's episode count, once in
`length`, is `episodes`).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from machine import cpu_capability, cpu_model

ROOT = Path(__file__).resolve().parent.parent
RECORD = ROOT / "bench" / "results" / "behaviour.json"
"""The first CPU's record; another CPU's is behaviour_<vendor>.json beside it (record_for)."""
FIELDS = ("frame", "kind", "episode", "episodes", "return", "length", "critic_loss", "actor_loss", "q_mean")
"""What is compared, in this order (wall_time and sps left out)."""
COMMON = ["logger.progress=false", "logger.tensorboard=false", "eval.episodes=2", "seed=3"]
CONFIGS: dict[str, list[list[str]]] = {
    "paper": [["env=cartpole_balance", "train.frames=4500", "eval.every=1500", "checkpoint.every=1500"]],
    "tuned_per_nstep": [
        ["preset=tuned", "env=pendulum", "buffer=prioritized", "buffer.n_step=3", "agent.warmup_frames=1000"]
        + ["train.frames=3000", "eval.every=1000", "checkpoint.every=1000"]
    ],
    "resumed": [
        ["env=pendulum", "train.frames=2000", "eval.every=500", "checkpoint.every=1000"],
        ["resume={run}", "train.frames=4000"],
    ],
    **{
        name: [
            ["variant=pixels", "env=cartpole_balance", "agent.warmup_frames=300", "train.frames=2000"]
            + ["eval.every=1000", "checkpoint.every=1000", f"env.pixel_obs={obs}"]
            + ["agent.critic_weight_decay=0.01"]
        ]
        for name, obs in (("pixels", "stack"), ("pixels_repeat", "repeat"))
    },
}


def ddpg() -> list[str]:
    script = Path(sys.executable).parent / "ddpg"
    return [str(script)] if script.exists() else [sys.executable, "-m", "ddpg_cli.cli"]


def rows_of(name: str, steps: list[list[str]], tmp: Path) -> list[list[str]]:
    run = tmp / name
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for i, args in enumerate(steps):
        args = [a.format(run=run) for a in args]
        extra = [*COMMON, f"hydra.run.dir={run}"] if i == 0 else []
        proc = subprocess.run(
            [*ddpg(), "train", *args, *extra], cwd=tmp, env=env, capture_output=True, text=True
        )
        if proc.returncode != 0:
            raise SystemExit(f"{name}: ddpg train {' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    with (run / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    from ddpg_cli.metrics import upgrade_row

    return [[upgrade_row(r).get(k, "") for k in FIELDS] for r in rows]


def machine() -> dict[str, str]:
    import torch

    return {"cpu": cpu_model(), "cpu_capability": cpu_capability() or "", "torch": torch.__version__}


def record_for(here: dict[str, str], writing: bool = False) -> Path:
    """The record made on this machine, or where to make it. A record matches on its CPU
    model, torch and torch's CPU capability (two machines both named "AMD EPYC" can differ
    in it, and so in their convolutions' floats). To compare, a record from before the
    capability was kept stands in when it matches on the rest and no record names this
    capability; a record is never written over one of those. A new record is behaviour.json,
    else behaviour_<vendor>_<capability>.json (the CPU model's first word)."""
    records = [
        (p, json.loads(p.read_text()).get("machine")) for p in sorted(RECORD.parent.glob("behaviour*.json"))
    ]
    for path, there in records:
        if there == here:
            return path
    unnamed = {k: v for k, v in here.items() if k != "cpu_capability"}
    for path, there in records:
        if not writing and "cpu_capability" not in there and there == unnamed:
            return path
    if not RECORD.is_file():
        return RECORD
    vendor = re.sub(r"\(.*?\)|[^a-z0-9]", "", here["cpu"].split()[0].lower()) or "other"
    return RECORD.with_name(f"behaviour_{vendor}_{here['cpu_capability'].lower() or 'unknown'}.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="record instead of compare")
    parser.add_argument("--record", type=Path, help="default: the record made on this machine (record_for)")
    parser.add_argument("--only", nargs="+", choices=list(CONFIGS), default=list(CONFIGS))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        got = {name: rows_of(name, CONFIGS[name], Path(tmp)) for name in args.only}
    here = machine()
    if args.record is None:
        args.record = record_for(here, writing=args.write)
        if not args.write and not args.record.is_file():
            args.record = RECORD  # no record from this machine: compare with the first CPU's
    if args.write:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        kept = {}
        if set(args.only) != set(CONFIGS) and args.record.is_file():  # one run added to the record
            old = json.loads(args.record.read_text())
            if old["machine"] != here:
                raise SystemExit(f"the record was made on {old['machine']}: re-record every run here")
            kept = old["runs"]
        args.record.write_text(json.dumps({"machine": here, "runs": {**kept, **got}}) + "\n")
        print(f"recorded {', '.join(f'{k} ({len(v)} rows)' for k, v in got.items())} in {args.record}")
        return
    record = json.loads(args.record.read_text())
    want, there = record["runs"], record["machine"]
    print(f"recorded on {there['cpu']} (torch {there['torch']}); now {here['cpu']} (torch {here['torch']})")
    if there != here:
        print("  another machine: a difference may be float rounding, not behaviour")
    failed = False
    for name, rows in got.items():
        ref = want.get(name)
        if rows == ref:
            print(f"{name:16} identical ({len(rows)} rows)")
            continue
        failed = True
        ref = ref or []
        first = next(
            (i for i, (a, b) in enumerate(zip(rows, ref, strict=False)) if a != b), min(len(rows), len(ref))
        )
        print(f"{name:16} DIFFERS at row {first} ({len(rows)} rows, recorded {len(ref)})")
        print(f"  now:      {rows[first] if first < len(rows) else '-'}")
        print(f"  recorded: {ref[first] if first < len(ref) else '-'}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
