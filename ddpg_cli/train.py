"""The training loop, in one place: collect, update, evaluate, checkpoint.

    until train.frames frames:
        a = clip(mu(s) + noise, -1, 1)   (uniform random during warm-up)
        env.step(a) -> replay.add -> agent.update(replay.sample)   after warm-up
        at an episode's end: its train row in metrics.csv
        every eval.every frames: deterministic episodes on a separate env -> metrics, best.pt
        every checkpoint.every frames (at the next episode end): last.pt

`lockstep` is that loop, for one run and for a population's members together; `Every`,
`Until` and `Pending` are its schedules. Steps count environment frames: with action
repeat k one agent step is k frames.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from omegaconf import DictConfig

from ddpg_cli import checkpoint
from ddpg_cli.agent.ddpg import STATS, build_agent
from ddpg_cli.agent.noise import make_noise, make_schedule
from ddpg_cli.agent.replay import make_buffer
from ddpg_cli.config import TrainConfig, to_dict
from ddpg_cli.envs import env_rng_state, make_env, replay_frame_stack, set_env_rng_state
from ddpg_cli.errors import Diverged, UserError
from ddpg_cli.metrics import Metrics, console, print_table, progress_bar, summary_table
from ddpg_cli.rollout import run_episodes
from ddpg_cli.runs import RunLock, record_frames, truncate_metrics, write_status
from ddpg_cli.runtime import (
    global_rng_state,
    resolve_device,
    seed_everything,
    set_global_rng_state,
    setup_torch,
    validate_train,
)
from ddpg_cli.video import VideoRecorder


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


class StopRequest:
    """SIGINT, SIGTERM and SIGUSR1 (SLURM's pre-emption warning) ask the loop to stop after
    the current step, checkpoint and exit 0; a second SIGINT stops at once."""

    SIGNALS = ("SIGINT", "SIGTERM", "SIGUSR1")

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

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

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""


class Trainer:
    def __init__(self, cfg: TrainConfig | DictConfig, run_dir: Path) -> None:
        self.cfg = cfg = validate_train(cfg)
        self.run_dir = Path(run_dir)
        setup_torch(cfg.threads)
        self.device = resolve_device(cfg.device)
        seed_everything(cfg.seed)
        self.env = make_env(cfg.env, cfg.seed)
        self.eval_env = make_env(cfg.env, cfg.seed, evaluation=True)
        obs_space, act_space = self.env.observation_space, self.env.action_space
        assert obs_space.shape is not None and act_space.shape is not None
        self.obs_shape = tuple(obs_space.shape)
        self.act_dim = int(act_space.shape[0])
        obs_dtype = self.env.observation_space.dtype
        self.agent = build_agent(cfg, self.obs_shape, self.act_dim, self.device)
        self.noise = make_noise(cfg.noise, self.act_dim, cfg.seed + 1)
        self.noise_schedule = make_schedule(cfg.noise)
        self.buffer = make_buffer(
            cfg.buffer,
            self.obs_shape,
            self.act_dim,
            cfg.seed + 2,
            obs_dtype,
            frame_stack=replay_frame_stack(cfg.env),
            gamma=float(cfg.agent.gamma),
        )
        self.rng = np.random.default_rng(cfg.seed + 3)
        # with a GPU the replay lives there too; agent.cudagraphs replays one captured graph
        self.device_replay = (
            self.device.type == "cuda"
            and getattr(self.buffer, "packed", False)
            and not self.buffer.prioritized
        )
        if self.device_replay:
            self.buffer.to_device(self.device)
        # read in the hot loop: plain ints, no OmegaConf lookups
        self.warmup_frames, self.batch_size = int(cfg.agent.warmup_frames), int(cfg.agent.batch_size)
        self.updates_per_step = int(cfg.agent.updates_per_step)
        self.can_update_after = max(self.warmup_frames, self.batch_size)
        self.graphed = self._graphed_step() if cfg.agent.cudagraphs else None
        # the first update's time is reported: it includes torch.compile's
        self._compile_pending = self.agent.update_kind == "compiled"
        self.ckpt_dir = self.run_dir / "checkpoints"
        self.frame = 0
        self.episode = 0
        self.best_eval = -math.inf
        self.last_eval = math.nan
        self.resumed_from: int | None = None
        self.redone = 0
        self.wall_offset = 0.0  # wall time already spent before a resume
        self.video_time = 0.0  # seconds of eval episodes recorded (rendering, encoding)
        self.last_ep_return = "-"
        self.interrupted = ""
        self._start = time.perf_counter()

    def _graphed_step(self):
        """agent.cudagraphs: the whole update (a device-side sample included) as one CUDA graph."""
        if not (self.device_replay and self.agent.update_kind == "fused"):
            raise UserError(
                "agent.cudagraphs=true needs device=cuda, MLP networks with "
                "agent.update=fused, flat observations and buffer=uniform"
            )
        from ddpg_cli.agent.graphs import GraphedStep

        return GraphedStep(self._device_update)

    # ---- pieces -------------------------------------------------------------------------
    def select_action(self, obs: np.ndarray) -> np.ndarray:
        if self.frame < self.warmup_frames:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        return self.explore(self.agent.act(obs))

    def explore(self, mu: np.ndarray) -> np.ndarray:
        """The behaviour action: mu(s) plus this frame's noise, clipped to [-1, 1]."""
        if self.noise_schedule is not None:
            self.noise.sigma = self.noise_schedule(self.frame)
        return np.clip(mu + self.noise.sample(), -1.0, 1.0).astype(np.float32)

    def _device_update(self) -> torch.Tensor:
        return self.agent.update(self.buffer.sample_device(self.batch_size))[0]

    def update(self, progress: float) -> torch.Tensor:
        """One update on a fresh batch (the captured graph, a device-side sample or a host
        one); returns the agent's STATS tensor. `progress` in [0, 1] anneals PER's beta."""
        if self.graphed is not None:
            return self.graphed()
        if self.device_replay:
            return self._device_update()
        batch = self.buffer.sample(self.batch_size, self.device, progress)
        t0 = time.perf_counter()
        stats, td_error = self.agent.update(batch)
        if self._compile_pending:
            self._compile_pending = False
            console.print(
                f"agent.update=compiled: the first update (torch.compile) took "
                f"{time.perf_counter() - t0:.1f} s"
            )
        if self.buffer.prioritized:
            self.buffer.update_priorities(batch["idx"], td_error.abs())
        return stats

    def evaluate(self) -> float:
        """eval.episodes deterministic episodes; with eval.video the first is recorded as
        videos/eval-<frame>.mp4 and sent to the metrics sinks."""
        episodes = int(self.cfg.eval.episodes)
        returns = []
        if self.cfg.eval.video:
            t0 = time.perf_counter()
            recorder = VideoRecorder(int(self.cfg.eval.video_size))
            returns += run_episodes(self.agent.act, self.eval_env, 1, frame_hook=recorder)
            path = recorder.save(self.run_dir / "videos" / f"eval-{self.frame}.mp4")
            self.metrics.video("eval/video", path, recorder.frames, 30, self.frame)
            self.video_time += time.perf_counter() - t0
        returns += run_episodes(self.agent.act, self.eval_env, episodes - len(returns))
        self.last_eval = float(np.mean(returns))
        return self.last_eval

    def payload(self) -> dict:
        return {
            "config": to_dict(self.cfg),
            "step": self.frame,
            "episode": self.episode,
            "obs_shape": list(self.obs_shape),
            "obs_dtype": str(self.env.observation_space.dtype),
            "act_dim": self.act_dim,
            "best_eval": self.best_eval,
            "last_eval": self.last_eval,
            "versions": checkpoint.package_versions(),
            "agent": self.agent.state_dict(),
        }

    def check_finite(self, row: dict | None = None) -> None:
        """Stop on a non-finite loss or parameter, before it can reach a checkpoint."""
        bad = [
            k for k, v in (row or {}).items() if isinstance(v, float) and not math.isfinite(v) and k != "sps"
        ]
        if not bad:
            for name, module in self.agent.modules().items():
                if not all(bool(torch.isfinite(p).all()) for p in module.parameters()):
                    bad.append(f"{name} parameters")
        if bad:
            last = self.ckpt_dir / "last.pt"
            kept = f"last good checkpoint: {last}" if last.exists() else "no checkpoint written"
            raise Diverged(f"training diverged at frame {self.frame}: non-finite {', '.join(bad)}; {kept}")

    def save(self, name: str) -> None:
        """An agent checkpoint (what `ddpg eval` needs), e.g. best.pt."""
        self.check_finite()
        checkpoint.save(self.ckpt_dir / name, self.payload())

    def save_last(self, mid_episode: bool) -> None:
        """last.pt: everything a continuation needs, the replay buffer in its own .npz.

        The buffer file is named by frame and written first; last.pt names it and its
        checksum; older buffer files go only once the new last.pt is in place.
        """
        self.check_finite()
        extra: dict = {}
        if self.cfg.checkpoint.buffer:
            name = f"buffer-{self.frame}.npz"
            sha = checkpoint.save_arrays(self.ckpt_dir / name, self.buffer.state_arrays())
            extra = {"buffer_file": name, "buffer_sha256": sha}
        checkpoint.save(
            self.ckpt_dir / "last.pt",
            {
                **self.payload(),
                **extra,
                "mid_episode": mid_episode,
                "wall_time": self.wall_offset + time.perf_counter() - self._start,
                "rng": global_rng_state(),
                "trainer_rng": self.rng.bit_generator.state,
                "noise": self.noise.state_dict(),
                "env_rng": env_rng_state(self.env),
                "eval_env_rng": env_rng_state(self.eval_env),
            },
        )
        for old in self.ckpt_dir.glob("buffer-*.npz"):
            if old.name != extra.get("buffer_file"):
                old.unlink(missing_ok=True)

    def restore(self) -> None:
        """Continue from checkpoints/last.pt: all state, the buffer, the metrics position."""
        data = checkpoint.load(self.ckpt_dir / "last.pt", map_location=self.device)
        if list(data["obs_shape"]) != list(self.obs_shape) or data["act_dim"] != self.act_dim:
            raise UserError("the checkpoint's shapes do not fit this run's env")
        self.agent.load_state_dict(data["agent"])
        self.noise.load_state_dict(data["noise"])
        self.rng.bit_generator.state = data["trainer_rng"]
        set_global_rng_state(data["rng"])
        set_env_rng_state(self.env, data["env_rng"])
        set_env_rng_state(self.eval_env, data["eval_env_rng"])
        self.frame, self.episode = int(data["step"]), int(data["episode"])
        self.best_eval, self.last_eval = float(data["best_eval"]), float(data["last_eval"])
        if "buffer_file" in data:
            arrays = checkpoint.load_arrays(self.ckpt_dir / data["buffer_file"], data["buffer_sha256"])
            self.buffer.load_state_arrays(arrays)
        self.resumed_from = self.frame
        self.wall_offset = float(data["wall_time"])
        self.redone = truncate_metrics(self.run_dir / "metrics.csv", self.frame)
        note = (
            ""
            if "buffer_file" in data
            else "; no replay buffer was saved (checkpoint.buffer=false): it starts empty"
        )
        partial = checkpoint.remove_partial_writes(self.ckpt_dir)  # under the run's lock
        if partial:
            note += f"; removed {partial} partial checkpoint file(s) an interrupted write left"
        console.print(
            f"resumed {self.run_dir} at frame {self.frame:,} from last.pt; "
            f"{self.redone:,} frames logged after it are redone{note}"
        )

    # ---- the loop -----------------------------------------------------------------------
    def run(self, resume: bool = False) -> float:
        """Collect and update until train.frames frames; evaluate and checkpoint on schedule;
        stop cleanly (checkpoint first) on SIGINT / SIGTERM / SIGUSR1."""
        cfg = self.cfg
        self.start(resume, StopRequest())
        try:
            with self.stop, progress_bar(int(cfg.train.frames), cfg.logger.progress) as self.bar:
                self.bar_task = self.bar.add_task(
                    "train",
                    total=int(cfg.train.frames),
                    completed=self.frame,
                    sps=0.0,
                    ep_return="-",
                    eval_return="-",
                )
                lockstep(self, cfg, self.stop)
        finally:
            self.metrics.close()
        self.interrupted = self.stop.name
        self.print_summary()
        return self.best_eval if cfg.train.objective == "best" else self.last_eval

    # ---- what the loop (`lockstep`) asks of what it steps: here one run, itself ----------
    @property
    def members(self) -> list[Trainer]:
        return [self]

    def act(self, observations: list[np.ndarray]) -> list[np.ndarray]:
        return [self.select_action(observations[0])]

    def update_all(self, progress: float) -> None:
        ep = self.episode_now
        ep.stats_sum += self.update(progress)
        ep.updates += 1

    def start(self, resume: bool, stop: StopRequest) -> None:
        """What comes before the first step: the checkpoint (resume), the metrics sinks."""
        if resume:
            self.restore()
        self.metrics = Metrics(
            self.run_dir,
            self.cfg.logger,
            purge_step=self.frame + 1 if resume else None,
            config=to_dict(self.cfg),
        )
        self.stop = stop
        self._start = time.perf_counter()
        self.episode_now = EpisodeStats.begin(self.frame, len(STATS), self.device)
        self.run_start_frame = self.frame

    def begin_episode(self) -> np.ndarray:
        obs, _ = self.env.reset()
        self.noise.reset()
        self.agent.observe(obs)
        return obs

    def advance(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool, int]:
        """Step the env with `action` and store the transition; count frames and return."""
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self.agent.observe(next_obs)
        done = terminated or truncated
        self.buffer.add(obs, action, reward, next_obs, terminated, done)
        frames = info.get("frames", 1)
        self.frame += frames
        ep = self.episode_now
        ep.ret += float(reward)
        ep.length += frames
        return next_obs, done, frames

    def end_episode(self) -> None:
        """The episode's train row (its return, and the mean losses of its updates)."""
        now = time.perf_counter()
        ep = self.episode_now
        self.episode += 1
        row = {
            "frame": self.frame,
            "kind": "train",
            "episode": self.episode,
            "wall_time": self.wall_offset + now - self._start,
            "return": ep.ret,
            "length": ep.length,
            "sps": (self.frame - ep.start_frame) / max(now - ep.start_time, 1e-9),
        }
        if ep.updates:
            row |= dict(zip(STATS, (ep.stats_sum / ep.updates).tolist(), strict=True))
        self.metrics.write(row)
        self.check_finite(row)
        self.last_ep_return = f"{ep.ret:.1f}"
        self.episode_now = ep.next(self.frame, now)

    def evaluate_and_log(self) -> None:
        value = self.evaluate()
        self.metrics.write(
            {
                "frame": self.frame,
                "kind": "eval",
                "episode": self.episode,
                "episodes": self.cfg.eval.episodes,
                "wall_time": self.wall_offset + time.perf_counter() - self._start,
                "return": value,
            }
        )
        if value > self.best_eval:
            self.best_eval = value
            self.save("best.pt")
        self.bar.update(self.bar_task, eval_return=f"{value:.1f}")

    def show_progress(self, frames: int, final: bool) -> None:
        if self.frame % 256 < frames or final:
            elapsed = time.perf_counter() - self._start
            self.bar.update(
                self.bar_task,
                completed=self.frame,
                sps=(self.frame - self.run_start_frame) / max(elapsed, 1e-9),
                ep_return=self.last_ep_return,
            )

    def print_summary(self) -> None:
        elapsed = time.perf_counter() - self._start
        rows = {
            "run dir": str(self.run_dir),
            "frames": f"{self.frame:,}"
            + (f" (resumed at {self.resumed_from:,})" if self.resumed_from is not None else ""),
            "episodes": self.episode,
            "wall time": f"{elapsed:.1f} s",
            "frames/s": (self.frame - self.run_start_frame) / max(elapsed, 1e-9),
            "final eval return": self.last_eval,
            "best eval return": self.best_eval,
            "checkpoint": str(self.ckpt_dir / "last.pt"),
        }
        if self.cfg.eval.video:
            rows["eval videos"] = f"{self.run_dir / 'videos'} ({self.video_time:.1f} s recording)"
        print_table(summary_table(f"ddpg train: {self.cfg.env.id}", rows))
        if self.stop.signum:
            console.print(
                f"stopped by {self.stop.name} at frame {self.frame:,}; checkpoint written. "
                f"Resume with: ddpg train resume={self.run_dir}"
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


def lockstep(stepped: Stepped, cfg: TrainConfig, stop: StopRequest) -> None:
    """The training loop, the only one: every member acts, steps its env and stores the
    transition; then the update(s) once warm-up is over; then each member's episode end,
    evaluation and checkpoint as its schedule says (the same frames for all). Until
    train.frames frames, or a stop signal (after its checkpoint)."""
    members = stepped.members
    first = members[0]
    until = Until(int(cfg.train.frames))
    evaluation = Every(int(cfg.eval.every))
    periodic = [Pending(Every(int(cfg.checkpoint.every))) for _ in members]
    # reset at the top of the loop: a checkpoint at an episode end comes first
    observations: list[np.ndarray | None] = [None] * len(members)
    while until(first.frame):
        current = [t.begin_episode() if o is None else o for t, o in zip(members, observations, strict=True)]
        prev = first.frame
        actions = stepped.act(current)
        steps = [t.advance(o, a) for t, o, a in zip(members, current, actions, strict=True)]
        if first.frame >= first.can_update_after:
            for _ in range(first.updates_per_step):
                stepped.update_all(first.frame / until.total)
        final = not until(first.frame)
        for k, (t, (next_obs, done, _)) in enumerate(zip(members, steps, strict=True)):
            observations[k] = None if done else next_obs
            if done:
                t.end_episode()
            if evaluation(prev, t.frame) or final:
                t.evaluate_and_log()
            if periodic[k].due(prev, t.frame, done) or final or stop.signum:
                t.save_last(mid_episode=not done)
        stepped.show_progress(steps[0][2], final)
        if stop.signum:
            break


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


def _train_locked(cfg, run_dir: Path, resume: bool) -> float:
    if resume:
        record_frames([run_dir], cfg.train.frames)
    write_status(run_dir, "running", pid=os.getpid(), host=socket.gethostname())
    try:
        trainer = Trainer(cfg, run_dir)
        try:
            value = trainer.run(resume=resume)
        finally:
            trainer.env.close()
            trainer.eval_env.close()
    except BaseException as err:
        write_status(run_dir, "failed", error=f"{type(err).__name__}: {err}".splitlines()[0])
        raise
    status = "interrupted" if trainer.interrupted else "done"
    write_status(
        run_dir,
        status,
        final_eval=value,
        best_eval=trainer.best_eval,
        frames=trainer.frame,
        **({"signal": trainer.interrupted} if trainer.interrupted else {}),
    )
    return value
