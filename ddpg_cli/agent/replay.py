"""A preallocated ring buffer of transitions, sampled uniformly with one index op per array."""

from __future__ import annotations

import numpy as np
import torch


class ReplayBuffer:
    def __init__(
        self, capacity: int, obs_shape: tuple[int, ...], act_dim: int, seed: int,
        obs_dtype: np.dtype = np.float32,
    ) -> None:
        if capacity < 1:
            raise ValueError("buffer.capacity must be >= 1")
        self.capacity = capacity
        self.obs = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
        self.next_obs = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
        self.action = np.zeros((capacity, act_dim), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        i = self.pos
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = terminated
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, batch_size: int) -> np.ndarray:
        return self.rng.integers(0, self.size, size=batch_size)

    def sample(self, batch_size: int, device: torch.device) -> dict[str, torch.Tensor]:
        idx = self.sample_indices(batch_size)
        batch = {
            "obs": self.obs[idx],
            "action": self.action[idx],
            "reward": self.reward[idx],
            "next_obs": self.next_obs[idx],
            "terminated": self.terminated[idx],
        }
        return {k: torch.from_numpy(v).to(device, non_blocking=True) for k, v in batch.items()}


def make_buffer(buffer_cfg, obs_shape, act_dim: int, seed: int, obs_dtype=np.float32):
    if buffer_cfg.kind != "uniform":
        raise ValueError(f"unknown buffer.kind '{buffer_cfg.kind}'")
    return ReplayBuffer(int(buffer_cfg.capacity), tuple(obs_shape), act_dim, seed, obs_dtype)
