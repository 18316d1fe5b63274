"""A preallocated ring buffer of transitions, sampled uniformly with one index op per array."""

from __future__ import annotations

import json

import numpy as np
import torch

from ddpg_cli.errors import UserError


class RingState:
    """Save and restore a ring buffer as plain arrays (its filled slots, position, RNG)."""

    ARRAYS: tuple[str, ...] = ()
    META: tuple[str, ...] = ("pos", "size")

    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {name: getattr(self, name)[: self.size] for name in self.ARRAYS}
        out["meta"] = np.array([int(getattr(self, m)) for m in self.META], dtype=np.int64)
        out["capacity"] = np.array(self.capacity, dtype=np.int64)
        out["rng"] = np.array(json.dumps(self.rng.bit_generator.state))
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if int(arrays["capacity"]) != self.capacity:
            raise UserError(f"the saved replay buffer has capacity {int(arrays['capacity'])}, "
                            f"this run {self.capacity}")
        for name, value in zip(self.META, arrays["meta"].tolist(), strict=True):
            setattr(self, name, type(getattr(self, name))(value))
        for name in self.ARRAYS:
            getattr(self, name)[: self.size] = arrays[name]
        self.rng.bit_generator.state = json.loads(str(arrays["rng"]))


class ReplayBuffer(RingState):
    ARRAYS = ("obs", "next_obs", "action", "reward", "terminated")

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

    @staticmethod
    def bytes_needed(capacity: int, obs_shape, act_dim: int, obs_dtype=np.float32) -> int:
        per = 2 * int(np.prod(obs_shape)) * np.dtype(obs_dtype).itemsize + 4 * (act_dim + 2)
        return capacity * per

    def add(self, obs, action, reward: float, next_obs, terminated: bool, done: bool = False) -> None:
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


class FrameReplayBuffer(RingState):
    """Pixel replay that stores each uint8 frame once and rebuilds k-frame stacks at sampling.

    Slot t holds the newest frame of transition t's observation; slot t+1 then holds the
    newest frame of its next observation (the next transition's observation, or, after an
    episode end, a slot kept only for that final frame, never sampled). `back[t]` counts the
    frames of the episode before slot t, so stacks at an episode start repeat its first frame,
    exactly as the FrameStack wrapper does. Slots whose frame history the ring has overwritten
    are never sampled.
    """

    ARRAYS = ("frames", "action", "reward", "terminated", "back", "valid")
    META = ("pos", "size", "_in_episode")

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_dim: int, seed: int,
                 frame_stack: int) -> None:
        if capacity < frame_stack + 2:
            raise ValueError(f"buffer.capacity must be >= {frame_stack + 2} with pixels")
        channels, h, w = obs_shape
        self.k = frame_stack
        self.c = channels // frame_stack
        self.capacity = capacity
        self.frames = np.zeros((capacity, self.c, h, w), dtype=np.uint8)
        self.action = np.zeros((capacity, act_dim), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.back = np.zeros(capacity, dtype=np.int64)
        self.valid = np.zeros(capacity, dtype=bool)
        self.pos = 0
        self.size = 0
        self._in_episode = False
        self.rng = np.random.default_rng(seed)

    @staticmethod
    def bytes_needed(capacity: int, obs_shape, act_dim: int, frame_stack: int) -> int:
        frame = int(np.prod(obs_shape)) // frame_stack
        return capacity * (frame + 4 * (act_dim + 2) + 8 + 1)

    def __len__(self) -> int:
        return int(self.valid.sum())

    def add(self, obs, action, reward: float, next_obs, terminated: bool, done: bool) -> None:
        i, cap = self.pos, self.capacity
        if not self._in_episode:
            self.back[i] = 0
            self._in_episode = True
        self.frames[i] = obs[-self.c:]
        self.action[i] = action
        self.reward[i] = reward
        self.terminated[i] = terminated
        self.valid[i] = True
        j = (i + 1) % cap
        self.frames[j] = next_obs[-self.c:]
        self.back[j] = self.back[i] + 1
        # slot j now holds a frame, not a transition; older slots that read frame i or j
        # as part of their history are stale
        for d in range(1, self.k + 1):
            self.valid[(i + d) % cap] = False
        self.pos = j
        if done:
            self.pos = (j + 1) % cap  # keep the final frame in slot j
            self._in_episode = False
        self.size = min(self.size + 1 + int(done), cap)

    def _stack(self, idx: np.ndarray, back: np.ndarray) -> np.ndarray:
        offsets = np.arange(self.k - 1, -1, -1)  # k-1, ..., 0 frames before
        ids = (idx[:, None] - np.minimum(offsets[None, :], back[:, None])) % self.capacity
        n, (c, h, w) = len(idx), self.frames.shape[1:]
        return self.frames[ids].reshape(n, self.k * c, h, w)

    def sample_indices(self, batch_size: int) -> np.ndarray:
        idx = self.rng.integers(0, self.size, size=batch_size)
        bad = ~self.valid[idx]
        while bad.any():
            idx[bad] = self.rng.integers(0, self.size, size=int(bad.sum()))
            bad = ~self.valid[idx]
        return idx

    def sample(self, batch_size: int, device: torch.device) -> dict[str, torch.Tensor]:
        idx = self.sample_indices(batch_size)
        nxt = (idx + 1) % self.capacity
        batch = {
            "obs": self._stack(idx, self.back[idx]),
            "action": self.action[idx],
            "reward": self.reward[idx],
            "next_obs": self._stack(nxt, self.back[nxt]),
            "terminated": self.terminated[idx],
        }
        return {k: torch.from_numpy(v).to(device, non_blocking=True) for k, v in batch.items()}


def available_memory() -> int:
    """Bytes of memory available to a new allocation (MemAvailable), or -1 if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return -1


def _gib(n: int) -> str:
    return f"{n / 2**30:.1f} GiB"


def check_fits(needed: int, capacity: int, available: int | None = None) -> None:
    """Refuse a buffer that does not fit in memory, saying what capacity would."""
    available = available_memory() if available is None else available
    if available < 0 or needed <= 0.9 * available:
        return
    fits = int(capacity * 0.9 * available / needed)
    raise UserError(
        f"the replay buffer needs {_gib(needed)} for buffer.capacity={capacity} but only "
        f"{_gib(available)} of memory is available; buffer.capacity={fits} would fit"
    )


def make_buffer(buffer_cfg, obs_shape, act_dim: int, seed: int, obs_dtype=np.float32,
                frame_stack: int | None = None):
    """A uniform replay buffer; with `frame_stack` (pixels) one that stores each frame once."""
    if buffer_cfg.kind != "uniform":
        raise ValueError(f"unknown buffer.kind '{buffer_cfg.kind}'")
    capacity = int(buffer_cfg.capacity)
    if frame_stack:
        check_fits(FrameReplayBuffer.bytes_needed(capacity, obs_shape, act_dim, frame_stack),
                   capacity)
        return FrameReplayBuffer(capacity, tuple(obs_shape), act_dim, seed, frame_stack)
    check_fits(ReplayBuffer.bytes_needed(capacity, obs_shape, act_dim, obs_dtype), capacity)
    return ReplayBuffer(capacity, tuple(obs_shape), act_dim, seed, obs_dtype)
