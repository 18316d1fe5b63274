"""`population.size=K`: K runs of one shape trained in lockstep in one process.

    ddpg train env=cartpole_balance population.size=5            # seeds 0..4
    ddpg train population.seeds=[0,1,2] population.tau=[0.001,0.005,0.01]

Each member is a `Trainer` of its own (env, eval env, noise, replay, networks, Adam state,
metrics, checkpoints) writing RUN_DIR/<member>/ as a separate run writes its directory,
`.hydra/config.yaml` included (the member's own config: its seed, population.size 1), so
`ddpg eval`, `plot`, `summarize` and `resume=` on a member work unchanged. What they share
is the update: `StackedUpdate` (agent/stacked.py) steps every member's networks at once,
and acting is one batched forward pass. `resume=RUN_DIR` continues every member.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from ddpg_cli.agent.stacked import StackedUpdate
from ddpg_cli.agent.update import Nets, Settings
from ddpg_cli.config import POPULATION_VARIED, PopulationConfig, TrainConfig, to_dict
from ddpg_cli.errors import UserError
from ddpg_cli.metrics import console, print_table, progress_bar, summary_table
from ddpg_cli.runs import RunLock, record_frames, write_status
from ddpg_cli.train import StopRequest, Trainer, ended_by, lockstep, validated


def _set(cfg: TrainConfig, dotted: str, value) -> TrainConfig:
    group, key = dotted.split(".")
    return replace(cfg, **{group: replace(getattr(cfg, group), **{key: value})})


def is_population(cfg: TrainConfig) -> bool:
    """population.size > 1, or members named by population.seeds (a population of 1)."""
    return cfg.population.size > 1 or bool(cfg.population.seeds)


def member_dirs(run_dir: Path) -> list[Path]:
    """The directories that hold a run's checkpoints: a population's members, else itself."""
    stored = OmegaConf.load(Path(run_dir) / ".hydra" / "config.yaml")
    pop = OmegaConf.select(stored, "population", default=None)
    if pop is None or not (pop.get("size", 1) > 1 or pop.get("seeds")):
        return [Path(run_dir)]
    from ddpg_cli.config import load_train_config

    return [Path(run_dir) / name for name, _, _ in members(load_train_config(stored))]


def members(cfg: TrainConfig) -> list[tuple[str, TrainConfig, list[str]]]:
    """Each member's directory name, config (population.size 1) and its own overrides."""
    pop = cfg.population
    seeds = list(pop.seeds) or [cfg.seed + k for k in range(pop.size)]
    out = []
    for k, seed in enumerate(seeds):
        member = replace(cfg, seed=int(seed), population=PopulationConfig(), resume=None)
        overrides = [f"seed={seed}"]
        for key, dotted in POPULATION_VARIED.items():
            values = getattr(pop, key)
            if values:
                member = _set(member, dotted, float(values[k]))
                overrides.append(f"{dotted}={values[k]}")
        out.append((",".join(overrides), member, overrides))
    return out


def write_member_dir(run_dir: Path, member_dir: Path, cfg: TrainConfig, own: list[str]) -> None:
    """The member's .hydra/: its config, the population's overrides with its own in place of
    population.*, and Hydra's record of the population's choices (for plot's grouping)."""
    hydra = member_dir / ".hydra"
    hydra.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(OmegaConf.create(to_dict(cfg)), hydra / "config.yaml")
    parent = run_dir / ".hydra"
    given = list(OmegaConf.load(parent / "overrides.yaml")) if (parent / "overrides.yaml").is_file() else []
    own_keys = {o.split("=", 1)[0] for o in own}
    kept = [
        str(o)
        for o in given
        if not str(o).lstrip("+~").startswith("population.") and str(o).split("=", 1)[0] not in own_keys
    ]
    OmegaConf.save(OmegaConf.create([*kept, *own]), hydra / "overrides.yaml")
    if (parent / "hydra.yaml").is_file():
        shutil.copy2(parent / "hydra.yaml", hydra / "hydra.yaml")


def check_population(cfg: TrainConfig) -> None:
    if cfg.network.kind != "mlp" or cfg.env.pixels:
        raise UserError(
            "population.size>1 needs state observations and network=mlp (the stacked fused update)"
        )
    if cfg.agent.cudagraphs:
        raise UserError("population.size>1 does not capture CUDA graphs: set agent.cudagraphs=false")
    from ddpg_cli.config import stacked_unsupported

    beyond = stacked_unsupported(cfg.agent, cfg.network)
    if beyond:
        raise UserError(f"population.size>1 runs DDPG's fused update, not {', '.join(beyond)}")


class Population:
    """K Trainers in lockstep, one stacked update (see the module docstring)."""

    def __init__(self, cfg: TrainConfig, run_dir: Path) -> None:
        check_population(cfg)
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.members = []
        for name, member_cfg, own in members(cfg):
            member_dir = self.run_dir / name
            if not (member_dir / ".hydra" / "config.yaml").is_file():
                write_member_dir(self.run_dir, member_dir, member_cfg, own)
            self.members.append(Trainer(member_cfg, member_dir))
        first = self.members[0]
        self.device = first.device
        nets = [
            Nets(
                t.agent.actor,
                t.agent.critic,
                *((t.agent.actor_target, t.agent.critic_target) if t.agent.target_networks else ()),
            )
            for t in self.members
        ]
        # each member's precision as its agent resolved it (fp32 where bf16 cannot apply)
        settings = [replace(Settings.of(t.cfg.agent), precision=t.agent.precision) for t in self.members]
        self.update = StackedUpdate(nets, settings, self.device)
        for k, t in enumerate(self.members):
            t.learner.use_updater(self.update.member(k))  # its optimisers' state; the update is ours

    # ---- one lockstep step --------------------------------------------------------------
    def act(self, observations: list[np.ndarray]) -> list[np.ndarray]:
        first = self.members[0]
        pairs = zip(self.members, observations, strict=True)
        if first.frame < first.collector.warmup_frames:
            return [t.collector.select_action(o, t.frame) for t, o in pairs]
        x = torch.as_tensor(np.stack(observations), device=self.device).unsqueeze(1)
        mu = self.update.act(x).squeeze(1).cpu().numpy()
        return [t.collector.explore(m, t.frame) for t, m in zip(self.members, mu, strict=True)]

    def update_all(self, progress: float) -> None:
        size = self.members[0].learner.batch_size
        buffers = [(t.collector.buffer, t.learner.device_replay) for t in self.members]
        batches = [
            buffer.sample_device(size) if on_device else buffer.sample(size, self.device, progress)
            for buffer, on_device in buffers  # with a GPU each member's replay lives there
        ]
        keys = [key for key in batches[0] if key != "idx"]
        if len(batches) == 1:  # a view, not a copy: the single run's kernels see the same strides
            batch = {key: batches[0][key].unsqueeze(0) for key in keys}
        else:
            batch = {key: torch.stack([b[key] for b in batches]) for key in keys}
        stats, td_error = self.update(batch)
        for k, (t, b) in enumerate(zip(self.members, batches, strict=True)):
            t.episode_now.stats_sum += stats[k]
            t.episode_now.updates += 1
            if t.collector.buffer.prioritized:
                t.collector.buffer.update_priorities(b["idx"], td_error[k].abs())

    # ---- the loop: train.lockstep, the one a single run uses --------------------------
    def run(self, resume: bool = False) -> list[float]:
        """Train every member to train.frames; each evaluates and checkpoints on its own
        schedule (the same frames for all: they step in lockstep)."""
        cfg = self.cfg
        self.stop = stop = StopRequest()
        for t in self.members:
            t.start(resume, stop)  # the population draws one bar for all (members have none)
        frames = {t.frame for t in self.members}
        if len(frames) > 1:
            raise UserError(
                f"the members' checkpoints are at different frames {sorted(frames)}; resume each alone"
            )
        self.start, self.start_frame = time.perf_counter(), self.members[0].frame
        total = int(cfg.train.frames)
        try:
            with stop, progress_bar(total, cfg.logger.progress) as self.bar:
                self.task = self.bar.add_task(
                    "train", total=total, completed=self.start_frame, sps=0.0, ep_return="-", eval_return="-"
                )
                lockstep(self, cfg, stop)
        finally:
            for t in self.members:
                t.metrics.close()
        for t in self.members:
            t.interrupted = stop.name
        self.print_summary(time.perf_counter() - self.start, self.start_frame, stop)
        best = cfg.train.objective == "best"
        return [t.evaluator.best if best else t.evaluator.last for t in self.members]

    def show_progress(self, frames: int, final: bool) -> None:
        first = self.members[0]
        if not (first.frame % 256 < frames or final):
            return
        evals = [t.evaluator.last for t in self.members]
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        self.bar.update(
            self.task,
            completed=first.frame,
            sps=len(self.members) * (first.frame - self.start_frame) / elapsed,
            ep_return=first.last_ep_return,
            eval_return=f"{np.nanmean(evals):.1f}" if not all(np.isnan(evals)) else "-",
        )

    def print_summary(self, elapsed: float, start_frame: int, stop) -> None:
        first = self.members[0]
        k = len(self.members)
        rows = {
            "run dir": str(self.run_dir),
            "members": k,
            "frames (each)": f"{first.frame:,}",
            "wall time": f"{elapsed:.1f} s",
            "frames/s (all members)": k * (first.frame - start_frame) / max(elapsed, 1e-9),
        }
        rows |= {f"final eval {t.run_dir.name}": t.evaluator.last for t in self.members}
        print_table(summary_table(f"ddpg train: {self.cfg.env.id}, population of {k}", rows))
        if stop.signum:
            console.print(
                f"stopped by {stop.name} at frame {first.frame:,}; checkpoints written. "
                f"Resume with: ddpg train resume={self.run_dir}"
            )


def train_population(cfg: TrainConfig, run_dir: Path, resume: bool = False) -> float:
    """Train a population in run_dir; returns the members' mean final (or best) eval."""
    run_dir = Path(run_dir)
    cfg = validated(cfg, run_dir)
    with contextlib.ExitStack() as locks:
        locks.enter_context(RunLock(run_dir))
        write_status(
            run_dir, "running", pid=os.getpid(), host=socket.gethostname(), members=cfg.population.size
        )
        try:
            pop = Population(cfg, run_dir)
            for t in pop.members:
                locks.enter_context(RunLock(t.run_dir))
                write_status(t.run_dir, "running", pid=os.getpid(), host=socket.gethostname())
            if resume:
                record_frames([run_dir, *(t.run_dir for t in pop.members)], cfg.train.frames)
            try:
                values = pop.run(resume=resume)
            finally:
                for t in pop.members:
                    t.collector.env.close()
                    t.evaluator.env.close()
        except BaseException as err:
            status, fields = ended_by(err)
            write_status(run_dir, status, **fields)
            for member_dir in (p for p in run_dir.iterdir() if (p / "status.json").is_file()):
                write_status(member_dir, status, **fields)
            raise
        status = "interrupted" if pop.members[0].interrupted else "done"
        for t, value in zip(pop.members, values, strict=True):
            extra = {"signal": t.interrupted} if t.interrupted else {}
            write_status(
                t.run_dir, status, final_eval=value, best_eval=t.evaluator.best, frames=t.frame, **extra
            )
        mean = float(np.mean(values))
        write_status(
            run_dir,
            status,
            members=[t.run_dir.name for t in pop.members],
            mean_eval=mean,
            frames=pop.members[0].frame,
        )
        return mean
