"""Pixel frames/s (variant=pixels on cartpole_balance) of this checkout against earlier
commits of it, in one run, on one core; then where a pixel agent step's time goes.

    .venv/bin/python bench/pixels.py [--pairs 2] [--rev NAME=REV ...] [--out FILE]

Each `--rev` is checked out (git worktree, removed after) and run with this venv's packages
(PYTHONPATH), so the rows differ by the project's code alone; the defaults are the steps of
the pixel speed work: `before` (0c0d7e2, every physics frame rendered, NCHW convolutions),
`render_once` (6fc23ff: only the frame the agent sees is rendered, one camera kept). `now` is
this checkout (the paper's observation, env.pixel_obs=repeat: every physics frame rendered),
`now_stack` the same with env.pixel_obs=stack (only each agent step's last frame rendered,
what the earlier commits observe), `now_compiled` with agent.update=compiled, and
`now_own` with network.actor_encoder=own (the actor's own conv encoder, the paper's; `now`
has the variant's actor on the critic's features, each encoder run once an update); `--only`
runs some of the rows. Rows alternate within
each pair in fresh processes, one torch thread, `taskset` to core 0. Frames/s is
bench/population.py's window: 4000 frames, 1000 of warm-up, measured from the end of the
first episode after warm-up (frame 2000) to the end, so start-up, warm-up and the final
evaluation are outside it. Beside it, the 4000 training frames over the whole process's CPU
seconds (start-up, warm-up and one 1000-frame evaluation included): other processes on the
machine stretch wall time, not CPU time, so this column is the steadier on a busy machine.

The profile (this checkout, in-process, one thread): one update of the conv networks at
batch 16 (median ms, and its top operators by self time from torch.profiler), its FLOPs
(torch's FlopCounterMode) against the rate the first conv layer alone reaches (the update's
floor at that rate), acting on one observation, one 64x64 render and one physics frame.
The same update with network.actor_encoder=own beside it, alternating (its ms, FLOPs and
the ratio). bench/results/pixels_shared.json was written at 6121a95, when `now` had the own
encoder, by `--only now now_shared` (now_shared was network.actor_encoder=critic): the same
two rows as `--only now_own now` today. Where the CPU has bf16 units (AMX, AVX512-BF16), the
same update under bf16 autocast, alternating with fp32 (the project has no bf16 conv path:
this measures what one would buy).
Writes bench/results/pixels.json; `--profile-only` redoes only the profile of OUT (a new
file if OUT does not exist).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from machine import cpu_model
from population import run_timed

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "pixels.json"
TIMING = {"cartpole_balance": (1000, 4000, 1000)}  # frames per episode, frames to run, warm-up
PIXELS = ("variant=pixels",)
REVS = {"before": "0c0d7e2", "render_once": "6fc23ff"}
ROWS = {
    "now": (),
    "now_stack": ("env.pixel_obs=stack",),
    "now_compiled": ("agent.update=compiled",),
    "now_own": ("network.actor_encoder=own",),
}
"""This checkout's rows: their overrides beside variant=pixels."""


def median_ms(f, n: int, repeats: int = 5) -> float:
    for _ in range(3):
        f()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        times.append((time.perf_counter() - t0) / n * 1e3)
    return statistics.median(times)


def profile() -> dict:
    """Where one pixel agent step's time goes, in this process (this checkout)."""
    import sys

    sys.path.insert(0, str(ROOT))
    import numpy as np
    import torch
    from hydra import compose, initialize_config_dir
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    from ddpg_cli.agent.ddpg import build_agent
    from ddpg_cli.agent.update import bf16_units
    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register, typed
    from ddpg_cli.envs import make_env

    register()

    def pixel_config(*extra: str):
        with initialize_config_dir(config_dir=conf_dir(), version_base="1.3"):
            return typed(compose(config_name="train", overrides=["env=cartpole_balance", *PIXELS, *extra]))

    cfg = pixel_config()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    env = make_env(cfg.env, run_seed=0)
    obs, _ = env.reset()
    shape, batch = tuple(obs.shape), int(cfg.agent.batch_size)
    agent = build_agent(cfg, shape, 1, torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)

    def frames() -> torch.Tensor:
        return torch.randint(0, 256, (batch, *shape), dtype=torch.uint8, generator=gen)

    batches = [
        {
            "obs": frames(),
            "action": torch.rand(batch, 1, generator=gen) * 2 - 1,
            "reward": torch.rand(batch, generator=gen),
            "next_obs": frames(),
            "terminated": torch.zeros(batch),
        }
        for _ in range(4)
    ]
    i = iter(range(10**9))
    out = {"update_ms": median_ms(lambda: agent.update(batches[next(i) % 4]), 40)}
    from torch.utils.flop_counter import FlopCounterMode

    own = build_agent(pixel_config(*ROWS["now_own"]), shape, 1, torch.device("cpu"))
    own_ms, now_ms = [], []
    for _ in range(3):  # alternating, so a drifting machine moves both
        own_ms.append(median_ms(lambda: own.update(batches[next(i) % 4]), 20))
        now_ms.append(median_ms(lambda: agent.update(batches[next(i) % 4]), 20))
    with FlopCounterMode(display=False) as own_flops:
        own.update(batches[0])
    out["actor_encoder_own"] = {
        "update_ms_own": own_ms,
        "update_ms_critic": now_ms,
        "speedup": statistics.median(a / b for a, b in zip(own_ms, now_ms, strict=True)),
        "update_gflop": own_flops.get_total_flops() / 1e9,
        "act_ms": median_ms(lambda: own.act(obs), 200),
    }
    units = bf16_units()
    if units:  # what bf16 autocast would buy the conv update (not a path the project has)

        def update_bf16() -> None:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                agent.update(batches[next(i) % 4])

        fp32, bf16 = [], []
        for _ in range(3):  # alternating, so a drifting machine moves both
            fp32.append(median_ms(lambda: agent.update(batches[next(i) % 4]), 20))
            bf16.append(median_ms(update_bf16, 20))
        out["bf16_autocast"] = {
            "units": units,
            "update_ms_fp32": fp32,
            "update_ms_bf16": bf16,
            "speedup": statistics.median(a / b for a, b in zip(fp32, bf16, strict=True)),
        }
    with FlopCounterMode(display=False) as flops:
        agent.update(batches[0])
    out["update_gflop"] = flops.get_total_flops() / 1e9
    out["update_gflop_per_s"] = out["update_gflop"] / out["update_ms"] * 1e3
    x = torch.rand(batch, shape[0], 64, 64).contiguous(memory_format=torch.channels_last)
    conv = torch.nn.Conv2d(shape[0], 32, 3, stride=2)
    with torch.no_grad():
        ms = median_ms(lambda: conv(x), 50)
    out["first_conv_gflop_per_s"] = 2 * batch * 32 * 31 * 31 * shape[0] * 9 / ms / 1e6
    out["update_floor_ms"] = out["update_gflop"] / out["first_conv_gflop_per_s"] * 1e3
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(20):
            agent.update(batches[next(i) % 4])
    ops = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in ops)
    out["update_top_ops"] = [
        {"op": e.key, "share": round(e.self_cpu_time_total / total, 3), "calls_per_update": e.count / 20}
        for e in ops[:8]
    ]
    out["act_ms"] = median_ms(lambda: agent.act(obs), 200)
    base = env.unwrapped
    out["render_ms"] = median_ms(lambda: base.render_frame(64, 64), 200)
    out["physics_frame_ms"] = median_ms(lambda: base.advance(np.zeros(1)), 500)
    return out


def worktree(rev: str, where: Path) -> Path:
    path = where / f"src-{rev}"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(path), rev],
        check=True,
        capture_output=True,
    )
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument(
        "--rev",
        action="append",
        default=None,
        metavar="NAME=REV",
        help="an earlier commit to run beside this checkout (default: before, render_once)",
    )
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--only", nargs="+", metavar="NAME", help="the rows to run (revs and ROWS)")
    parser.add_argument("--profile-only", action="store_true", help="redo OUT's profile, not its rows")
    args = parser.parse_args()
    import torch

    if args.profile_only:
        out = json.loads(args.out.read_text()) if args.out.is_file() else {}
        here = {"cpu": cpu_model(), "torch": torch.__version__}
        if out.get("machine", here) != here:
            out["profile_machine"] = here
        else:
            out["machine"] = here
        out["profile"] = profile()
        args.out.write_text(json.dumps(out, indent=2) + "\n")
        print(json.dumps(out["profile"], indent=1))
        return

    revs = dict(r.split("=", 1) for r in args.rev) if args.rev else REVS
    rows = dict(ROWS)
    if args.only:
        revs = {k: v for k, v in revs.items() if k in args.only}
        rows = {k: v for k, v in rows.items() if k in args.only}
    names = [n for n in args.only if n in revs or n in rows] if args.only else [*revs, *rows]
    fps: dict[str, list[float]] = {name: [] for name in names}
    cpu_fps: dict[str, list[float]] = {name: [] for name in names}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        # the revs in worktrees; this checkout's rows from wherever it lies; in the order of names
        sources: dict[str, Path | None] = {n: worktree(revs[n], tmp) if n in revs else ROOT for n in names}
        runs = tmp / "runs"
        runs.mkdir()
        try:
            for _ in range(args.pairs):
                for name, source in sources.items():
                    extra = rows.get(name, ())
                    window, cpu = run_timed("cartpole_balance", 1, runs, (*PIXELS, *extra), TIMING, source)
                    fps[name].append(window)
                    cpu_fps[name].append(TIMING["cartpole_balance"][1] / cpu)
                    print(
                        f"{name:14} {window:7.1f} frames/s, {cpu_fps[name][-1]:6.1f} per CPU second",
                        flush=True,
                    )
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], check=False)
    first = names[0]  # the ratios' base: the first row (--only's first)
    out: dict = {
        "machine": {"cpu": cpu_model(), "torch": torch.__version__},
        "task": "cartpole_balance",
        "revs": revs,
        "frames_per_s": fps,
        "medians": {k: statistics.median(v) for k, v in fps.items()},
        f"ratios_over_{first}": {
            k: statistics.median([b / a for a, b in zip(fps[first], v, strict=True)]) for k, v in fps.items()
        },
        "frames_per_cpu_s": cpu_fps,
        "cpu_medians": {k: statistics.median(v) for k, v in cpu_fps.items()},
        f"cpu_ratios_over_{first}": {
            k: statistics.median([b / a for a, b in zip(cpu_fps[first], v, strict=True)])
            for k, v in cpu_fps.items()
        },
        "profile": profile(),
    }
    print(f"\n{out['machine']['cpu']}, torch {out['machine']['torch']}, one core, {args.pairs} pairs")
    print(f"{'code':14} {'frames/s':>10} {'x ' + first:>10} {'frames/CPU s':>13} {'x ' + first:>10}")
    for k in fps:
        print(
            f"{k:14} {out['medians'][k]:10.1f} {out[f'ratios_over_{first}'][k]:10.2f} "
            f"{out['cpu_medians'][k]:13.1f} {out[f'cpu_ratios_over_{first}'][k]:10.2f}"
        )
    p = out["profile"]
    print(
        f"\nupdate {p['update_ms']:.1f} ms, act {p['act_ms']:.2f} ms, render {p['render_ms']:.2f} ms, "
        f"physics frame {p['physics_frame_ms']:.3f} ms"
    )
    print(
        f"an update is {p['update_gflop']:.2f} GFLOP ({p['update_gflop_per_s']:.0f} GFLOP/s); the first conv "
        f"layer alone runs at {p['first_conv_gflop_per_s']:.0f} GFLOP/s, so the update at that rate would "
        f"take {p['update_floor_ms']:.1f} ms"
    )
    own = p["actor_encoder_own"]
    print(
        f"network.actor_encoder=own: update {statistics.median(own['update_ms_own']):.1f} ms against "
        f"{statistics.median(own['update_ms_critic']):.1f} ms, {own['speedup']:.2f}x slower (alternating), "
        f"{own['update_gflop']:.2f} GFLOP against {p['update_gflop']:.2f}; act {own['act_ms']:.2f} ms"
    )
    for op in p["update_top_ops"]:
        print(f"  {op['op']:36} {op['share']:6.1%}  {op['calls_per_update']:5.1f} calls an update")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
