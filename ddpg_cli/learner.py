"""Learning: the agent's updates on batches of the replay, and what they may not leave behind.

Each update draws a fresh batch (on the host, on the device where the replay lives there, or
inside one captured CUDA graph with agent.cudagraphs), runs the agent's update rule
(agent/ddpg.py, agent/update.py) and, with buffer=prioritized, writes the batch's new
priorities back. Updates start once agent.warmup_frames frames and one batch are stored.
"""

from __future__ import annotations

import math
import time
from typing import Any, cast

import torch

from ddpg_cli.agent.ddpg import DDPG
from ddpg_cli.agent.update import Updater
from ddpg_cli.config import TrainConfig
from ddpg_cli.errors import UserError
from ddpg_cli.metrics import console


class Learner:
    """One run's agent and how it is updated from the replay `buffer`."""

    def __init__(self, cfg: TrainConfig, agent: DDPG, buffer, device: torch.device) -> None:
        self.agent, self.buffer, self.device = agent, buffer, device
        # with a GPU the replay lives there too; agent.cudagraphs replays one captured graph
        self.device_replay = (
            device.type == "cuda" and getattr(buffer, "packed", False) and not buffer.prioritized
        )
        if self.device_replay:
            buffer.to_device(device)
        # read in the hot loop: plain ints, no OmegaConf lookups
        self.batch_size = int(cfg.agent.batch_size)
        self.updates_per_step = int(cfg.agent.updates_per_step)
        self.can_update_after = max(int(cfg.agent.warmup_frames), self.batch_size)
        self.lr_decay = float(cfg.agent.lr_decay) != 1.0  # the autograd update's schedule
        self.graphed = self._graphed_step() if cfg.agent.cudagraphs else None
        # the first update's time is reported: it includes torch.compile's
        self._compile_pending = agent.update_kind == "compiled"

    def _graphed_step(self):
        """agent.cudagraphs: the whole update (a device-side sample included) as one CUDA graph."""
        if not (self.device_replay and self.agent.update_kind == "fused"):
            raise UserError(
                "agent.cudagraphs=true needs device=cuda, MLP networks with "
                "agent.update=fused, flat observations and buffer=uniform"
            )
        from ddpg_cli.agent.graphs import GraphedStep

        return GraphedStep(self._device_update)

    def _device_update(self) -> torch.Tensor:
        return self.agent.update(self.buffer.sample_device(self.batch_size))[0]

    def use_updater(self, updater: Updater) -> None:
        """Compute this agent's updates with `updater` (a population's member of one stacked
        update); its networks and optimisers stay this agent's."""
        self.agent.updater = updater

    def update(self, progress: float) -> torch.Tensor:
        """One update on a fresh batch; returns the agent's STATS tensor. `progress` in
        [0, 1] anneals PER's beta."""
        if self.lr_decay:  # the rates for this frame (autograd only, so never graphed)
            cast(Any, self.agent.updater).schedule(progress)
        if self.graphed is not None:
            return self.graphed()
        if self.device_replay:
            return self._device_update()
        batch = self.buffer.sample(self.batch_size, self.device, progress)
        t0 = time.perf_counter()
        stats, td_error = self.agent.update(batch)
        if self._compile_pending:
            self._compile_pending = False
            console.print(
                f"agent.update=compiled: the first update (torch.compile) took "
                f"{time.perf_counter() - t0:.1f} s"
            )
        if self.buffer.prioritized:
            self.buffer.update_priorities(batch["idx"], td_error.abs())
        return stats

    def non_finite(self, row: dict | None = None) -> list[str]:
        """What is not finite: a row's losses (its rate aside), else the networks' parameters."""
        bad = [
            k for k, v in (row or {}).items() if isinstance(v, float) and not math.isfinite(v) and k != "sps"
        ]
        if not bad:
            for name, module in self.agent.modules().items():
                if not all(bool(torch.isfinite(p).all()) for p in module.parameters()):
                    bad.append(f"{name} parameters")
        return bad

    # ---- state: what a checkpoint saves of it, and what resume restores --------------------
    def state(self) -> dict:
        return {"agent": self.agent.state_dict()}

    def load_state(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
