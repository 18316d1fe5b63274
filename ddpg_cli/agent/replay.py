"""Preallocated ring buffers of transitions, sampled uniformly or by priority.

Flat float32 observations are packed with the rest of a transition into one row of one
array, so a batch is one index op and one tensor, split into views. Pixels store each frame
once (FrameReplayBuffer). Either storage samples uniformly or, with `buffer=prioritized`,
proportionally to priority from a sum tree (Schaul et al. 2016); `buffer.n_step` turns
transitions into n-step ones before they are stored.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ddpg_cli.config import BufferConfig

import json
from collections import deque

import numpy as np
import torch

from ddpg_cli.errors import UserError


class SumTree:
    """Sums of non-negative priorities over `capacity` slots in a flat binary tree.

    `set` and `find` are O(log n) and vectorised over a batch: one numpy op per tree level.
    Parents are recomputed from their children (never incremented), so sums do not drift.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.depth = max(1, (capacity - 1).bit_length())
        self.leaves = 1 << self.depth
        self.tree = np.zeros(2 * self.leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, idx) -> np.ndarray:
        return self.tree[np.asarray(idx) + self.leaves]

    def set(self, idx, values) -> None:
        node = np.asarray(idx, dtype=np.int64) + self.leaves
        self.tree[node] = values
        for _ in range(self.depth):
            node >>= 1
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def find(self, prefix: np.ndarray) -> np.ndarray:
        """The slot whose interval of the cumulative sums holds each prefix value."""
        node = np.ones(len(prefix), dtype=np.int64)
        value = np.asarray(prefix, dtype=np.float64).copy()
        for _ in range(self.depth):
            left = self.tree[2 * node]
            right = value >= left
            value -= left * right
            node = 2 * node + right
        return node - self.leaves


class Prioritized:
    """Proportional prioritisation: P(i) = p_i^alpha / sum p^alpha, p = |TD error| + eps.

    New transitions get the largest priority seen so far; importance weights
    w_i = (N P(i))^-beta are divided by the batch's largest (N cancels), beta annealed
    linearly from beta0 to 1 over training.
    """

    def __init__(self, capacity: int, alpha: float, beta0: float, eps: float) -> None:
        self.tree = SumTree(capacity)
        self.alpha, self.beta0, self.eps = alpha, beta0, eps
        self.max_priority = 1.0

    def beta(self, progress: float) -> float:
        return self.beta0 + (1.0 - self.beta0) * min(max(progress, 0.0), 1.0)

    def added(self, slots) -> None:
        self.tree.set(slots, self.max_priority**self.alpha)

    def removed(self, slots) -> None:
        self.tree.set(slots, 0.0)

    def sample(self, rng: np.random.Generator, batch_size: int, progress: float):
        """Stratified: one draw from each of batch_size equal slices of the total."""
        total = self.tree.total
        prefix = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        idx = self.tree.find(np.minimum(prefix, np.nextafter(total, 0)))
        p = self.tree.get(idx)
        while (bad := p <= 0).any():  # only on float rounding at an interval's edge
            idx[bad] = self.tree.find(rng.random(int(bad.sum())) * total)
            p = self.tree.get(idx)
        weights = (p / total) ** -self.beta(progress)
        return idx, (weights / weights.max()).astype(np.float32)

    def update(self, idx: np.ndarray, td_abs: np.ndarray) -> None:
        priority = np.abs(np.asarray(td_abs, dtype=np.float64)) + self.eps
        self.max_priority = max(self.max_priority, float(priority.max()))
        self.tree.set(idx, priority**self.alpha)


class NStep:
    """Turns 1-step transitions into n-step ones: R = sum_k gamma^k r_{t+k} over up to n
    steps, the observation n steps later, and that bootstrap's discount gamma^m.

    At an episode end every pending start is flushed with the steps it has: a termination
    stops the sum (no bootstrap), a truncation bootstraps from the final observation.
    """

    def __init__(self, n: int, gamma: float) -> None:
        self.n, self.gamma = n, gamma
        self.pending: deque = deque()  # (obs, action, reward) of the steps not yet emitted
        self.last_next_obs: np.ndarray | None = None  # the last next observation, while pending

    def push(self, obs, action, reward: float, next_obs, terminated: bool, done: bool):
        self.pending.append((obs, action, float(reward)))
        self.last_next_obs = next_obs  # a reference, as `pending` keeps its observations
        out = []
        if done:
            while self.pending:
                out.append(self._emit(next_obs, terminated))
                self.pending.popleft()
        elif len(self.pending) == self.n:
            out.append(self._emit(next_obs, False))
            self.pending.popleft()
        return out

    def cut(self):
        """The episode ends here without a termination (a stop, then a resume that starts a
        new one): every pending start is flushed as at a truncation, bootstrapping from the
        last observation. A checkpoint from before that observation was kept drops them."""
        out = []
        while self.pending and self.last_next_obs is not None:
            out.append(self._emit(self.last_next_obs, False))
            self.pending.popleft()
        self.pending.clear()
        return out

    def _emit(self, next_obs, terminated: bool):
        obs, action, _ = self.pending[0]
        ret = 0.0
        for k, (_, _, r) in enumerate(self.pending):
            ret += self.gamma**k * r
        return obs, action, ret, next_obs, terminated, self.gamma ** len(self.pending)

    def state_arrays(self) -> dict[str, np.ndarray]:
        if not self.pending:
            return {"nstep_len": np.array(0)}
        obs, action, reward = zip(*self.pending, strict=True)
        return {
            "nstep_len": np.array(len(obs)),
            "nstep_obs": np.stack(obs),
            "nstep_action": np.stack(action),
            "nstep_reward": np.array(reward),
            "nstep_next_obs": np.asarray(self.last_next_obs),
        }

    def load_state_arrays(self, arrays) -> None:
        self.pending.clear()
        self.last_next_obs = arrays["nstep_next_obs"] if "nstep_next_obs" in arrays else None
        for i in range(int(arrays["nstep_len"])):
            self.pending.append(
                (arrays["nstep_obs"][i], arrays["nstep_action"][i], float(arrays["nstep_reward"][i]))
            )


class RingState:
    """Save and restore a ring buffer as plain arrays (its filled slots, position, RNG)."""

    ARRAYS: tuple[str, ...] = ()
    META: tuple[str, ...] = ("pos", "size")
    prio: Prioritized | None = None
    nstep: NStep | None = None
    # set by each buffer's __init__
    capacity: int
    size: int
    pos: int
    rng: np.random.Generator

    def sample_indices(self, batch_size: int) -> np.ndarray:
        raise NotImplementedError

    @property
    def prioritized(self) -> bool:
        return self.prio is not None

    def filled(self) -> int:
        """How many leading slots hold data (what a checkpoint saves)."""
        return self.size

    def cut(self) -> None:
        """The episode in progress ends here without a termination: a resume after a stop
        mid-episode starts a new one, and no stored transition may span the two."""

    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {name: getattr(self, name)[: self.filled()] for name in self.ARRAYS}
        out["meta"] = np.array([int(getattr(self, m)) for m in self.META], dtype=np.int64)
        out["capacity"] = np.array(self.capacity, dtype=np.int64)
        out["rng"] = np.array(json.dumps(self.rng.bit_generator.state))
        if self.prio is not None:
            out["priorities"] = self.prio.tree.get(np.arange(self.size))
            out["max_priority"] = np.array(self.prio.max_priority)
        if self.nstep is not None:
            out |= self.nstep.state_arrays()
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if int(arrays["capacity"]) != self.capacity:
            raise UserError(
                f"the saved replay buffer has capacity {int(arrays['capacity'])}, this run {self.capacity}"
            )
        for name, value in zip(self.META, arrays["meta"].tolist(), strict=True):
            setattr(self, name, type(getattr(self, name))(value))
        for name in self.ARRAYS:
            getattr(self, name)[: len(arrays[name])] = arrays[name]
        self.rng.bit_generator.state = json.loads(str(arrays["rng"]))
        if (self.prio is not None) != ("priorities" in arrays):
            raise UserError("the saved replay buffer and this run differ in buffer.kind")
        if self.prio is not None:
            self.prio.tree.set(np.arange(self.size), arrays["priorities"])
            self.prio.max_priority = float(arrays["max_priority"])
        if self.nstep is not None:
            self.nstep.load_state_arrays(arrays)

    def _sample_slots(self, batch_size: int, progress: float):
        """Slots of a batch and their importance weights (None when uniform)."""
        if self.prio is not None:
            return self.prio.sample(self.rng, batch_size, progress)
        return self.sample_indices(batch_size), None

    def update_priorities(self, idx, td_abs) -> None:
        """New priorities of the slots `idx` (a prioritized batch's "idx") from their |TD
        errors| (prioritized only)."""
        if self.prio is not None:
            td = td_abs.detach().cpu().numpy() if isinstance(td_abs, torch.Tensor) else td_abs
            slots = idx.cpu().numpy() if isinstance(idx, torch.Tensor) else idx
            self.prio.update(slots, td)

    @staticmethod
    def _tensors(batch: dict, idx, weights, device) -> dict[str, torch.Tensor]:
        if weights is not None:
            batch["weights"] = weights
        out = {k: torch.from_numpy(v).to(device, non_blocking=True) for k, v in batch.items()}
        return RingState._with_slots(out, idx, weights)

    @staticmethod
    def _with_slots(batch: dict[str, torch.Tensor], idx, weights) -> dict[str, torch.Tensor]:
        """A prioritized batch carries its slots as "idx" (on the host, for the sum tree),
        which `update_priorities` takes back with the batch's TD errors."""
        if weights is not None:
            batch["idx"] = torch.from_numpy(np.asarray(idx))
        return batch


class ReplayBuffer(RingState):
    """Transitions (obs, action, reward, next_obs, terminated, discount): discount is the
    bootstrap's gamma^m (m = the steps summed into the reward: 1 without n-step)."""

    ARRAYS = ("obs", "next_obs", "action", "reward", "terminated", "discount")

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...],
        act_dim: int,
        seed: int,
        obs_dtype: np.dtype | type = np.float32,
        *,
        gamma: float,
        n_step: int = 1,
        prio: Prioritized | None = None,
    ) -> None:
        if capacity < 1:
            raise ValueError("buffer.capacity must be >= 1")
        self.capacity = capacity
        self.packed = len(obs_shape) == 1 and np.dtype(obs_dtype) == np.float32
        if self.packed:  # one row: obs | next_obs | action | reward | terminated | discount
            d, e = int(obs_shape[0]), 2 * int(obs_shape[0]) + act_dim
            self.columns: dict[str, slice | int] = {
                "obs": slice(0, d),
                "next_obs": slice(d, 2 * d),
                "action": slice(2 * d, e),
                "reward": e,
                "terminated": e + 1,
                "discount": e + 2,
            }
            self.data = np.zeros((capacity, e + 3), dtype=np.float32)
            for name, cols in self.columns.items():
                setattr(self, name, self.data[:, cols])
        else:
            self.obs = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
            self.next_obs = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
            self.action = np.zeros((capacity, act_dim), dtype=np.float32)
            self.reward = np.zeros(capacity, dtype=np.float32)
            self.terminated = np.zeros(capacity, dtype=np.float32)
            self.discount = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)
        self.gamma = gamma
        self.nstep = NStep(n_step, gamma) if n_step > 1 else None
        self.prio = prio
        self.data_t: torch.Tensor | None = None  # a copy on the training device (to_device)

    def to_device(self, device: torch.device) -> None:
        """Keep a copy of the storage on `device` and sample there (`sample_device`): with a
        GPU a batch then never crosses the bus. Flat float observations, uniform sampling."""
        if not self.packed or self.prio is not None:
            raise UserError("device replay needs flat float32 observations and buffer=uniform")
        self.data_t = torch.from_numpy(self.data).to(device, copy=True)
        self.size_t = torch.tensor(float(self.size), device=device)

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super().load_state_arrays(arrays)
        if self.data_t is not None:  # refresh the device copy
            self.data_t.copy_(torch.from_numpy(self.data))
            self.size_t.fill_(float(self.size))

    def sample_device(self, batch_size: int) -> dict[str, torch.Tensor]:
        """A uniform batch drawn on the storage's device with torch's default generator
        there. The bound is a tensor, not a Python int, so a captured CUDA graph of this
        call stays correct as the buffer grows."""
        assert self.data_t is not None and self.size_t is not None, "to_device() first"
        idx = torch.rand(batch_size, device=self.data_t.device).mul_(self.size_t).long()
        rows = self.data_t.index_select(0, idx)
        return {name: rows[:, cols] for name, cols in self.columns.items()}

    def __len__(self) -> int:
        return self.size

    @staticmethod
    def bytes_needed(capacity: int, obs_shape, act_dim: int, obs_dtype=np.float32) -> int:
        per = 2 * int(np.prod(obs_shape)) * np.dtype(obs_dtype).itemsize + 4 * (act_dim + 3)
        return capacity * per

    def add(self, obs, action, reward: float, next_obs, terminated: bool, done: bool = False) -> None:
        if self.nstep is None:
            self._write(obs, action, reward, next_obs, terminated, self.gamma)
            return
        for transition in self.nstep.push(obs, action, reward, next_obs, terminated, done):
            self._write(*transition)

    def cut(self) -> None:
        """n-step: the pending starts are stored as at a truncation (see NStep.cut)."""
        if self.nstep is not None:
            for transition in self.nstep.cut():
                self._write(*transition)

    def _write(self, obs, action, reward, next_obs, terminated, discount) -> None:
        i = self.pos
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = terminated
        self.discount[i] = discount
        if self.prio is not None:
            self.prio.added(i)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        if self.data_t is not None:
            self.data_t[i].copy_(torch.from_numpy(self.data[i]))
            self.size_t.fill_(float(self.size))

    def sample_indices(self, batch_size: int) -> np.ndarray:
        return self.rng.integers(0, self.size, size=batch_size)

    def sample(self, batch_size: int, device: torch.device, progress: float = 0.0) -> dict[str, torch.Tensor]:
        """A batch; prioritized adds "weights" (`progress` in [0, 1] anneals beta)."""
        idx, weights = self._sample_slots(batch_size, progress)
        if self.packed:
            rows = torch.from_numpy(self.data[idx]).to(device, non_blocking=True)
            batch = {name: rows[:, cols] for name, cols in self.columns.items()}
            if weights is not None:
                batch["weights"] = torch.from_numpy(weights).to(device, non_blocking=True)
            return self._with_slots(batch, idx, weights)
        return self._tensors({name: getattr(self, name)[idx] for name in self.ARRAYS}, idx, weights, device)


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

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...],
        act_dim: int,
        seed: int,
        frame_stack: int,
        prio: Prioritized | None = None,
    ) -> None:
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
        self.prio = prio

    @staticmethod
    def bytes_needed(capacity: int, obs_shape, act_dim: int, frame_stack: int) -> int:
        frame = int(np.prod(obs_shape)) // frame_stack
        return capacity * (frame + 4 * (act_dim + 2) + 8 + 1)

    def __len__(self) -> int:
        return int(self.valid.sum())

    def filled(self) -> int:
        """Mid-episode the slot after the last transition holds its next frame too."""
        return min(self.size + int(self._in_episode), self.capacity)

    def cut(self) -> None:
        """Keep the open episode's last frame in its slot, as at an episode end: the next
        episode starts after it, its stacks from its own first frame."""
        if self._in_episode:
            self.pos = (self.pos + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)
            self._in_episode = False

    def add(self, obs, action, reward: float, next_obs, terminated: bool, done: bool) -> None:
        i, cap = self.pos, self.capacity
        if not self._in_episode:
            self.back[i] = 0
            self._in_episode = True
        self.frames[i] = obs[-self.c :]
        self.action[i] = action
        self.reward[i] = reward
        self.terminated[i] = terminated
        self.valid[i] = True
        j = (i + 1) % cap
        self.frames[j] = next_obs[-self.c :]
        self.back[j] = self.back[i] + 1
        # slot j now holds a frame, not a transition; older slots that read frame i or j
        # as part of their history are stale
        stale = [(i + d) % cap for d in range(1, self.k + 1)]
        self.valid[stale] = False
        if self.prio is not None:
            self.prio.added(i)
            self.prio.removed(stale)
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

    def sample(self, batch_size: int, device: torch.device, progress: float = 0.0) -> dict[str, torch.Tensor]:
        idx, weights = self._sample_slots(batch_size, progress)
        nxt = (idx + 1) % self.capacity
        batch = {
            "obs": self._stack(idx, self.back[idx]),
            "action": self.action[idx],
            "reward": self.reward[idx],
            "next_obs": self._stack(nxt, self.back[nxt]),
            "terminated": self.terminated[idx],
        }
        return self._tensors(batch, idx, weights, device)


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


def make_buffer(
    buffer_cfg: BufferConfig,
    obs_shape,
    act_dim: int,
    seed: int,
    obs_dtype=np.float32,
    frame_stack: int | None = None,
    *,
    gamma: float,
):
    """The replay buffer of `buffer_cfg`; with `frame_stack` (pixels) one that stores each
    frame once. `gamma` (agent.gamma, the one discount) has no default: it is the discount
    of the bootstrap each stored transition carries, gamma^m after m summed rewards."""
    kind = buffer_cfg.kind
    if kind not in ("uniform", "prioritized"):
        raise ValueError(f"unknown buffer.kind '{kind}'")
    capacity = int(buffer_cfg.capacity)
    n_step = int(buffer_cfg.n_step)
    prio = None
    if kind == "prioritized":
        prio = Prioritized(capacity, float(buffer_cfg.alpha), float(buffer_cfg.beta0), float(buffer_cfg.eps))
        check_fits(prio.tree.tree.nbytes, capacity)
    if frame_stack:
        if n_step > 1:
            raise UserError("buffer.n_step > 1 is not supported with pixels (variant=pixels)")
        check_fits(FrameReplayBuffer.bytes_needed(capacity, obs_shape, act_dim, frame_stack), capacity)
        return FrameReplayBuffer(capacity, tuple(obs_shape), act_dim, seed, frame_stack, prio)
    check_fits(ReplayBuffer.bytes_needed(capacity, obs_shape, act_dim, obs_dtype), capacity)
    return ReplayBuffer(
        capacity, tuple(obs_shape), act_dim, seed, obs_dtype, gamma=gamma, n_step=n_step, prio=prio
    )
