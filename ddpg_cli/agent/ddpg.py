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
of its batch of s'. (Bootstrapping in eval mode, from running statistics, learned Pendulum-v1
far more slowly in our runs.) Only acting uses the actor in eval mode (running statistics).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ddpg_cli.agent.fused import FusedUpdate
from ddpg_cli.agent.networks import build_networks, decayed

STATS = ("critic_loss", "actor_loss", "q_mean")
"""What `DDPG.update` returns, in this order, as one tensor."""


def _adam(params, lr: float, weight_decay: float = 0.0) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)


def _critic_adam(critic: nn.Module, lr: float, weight_decay: float, scope: str):
    """Adam on the critic with coupled L2 decay on the parameters `scope` names: one group
    for `all` (as torch.optim.Adam(weight_decay=...) alone), else decayed + undecayed."""
    if scope == "all" or weight_decay == 0:
        return _adam(critic.parameters(), lr, weight_decay)
    flags = decayed(critic, scope)
    params = list(critic.parameters())
    groups = [
        {"params": [p for p, f in zip(params, flags, strict=True) if f]},
        {"params": [p for p, f in zip(params, flags, strict=True) if not f], "weight_decay": 0.0},
    ]
    return _adam(groups, lr, weight_decay)


def _frozen_copy(module: nn.Module) -> nn.Module:
    """A target copy: no gradients, and (like the online nets in an update) in train mode."""
    target = copy.deepcopy(module)
    target.requires_grad_(False)
    return target


class DDPG:
    def __init__(
        self, agent_cfg, net_cfg, obs_shape: tuple[int, ...], act_dim: int, device: torch.device
    ) -> None:
        self.cfg = agent_cfg
        self.device = device
        self.gamma = float(agent_cfg.gamma)
        self.tau = float(agent_cfg.tau)
        self.reward_scale = float(agent_cfg.get("reward_scale", 1.0))
        self.decay_scope = str(agent_cfg.get("critic_weight_decay_scope", "all"))
        actor, critic = build_networks(net_cfg, obs_shape, act_dim)
        self.actor = actor.to(device)
        self.critic = critic.to(device)
        self.target_networks = bool(agent_cfg.target_networks)
        if self.target_networks:
            self.actor_target = _frozen_copy(self.actor)
            self.critic_target = _frozen_copy(self.critic)
            self._online_params: list[torch.Tensor] = [*self.actor.parameters(), *self.critic.parameters()]
            self._target_params: list[torch.Tensor] = [
                *self.actor_target.parameters(),
                *self.critic_target.parameters(),
            ]
        self.act_dim = act_dim
        # agent.fused: the hand-written update (MLP networks); otherwise autograd, compiled
        # with torch.compile on request
        self.compiled = bool(agent_cfg.get("compile", False))
        self.fused = bool(agent_cfg.get("fused", True)) and net_cfg.kind == "mlp" and not self.compiled
        # torch.optim.Adam, or the fused update's own Adam with the same state_dict keys
        self.actor_opt: Any
        self.critic_opt: Any
        if self.fused:
            self._fused = FusedUpdate(self)
            self.actor_opt, self.critic_opt = self._fused.actor_opt, self._fused.critic_opt
        else:
            self.actor_opt = _adam(self.actor.parameters(), agent_cfg.actor_lr)
            self.critic_opt = _critic_adam(
                self.critic, agent_cfg.critic_lr, agent_cfg.critic_weight_decay, self.decay_scope
            )
            self._stats = torch.zeros(len(STATS), device=device)
            self._autograd = torch.compile(self.autograd_update) if self.compiled else self.autograd_update

    # ---- acting -------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action mu(s) in [-1, 1] (actor in eval mode, no autograd)."""
        x = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        if self.fused:
            return self._fused.act(x).squeeze(0).cpu().numpy()
        self.actor.eval()
        action = self.actor(self._prep(x)).squeeze(0)
        self.actor.train()
        return action.cpu().numpy()

    def _prep(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations as the networks take them (uint8 pixels scaled to [0, 1])."""
        if obs.dtype == torch.uint8:
            return obs.float().div_(255.0)
        return obs

    # ---- learning -----------------------------------------------------------------------
    def _bootstrap_nets(self) -> tuple[nn.Module, nn.Module]:
        if self.target_networks:
            return self.actor_target, self.critic_target
        return self.actor, self.critic

    @torch.no_grad()
    def bellman_target(self, reward, next_obs, terminated, discount=None) -> torch.Tensor:
        """y = c r + gamma^m (1 - terminated) Q'(s', mu'(s')); `discount` = gamma^m per sample
        (n-step returns), else gamma; c = agent.reward_scale."""
        actor_t, critic_t = self._bootstrap_nets()
        next_q = critic_t(next_obs, actor_t(next_obs))
        if self.reward_scale != 1.0:
            reward = reward * self.reward_scale
        return reward + (self.gamma if discount is None else discount) * (1.0 - terminated) * next_q

    def update(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """One critic and one actor step on a batch; returns the tensor of STATS (critic
        loss, actor loss, mean Q), valid until the next update."""
        obs = self._prep(batch["obs"])
        next_obs = self._prep(batch["next_obs"])
        update = self._fused if self.fused else self._autograd
        return update(
            obs,
            batch["action"],
            batch["reward"],
            next_obs,
            batch["terminated"],
            batch.get("discount"),
            batch.get("weights"),
        )

    def autograd_update(
        self, obs, action, reward, next_obs, terminated, discount=None, weights=None
    ) -> torch.Tensor:
        """The plain update: autograd and torch.optim (the reference the fused one matches).
        `weights`: importance weights of a prioritized batch, on each squared TD error."""
        y = self.bellman_target(reward, next_obs, terminated, discount)

        q = self.critic(obs, action)
        self.td_error = (q - y).detach()
        if weights is None:
            critic_loss = F.mse_loss(q, y)
        else:
            critic_loss = (weights * (q - y) ** 2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        self.critic.requires_grad_(False)
        actor_loss = -self.critic(obs, self.actor(obs)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        if self.target_networks:
            self.soft_update()
        stats = torch.stack([critic_loss.detach(), actor_loss.detach(), q.detach().mean()])
        return self._stats.copy_(stats)

    @torch.no_grad()
    def soft_update(self) -> None:
        torch._foreach_lerp_(self._target_params, self._online_params, self.tau)

    # ---- state --------------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        mods = {"actor": self.actor, "critic": self.critic}
        if self.target_networks:
            mods |= {"actor_target": self.actor_target, "critic_target": self.critic_target}
        return mods

    def state_dict(self) -> dict:
        # clones: with agent.fused the parameters are views of one flat tensor
        state = {
            name: {k: v.clone() for k, v in m.state_dict().items()} for name, m in self.modules().items()
        }
        state["actor_opt"] = self.actor_opt.state_dict()
        state["critic_opt"] = self.critic_opt.state_dict()
        return state

    def load_state_dict(self, state: dict, actor_only: bool = False) -> None:
        if actor_only:
            self.actor.load_state_dict(state["actor"])
            return
        for name, m in self.modules().items():
            m.load_state_dict(state[name])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
