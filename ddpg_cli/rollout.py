"""Episodes of a policy on an env: what evaluation, `ddpg eval`, videos and the random
baseline of `ddpg plot` all run."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np


def run_episodes(
    policy: Callable[[np.ndarray], np.ndarray], env: gym.Env, episodes: int, frame_hook=None, trace=None
) -> list[float]:
    """Episode returns of `policy(obs) -> action`; `frame_hook(env)` runs after each reset/step;
    `trace` (q_estimates.QRecorder) sees each step's obs, action and reward, `on_step`, and
    each episode's last observation and whether it terminated, `on_end`."""
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        if frame_hook:
            frame_hook(env)
        total, done = 0.0, False
        while not done:
            action = policy(obs)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            if frame_hook:
                frame_hook(env)
            if trace is not None:
                trace.on_step(obs, action, float(reward))
            obs = next_obs
            total += float(reward)
            done = terminated or truncated
        if trace is not None:
            trace.on_end(obs, bool(terminated))
        returns.append(total)
    return returns
