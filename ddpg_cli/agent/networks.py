"""Actor and critic networks with the paper's layout and initialisation.

Low-dim: ReLU hidden layers (400, 300 by default), tanh actor output, the action enters the
critic at its second hidden layer. With batch norm: on the state input, before every actor
non-linearity, and on the critic's layers before the action input. Final layers are drawn
from U[-final_init, final_init], all others from U[-1/sqrt(f), 1/sqrt(f)] with f the fan-in.
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn

from ddpg_cli.config import DecayScope, NetworkConfig
from ddpg_cli.errors import UserError


def fan_in_init_(layer: nn.Linear | nn.Conv2d) -> None:
    fan_in = layer.weight[0].numel()
    bound = 1.0 / math.sqrt(fan_in)
    assert layer.bias is not None  # every layer here has a bias
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.uniform_(layer.bias, -bound, bound)


def final_init_(layer: nn.Linear, bound: float) -> None:
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.uniform_(layer.bias, -bound, bound)


def _linear(n_in: int, n_out: int) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    fan_in_init_(layer)
    return layer


def _hidden(n_in: int, n_out: int, batch_norm: bool, layer_norm: bool = False) -> list[nn.Module]:
    layers: list[nn.Module] = [_linear(n_in, n_out)]
    if batch_norm:
        layers.append(nn.BatchNorm1d(n_out))
    if layer_norm:
        layers.append(nn.LayerNorm(n_out))
    layers.append(nn.ReLU())
    return layers


def trunk(obs_dim: int, trunk_dim: int) -> list[nn.Module]:
    """DrQ-v2's input trunk: Linear, LayerNorm, tanh (none when trunk_dim is 0)."""
    if trunk_dim <= 0:
        return []
    return [_linear(obs_dim, trunk_dim), nn.LayerNorm(trunk_dim), nn.Tanh()]


def orthogonal_init_(module: nn.Module) -> None:
    """Every linear layer's weight orthogonal (gain 1), its bias 0, as DrQ-v2 initialises."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.orthogonal_(m.weight)
            nn.init.zeros_(m.bias)


class Actor(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: list[int],
        batch_norm: bool,
        final_init: float,
        trunk_dim: int = 0,
        input_bn: bool | None = None,
        output_bn: bool = False,
    ) -> None:
        """`batch_norm`: before every hidden non-linearity; `input_bn` (default: the same):
        on the state input; `output_bn`: before the output tanh too."""
        super().__init__()
        input_bn = batch_norm if input_bn is None else input_bn
        layers: list[nn.Module] = [nn.BatchNorm1d(obs_dim)] if input_bn else []
        layers += trunk(obs_dim, trunk_dim)
        n_in = trunk_dim or obs_dim
        for n_out in hidden_sizes:
            layers += _hidden(n_in, n_out, batch_norm)
            n_in = n_out
        out = nn.Linear(n_in, act_dim)
        final_init_(out, final_init)
        layers += [out, *([nn.BatchNorm1d(act_dim)] if output_bn else []), nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    def pre_tanh(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before its tanh (agent.actor_pre_tanh_penalty)."""
        return self.net[:-1](obs)


class Critic(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: list[int],
        batch_norm: bool,
        final_init: float,
        trunk_dim: int = 0,
        input_bn: bool | None = None,
        action_layer: int = 2,
        layer_norm: bool = False,
        bn_every_layer: bool = False,
        outputs: int = 1,
    ) -> None:
        """`action_layer`: the layer the action joins, 2 (the paper's: after the first
        hidden layer, which sees the state alone) or 1 (with the state at the input);
        `layer_norm`: LayerNorm after every hidden linear layer, before its ReLU;
        `bn_every_layer`: with batch_norm, batch norm after the hidden layers the action
        has joined too (CrossQ's and XQC's critics), not only before it joins (the paper's);
        `outputs` > 1: that many outputs (a categorical critic's logits), not one Q."""
        super().__init__()
        first, *rest = hidden_sizes
        input_bn = batch_norm if input_bn is None else input_bn
        layers: list[nn.Module] = [nn.BatchNorm1d(obs_dim)] if input_bn else []
        layers += trunk(obs_dim, trunk_dim)
        if action_layer == 2:
            layers += _hidden(trunk_dim or obs_dim, first, batch_norm, layer_norm)
        else:
            rest = list(hidden_sizes)
        self.state_net = nn.Sequential(*layers)
        joint: list[nn.Module] = []
        n_in = (first if action_layer == 2 else trunk_dim or obs_dim) + act_dim
        for n_out in rest:
            joint += _hidden(n_in, n_out, batch_norm=batch_norm and bn_every_layer, layer_norm=layer_norm)
            n_in = n_out
        out = nn.Linear(n_in, outputs)
        final_init_(out, final_init)
        joint.append(out)
        self.joint_net = nn.Sequential(*joint)
        self.outputs = outputs

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = self.state_net(obs)
        out = self.joint_net(torch.cat([h, action], dim=-1))
        return out.squeeze(-1) if self.outputs == 1 else out


class CategoricalCritic(nn.Module):
    """A categorical critic (Bellemare et al. 2017's C51, as XQC's critic): `body` gives
    logits over a fixed support of atoms z_1..z_N evenly spaced on [v_min, v_max]; Q(s, a) is
    the expectation sum_i softmax(logits)_i z_i, which is what acting, the actor's loss and
    every reader of Q see; `logits` is what the critic learns (cross-entropy to the
    projected target distribution, rules.categorical_projection)."""

    support: torch.Tensor

    def __init__(self, body: nn.Module, v_min: float, v_max: float, bins: int) -> None:
        super().__init__()
        self.body = body
        self.register_buffer("support", torch.linspace(v_min, v_max, bins), persistent=False)

    def logits(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.body(obs, action)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.logits(obs, action), dim=-1) @ self.support


class Critics(nn.Module):
    """Several critics of one shape, trained alike: forward gives each one's Q, stacked
    (critics, batch). TD3's clipped double Q bootstraps from their minimum; the actor
    follows the first (`heads[0]`)."""

    def __init__(self, heads: list[nn.Module]) -> None:
        super().__init__()
        self.heads = nn.ModuleList(heads)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.stack([h(obs, action) for h in self.heads])

    def logits(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Categorical heads: each one's logits, stacked (critics, batch, bins)."""
        return torch.stack([cast(CategoricalCritic, h).logits(obs, action) for h in self.heads])


class ConvEncoder(nn.Module):
    """3 conv layers of `filters` channels (3x3, stride 2, no pooling), ReLU, flattened."""

    def __init__(self, in_shape: tuple[int, ...], filters: int, layers: int, batch_norm: bool):
        super().__init__()
        mods: list[nn.Module] = []
        channels = in_shape[0]
        for _ in range(layers):
            conv = nn.Conv2d(channels, filters, kernel_size=3, stride=2)
            fan_in_init_(conv)
            mods.append(conv)
            if batch_norm:
                mods.append(nn.BatchNorm2d(filters))
            mods.append(nn.ReLU())
            channels = filters
        mods.append(nn.Flatten())
        self.net = nn.Sequential(*mods)
        with torch.no_grad():
            self.out_dim = int(self.net(torch.zeros(2, *in_shape)).shape[1])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # NHWC in memory (the logical NCHW shape unchanged): oneDNN's convolutions on the CPU
        # run 2-3x faster so than on NCHW at these sizes (bench/pixels.py); the weights stay
        # as they are, and the flatten reads the features in NCHW order as before.
        return self.net(obs.contiguous(memory_format=torch.channels_last))


def conv_actor_head(n_in: int, act_dim: int, net_cfg, bn: bool, output_bn: bool) -> nn.Sequential:
    """A conv actor's fully connected layers on its encoder's features, then tanh."""
    layers: list[nn.Module] = []
    for n_out in net_cfg.hidden_sizes:
        layers += _hidden(n_in, n_out, bn)
        n_in = n_out
    out = nn.Linear(n_in, act_dim)
    final_init_(out, net_cfg.final_init)
    return nn.Sequential(*layers, out, *([nn.BatchNorm1d(act_dim)] if output_bn else []), nn.Tanh())


class ConvActor(nn.Module):
    """Pixels -> conv encoder -> fully connected layers -> tanh."""

    def __init__(self, obs_shape, act_dim: int, net_cfg, bn: bool, output_bn: bool = False) -> None:
        """`bn`: batch norm in this network (build_networks reads network.bn_scope);
        `output_bn`: before the output tanh too (network.bn_output)."""
        super().__init__()
        self.encoder = ConvEncoder(obs_shape, net_cfg.filters, net_cfg.conv_layers, bn)
        self.head = conv_actor_head(self.encoder.out_dim, act_dim, net_cfg, bn, output_bn)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))

    def pre_tanh(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before its tanh (agent.actor_pre_tanh_penalty)."""
        return self.head[:-1](self.encoder(obs))


class CriticFeatureActor(nn.Module):
    """network.actor_encoder=critic: the actor reads its critic's conv features, detached
    (DrQ-v2's arrangement), through fully connected layers of its own. The encoder is the
    critic's (its parameters, optimiser, decay and checkpoint entry are the critic's) and
    learns from the TD loss alone; the actor's loss reaches only its own layers. A target
    actor copied with its critic in one deepcopy reads the target critic's encoder."""

    def __init__(self, encoder: ConvEncoder, act_dim: int, net_cfg, bn: bool, output_bn: bool = False):
        super().__init__()
        self._shared = (encoder,)  # held, not registered: no part of this module's parameters or state
        self.head = conv_actor_head(encoder.out_dim, act_dim, net_cfg, bn, output_bn)

    @property
    def encoder(self) -> ConvEncoder:
        return self._shared[0]

    def train(self, mode: bool = True):
        """The shared encoder follows (its batch norm, where the critic has one, acts on
        running statistics when the actor acts in eval mode)."""
        self.encoder.train(mode)
        return super().train(mode)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs).detach())

    def pre_tanh(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before its tanh (agent.actor_pre_tanh_penalty)."""
        return self.head[:-1](self.encoder(obs).detach())


class ConvCritic(nn.Module):
    """Pixels -> conv encoder; the action joins at the first fully connected layer."""

    def __init__(self, obs_shape, act_dim: int, net_cfg, bn: bool) -> None:
        """`bn`: batch norm in this network (build_networks reads network.bn_scope)."""
        super().__init__()
        self.encoder = ConvEncoder(obs_shape, net_cfg.filters, net_cfg.conv_layers, bn)
        layers: list[nn.Module] = []
        n_in = self.encoder.out_dim + act_dim
        for n_out in net_cfg.hidden_sizes:
            layers += _hidden(n_in, n_out, batch_norm=False)
            n_in = n_out
        out = nn.Linear(n_in, 1)
        final_init_(out, net_cfg.final_init)
        self.head = nn.Sequential(*layers, out)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head_on(self.encoder(obs), action)

    def head_on(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q from the encoder's features of s and the action."""
        return self.head(torch.cat([features, action], dim=-1)).squeeze(-1)


class ResidualBlock(nn.Module):
    """SimBa's block: x + W2 relu(W1 LayerNorm(x)), the inner width `expansion` x wider."""

    def __init__(self, width: int, expansion: int) -> None:
        super().__init__()
        inner = nn.Linear(width, width * expansion)
        nn.init.kaiming_normal_(inner.weight, nonlinearity="relu")
        nn.init.zeros_(inner.bias)
        out = nn.Linear(width * expansion, width)
        nn.init.kaiming_normal_(out.weight, nonlinearity="linear")
        nn.init.zeros_(out.bias)
        self.mlp = nn.Sequential(nn.LayerNorm(width), inner, nn.ReLU(), out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.mlp(x)


def simba_body(n_in: int, width: int, blocks: int, expansion: int, n_out: int) -> nn.Sequential:
    """SimBa (Lee et al. 2024): a linear embedding, residual blocks, a final LayerNorm, the
    output layer; embedding and output orthogonal (gain 1), biases 0."""
    embed, head = nn.Linear(n_in, width), nn.Linear(width, n_out)
    for layer in (embed, head):
        nn.init.orthogonal_(layer.weight)
        nn.init.zeros_(layer.bias)
    return nn.Sequential(
        embed, *(ResidualBlock(width, expansion) for _ in range(blocks)), nn.LayerNorm(width), head
    )


class SimbaActor(nn.Module):
    """network.kind=simba's actor: the SimBa body, then tanh."""

    def __init__(self, obs_dim: int, act_dim: int, net_cfg: NetworkConfig) -> None:
        super().__init__()
        body = simba_body(obs_dim, net_cfg.actor_width, net_cfg.actor_blocks, net_cfg.expansion, act_dim)
        self.net = nn.Sequential(*body, nn.Tanh())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    def pre_tanh(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before its tanh (agent.actor_pre_tanh_penalty)."""
        return self.net[:-1](obs)


class SimbaCritic(nn.Module):
    """network.kind=simba's critic: the SimBa body over the state and action together."""

    def __init__(self, obs_dim: int, act_dim: int, net_cfg: NetworkConfig) -> None:
        super().__init__()
        self.net = simba_body(obs_dim + act_dim, net_cfg.width, net_cfg.blocks, net_cfg.expansion, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)


def simba_networks(
    net_cfg: NetworkConfig, obs_shape: tuple[int, ...], act_dim: int, critics: int
) -> tuple[nn.Module, nn.Module]:
    """build_networks' SimBa networks (flat states; no batch norm: they have LayerNorms)."""
    if len(obs_shape) != 1:
        raise UserError(f"network.kind=simba needs flat state observations, got shape {obs_shape}")
    if net_cfg.batch_norm:
        raise UserError("network.kind=simba has no batch norm; set network.batch_norm=false")
    obs_dim = int(obs_shape[0])
    heads = [SimbaCritic(obs_dim, act_dim, net_cfg) for _ in range(critics)]
    return SimbaActor(obs_dim, act_dim, net_cfg), heads[0] if critics == 1 else Critics(list(heads))


DECAY_SCOPES = tuple(DecayScope)
"""Which critic parameters `agent.critic_weight_decay` shrinks (see `decayed`)."""


def decayed(critic: nn.Module, scope: str) -> list[bool]:
    """For each of `critic.parameters()` in order, whether L2 weight decay applies to it.

    `all`: every parameter (biases, batch-norm scale and shift, the output layer included);
    `weights`: the weight matrices (and kernels) of every linear and conv layer;
    `hidden_weights`: those of the hidden layers only, not the output layer (OpenAI baselines'
    DDPG: its critic_l2_reg covers the hidden fully connected weights, nothing else);
    `conv_weights`: the conv kernels only (a conv critic's encoder), none of the fully
    connected layers the action joins.
    """
    if scope not in DECAY_SCOPES:
        raise ValueError(f"unknown weight decay scope '{scope}'")
    if isinstance(critic, Critics):  # each critic's own output layer
        return [flag for head in critic.heads for flag in decayed(head, scope)]
    weight_layers = [m for m in critic.modules() if isinstance(m, nn.Linear | nn.Conv2d)]
    chosen = {id(m.weight) for m in weight_layers if scope != "conv_weights" or isinstance(m, nn.Conv2d)}
    if scope == "hidden_weights":
        chosen.discard(id(weight_layers[-1].weight))  # modules() is in order: the output is last
    return [scope == "all" or id(p) in chosen for p in critic.parameters()]


class BatchRenorm1d(nn.BatchNorm1d):
    """Batch renormalisation (Ioffe 2017), as CrossQ's critic uses it. In training, with the
    batch's mean m_B and standard deviation s_B = sqrt(var_B + eps) and the running ones m and
    s = sqrt(running_var + eps) (before this batch updates them):

        y = weight * ((x - m_B) / s_B * r + d) + bias,
        r = clip(s_B / s, 1 / r_max, r_max),  d = clip((m_B - m) / s, -d_max, d_max),

    r and d without gradient; for the first `warmup` training passes r = 1 and d = 0 (plain
    batch norm) while the running statistics settle. The running statistics follow the batch
    as batch norm's do (rate `momentum`, the unbiased batch variance); in eval mode they
    normalise, as batch norm's do. r_max 3 and d_max 5 (CrossQ's)."""

    R_MAX, D_MAX = 3.0, 5.0

    def __init__(self, num_features: int, warmup: int, momentum: float = 0.1, eps: float = 1e-5) -> None:
        super().__init__(num_features, momentum=momentum, eps=eps)
        self.warmup = int(warmup)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        assert self.running_mean is not None and self.running_var is not None
        assert self.num_batches_tracked is not None
        if not self.training:
            return super().forward(x)
        mean, var = x.mean(dim=0), x.var(dim=0, unbiased=False)
        std = torch.sqrt(var + self.eps)
        with torch.no_grad():
            running_std = torch.sqrt(self.running_var + self.eps)
            if int(self.num_batches_tracked) < self.warmup:
                r, d = torch.ones_like(std), torch.zeros_like(mean)
            else:
                r = (std / running_std).clamp(1.0 / self.R_MAX, self.R_MAX)
                d = ((mean - self.running_mean) / running_std).clamp(-self.D_MAX, self.D_MAX)
            m = float(self.momentum if self.momentum is not None else 0.1)
            self.running_mean.add_(m * (mean - self.running_mean))
            self.running_var.add_(m * (x.var(dim=0, unbiased=True) - self.running_var))
            self.num_batches_tracked.add_(1)
        return ((x - mean) / std * r + d) * self.weight + self.bias


def scale_invariant_rows(module: nn.Module) -> list[torch.Tensor]:
    """The weight matrices of the linear layers of `module` followed directly by batch norm:
    scaling a row (one unit's weights) leaves the layer's output in training mode as it was,
    so only their direction matters (network.weight_norm keeps each row at norm 1)."""
    out = []
    for seq in module.modules():
        if isinstance(seq, nn.Sequential):
            layers = list(seq)
            for a, b in zip(layers, layers[1:], strict=False):
                if isinstance(a, nn.Linear) and isinstance(b, nn.modules.batchnorm._BatchNorm):
                    out.append(a.weight)
    return out


def output_rows(module: nn.Module) -> list[torch.Tensor]:
    """The output layer's weight matrix of each critic in `module` (network.weight_norm_output)."""
    return [cast(nn.Linear, c.joint_net[-1]).weight for c in module.modules() if isinstance(c, Critic)]


def unit_rows(module: nn.Module, weight_norm: bool, output: bool) -> list[torch.Tensor]:
    """The critic's matrices whose rows network.weight_norm keeps at unit length: those batch
    norm follows, and with weight_norm_output each critic's output layer."""
    if not weight_norm:
        return []
    return scale_invariant_rows(module) + (output_rows(module) if output else [])


@torch.no_grad()
def project_rows_(weights: list[torch.Tensor]) -> None:
    """Each row of each matrix scaled to unit L2 norm."""
    for w in weights:
        w.div_(w.norm(dim=1, keepdim=True).clamp_min(1e-12))


def renorm_(module: nn.Module, warmup: int) -> None:
    """Every BatchNorm1d inside `module` replaced by a BatchRenorm1d of the same size, rate and
    epsilon (network.batch_renorm)."""
    for name, child in module.named_children():
        if type(child) is nn.BatchNorm1d:
            momentum = float(child.momentum) if child.momentum is not None else 0.1
            setattr(module, name, BatchRenorm1d(child.num_features, warmup, momentum, child.eps))
        else:
            renorm_(child, warmup)


def configure_batch_norm_(module: nn.Module, momentum: float, eps: float) -> None:
    """Every batch norm layer of `module` with this running-statistics rate and epsilon."""
    for m in module.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.momentum, m.eps = momentum, eps


def bn_statistics(modules: list[nn.Module | None]) -> list[torch.Tensor]:
    """The running means and variances of every batch norm layer in `modules`, in order:
    what a target network's soft update carries along when it bootstraps in eval mode."""
    return [
        t
        for module in modules
        if module is not None
        for m in module.modules()
        if isinstance(m, nn.modules.batchnorm._BatchNorm)
        for t in (m.running_mean, m.running_var)
        if t is not None
    ]


def conv_networks(
    net_cfg: NetworkConfig,
    obs_shape: tuple[int, ...],
    act_dim: int,
    critics: int,
    actor_bn: bool,
    critic_bn: bool,
) -> tuple[nn.Module, nn.Module]:
    """build_networks' pixel networks: ConvActor and ConvCritic(s), batch norm where asked;
    with network.actor_encoder=critic a CriticFeatureActor on the one ConvCritic's encoder."""
    bn, scope = bool(net_cfg.batch_norm), str(net_cfg.bn_scope)
    if len(obs_shape) != 3:
        raise ValueError(f"network=conv needs image observations, got shape {obs_shape}")
    if bn and scope == "input":
        raise UserError("network.bn_scope=input is for network=mlp: conv networks have no state-input layer")
    if net_cfg.critic_layer_norm:
        raise UserError("network.critic_layer_norm is for network=mlp")
    output_bn = bool(net_cfg.bn_output) and actor_bn
    conv_actor: nn.Module
    conv_critic: nn.Module
    if net_cfg.actor_encoder == "critic":
        if critics != 1:
            raise UserError(
                f"network.actor_encoder=critic reads one critic's encoder; agent.critics={critics} "
                "has several: use network.actor_encoder=own"
            )
        shared = ConvCritic(obs_shape, act_dim, net_cfg, critic_bn)
        conv_actor = CriticFeatureActor(shared.encoder, act_dim, net_cfg, actor_bn, output_bn)
        conv_critic = shared
    else:
        conv_critic = (
            ConvCritic(obs_shape, act_dim, net_cfg, critic_bn)
            if critics == 1
            else Critics([ConvCritic(obs_shape, act_dim, net_cfg, critic_bn) for _ in range(critics)])
        )
        conv_actor = ConvActor(obs_shape, act_dim, net_cfg, actor_bn, output_bn=output_bn)
    for net in (conv_actor, conv_critic):
        configure_batch_norm_(net, float(net_cfg.bn_momentum), float(net_cfg.bn_eps))
    return conv_actor, conv_critic


def mlp_critic(
    net_cfg: NetworkConfig, obs_dim: int, act_dim: int, bn: tuple[bool, bool], tail: tuple[float, int]
) -> nn.Module:
    """One MLP critic as network.* says: `bn` (batch norm in its layers, on its state input),
    `tail` (final_init, trunk_dim); a CategoricalCritic with network.critic_bins."""
    sizes = list(net_cfg.critic_hidden_sizes or net_cfg.hidden_sizes)
    bins = int(net_cfg.critic_bins)
    body = Critic(
        obs_dim,
        act_dim,
        sizes,
        bn[0],
        *tail,
        input_bn=bn[1],
        action_layer=int(net_cfg.critic_action_layer),
        layer_norm=bool(net_cfg.critic_layer_norm),
        bn_every_layer=bool(net_cfg.critic_bn_every_layer),
        outputs=bins or 1,
    )
    return (
        CategoricalCritic(body, float(net_cfg.critic_vmin), float(net_cfg.critic_vmax), bins)
        if bins
        else body
    )


def build_networks(
    net_cfg: NetworkConfig, obs_shape: tuple[int, ...], act_dim: int, critics: int = 1
) -> tuple[nn.Module, nn.Module]:
    """Actor and critic (`critics` > 1: a `Critics` of that many) for these shapes."""
    # network.bn_scope: (batch norm in the layers, on the state input), per network
    bn = bool(net_cfg.batch_norm)
    scope = str(net_cfg.bn_scope)
    actor_bn = (bn and scope in ("all", "actor"), bn and scope in ("all", "actor", "input"))
    critic_bn = (bn and scope in ("all", "critic"), bn and scope in ("all", "critic", "input"))
    if net_cfg.kind == "conv":
        return conv_networks(net_cfg, obs_shape, act_dim, critics, actor_bn[0], critic_bn[0])
    if net_cfg.kind == "simba":
        return simba_networks(net_cfg, obs_shape, act_dim, critics)
    if net_cfg.kind != "mlp":
        raise ValueError(f"unknown network.kind '{net_cfg.kind}'")
    if len(obs_shape) != 1:
        raise ValueError(
            f"network=mlp needs flat observations, got shape {obs_shape}; "
            "pixels need network=conv (variant=pixels sets it)"
        )
    obs_dim = int(obs_shape[0])
    sizes = list(net_cfg.hidden_sizes)
    common = (obs_dim, act_dim, sizes)
    tail = (float(net_cfg.final_init), net_cfg.trunk_dim)
    output_bn = bool(net_cfg.bn_output) and actor_bn[0]
    actor: nn.Module = Actor(*common, actor_bn[0], *tail, input_bn=actor_bn[1], output_bn=output_bn)

    heads = [mlp_critic(net_cfg, obs_dim, act_dim, critic_bn, tail) for _ in range(critics)]
    critic: nn.Module = heads[0] if critics == 1 else Critics(heads)
    if net_cfg.init == "orthogonal":
        orthogonal_init_(actor)
        orthogonal_init_(critic)
    for module in (actor, critic):
        configure_batch_norm_(module, float(net_cfg.bn_momentum), float(net_cfg.bn_eps))
        if net_cfg.batch_renorm:
            renorm_(module, int(net_cfg.renorm_warmup))
    if net_cfg.weight_norm:  # from the start: the target critic is copied from this one
        project_rows_(unit_rows(critic, True, bool(net_cfg.weight_norm_output)))
    return actor, critic
