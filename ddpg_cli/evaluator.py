"""Evaluating during training: eval.episodes deterministic episodes (mu(s), no noise, the actor
in eval mode) on an env of their own, seeded apart from the training env; with eval.video the
first is recorded as videos/eval-<frame>.mp4; with eval.q_stride the critic's estimates
beside the observed returns go to q.csv.gz (q_estimates.py). It keeps the last and the best
evaluation.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ddpg_cli.agent.ddpg import DDPG
from ddpg_cli.config import TrainConfig
from ddpg_cli.envs import env_rng_state, set_env_rng_state
from ddpg_cli.q_estimates import QRecorder, append_rows
from ddpg_cli.rollout import run_episodes
from ddpg_cli.video import VideoRecorder


class Evaluator:
    def __init__(self, cfg: TrainConfig, agent: DDPG, eval_env, run_dir: Path) -> None:
        self.agent, self.env, self.run_dir = agent, eval_env, run_dir
        self.episodes = int(cfg.eval.episodes)
        self.video, self.video_size = bool(cfg.eval.video), int(cfg.eval.video_size)
        self.q_stride, self.gamma = int(cfg.eval.q_stride), float(cfg.agent.gamma)
        self.best = -math.inf
        self.last = math.nan
        self.video_time = 0.0  # seconds of eval episodes recorded (rendering, encoding)

    def evaluate(self, frame: int, metrics) -> float:
        """The mean return of eval.episodes episodes at `frame` (a video of the first to
        `metrics` with eval.video); kept as the last evaluation."""
        returns = []
        trace = QRecorder(self.agent, self.gamma, self.q_stride, frame) if self.q_stride else None
        if self.video:
            t0 = time.perf_counter()
            recorder = VideoRecorder(self.video_size)
            returns += run_episodes(self.agent.act, self.env, 1, frame_hook=recorder, trace=trace)
            path = recorder.save(self.run_dir / "videos" / f"eval-{frame}.mp4")
            metrics.video("eval/video", path, recorder.frames, 30, frame)
            self.video_time += time.perf_counter() - t0
        returns += run_episodes(self.agent.act, self.env, self.episodes - len(returns), trace=trace)
        if trace is not None:
            append_rows(self.run_dir, trace.rows)
        self.last = float(np.mean(returns))
        return self.last

    def improved(self) -> bool:
        """Whether the last evaluation is the best so far (then it is the best)."""
        if self.last > self.best:
            self.best = self.last
            return True
        return False

    # ---- state: what a checkpoint saves of it, and what resume restores --------------------
    def state(self) -> dict:
        return {"best_eval": self.best, "last_eval": self.last, "eval_env_rng": env_rng_state(self.env)}

    def load_state(self, state: dict) -> None:
        self.best, self.last = float(state["best_eval"]), float(state["last_eval"])
        set_env_rng_state(self.env, state["eval_env_rng"])
