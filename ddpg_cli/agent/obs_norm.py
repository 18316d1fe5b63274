"""Running observation normalisation (`network.obs_norm`): SimBa's RSNorm, for flat states.

Every observation the agent is given while it trains (each reset and each step, through
`observe`) updates a running mean and variance (Welford's, counted in float64 so that a
million frames lose nothing); the networks then see (s - mean) / sqrt(var + eps), acting and
learning alike, replayed states normalised with the statistics of now. Evaluation episodes
do not update it. The statistics are part of the agent's state: checkpoints carry them,
`ddpg eval` uses them, and a resumed run continues them.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class RunningNorm(nn.Module):
    """Running mean and variance of observations of one flat shape, applied as a shift and
    a scale. The statistics are kept in numpy (an update per env step is a few microseconds);
    on the CPU the module's buffers are views of those arrays, elsewhere copies made after
    each update."""

    count: torch.Tensor
    mean: torch.Tensor
    m2: torch.Tensor
    shift: torch.Tensor
    scale: torch.Tensor

    def __init__(self, dim: int, eps: float = 1e-8, device: torch.device | None = None) -> None:
        super().__init__()
        self.eps = eps
        self._host: dict[str, np.ndarray] = {
            "count": np.zeros((), np.float64),
            "mean": np.zeros(dim, np.float64),
            "m2": np.zeros(dim, np.float64),
            "shift": np.zeros(dim, np.float32),
            "scale": np.ones(dim, np.float32),
        }
        for name, arr in self._host.items():
            self.register_buffer(name, torch.from_numpy(arr), persistent=name not in ("shift", "scale"))
        self._shared = device is None or torch.device(device).type == "cpu"
        if not self._shared:
            self.to(device)

    def observe(self, obs: np.ndarray) -> None:
        """Count one observation (Welford's update, in place)."""
        h = self._host
        x = np.asarray(obs, dtype=np.float64).reshape(-1)
        h["count"] += 1.0
        delta = x - h["mean"]
        h["mean"] += delta / h["count"]
        h["m2"] += delta * (x - h["mean"])
        self._publish()

    def _publish(self) -> None:
        h = self._host
        var = h["m2"] / h["count"] if h["count"] > 0 else np.ones_like(h["m2"])
        h["shift"][:] = h["mean"]
        h["scale"][:] = 1.0 / np.sqrt(var + self.eps)
        if not self._shared:
            for name, arr in h.items():
                getattr(self, name).copy_(torch.from_numpy(arr))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.shift) * self.scale

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        if not self._shared:  # the loaded device tensors back into the host arrays
            for name in ("count", "mean", "m2"):
                self._host[name][...] = getattr(self, name).cpu().numpy()
        self._publish()
