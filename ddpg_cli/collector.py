"""Collecting: the training env, the exploration noise, the replay buffer and the behaviour
policy. One agent step is

    a = uniform in [-1, 1]                 during warm-up (agent.warmup_frames)
    a = clip(mu(s) + noise, -1, 1)         after it (noise.* scheduled by frame)
    env.step(a) -> buffer.add(s, a, r, s', terminated, done)

The collector stores exactly what the env gave. It knows nothing of updates or evaluation.
"""

from __future__ import annotations

import numpy as np

from ddpg_cli.agent.ddpg import DDPG
from ddpg_cli.agent.noise import make_noise, make_schedule
from ddpg_cli.agent.replay import make_buffer
from ddpg_cli.config import TrainConfig
from ddpg_cli.envs import env_rng_state, env_shapes, replay_frame_stack, set_env_rng_state


class Collector:
    """The env, the noise and the replay of one run, and the behaviour policy over them."""

    def __init__(self, cfg: TrainConfig, env, agent: DDPG) -> None:
        self.env, self.agent = env, agent
        self.obs_shape, self.act_dim = env_shapes(env)
        self.noise = make_noise(cfg.noise, self.act_dim, cfg.seed + 1)
        self.noise_schedule = make_schedule(cfg.noise)
        self.buffer = make_buffer(
            cfg.buffer,
            self.obs_shape,
            self.act_dim,
            cfg.seed + 2,
            env.observation_space.dtype,
            frame_stack=replay_frame_stack(cfg.env),
            gamma=float(cfg.agent.gamma),
        )
        self.rng = np.random.default_rng(cfg.seed + 3)  # warm-up actions
        self.warmup_frames = int(cfg.agent.warmup_frames)

    def select_action(self, obs: np.ndarray, frame: int) -> np.ndarray:
        """The behaviour action at `frame`: uniform during warm-up, then mu(s) + noise."""
        if frame < self.warmup_frames:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        return self.explore(self.agent.act(obs), frame)

    def explore(self, mu: np.ndarray, frame: int) -> np.ndarray:
        """The behaviour action: mu(s) plus this frame's noise, clipped to [-1, 1]."""
        if self.noise_schedule is not None:
            self.noise.sigma = self.noise_schedule(frame)
        return np.clip(mu + self.noise.sample(), -1.0, 1.0).astype(np.float32)

    def begin_episode(self) -> np.ndarray:
        """A new episode: the replay closes one left open (a resume after a stop mid-episode
        starts here, so no stored transition spans two episodes), the env resets, the noise
        restarts."""
        self.buffer.cut()
        obs, _ = self.env.reset()
        self.noise.reset()
        self.agent.observe(obs)
        return obs

    def step(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, float, bool, int]:
        """Step the env with `action` and store the transition: the next observation, the
        reward, whether the episode ended, and the frames the step ran."""
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self.agent.observe(next_obs)
        done = terminated or truncated
        self.buffer.add(obs, action, reward, next_obs, terminated, done)
        return next_obs, float(reward), done, info.get("frames", 1)

    # ---- state: what a checkpoint saves of it, and what resume restores --------------------
    def state(self) -> dict:
        return {
            "trainer_rng": self.rng.bit_generator.state,
            "noise": self.noise.state_dict(),
            "env_rng": env_rng_state(self.env),
        }

    def load_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state["trainer_rng"]
        self.noise.load_state_dict(state["noise"])
        set_env_rng_state(self.env, state["env_rng"])
