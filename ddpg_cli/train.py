"""The training loop, in one place: collect, update, evaluate, checkpoint.

    a = clip(mu(s) + noise, -1, 1)   (uniform random during warm-up)
    env.step(a) -> replay.add -> agent.update(replay.sample)   every agent step after warm-up
    every eval.every frames: deterministic episodes on a separate env -> metrics, best.pt
    every checkpoint.every frames: last.pt

Steps count environment frames: with action repeat k one agent step is k frames.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ddpg_cli import checkpoint
from ddpg_cli.agent.ddpg import DDPG
from ddpg_cli.agent.noise import make_noise
from ddpg_cli.agent.replay import make_buffer
from ddpg_cli.config import to_dict
from ddpg_cli.envs import make_env
from ddpg_cli.errors import Diverged
from ddpg_cli.metrics import Metrics, console, progress_bar, summary_table
from ddpg_cli.runtime import resolve_device, seed_everything, setup_torch, validate_train


def run_episodes(agent: DDPG, env: gym.Env, episodes: int, frame_hook=None) -> list[float]:
    """Deterministic episodes (no noise); `frame_hook(env)` is called after each reset/step."""
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        if frame_hook:
            frame_hook(env)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.act(obs))
            if frame_hook:
                frame_hook(env)
            total += reward
            done = terminated or truncated
        returns.append(total)
    return returns


def _crossed(prev: int, now: int, every: int) -> bool:
    return now // every > prev // every


class Trainer:
    def __init__(self, cfg, run_dir: Path) -> None:
        validate_train(cfg)
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        setup_torch(cfg.threads)
        self.device = resolve_device(cfg.device)
        seed_everything(cfg.seed)
        self.env = make_env(cfg.env, cfg.seed)
        self.eval_env = make_env(cfg.env, cfg.seed, evaluation=True)
        self.obs_shape = tuple(self.env.observation_space.shape)
        self.act_dim = int(self.env.action_space.shape[0])
        obs_dtype = self.env.observation_space.dtype
        self.agent = DDPG(cfg.agent, cfg.network, self.obs_shape, self.act_dim, self.device)
        self.noise = make_noise(cfg.noise, self.act_dim, cfg.seed + 1)
        self.buffer = make_buffer(cfg.buffer, self.obs_shape, self.act_dim, cfg.seed + 2, obs_dtype,
                                  frame_stack=cfg.env.frame_stack if cfg.env.pixels else None)
        self.rng = np.random.default_rng(cfg.seed + 3)
        self.ckpt_dir = self.run_dir / "checkpoints"
        self.frame = 0
        self.episode = 0
        self.best_eval = -math.inf
        self.last_eval = math.nan

    # ---- pieces -------------------------------------------------------------------------
    def select_action(self, obs: np.ndarray) -> np.ndarray:
        if self.frame < self.cfg.agent.warmup_steps:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        action = self.agent.act(obs) + self.noise.sample()
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def evaluate(self) -> float:
        returns = run_episodes(self.agent, self.eval_env, self.cfg.eval.episodes)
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
        bad = [k for k, v in (row or {}).items()
               if isinstance(v, float) and not math.isfinite(v) and k != "sps"]
        if not bad:
            for name, module in self.agent.modules().items():
                if not all(bool(torch.isfinite(p).all()) for p in module.parameters()):
                    bad.append(f"{name} parameters")
        if bad:
            last = self.ckpt_dir / "last.pt"
            kept = f"last good checkpoint: {last}" if last.exists() else "no checkpoint written"
            raise Diverged(f"training diverged at frame {self.frame}: non-finite "
                           f"{', '.join(bad)}; {kept}")

    def save(self, name: str) -> None:
        self.check_finite()
        checkpoint.save(self.ckpt_dir / name, self.payload())

    # ---- the loop -----------------------------------------------------------------------
    def run(self) -> float:
        cfg = self.cfg
        total = int(cfg.train.steps)
        metrics = Metrics(self.run_dir, cfg.logger.tensorboard)
        start = time.perf_counter()
        obs, _ = self.env.reset()
        self.noise.reset()
        ep_return, ep_len = 0.0, 0
        stats_sum: dict[str, torch.Tensor] = {}
        n_updates = 0
        ep_start_time, ep_start_frame = start, 0
        last_ep_return = "-"
        can_update_after = max(int(cfg.agent.warmup_steps), int(cfg.agent.batch_size))
        try:
            with progress_bar(total, cfg.logger.progress) as bar:
                task = bar.add_task("train", total=total, sps=0.0, ep_return="-", eval_return="-")
                while self.frame < total:
                    action = self.select_action(obs)
                    next_obs, reward, terminated, truncated, info = self.env.step(action)
                    self.buffer.add(obs, action, reward, next_obs, terminated,
                                    terminated or truncated)
                    obs = next_obs
                    prev = self.frame
                    frames = info.get("frames", 1)
                    self.frame += frames
                    ep_return += reward
                    ep_len += frames

                    if self.frame >= can_update_after:
                        for _ in range(cfg.agent.updates_per_step):
                            stats = self.agent.update(
                                self.buffer.sample(cfg.agent.batch_size, self.device)
                            )
                            for k, v in stats.items():
                                stats_sum[k] = stats_sum[k] + v if k in stats_sum else v
                            n_updates += 1

                    if terminated or truncated:
                        now = time.perf_counter()
                        self.episode += 1
                        row = {"step": self.frame, "kind": "train", "episode": self.episode,
                               "wall_time": now - start, "return": ep_return, "length": ep_len,
                               "sps": (self.frame - ep_start_frame) / max(now - ep_start_time, 1e-9)}
                        for k, v in stats_sum.items():
                            row[k] = float(v) / n_updates
                        metrics.write(row)
                        self.check_finite(row)
                        last_ep_return = f"{ep_return:.1f}"
                        stats_sum, n_updates = {}, 0
                        ep_start_time, ep_start_frame = now, self.frame
                        obs, _ = self.env.reset()
                        self.noise.reset()
                        ep_return, ep_len = 0.0, 0

                    final = self.frame >= total
                    if _crossed(prev, self.frame, cfg.eval.every) or final:
                        value = self.evaluate()
                        metrics.write({"step": self.frame, "kind": "eval",
                                       "episode": self.episode,
                                       "wall_time": time.perf_counter() - start, "return": value,
                                       "length": cfg.eval.episodes})
                        if value > self.best_eval:
                            self.best_eval = value
                            self.save("best.pt")
                        bar.update(task, eval_return=f"{value:.1f}")
                    if _crossed(prev, self.frame, cfg.checkpoint.every) or final:
                        self.save("last.pt")
                    if self.frame % 256 < frames or final:
                        elapsed = time.perf_counter() - start
                        bar.update(task, completed=self.frame, sps=self.frame / max(elapsed, 1e-9),
                                   ep_return=last_ep_return)
        finally:
            metrics.close()
        elapsed = time.perf_counter() - start
        console.print(summary_table(f"ddpg train: {cfg.env.id}", {
            "run dir": str(self.run_dir),
            "frames": f"{self.frame:,}",
            "episodes": self.episode,
            "wall time": f"{elapsed:.1f} s",
            "frames/s": self.frame / max(elapsed, 1e-9),
            "final eval return": self.last_eval,
            "best eval return": self.best_eval,
            "checkpoint": str(self.ckpt_dir / "last.pt"),
        }))
        return self.best_eval if cfg.train.objective == "best" else self.last_eval


def write_status(run_dir: Path, status: str, **fields) -> None:
    """status.json: `running`, `done` or `failed` (with the error), replaced atomically."""
    path = Path(run_dir) / "status.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"status": status, **fields}) + "\n")
    os.replace(tmp, path)


def train(cfg, run_dir: Path) -> float:
    """Train as `cfg` says inside `run_dir`; returns the final eval return."""
    write_status(run_dir, "running", pid=os.getpid(), host=socket.gethostname())
    try:
        trainer = Trainer(cfg, run_dir)
        try:
            value = trainer.run()
        finally:
            trainer.env.close()
            trainer.eval_env.close()
    except BaseException as err:
        write_status(run_dir, "failed", error=f"{type(err).__name__}: {err}".splitlines()[0])
        raise
    write_status(run_dir, "done", final_eval=value, best_eval=trainer.best_eval,
                 frames=trainer.frame)
    return value
