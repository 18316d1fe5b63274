"""DDPG: a deterministic actor, a Q critic, soft-updated target copies of both.

The agent knows shapes, never an env. One update, as in the paper's Algorithm 1:

    y      = r + gamma * (1 - terminated) * Q'(s', mu'(s'))      (bootstraps through truncation)
    critic : minimise mean (y - Q(s, a))^2   (+ L2 weight decay on the critic, on the
             parameters agent.critic_weight_decay_scope names; r scaled by agent.reward_scale)
    actor  : maximise mean Q(s, mu(s))
    targets: theta' <- tau * theta + (1 - tau) * theta'

Without target networks (`agent.target_networks=false`) y uses the online mu and Q; no copy
is kept and no soft update runs. With batch norm, every network in an update runs in train
mode: Q(s, a) normalises with the statistics of its batch of s and Q'(s', mu'(s')) with those
of its batch of s'. `agent.bootstrap_bn=eval` computes Q'(s', mu'(s')) from running
statistics instead, the targets' statistics following the online ones by the soft update.
Acting always uses the actor in eval mode (running statistics).

How the update is computed is `agent.update` (agent/update.py): one signature for every
implementation, batch in, (stats, TD errors) out.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ddpg_cli.config import AgentConfig, NetworkConfig, TrainConfig

import copy
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from ddpg_cli.agent.networks import CriticFeatureActor, build_networks
from ddpg_cli.agent.obs_norm import RunningNorm
from ddpg_cli.agent.update import (
    STATS,
    AutogradUpdate,
    CriticFeatureUpdate,
    Nets,
    Settings,
    Updater,
    precision_of,
    update_kind,
)
from ddpg_cli.errors import UserError

__all__ = ["DDPG", "STATS", "build_agent"]


def _frozen_copies(actor: nn.Module, critic: nn.Module) -> tuple[nn.Module, nn.Module]:
    """Target copies: no gradients, and (like the online nets in an update) in train mode.
    Copied together, so what the online nets share the targets share: with
    network.actor_encoder=critic the target actor reads the target critic's encoder."""
    targets = copy.deepcopy((actor, critic))
    for target in targets:
        target.requires_grad_(False)
    return targets


class DDPG:
    def __init__(
        self,
        agent_cfg: AgentConfig,
        net_cfg: NetworkConfig,
        obs_shape: tuple[int, ...],
        act_dim: int,
        device: torch.device,
    ) -> None:
        self.cfg = agent_cfg
        self.device = device
        self.act_dim = act_dim
        self.update_kind = update_kind(agent_cfg, net_cfg)
        self.obs_norm: RunningNorm | None = None
        if net_cfg.obs_norm:
            if len(obs_shape) != 1:
                raise UserError("network.obs_norm is for flat state observations, not pixels")
            self.obs_norm = RunningNorm(int(obs_shape[0]), device=device)
        actor, critic = build_networks(net_cfg, obs_shape, act_dim, critics=int(agent_cfg.critics))
        self.actor = actor.to(device)
        self.critic = critic.to(device)
        self.target_networks = bool(agent_cfg.target_networks)
        if self.target_networks:
            self.actor_target, self.critic_target = _frozen_copies(self.actor, self.critic)
            nets = Nets(self.actor, self.critic, self.actor_target, self.critic_target)
        else:
            nets = Nets(self.actor, self.critic)
        settings = replace(
            Settings.of(agent_cfg),
            precision=precision_of(agent_cfg, self.update_kind, device),
            weight_norm=bool(net_cfg.weight_norm),
            weight_norm_output=bool(net_cfg.weight_norm_output),
        )
        self.precision = settings.precision
        if isinstance(self.actor, CriticFeatureActor):
            self.updater: Updater = CriticFeatureUpdate(
                nets, settings, device, compiled=self.update_kind == "compiled"
            )
        elif self.update_kind == "fused":
            from ddpg_cli.agent.fused import FusedUpdate

            self.updater = FusedUpdate(nets, settings, device)
        else:
            self.updater = AutogradUpdate(nets, settings, device, compiled=self.update_kind == "compiled")

    @property
    def actor_opt(self):
        return self.updater.actor_opt

    @property
    def critic_opt(self):
        return self.updater.critic_opt

    # ---- acting -------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action mu(s) in [-1, 1] (actor in eval mode, no autograd)."""
        x = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        return self.updater.act(self._prep(x)).squeeze(0).cpu().numpy()

    def observe(self, obs: np.ndarray) -> None:
        """A state the agent met in training: network.obs_norm counts it (else nothing)."""
        if self.obs_norm is not None:
            self.obs_norm.observe(obs)

    def _prep(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations as the networks take them (uint8 pixels scaled to [0, 1]; states
        normalised where network.obs_norm says)."""
        if obs.dtype == torch.uint8:  # frames: NHWC in memory, as the conv encoder takes them
            if obs.dim() == 4:
                obs = obs.contiguous(memory_format=torch.channels_last)
            return obs.float().div_(255.0)
        return obs if self.obs_norm is None else self.obs_norm(obs)

    # ---- learning -----------------------------------------------------------------------
    def update(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """One critic and one actor step on a batch; returns the tensor of STATS (critic
        loss, actor loss, mean Q) and the batch's TD errors q - y, valid until the next
        update. Keys other than the update's (a prioritized batch's `idx`) are ignored."""
        batch = {**batch, "obs": self._prep(batch["obs"]), "next_obs": self._prep(batch["next_obs"])}
        return self.updater(batch)

    # ---- state --------------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        mods = {"actor": self.actor, "critic": self.critic}
        if self.target_networks:
            mods |= {"actor_target": self.actor_target, "critic_target": self.critic_target}
        return mods

    def state_dict(self) -> dict:
        # clones: with agent.update=fused the parameters are views of one flat tensor
        state: dict[str, Any] = {
            name: {k: v.clone() for k, v in m.state_dict().items()} for name, m in self.modules().items()
        }
        state["actor_opt"] = self.actor_opt.state_dict()
        state["critic_opt"] = self.critic_opt.state_dict()
        state["updates"] = int(self.updater.updates)  # where actor_delay stands
        if self.obs_norm is not None:
            state["obs_norm"] = {k: v.clone() for k, v in self.obs_norm.state_dict().items()}
        return state

    def load_state_dict(self, state: dict, actor_only: bool = False) -> None:
        if self.obs_norm is not None:  # acting needs it too
            self.obs_norm.load_state_dict(state["obs_norm"])
        if actor_only:
            self.actor.load_state_dict(state["actor"])
            if isinstance(self.actor, CriticFeatureActor):  # it acts through the critic's encoder
                self.critic.load_state_dict(state["critic"])
        else:
            for name, m in self.modules().items():
                m.load_state_dict(state[name])
            self.actor_opt.load_state_dict(state["actor_opt"])
            self.critic_opt.load_state_dict(state["critic_opt"])
            self.updater.updates = int(state.get("updates", 0))
        self.updater.parameters_written()  # a bf16 copy follows the masters


def build_agent(cfg: TrainConfig, obs_shape: tuple[int, ...], act_dim: int, device: torch.device) -> DDPG:
    """The agent a train config describes, for these shapes: what `ddpg train`, `ddpg eval`
    and the benchmarks build."""
    return DDPG(cfg.agent, cfg.network, tuple(obs_shape), int(act_dim), device)
