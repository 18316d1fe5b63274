"""Exploration noise processes, each with its own seeded generator and a reset per episode."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ddpg_cli.config import NoiseConfig

import numpy as np


class Noise:
    sigma: float = 0.0
    """The scale a schedule sets (no noise: nothing to scale)."""

    def __init__(self, act_dim: int, seed: int) -> None:
        self.act_dim = act_dim
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def sample(self) -> np.ndarray:
        return np.zeros(self.act_dim)

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]


class GaussianNoise(Noise):
    def __init__(self, act_dim: int, seed: int, sigma: float) -> None:
        super().__init__(act_dim, seed)
        self.sigma = sigma

    def sample(self) -> np.ndarray:
        return self.sigma * self.rng.standard_normal(self.act_dim)


class OUNoise(Noise):
    """dx = theta (mu - x) dt + sigma sqrt(dt) dW, started at mu at each episode."""

    def __init__(self, act_dim: int, seed: int, theta: float, sigma: float, mu: float, dt: float) -> None:
        super().__init__(act_dim, seed)
        self.theta, self.sigma, self.mu, self.dt = theta, sigma, mu, dt
        self.x = np.full(act_dim, mu)

    def reset(self) -> None:
        self.x = np.full(self.act_dim, self.mu)

    def sample(self) -> np.ndarray:
        dw = self.rng.standard_normal(self.act_dim) * np.sqrt(self.dt)
        self.x = self.x + self.theta * (self.mu - self.x) * self.dt + self.sigma * dw
        return self.x

    def state_dict(self) -> dict:
        return {**super().state_dict(), "x": self.x.tolist()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.x = np.asarray(state["x"], dtype=np.float64)


def make_noise(noise_cfg: NoiseConfig, act_dim: int, seed: int) -> Noise:
    kind = noise_cfg.kind
    if kind == "ou":
        return OUNoise(act_dim, seed, noise_cfg.theta, noise_cfg.sigma, noise_cfg.mu, noise_cfg.dt)
    if kind == "gaussian":
        return GaussianNoise(act_dim, seed, noise_cfg.sigma)
    if kind == "none":
        return Noise(act_dim, seed)
    raise ValueError(f"unknown noise.kind '{kind}'")


class Schedule:
    """Scheduled exploration: sigma from `start` to `end` linearly over the first `frames`
    frames, then `end`. A function of the frame count alone, so a resumed run (whose frame
    count is restored) continues it where it was."""

    def __init__(self, start: float, end: float, frames: int) -> None:
        self.start, self.end, self.frames = start, end, frames

    def __call__(self, frame: int) -> float:
        done = min(max(frame / self.frames, 0.0), 1.0)
        return self.start + (self.end - self.start) * done


def make_schedule(noise_cfg: NoiseConfig) -> Schedule | None:
    if noise_cfg.sigma_end is None:
        return None
    return Schedule(float(noise_cfg.sigma), float(noise_cfg.sigma_end), int(noise_cfg.schedule_frames))
