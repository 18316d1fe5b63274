"""How one DDPG update is computed: `agent.update` names the implementation.

- `autograd`: autograd and torch.optim, the reference;
- `fused`: the same arithmetic written out by hand for MLP networks (agent/fused.py);
- `compiled`: the autograd update under torch.compile.

Every implementation has one signature: `update(batch) -> (stats, td_error)`, a batch in
(obs, action, reward, next_obs, terminated; with n-step returns `discount`, with prioritized
replay `weights`), the tensor of STATS and the per-sample TD error q - y out. Each owns its
two Adam optimisers, and their state is saved in one form whichever wrote it: per parameter
of the network, in the order of `module.parameters()` (`adam_state`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

if TYPE_CHECKING:
    from ddpg_cli.config import AgentConfig, NetworkConfig

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from ddpg_cli.agent import critics, rules
from ddpg_cli.agent.networks import (
    CategoricalCritic,
    Critics,
    bn_statistics,
    decayed,
    project_rows_,
    scale_invariant_rows,
    unit_rows,
)
from ddpg_cli.config import check_update
from ddpg_cli.errors import UserError

STATS = ("critic_loss", "actor_loss", "q_mean")
"""What an update returns first, in this order, as one tensor."""


@torch.no_grad()
def act_in_eval_mode(actor: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """mu(s) from the actor module in eval mode (running batch-norm statistics), no autograd;
    the module is back in train mode after."""
    actor.eval()
    action = actor(obs)
    actor.train()
    return action


class Updater(Protocol):
    """What DDPG holds as its update: AutogradUpdate, FusedUpdate, or a population member's
    stacked.MemberUpdater (whose update is the population's)."""

    actor_opt: Any
    """The actor's optimiser: state_dict() / load_state_dict() in `adam_state`'s form."""
    critic_opt: Any
    updates: int
    """Critic updates so far: the actor steps every agent.actor_delay of them."""

    def __call__(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """One update on a batch: (the STATS tensor, the batch's TD errors q - y)."""
        ...

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """mu(s) of a batch of prepared observations, the actor in eval mode, no autograd."""
        ...

    def parameters_written(self) -> None:
        """Called after the online parameters were written from outside (a checkpoint)."""
        ...


def update_kind(agent_cfg: AgentConfig, net_cfg: NetworkConfig) -> str:
    """The implementation `agent.update` names (configs from before that key name it with
    agent.fused / agent.compile: config.load_train_config carries that over). A combination
    that cannot run is refused in one line."""
    value: object = agent_cfg.update
    if callable(value):  # a DictConfig's own .update method: the config was never typed
        raise TypeError("DDPG takes the typed config: ddpg_cli.config.typed(cfg).agent")
    kind = str(value)
    check_update(kind, str(net_cfg.kind))
    # the keys that only the autograd update computes: (key, on, the updates, MLP networks only)
    only = (
        (
            "agent.bootstrap_bn=joint (one pass of s and s' through the critic)",
            str(agent_cfg.bootstrap_bn) == "joint",
            ("autograd", "compiled"),
            True,
        ),
        (
            "agent.actor_critic_bn=eval (the critic's running statistics in the actor's loss)",
            str(agent_cfg.actor_critic_bn) == "eval",
            ("autograd",),
            True,
        ),
        ("network.batch_renorm", net_cfg.batch_renorm, ("autograd",), True),
        ("network.critic_bins (a categorical critic)", net_cfg.critic_bins, ("autograd",), True),
        ("network.weight_norm", net_cfg.weight_norm, ("autograd",), True),
        (
            "agent.lr_decay<1 (a learning-rate schedule)",
            float(agent_cfg.lr_decay) != 1.0,
            ("autograd",),
            False,
        ),
    )
    for key, on, kinds, mlp in only:
        where = " or ".join(kinds)
        if on and mlp and (kind not in kinds or str(net_cfg.kind) != "mlp"):
            raise UserError(
                f"{key} runs in agent.update={where} with network.kind=mlp, not update={kind} "
                f"with network.kind={net_cfg.kind}"
            )
        if on and not mlp and kind not in kinds:
            raise UserError(f"{key} runs in agent.update={where}, not {kind}")
    return kind


def bf16_units() -> str | None:
    """The CPU's bf16 matrix units, as /proc/cpuinfo names them (amx_bf16, avx512_bf16), or
    None where it has neither (or does not say)."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return None
    return next((f for f in ("amx_bf16", "avx512_bf16") if f in flags), None)


def precision_of(agent_cfg: AgentConfig, kind: str, device: torch.device) -> str:
    """The precision this run's update multiplies in: agent.precision, or fp32 (said in one
    line) where bf16 cannot apply."""
    want = str(agent_cfg.precision)
    if want == "fp32":
        return want
    why = None
    if kind != "fused":
        why = f"it is a path of agent.update=fused, and this run's update is {kind}"
    elif device.type == "cpu" and bf16_units() is None:
        why = "this CPU has no bf16 matrix units (neither amx_bf16 nor avx512_bf16)"
    if why is None:
        return want
    from ddpg_cli.metrics import console

    console.print(f"agent.precision=bf16: {why}; this run multiplies in fp32")
    return "fp32"


def batch_args(batch: dict[str, torch.Tensor]) -> tuple:
    """A batch as an update step's arguments: obs, action, reward, next_obs, terminated, and
    the optional discount (n-step) and weights (prioritized)."""
    keys = ("obs", "action", "reward", "next_obs", "terminated")
    return (*(batch[k] for k in keys), batch.get("discount"), batch.get("weights"))


@dataclass(frozen=True)
class Nets:
    """The networks an update trains: online actor and critic, and their targets (None
    without target networks: bootstrapping then uses the online ones)."""

    actor: nn.Module
    critic: nn.Module
    actor_target: nn.Module | None = None
    critic_target: nn.Module | None = None

    def bootstrap(self) -> tuple[nn.Module, nn.Module]:
        if self.actor_target is not None and self.critic_target is not None:
            return self.actor_target, self.critic_target
        return self.actor, self.critic


@dataclass(frozen=True)
class Settings:
    """The numbers of an update, read once from the agent config."""

    gamma: float
    tau: float
    actor_lr: float
    critic_lr: float
    weight_decay: float
    decay_scope: str
    reward_scale: float
    target_noise: float = 0.0
    target_noise_clip: float = 0.5
    actor_delay: int = 1
    pre_tanh_penalty: float = 0.0
    huber: float = 0.0
    bootstrap_bn: str = "train"
    actor_critic_bn: str = "train"
    precision: str = "fp32"
    lr_decay: float = 1.0
    weight_norm: bool = False
    weight_norm_output: bool = False

    @classmethod
    def of(cls, agent_cfg: AgentConfig) -> Settings:
        return cls(
            gamma=float(agent_cfg.gamma),
            tau=float(agent_cfg.tau),
            actor_lr=float(agent_cfg.actor_lr),
            critic_lr=float(agent_cfg.critic_lr),
            weight_decay=float(agent_cfg.critic_weight_decay),
            decay_scope=str(agent_cfg.critic_weight_decay_scope),
            reward_scale=float(agent_cfg.reward_scale),
            target_noise=float(agent_cfg.target_noise),
            target_noise_clip=float(agent_cfg.target_noise_clip),
            actor_delay=int(agent_cfg.actor_delay),
            pre_tanh_penalty=float(agent_cfg.actor_pre_tanh_penalty),
            huber=float(agent_cfg.huber),
            bootstrap_bn=str(agent_cfg.bootstrap_bn),
            actor_critic_bn=str(agent_cfg.actor_critic_bn),
            precision=str(agent_cfg.precision),
            lr_decay=float(agent_cfg.lr_decay),
        )


# ---- optimiser state, one form for every implementation -----------------------------------
def adam_state(step: torch.Tensor, exp_avg: list[torch.Tensor], exp_avg_sq: list[torch.Tensor]) -> dict:
    return {
        "step": step.detach().clone().float().cpu(),
        "exp_avg": [t.detach().clone() for t in exp_avg],
        "exp_avg_sq": [t.detach().clone() for t in exp_avg_sq],
    }


def _adam(params, lr: float, weight_decay: float = 0.0) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)


class TorchAdam:
    """torch.optim.Adam over one network, with coupled L2 decay on the parameters `scope`
    names (one group for `all`, else decayed + undecayed), saved per parameter."""

    def __init__(self, module: nn.Module, lr: float, weight_decay: float = 0.0, scope: str = "all"):
        self.params = list(module.parameters())
        if scope == "all" or weight_decay == 0:
            self.opt = _adam(self.params, lr, weight_decay)
        else:
            flags = decayed(module, scope)
            groups = [
                {"params": [p for p, f in zip(self.params, flags, strict=True) if f]},
                {
                    "params": [p for p, f in zip(self.params, flags, strict=True) if not f],
                    "weight_decay": 0.0,
                },
            ]
            self.opt = _adam(groups, lr, weight_decay)

    def zero_grad(self) -> None:
        self.opt.zero_grad(set_to_none=True)

    def set_lr(self, lr: float) -> None:
        for group in self.opt.param_groups:
            group["lr"] = lr

    def step(self) -> None:
        self.opt.step()

    def state_dict(self) -> dict:
        if not self.opt.state:
            zeros = [torch.zeros_like(p) for p in self.params]
            return adam_state(torch.zeros(()), zeros, zeros)
        states = [self.opt.state[p] for p in self.params]
        return adam_state(
            torch.as_tensor(states[0]["step"]),
            [s["exp_avg"] for s in states],
            [s["exp_avg_sq"] for s in states],
        )

    def load_state_dict(self, state: dict) -> None:
        if "state" in state:  # torch.optim's own form (checkpoints from before agent.update)
            self.opt.load_state_dict(state)
            return
        exp_avg, exp_avg_sq = (
            split_like(state["exp_avg"], self.params),
            split_like(state["exp_avg_sq"], self.params),
        )
        fused = bool(self.opt.defaults.get("fused"))
        for p, m, v in zip(self.params, exp_avg, exp_avg_sq, strict=True):
            step = state["step"].detach().clone().float()
            self.opt.state[p] = {
                "step": step.to(p.device) if fused else step.cpu(),
                "exp_avg": m.detach().clone().to(p),
                "exp_avg_sq": v.detach().clone().to(p),
            }


def split_like(values, params: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """Per-parameter tensors from a list of them, or from one flat tensor (the fused update's
    form before agent.update)."""
    if isinstance(values, torch.Tensor):
        return [t.view_as(p) for t, p in zip(values.split([p.numel() for p in params]), params, strict=True)]
    if len(values) != len(params) or any(v.shape != p.shape for v, p in zip(values, params, strict=True)):
        raise UserError("the checkpoint's optimiser state does not fit these networks")
    return list(values)


# ---- the autograd update ---------------------------------------------------------------------
class AutogradUpdate:
    """The plain update: autograd and torch.optim (the reference the fused one matches);
    `compiled` runs its step under torch.compile."""

    def __init__(self, nets: Nets, settings: Settings, device: torch.device, compiled: bool = False):
        self.nets, self.s = nets, settings
        self.actor_opt = TorchAdam(nets.actor, settings.actor_lr)
        self.critic_opt = TorchAdam(
            nets.critic, settings.critic_lr, settings.weight_decay, settings.decay_scope
        )
        self._stats = torch.zeros(len(STATS), device=device)
        self._online: list[torch.Tensor] = [*nets.actor.parameters(), *nets.critic.parameters()]
        self._targets: list[torch.Tensor] | None = (
            [*nets.actor_target.parameters(), *nets.critic_target.parameters()]
            if nets.actor_target is not None and nets.critic_target is not None
            else None
        )
        # bootstrapping in eval mode: the targets' batch-norm statistics follow by the soft update
        self._bn_pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = (
            (bn_statistics([nets.actor_target, nets.critic_target]), bn_statistics([nets.actor, nets.critic]))
            if self._targets is not None and settings.bootstrap_bn == "eval"
            else None
        )
        # compiled: each step on its own; the delay's counting stays outside the graphs
        self._critic_step = torch.compile(self.critic_step) if compiled else self.critic_step
        self._actor_step = torch.compile(self.actor_step) if compiled else self.actor_step
        self.updates = 0  # critic updates so far: the actor steps every actor_delay of them
        # network.critic_bins: the categorical critic's atoms (None: a scalar critic)
        head = nets.critic.heads[0] if isinstance(nets.critic, Critics) else nets.critic
        self._support: torch.Tensor | None = head.support if isinstance(head, CategoricalCritic) else None
        # network.weight_norm: the critic's rows that batch norm follows, kept at unit length
        self._unit_rows = unit_rows(nets.critic, settings.weight_norm, settings.weight_norm_output)
        if settings.weight_norm and not scale_invariant_rows(nets.critic):
            raise UserError(
                "network.weight_norm needs batch norm in the critic (network.bn_scope=all or critic)"
            )

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return act_in_eval_mode(self.nets.actor, obs)

    def schedule(self, progress: float) -> None:
        """agent.lr_decay: both learning rates at `progress` (frame / train.frames) of training,
        lr (1 - (1 - lr_decay) progress); read from the frame alone, so a resume goes on with
        the rates the run had."""
        if self.s.lr_decay == 1.0:
            return
        scale = 1.0 - (1.0 - self.s.lr_decay) * min(max(progress, 0.0), 1.0)
        self.actor_opt.set_lr(self.s.actor_lr * scale)
        self.critic_opt.set_lr(self.s.critic_lr * scale)

    def parameters_written(self) -> None:
        """Nothing to follow: the modules hold the parameters themselves."""

    def __call__(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        td_error = self._critic_step(*batch_args(batch))
        self.updates += 1
        if rules.actor_steps(self.updates, self.s.actor_delay):
            self._actor_step(batch["obs"])
        return self._stats, td_error

    @torch.no_grad()
    def bellman_target(self, reward, next_obs, terminated, discount=None) -> torch.Tensor:
        """y = c r + gamma^m (1 - terminated) Q'(s', a'), a' = mu'(s') (plus clipped noise
        with agent.target_noise), Q' the minimum over the target critics when there are
        several, both in eval mode with agent.bootstrap_bn=eval; `discount` = gamma^m per
        sample (n-step returns), else gamma; c = agent.reward_scale."""
        actor_t, critic_t = self.nets.bootstrap()
        if self.s.bootstrap_bn == "eval":  # running statistics (no-op without batch norm)
            actor_t.eval()
            critic_t.eval()
        next_q = self.bootstrap_q(actor_t, critic_t, next_obs)
        actor_t.train()
        critic_t.train()
        if next_q.dim() == 2:  # several critics: clipped double Q
            next_q = rules.clipped_min(next_q)
        return rules.bellman_target(reward, next_q, terminated, discount, self.s.gamma, self.s.reward_scale)

    def bootstrap_q(self, actor_t: nn.Module, critic_t: nn.Module, next_obs) -> torch.Tensor:
        """Q'(s', a') of each target critic, a' = mu'(s') with agent.target_noise's noise."""
        next_a = rules.target_action(actor_t(next_obs), self.s.target_noise, self.s.target_noise_clip)
        return critic_t(next_obs, next_a)

    def critic_q(self, obs, action) -> torch.Tensor:
        """Q(s, a) of each online critic, with autograd: (batch,), or (critics, batch)."""
        return self.nets.critic(obs, action)

    def policy_q(self, obs) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Q_1(s, mu(s)), and the actor's pre-tanh output where agent.actor_pre_tanh_penalty
        needs it: what the actor's loss is made of. With agent.actor_critic_bn=eval the
        critic reads it with its running statistics (and leaves them as they were)."""
        actor, critic = self.nets.actor, self.nets.critic
        q_of = critic.heads[0] if isinstance(critic, Critics) else critic
        pre = cast(Any, actor).pre_tanh(obs) if self.s.pre_tanh_penalty else None  # Actor's, ConvActor's
        mu = torch.tanh(pre) if pre is not None else actor(obs)
        if self.s.actor_critic_bn != "eval":
            return q_of(obs, mu), pre
        was = q_of.training
        q_of.eval()
        try:
            return q_of(obs, mu), pre
        finally:
            q_of.train(was)

    def critic_step(self, obs, action, reward, next_obs, terminated, discount=None, weights=None):
        """One Adam step of the critic(s) on the Bellman target; returns the TD errors."""
        if self._support is not None:
            q, y, critic_loss = critics.categorical_q_and_loss(
                self.nets, self.s, self._support, obs, action, reward, next_obs, terminated, discount, weights
            )
        else:
            if self.s.bootstrap_bn == "joint":
                q, y = critics.joint_q_and_target(
                    self.nets, self.s, obs, action, reward, next_obs, terminated, discount
                )
            else:
                y = self.bellman_target(reward, next_obs, terminated, discount)
                q = self.critic_q(obs, action)  # (batch,), or (critics, batch)
            critic_loss = rules.critic_loss(q, y, weights, self.s.huber)  # each critic learns y
        td_error = ((q[0] if q.dim() == 2 else q) - y).detach()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        if self._unit_rows:
            project_rows_(self._unit_rows)
        with torch.no_grad():
            self._stats[0] = critic_loss
            self._stats[2] = q.mean()
        return td_error

    def actor_step(self, obs) -> None:
        """One Adam step of the actor up the (first) critic's Q (less the pre-tanh penalty),
        then the soft target update."""
        critic = self.nets.critic
        critic.requires_grad_(False)
        actor_loss = rules.actor_loss(*self.policy_q(obs), self.s.pre_tanh_penalty)
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        critic.requires_grad_(True)
        with torch.no_grad():
            self._stats[1] = actor_loss
            if self._targets is not None:
                rules.polyak_(self._targets, self._online, self.s.tau)
            if self._bn_pairs is not None:
                rules.polyak_(*self._bn_pairs, self.s.tau)


class CriticFeatureUpdate(AutogradUpdate):
    """The autograd update for network.actor_encoder=critic (networks.CriticFeatureActor):
    the same losses, each conv encoder run once an update. The online critic's encoder
    reads s once, with autograd for the critic's loss; its features, detached, are what
    the actor's step reads (computed before the critic's step, as DrQ-v2's update does).
    The target critic's encoder reads s' once, for both target heads."""

    def __init__(self, nets: Nets, settings: Settings, device: torch.device, compiled: bool = False):
        super().__init__(nets, settings, device, compiled)
        self._features: torch.Tensor | None = None

    def bootstrap_q(self, actor_t: nn.Module, critic_t: nn.Module, next_obs) -> torch.Tensor:
        conv_critic = cast(Any, critic_t)  # a ConvCritic
        h = conv_critic.encoder(next_obs)
        mu = cast(Any, actor_t).head(h)
        next_a = rules.target_action(mu, self.s.target_noise, self.s.target_noise_clip)
        return conv_critic.head_on(h, next_a)

    def critic_q(self, obs, action) -> torch.Tensor:
        conv_critic = cast(Any, self.nets.critic)
        h = conv_critic.encoder(obs)
        self._features = h.detach()
        return conv_critic.head_on(h, action)

    def policy_q(self, obs) -> tuple[torch.Tensor, torch.Tensor | None]:
        h = self._features
        if h is None or h.shape[0] != obs.shape[0]:
            raise RuntimeError("the actor's step reads the features of this update's critic step")
        head = cast(Any, self.nets.actor).head
        pre = head[:-1](h) if self.s.pre_tanh_penalty else None
        mu = torch.tanh(pre) if pre is not None else head(h)
        return cast(Any, self.nets.critic).head_on(h, mu), pre
