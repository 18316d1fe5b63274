"""Episodes of a policy on an env: what evaluation, `ddpg eval`, videos and the random
baseline of `ddpg plot` all run."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np


def run_episodes(
    policy: Callable[[np.ndarray], np.ndarray], env: gym.Env, episodes: int, frame_hook=None
) -> list[float]:
    """Episode returns of `policy(obs) -> action`; `frame_hook(env)` runs after each reset/step."""
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        if frame_hook:
            frame_hook(env)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            if frame_hook:
                frame_hook(env)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns
