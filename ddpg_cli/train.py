"""The training loop, in one place: collect, update, evaluate, checkpoint.

    until train.frames frames:
        a = clip(mu(s) + noise, -1, 1)   (uniform random during warm-up)
        env.step(a) -> replay.add -> agent.update(replay.sample)   after warm-up
        at an episode's end: its train row in metrics.csv
        every eval.every frames: deterministic episodes on a separate env -> metrics, best.pt
        every checkpoint.every frames (at the next episode end): last.pt

`lockstep` is that loop, for one run and for a population's members together; `Every`,
`Until` and `Pending` are its schedules. Steps count environment frames: with action
repeat k one agent step is k frames. A `Trainer` is one run, made of what the loop does:
collecting (collector.py: env, noise, replay), learning (learner.py: the agent's updates),
evaluating (evaluator.py) and checkpointing (run_state.py: what last.pt saves and resume
restores, every piece's state side by side).
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from omegaconf import DictConfig

from ddpg_cli import checkpoint
from ddpg_cli.agent.ddpg import STATS, build_agent
from ddpg_cli.collector import Collector
from ddpg_cli.config import TrainConfig, to_dict
from ddpg_cli.envs import env_shapes, make_env
from ddpg_cli.evaluator import Evaluator
from ddpg_cli.learner import Learner
from ddpg_cli.metrics import Metrics, console, print_table, progress_bar, summary_table
from ddpg_cli.run_state import Checkpoints, Stateful
from ddpg_cli.runs import RunLock, record_frames, record_provenance, write_status
from ddpg_cli.runtime import (
    global_rng_state,
    resolve_device,
    seed_everything,
    set_global_rng_state,
    setup_torch,
    validate_train,
)


class Every:
    """Due each time the frame count crosses a multiple of `every` (one agent step can
    advance several frames)."""

    def __init__(self, every: int) -> None:
        self.every = every

    def __call__(self, prev: int, now: int) -> bool:
        return now // self.every > prev // self.every


class Until:
    """True while fewer than `total` frames have run."""

    def __init__(self, total: int) -> None:
        self.total = total

    def __call__(self, frame: int) -> bool:
        return frame < self.total


class Pending:
    """A periodic checkpoint that waits for the episode's end, so a resume starts from a
    reset, unless a whole period passes without one (long or endless episodes)."""

    def __init__(self, every: Every) -> None:
        self.every = every
        self.since: int | None = None

    def due(self, prev: int, now: int, episode_ended: bool) -> bool:
        if self.since is None and self.every(prev, now):
            self.since = now
        if self.since is None or not (episode_ended or now - self.since >= self.every.every):
            return False
        self.since = None
        return True


@dataclass
class EpisodeStats:
    """The running episode: return, frames, and its updates' summed STATS (kept on the
    device, read once at the episode's end)."""

    start_frame: int
    start_time: float
    stats_sum: torch.Tensor
    ret: float = 0.0
    length: int = 0
    updates: int = 0

    @classmethod
    def begin(cls, frame: int, n_stats: int, device) -> EpisodeStats:
        return cls(frame, time.perf_counter(), torch.zeros(n_stats, device=device))

    def next(self, frame: int, now: float) -> EpisodeStats:
        return EpisodeStats(frame, now, self.stats_sum.zero_())

    def row(self, frame: int, now: float) -> dict:
        """Its train row's return, length, rate and the mean losses of its updates."""
        row = {"return": self.ret, "length": self.length}
        row["sps"] = (frame - self.start_frame) / max(now - self.start_time, 1e-9)
        if self.updates:
            row |= dict(zip(STATS, (self.stats_sum / self.updates).tolist(), strict=True))
        return row


def _silent(unraisable) -> None:
    """sys.unraisablehook once a second SIGINT has stopped the process: nothing printed."""


class StopRequest:
    """SIGINT and SIGTERM ask the loop to stop after the current step, SIGUSR1 and SIGUSR2
    (SLURM's pre-emption or time-limit warning; a submitit job asks for USR2) at the end of
    the current episode (`due`); then it checkpoints and exits 0 (under SLURM the warning is
    then passed on: `pass_on_preemption`). A second SIGINT stops at once: a KeyboardInterrupt
    raised wherever the process is, so a checkpoint being written is abandoned and its temp
    file removed (checkpoint._atomic_write)."""

    SIGNALS = ("SIGINT", "SIGTERM", "SIGUSR1", "SIGUSR2")
    WARNINGS = ("SIGUSR1", "SIGUSR2")  # the run has time left: stop at the episode's end
    WAIT_STEPS = 1000  # at most this many loop steps (a dm_control episode at repeat 1)
    last: int | None = None  # the signal that stopped this process's last run (None: none)

    def __init__(self) -> None:
        self.signum: int | None = None
        self.waited = 0
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            # The process goes down from here. An object the interrupt cut off mid-construction
            # (np.savez's ZipFile while the replay is written) would print a finalizer's
            # traceback at exit, after the one line that says the run stopped at once.
            sys.unraisablehook = _silent
            raise KeyboardInterrupt
        self.signum = signum
        self.waited = 0

    def due(self, episode_over: bool) -> bool:
        """Whether the loop stops after this step: at once for SIGINT and SIGTERM; for a
        warning, at the end of the current episode (of every member's), so the checkpoint is
        one an uninterrupted run passes through too and the continued run is the same run,
        frame for frame; a later SIGINT or SIGTERM, or WAIT_STEPS steps, stop it sooner."""
        if self.signum is None:
            return False
        if episode_over or signal.Signals(self.signum).name not in self.WARNINGS:
            return True
        self.waited += 1
        return self.waited >= self.WAIT_STEPS

    def __enter__(self) -> StopRequest:
        for name in self.SIGNALS:
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: leave signals to the launcher
                break
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        StopRequest.last = self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""


class Trainer:
    """One run: its collector (env, noise, replay), learner (the agent's updates), evaluator
    and checkpoints, as `lockstep` steps them; itself the progress piece of its state (frame,
    episode, wall time, the global RNGs: run_state.py)."""

    def __init__(self, cfg: TrainConfig | DictConfig, run_dir: Path) -> None:
        self.cfg = cfg = validate_train(cfg)
        self.run_dir = Path(run_dir)
        setup_torch(cfg.threads)
        self.device = resolve_device(cfg.device)
        seed_everything(cfg.seed)
        env = make_env(cfg.env, cfg.seed)
        eval_env = make_env(cfg.env, cfg.seed, evaluation=True)
        obs_shape, act_dim = env_shapes(env)
        self.agent = build_agent(cfg, obs_shape, act_dim, self.device)
        self.collector = Collector(cfg, env, self.agent)
        self.learner = Learner(cfg, self.agent, self.collector.buffer, self.device)
        self.evaluator = Evaluator(cfg, self.agent, eval_env, self.run_dir)
        header = {
            "config": to_dict(cfg),
            "obs_shape": list(obs_shape),
            "obs_dtype": str(env.observation_space.dtype),
            "act_dim": act_dim,
            "versions": checkpoint.package_versions(),
        }
        pieces: dict[str, Stateful] = {"progress": self, "collector": self.collector}
        pieces |= {"learner": self.learner, "evaluator": self.evaluator}
        buffer, ckpt_dir = self.collector.buffer, self.run_dir / "checkpoints"
        self.checkpoints = Checkpoints(ckpt_dir, header, pieces, buffer, self.learner, cfg.checkpoint.buffer)
        self.frame = self.episode = 0
        self.resumed_from: int | None = None
        self.wall_offset = 0.0  # wall time already spent before a resume
        self.last_ep_return, self.interrupted = "-", ""
        self._start = time.perf_counter()
        self.attach_bar(None, None)

    # ---- state: the progress piece (run_state.py) -----------------------------------------
    def state(self) -> dict:
        wall = self.wall_offset + time.perf_counter() - self._start
        return {"step": self.frame, "episode": self.episode, "wall_time": wall, "rng": global_rng_state()}

    def load_state(self, state: dict) -> None:
        self.frame, self.episode = int(state["step"]), int(state["episode"])
        self.wall_offset = float(state["wall_time"])
        set_global_rng_state(state["rng"])

    # ---- the loop -----------------------------------------------------------------------
    def run(self, resume: bool = False) -> float:
        """Collect and update until train.frames frames; evaluate and checkpoint on schedule;
        stop cleanly (checkpoint first) on SIGINT / SIGTERM / SIGUSR1 / SIGUSR2."""
        cfg, total = self.cfg, int(self.cfg.train.frames)
        self.start(resume, StopRequest())
        try:
            with self.stop, progress_bar(total, cfg.logger.progress) as bar:
                task = bar.add_task(
                    "train", total=total, completed=self.frame, sps=0.0, ep_return="-", eval_return="-"
                )
                self.attach_bar(bar, task)
                lockstep(self, cfg, self.stop)
        finally:
            self.metrics.close()
        self.interrupted = self.stop.name
        print_summary(self)
        return self.evaluator.best if cfg.train.objective == "best" else self.evaluator.last

    def attach_bar(self, bar, task) -> None:
        """Where the run shows its progress (a population draws one bar for all: None)."""
        self.bar, self.bar_task = bar, task

    # ---- what the loop (`lockstep`) asks of what it steps: here one run, itself ----------
    @property
    def members(self) -> list[Trainer]:
        return [self]

    def act(self, observations: list[np.ndarray]) -> list[np.ndarray]:
        return [self.collector.select_action(observations[0], self.frame)]

    def update_all(self, progress: float) -> None:
        ep = self.episode_now
        ep.stats_sum += self.learner.update(progress)
        ep.updates += 1

    def start(self, resume: bool, stop: StopRequest) -> None:
        """What comes before the first step: the checkpoint (resume), the metrics sinks."""
        replay = None
        if resume:
            replay = self.checkpoints.resume(self.device, self.run_dir).record()
            self.resumed_from = self.frame
        record_provenance(self.run_dir, self.frame, replay)
        config = to_dict(self.cfg)
        self.metrics = Metrics(
            self.run_dir, self.cfg.logger, purge_step=self.frame + 1 if resume else None, config=config
        )
        self.stop = stop
        self._start = time.perf_counter()
        self.episode_now = EpisodeStats.begin(self.frame, len(STATS), self.device)
        self.run_start_frame = self.frame

    def begin_episode(self) -> np.ndarray:
        return self.collector.begin_episode()

    def advance(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool, int]:
        """Step the env with `action` and store the transition; count frames and return."""
        next_obs, reward, done, frames = self.collector.step(obs, action)
        self.frame += frames
        ep = self.episode_now
        ep.ret += reward
        ep.length += frames
        return next_obs, done, frames

    def end_episode(self) -> None:
        """The episode's train row (its return, and the mean losses of its updates)."""
        now = time.perf_counter()
        ep = self.episode_now
        self.episode += 1
        row = {"frame": self.frame, "kind": "train", "episode": self.episode}
        row |= {"wall_time": self.wall_offset + now - self._start, **ep.row(self.frame, now)}
        self.metrics.write(row)
        self.checkpoints.guard(self.frame, row)
        self.last_ep_return = f"{ep.ret:.1f}"
        self.episode_now = ep.next(self.frame, now)

    def evaluate_and_log(self) -> None:
        value = self.evaluator.evaluate(self.frame, self.metrics)
        wall = self.wall_offset + time.perf_counter() - self._start
        row = {
            "frame": self.frame,
            "kind": "eval",
            "episode": self.episode,
            "episodes": self.evaluator.episodes,
        }
        self.metrics.write({**row, "wall_time": wall, "return": value})
        if self.evaluator.improved():
            self.checkpoints.save_agent("best.pt", self.frame)
        if self.bar is not None:
            self.bar.update(self.bar_task, eval_return=f"{value:.1f}")

    def save_last(self, mid_episode: bool, stopping: bool = False) -> None:
        self.checkpoints.save_last(self.frame, mid_episode, stopping)

    def show_progress(self, frames: int, final: bool) -> None:
        if self.bar is not None and (self.frame % 256 < frames or final):
            elapsed = time.perf_counter() - self._start
            self.bar.update(
                self.bar_task,
                completed=self.frame,
                sps=(self.frame - self.run_start_frame) / max(elapsed, 1e-9),
                ep_return=self.last_ep_return,
            )


def print_summary(t: Trainer) -> None:
    """The run's summary table, and how to resume a run a signal stopped."""
    elapsed = time.perf_counter() - t._start
    resumed = f" (resumed at {t.resumed_from:,})" if t.resumed_from is not None else ""
    rows = {
        "run dir": str(t.run_dir),
        "frames": f"{t.frame:,}{resumed}",
        "episodes": t.episode,
        "wall time": f"{elapsed:.1f} s",
        "frames/s": (t.frame - t.run_start_frame) / max(elapsed, 1e-9),
        "final eval return": t.evaluator.last,
        "best eval return": t.evaluator.best,
        "checkpoint": str(t.checkpoints.path / "last.pt"),
    }
    if t.cfg.eval.video:
        rows["eval videos"] = f"{t.run_dir / 'videos'} ({t.evaluator.video_time:.1f} s recording)"
    print_table(summary_table(f"ddpg train: {t.cfg.env.id}", rows))
    if t.stop.signum:
        console.print(
            f"stopped by {t.stop.name} at frame {t.frame:,}; checkpoint written. "
            f"Resume with: ddpg train resume={t.run_dir}"
        )


class Stepped(Protocol):
    """What `lockstep` steps: one Trainer (itself its only member), or a population's members
    with their acting batched and one stacked update (population.py)."""

    @property
    def members(self) -> list[Trainer]: ...

    def act(self, observations: list[np.ndarray]) -> list[np.ndarray]:
        """Each member's behaviour action for its observation."""
        ...

    def update_all(self, progress: float) -> None:
        """One update of every member (its stats into its episode's sums)."""
        ...

    def show_progress(self, frames: int, final: bool) -> None: ...


def holds_a_batch(members: list[Trainer]) -> bool:
    """Whether every member's replay holds one batch (after a resume without its replay it may
    not, though warm-up is long over)."""
    return all(len(t.collector.buffer) >= t.learner.batch_size for t in members)


def lockstep(stepped: Stepped, cfg: TrainConfig, stop: StopRequest) -> None:
    """The training loop, the only one: every member acts, steps its env and stores the
    transition; then the update(s) once warm-up is over; then each member's episode end,
    evaluation and checkpoint as its schedule says (the same frames for all). Until
    train.frames frames, or a stop signal (after its checkpoint)."""
    members = stepped.members
    first = members[0]
    can_update_after, updates_per_step = first.learner.can_update_after, first.learner.updates_per_step
    until = Until(int(cfg.train.frames))
    evaluation = Every(int(cfg.eval.every))
    periodic = [Pending(Every(int(cfg.checkpoint.every))) for _ in members]
    # reset at the top of the loop: a checkpoint at an episode end comes first
    observations: list[np.ndarray | None] = [None] * len(members)
    # updates start after warm-up once every replay holds a batch (asked until it first does:
    # a resume that restored no replay refills one before its first update)
    ready = False
    while until(first.frame):
        current = [t.begin_episode() if o is None else o for t, o in zip(members, observations, strict=True)]
        prev = first.frame
        actions = stepped.act(current)
        steps = [t.advance(o, a) for t, o, a in zip(members, current, actions, strict=True)]
        ready = ready or (first.frame >= can_update_after and holds_a_batch(members))
        if ready:
            for _ in range(updates_per_step):
                stepped.update_all(first.frame / until.total)
        final = not until(first.frame)
        saved = [False] * len(members)
        for k, (t, (next_obs, done, _)) in enumerate(zip(members, steps, strict=True)):
            observations[k] = None if done else next_obs
            if done:
                t.end_episode()
            if evaluation(prev, t.frame) or final:
                t.evaluate_and_log()
            if periodic[k].due(prev, t.frame, done) or final:
                t.save_last(mid_episode=not done)
                saved[k] = True
        # asked after this step's work: a signal that came during it stops here, at this step
        stopping = stop.due(all(done for _, done, _ in steps))
        if stopping:  # this step's checkpoint, with the replay (checkpoint.buffer=false too)
            for t, (_, done, _), was_saved in zip(members, steps, saved, strict=True):
                if not (was_saved and t.checkpoints.save_buffer):
                    t.save_last(mid_episode=not done, stopping=True)
        stepped.show_progress(steps[0][2], final)
        if stopping:
            break


def pass_on_preemption() -> None:
    """Once a run stopped by SIGUSR1 or SIGUSR2 (a pre-emption or time-limit warning: SLURM
    sends the one its job asked for, submitit's jobs ask for USR2) has written its checkpoint
    and status and released its lock, give the signal to the handler that was in place before
    the run's own, else to the other one's. In a job that submitit started, that is
    submitit's: it requeues the job and exits, and the requeued job continues the run
    (cli._sweep_job). With no Python handler on either (a plain run), nothing happens."""
    caught, StopRequest.last = StopRequest.last, None
    usr = [getattr(signal, name) for name in StopRequest.WARNINGS if hasattr(signal, name)]
    if caught is None or caught not in usr:
        return
    for sig in sorted(usr, key=lambda s: s != caught):
        handler = signal.getsignal(sig)
        if callable(handler):
            handler(sig, None)
            return


def validated(cfg, run_dir: Path) -> TrainConfig:
    """The typed, checked config; a bad one is written to the run dir's status (as a failed
    start is) and raised."""
    try:
        return validate_train(cfg)
    except BaseException as err:
        with RunLock(run_dir):
            write_status(run_dir, "failed", error=f"{type(err).__name__}: {err}".splitlines()[0])
        raise


def train(cfg, run_dir: Path, resume: bool = False) -> float:
    """Train one run as `cfg` says inside `run_dir` (continuing it with `resume`); returns
    the final (or best: train.objective) eval return. A run directory another process is
    writing is refused before anything in it is touched. (A population: population.py.)"""
    cfg = validated(cfg, run_dir)
    with RunLock(run_dir):
        return _train_locked(cfg, run_dir, resume)


def ended_by(err: BaseException) -> tuple[str, dict]:
    """status.json for a run that raised: `failed` with the error, or `interrupted` for an
    exit or a second Ctrl-C (e.g. submitit's requeue when SLURM's warning comes before the
    loop has set its own handlers): not a failure, and its last checkpoint still continues."""
    line = f"{type(err).__name__}: {err}".splitlines()[0]
    if isinstance(err, SystemExit | KeyboardInterrupt):
        return "interrupted", {"stopped_by": line}
    return "failed", {"error": line}


def _train_locked(cfg, run_dir: Path, resume: bool) -> float:
    if resume:
        record_frames([run_dir], cfg.train.frames)
    write_status(run_dir, "running", pid=os.getpid(), host=socket.gethostname())
    try:
        trainer = Trainer(cfg, run_dir)
        try:
            value = trainer.run(resume=resume)
        finally:
            trainer.collector.env.close()
            trainer.evaluator.env.close()
    except BaseException as err:
        status, fields = ended_by(err)
        write_status(run_dir, status, **fields)
        raise
    status = "interrupted" if trainer.interrupted else "done"
    write_status(
        run_dir,
        status,
        final_eval=value,
        best_eval=trainer.evaluator.best,
        frames=trainer.frame,
        **({"signal": trainer.interrupted} if trainer.interrupted else {}),
    )
    return value
