"""K members' fused updates as one: the networks of a population stacked (population.size).

Every member has networks of one shape. Their parameters live in one (K, n) tensor, row k
member k's, in the order `FusedUpdate` lays out one member (actor, then critic); each
member's modules keep their parameters as views of their row, so acting, evaluation and
checkpoints see every step, and a member's state dict is what a separate run writes. The
targets likewise, and each batch-norm layer's running statistics are one (K, F) tensor.

One update is FusedUpdate's arithmetic on a leading member dimension:

- a linear layer is one `baddbmm` forward and two `bmm` backward for all K;
- batch norm runs the K members' features side by side as K*F channels of one
  `native_batch_norm`: the statistics are each member's own, over its own batch;
- each network's Adam step is one fused kernel over all members' rows (one per distinct
  learning rate), the soft update one `lerp_` (tau per member where they differ);
- with agent.precision=bf16 the wide layers multiply in bf16, as FusedUpdate does for one
  member (fp32 masters, Adam, batch norm, targets and acting), from contiguous bf16 copies
  of their weights in both layouts, (K, out, in) and (K, in, out), refreshed after each Adam
  step: a batched product of a transposed or row-strided bf16 operand copies it first.

On a CPU the kernels compute each member as a separate run's kernels do (tested equal), so a
population of 1 is a plain run, bit for bit. What the population saves is the per-operation
overhead, paid once for K members instead of K times.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import nn

from ddpg_cli.agent import rules
from ddpg_cli.agent.fused import BF16, critic_decay, load_moments, wide
from ddpg_cli.agent.update import Nets, Settings, act_in_eval_mode, adam_state, split_like
from ddpg_cli.errors import UserError

aten = torch.ops.aten


def _params(nets: list[nn.Module]) -> list[nn.Parameter]:
    return [p for m in nets for p in m.parameters()]


def stack_(members: list[list[nn.Module]], with_grad: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Move the parameters of each member's modules into row k of one (K, n) tensor (and a
    gradient tensor of that shape); each parameter becomes a view of its slice."""
    rows = [torch.cat([p.detach().reshape(-1) for p in _params(mods)]) for mods in members]
    flat = torch.stack(rows)
    grad = torch.zeros_like(flat) if with_grad else None
    for k, mods in enumerate(members):
        offset = 0
        for p in _params(mods):
            n = p.numel()
            p.data = flat[k, offset : offset + n].view_as(p)
            if grad is not None:
                p.grad = grad[k, offset : offset + n].view_as(p)
            offset += n
    return flat, grad


def stack_buffers_(members: list[list[nn.Module]]) -> list[torch.Tensor]:
    """Each batch-norm layer's running mean and variance of every member as one (K, F)
    tensor, the members' buffers replaced by its rows; and num_batches_tracked as (K,)."""
    layers = [[m for mod in mods for m in mod.modules() if isinstance(m, nn.BatchNorm1d)] for mods in members]
    stacked = []
    for j in range(len(layers[0])):
        for name in ("running_mean", "running_var", "num_batches_tracked"):
            t = torch.stack([cast(torch.Tensor, getattr(ls[j], name)) for ls in layers])
            for k, ls in enumerate(layers):
                ls[j]._buffers[name] = t[k]
            stacked.append(t)
    return stacked


class SLayer:
    """One layer of a stacked plan: its (K, ...) views of the weights, gradients and buffers."""

    __slots__ = (
        "kind",
        "weight",
        "bias",
        "weight_grad",
        "bias_grad",
        "rm",
        "rv",
        "nbt",
        "momentum",
        "eps",
        "w16",
        "w16t",
        "b16",
    )
    weight: torch.Tensor
    bias: torch.Tensor
    weight_grad: torch.Tensor
    bias_grad: torch.Tensor
    rm: torch.Tensor
    rv: torch.Tensor
    nbt: torch.Tensor
    momentum: float
    eps: float
    w16: torch.Tensor | None
    w16t: torch.Tensor  # set with w16
    b16: torch.Tensor  # set with w16

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.w16 = None  # (K, ...) bf16 copies of weight and bias: see low_precision_stacked_


class Layout:
    """Where each parameter of one member sits in its row: (offset, shape) by parameter id."""

    def __init__(self, modules: list[nn.Module]) -> None:
        self.where: dict[int, tuple[int, torch.Size]] = {}
        offset = 0
        for p in _params(modules):
            self.where[id(p)] = (offset, p.shape)
            offset += p.numel()

    def view(self, flat: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        offset, shape = self.where[id(p)]
        n = shape.numel()
        return flat[:, offset : offset + n].view(flat.shape[0], *shape)


def parse_stacked(
    seq: nn.Sequential, layout: Layout, flat: torch.Tensor, grad: torch.Tensor | None, buffers: dict
) -> list[SLayer]:
    """Member 0's Sequential as a plan over the stacked tensors (call before stack_: the
    layout is read from member 0's parameters as they are)."""
    plan = []
    for m in seq:
        if isinstance(m, nn.Linear | nn.BatchNorm1d):
            layer = SLayer("linear" if isinstance(m, nn.Linear) else "bn")
            layer.weight, layer.bias = layout.view(flat, m.weight), layout.view(flat, m.bias)
            if grad is not None:
                layer.weight_grad, layer.bias_grad = layout.view(grad, m.weight), layout.view(grad, m.bias)
            if isinstance(m, nn.BatchNorm1d):
                layer.rm, layer.rv, layer.nbt = buffers[id(m)]
                layer.momentum, layer.eps = float(m.momentum or 0.0), m.eps
        elif isinstance(m, nn.ReLU):
            layer = SLayer("relu")
        elif isinstance(m, nn.Tanh):
            layer = SLayer("tanh")
        else:
            raise TypeError(f"the stacked update has no rule for {type(m).__name__}")
        plan.append(layer)
    return plan


def low_precision_stacked_(plan: list[SLayer]) -> list[SLayer]:
    """Give the wide linear layers of `plan` (fused.wide: the single run's rule) contiguous
    bf16 copies of their weight in both layouts and of their bias, and return those layers
    (refresh_ them whenever the masters change)."""
    layers = [m for m in plan if wide(m)]
    for layer in layers:
        layer.w16 = torch.empty(layer.weight.shape, dtype=BF16, device=layer.weight.device)
        layer.w16t = torch.empty_like(layer.w16.transpose(1, 2), memory_format=torch.contiguous_format)
        layer.b16 = torch.empty(layer.bias.shape, dtype=BF16, device=layer.bias.device)
    refresh_(layers)
    return layers


def refresh_(layers: list[SLayer]) -> None:
    """The bf16 copies of these wide layers follow their fp32 masters."""
    for layer in layers:
        assert layer.w16 is not None
        layer.w16.copy_(layer.weight)
        layer.w16t.copy_(layer.w16.transpose(1, 2))
        layer.b16.copy_(layer.bias)


# A population of one runs the single-run kernels (mm, addmm): bmm's kernels for shapes with a
# dimension of 1 (the critic's output layer) sum in another order, and K=1 is a plain run.
def _bmm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.mm(a[0], b[0]).unsqueeze(0) if a.shape[0] == 1 else torch.bmm(a, b)


def _linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    if x.shape[0] == 1:
        return torch.addmm(bias[0], x[0], weight[0].t()).unsqueeze(0)
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))


def _linear16(x: torch.Tensor, layer: SLayer) -> torch.Tensor:
    """A bf16 layer's forward product from its (K, in, out) copy: no transposed operand."""
    assert layer.w16 is not None
    if x.shape[0] == 1:
        return torch.addmm(layer.b16[0], x[0], layer.w16[0].t()).unsqueeze(0)
    return torch.baddbmm(layer.b16.unsqueeze(1), x, layer.w16t)


def _bias_grad(grad: torch.Tensor) -> torch.Tensor:
    """Summed in fp32 (a bf16 layer's grad too, as FusedUpdate sums it)."""
    f32 = torch.float32
    return torch.sum(grad[0], 0, dtype=f32).unsqueeze(0) if grad.shape[0] == 1 else grad.sum(1, dtype=f32)


def _param_grads_(layer: SLayer, grad: torch.Tensor, saved: torch.Tensor) -> None:
    """A linear layer's weight and bias gradients. At K=1 in fp32 they are written in place
    into the gradient's row with `out=`, as FusedUpdate writes them: on AVX2 CPUs the matrix
    kernel rounds the first column differently for an output not 16-byte aligned (a layer at
    an offset of the flat gradient that is not a multiple of 4 floats), so a product made
    elsewhere and copied in would not be a plain run's, bit for bit."""
    if grad.shape[0] == 1 and layer.w16 is None:
        torch.mm(grad[0].t(), saved[0], out=layer.weight_grad[0])
        torch.sum(grad[0], 0, dtype=layer.bias_grad.dtype, out=layer.bias_grad[0])
        return
    layer.weight_grad.copy_(_bmm(grad.transpose(1, 2), saved))
    layer.bias_grad.copy_(_bias_grad(grad))


def _bn(layer: SLayer, x: torch.Tensor, training: bool):
    """Batch norm of (K, B, F) as K*F channels of (B, K*F): each member's own statistics."""
    k, b, f = x.shape
    xc = x.transpose(0, 1).reshape(b, k * f)
    y, mean, invstd = aten.native_batch_norm(
        xc,
        layer.weight.reshape(k * f),
        layer.bias.reshape(k * f),
        layer.rm.view(k * f),
        layer.rv.view(k * f),
        training,
        layer.momentum if training else 0.0,
        layer.eps,
    )
    return xc, y.view(b, k, f).transpose(0, 1), mean, invstd


def forward(plan: list[SLayer], x: torch.Tensor, tape: list | None = None, training: bool = True):
    """Run a stacked plan on x (K, B, in); batch norm in train mode (running statistics
    updated) or, with training=False, from running statistics."""
    for layer in plan:
        kind = layer.kind
        if kind == "linear":
            if layer.w16 is None:
                y = _linear(x, layer.weight, layer.bias)
            else:  # the product in bf16, everything outside the layer in fp32
                x = x.to(BF16)
                y = _linear16(x, layer).float()
            if tape is not None:
                tape.append(x)
        elif kind == "bn":
            xc, y, mean, invstd = _bn(layer, x, training)
            if training:
                layer.nbt.add_(1)
            if tape is not None:
                tape.append((xc, mean, invstd))
        elif kind == "relu":
            y = torch.relu(x)
            if tape is not None:
                tape.append(y)
        else:
            y = torch.tanh(x)
            if tape is not None:
                tape.append(y)
        x = y
    return x


def backward(plan: list[SLayer], tape: list, grad: torch.Tensor, input_cols: slice | None, param_grads=True):
    """Back-propagate grad (K, B, out) through a recorded stacked forward pass (as
    fused.backward does for one member); returns the input's gradient on `input_cols`."""
    for i in range(len(plan) - 1, -1, -1):
        layer = plan[i]
        kind = layer.kind
        saved = tape.pop()
        if kind == "linear":
            weight = layer.weight
            if layer.w16 is not None:  # saved is the bf16 input it multiplied
                grad, weight = grad.to(BF16), layer.w16
            if param_grads:
                _param_grads_(layer, grad, saved)
            if i == 0 and input_cols is None:
                return None
            grad = _bmm(grad, weight if i > 0 else weight[:, :, input_cols])
            if layer.w16 is not None:
                grad = grad.float()
            if i == 0:
                return grad
        elif kind == "bn":
            xc, mean, invstd = saved
            k, b, f = grad.shape
            need_input = not (i == 0 and input_cols is None)
            gx, gw, gb = aten.native_batch_norm_backward(
                grad.transpose(0, 1).reshape(b, k * f),
                xc,
                layer.weight.reshape(k * f),
                layer.rm.view(k * f),
                layer.rv.view(k * f),
                mean,
                invstd,
                True,
                layer.eps,
                [need_input, param_grads, param_grads],
            )
            if param_grads:
                layer.weight_grad.copy_(gw.view(k, f))
                layer.bias_grad.copy_(gb.view(k, f))
            if i == 0:
                return None if gx is None else gx.view(b, k, f).transpose(0, 1)
            grad = gx.view(b, k, f).transpose(0, 1)
        elif kind == "relu":
            grad = aten.threshold_backward(grad, saved, 0)
        else:
            grad = aten.tanh_backward(grad, saved)
    return grad


class StackedAdam:
    """Adam over rows of one (K, n) slice, with the fused kernel: one call per distinct
    learning rate; the state is kept per member and saved per parameter, as Adam's."""

    def __init__(self, param: torch.Tensor, grad: torch.Tensor, lrs: list[float], decay, params: list[list]):
        self.param, self.grad, self.params = param, grad, params
        self.decay_vec = decay if isinstance(decay, torch.Tensor) else None
        self.weight_decay = 0.0 if self.decay_vec is not None else float(decay)
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        self.steps = torch.zeros(param.shape[0], dtype=torch.float32, device=param.device)
        self.groups = {lr: [k for k, v in enumerate(lrs) if v == lr] for lr in dict.fromkeys(lrs)}

    def step(self) -> None:
        self.steps.add_(1)
        if self.decay_vec is not None:
            self.grad.addcmul_(self.param, self.decay_vec)
        for lr, rows in self.groups.items():
            torch._fused_adam_(
                [self.param[k] for k in rows],
                [self.grad[k] for k in rows],
                [self.exp_avg[k] for k in rows],
                [self.exp_avg_sq[k] for k in rows],
                [],
                [self.steps[k] for k in rows],
                lr=lr,
                beta1=0.9,
                beta2=0.999,
                weight_decay=self.weight_decay,
                eps=1e-8,
                amsgrad=False,
                maximize=False,
            )

    def member(self, k: int) -> MemberAdam:
        return MemberAdam(self, k)


class MemberAdam:
    """One member's view of a StackedAdam: the optimiser its agent saves and restores."""

    def __init__(self, opt: StackedAdam, k: int) -> None:
        self.opt, self.k = opt, k

    def state_dict(self) -> dict:
        o, k = self.opt, self.k
        return adam_state(
            o.steps[k], split_like(o.exp_avg[k], o.params[k]), split_like(o.exp_avg_sq[k], o.params[k])
        )

    def load_state_dict(self, state: dict) -> None:
        o, k = self.opt, self.k
        load_moments(
            state,
            o.steps[k],
            o.exp_avg[k],
            o.exp_avg_sq[k],
            o.params[k],
            "this checkpoint's optimiser state is torch.optim's own; it cannot join a population",
        )


class MemberUpdater:
    """What member k's agent holds as its updater: its optimisers' state (for checkpoints)
    and the batched act; the update itself is the population's."""

    def __init__(self, stacked: StackedUpdate, k: int, actor: nn.Module) -> None:
        self.stacked, self.actor = stacked, actor
        self.actor_opt = stacked.actor_opt.member(k)
        self.critic_opt = stacked.critic_opt.member(k)
        self.updates = 0  # no actor delay in a population: kept for the checkpoint's form

    def __call__(self, batch):
        raise RuntimeError("a population member is updated by its population (StackedUpdate)")

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """One member acting alone (its own evaluation); the population acts for all its
        members at once through StackedUpdate.act."""
        return act_in_eval_mode(self.actor, obs)

    def parameters_written(self) -> None:
        """After a member's checkpoint is loaded: the bf16 copy follows the masters."""
        self.stacked.parameters_written()


SAME = (
    "gamma",
    "weight_decay",
    "decay_scope",
    "reward_scale",
    "target_noise",
    "actor_delay",
    "bootstrap_bn",
    "precision",
)
"""Settings every member must share: the population's update has one of each."""


def shared_settings(settings: list[Settings]) -> Settings:
    """The first member's settings, once every key of SAME is checked to agree and the
    population's update computes them (no TD3 smoothing or delay)."""
    s0 = settings[0]
    for key in SAME:
        values = {getattr(s, key) for s in settings}
        if len(values) > 1:
            raise UserError(f"a population's members share agent settings; {key} differs: {sorted(values)}")
    if s0.huber > 0:
        raise UserError("population.size>1 runs DDPG's fused update with the squared loss: no agent.huber")
    if s0.target_noise > 0 or s0.actor_delay > 1:
        raise UserError("population.size>1 runs DDPG's fused update: no target_noise or actor_delay")
    return s0


class StackedUpdate:
    """The fused DDPG update of K members with networks of one shape (see the module
    docstring). Takes over the members' parameters: their modules keep them as views."""

    def __init__(self, members: list[Nets], settings: list[Settings], device: torch.device) -> None:
        s0 = shared_settings(settings)
        self.K = len(members)
        self.actors = [n.actor for n in members]  # each member's, for its own evaluation
        self.gamma, self.reward_scale = s0.gamma, s0.reward_scale
        taus = [s.tau for s in settings]
        self.tau: float | torch.Tensor = (
            taus[0] if len(set(taus)) == 1 else torch.tensor(taus, device=device).unsqueeze(1)
        )
        buffers = self._online(members, settings)
        self.targets = members[0].actor_target is not None
        t_buffers = self._target_plans(members)
        self.bootstrap_eval = s0.bootstrap_bn == "eval"
        # bootstrapping in eval mode: the targets' (K, F) statistics follow by the soft update
        self.bn_pairs = (
            [(t[i], o[i]) for t, o in zip(t_buffers.values(), buffers.values(), strict=True) for i in (0, 1)]
            if self.targets and self.bootstrap_eval
            else []
        )
        self.stats = torch.zeros(self.K, 3, device=device)
        # agent.precision=bf16: the wide online layers' bf16 copies, per network
        bf16 = s0.precision == "bf16"
        self.wide_actor = low_precision_stacked_(self.actor_plan) if bf16 else []
        self.wide_critic = (
            low_precision_stacked_(self.critic_state_plan + self.critic_joint_plan) if bf16 else []
        )

    def _online(self, members: list[Nets], settings: list[Settings]) -> dict:
        """The members' online parameters stacked (flat, grad), their plans and optimisers;
        returns their batch-norm buffers."""
        s0 = settings[0]
        online = [[cast(Any, n.actor), cast(Any, n.critic)] for n in members]
        actor, critic = online[0]
        self.h_dim = [m for m in critic.state_net if isinstance(m, nn.Linear)][-1].out_features
        n_actor = sum(p.numel() for p in actor.parameters())
        layout = Layout([actor, critic])
        buffers = self._buffers(online)
        self.flat, grad = stack_(online, with_grad=True)
        assert grad is not None
        self.grad = grad
        self.actor_plan = parse_stacked(actor.net, layout, self.flat, grad, buffers)
        self.critic_state_plan = parse_stacked(critic.state_net, layout, self.flat, grad, buffers)
        self.critic_joint_plan = parse_stacked(critic.joint_net, layout, self.flat, grad, buffers)
        self.actor_opt = StackedAdam(
            self.flat[:, :n_actor],
            grad[:, :n_actor],
            [s.actor_lr for s in settings],
            0.0,
            [list(a.parameters()) for a, _ in online],
        )
        self.critic_opt = StackedAdam(
            self.flat[:, n_actor:],
            grad[:, n_actor:],
            [s.critic_lr for s in settings],
            critic_decay(critic, s0.weight_decay, s0.decay_scope),
            [list(c.parameters()) for _, c in online],
        )
        return buffers

    def _target_plans(self, members: list[Nets]) -> dict:
        """The members' targets stacked and their plans (the online plans without target
        networks); returns the targets' batch-norm buffers."""
        if not self.targets:
            self.t_actor_plan, self.t_critic_state_plan, self.t_critic_joint_plan = (
                self.actor_plan,
                self.critic_state_plan,
                self.critic_joint_plan,
            )
            return {}
        target_mods = [[cast(Any, n.actor_target), cast(Any, n.critic_target)] for n in members]
        t_layout = Layout(target_mods[0])
        t_buffers = self._buffers(target_mods)
        self.target_flat, _ = stack_(target_mods, with_grad=False)
        t_actor, t_critic = target_mods[0]
        self.t_actor_plan = parse_stacked(t_actor.net, t_layout, self.target_flat, None, t_buffers)
        self.t_critic_state_plan = parse_stacked(
            t_critic.state_net, t_layout, self.target_flat, None, t_buffers
        )
        self.t_critic_joint_plan = parse_stacked(
            t_critic.joint_net, t_layout, self.target_flat, None, t_buffers
        )
        return t_buffers

    def parameters_written(self) -> None:
        """Call after writing the online parameters from outside (a checkpoint load)."""
        refresh_(self.wide_actor + self.wide_critic)

    @staticmethod
    def _buffers(members: list[list[nn.Module]]) -> dict[int, tuple[torch.Tensor, ...]]:
        """Stack the members' batch-norm buffers; member 0's layer id -> its (K, F) tensors."""
        firsts = [m for mod in members[0] for m in mod.modules() if isinstance(m, nn.BatchNorm1d)]
        flat = stack_buffers_(members)
        return {id(m): tuple(flat[3 * j : 3 * j + 3]) for j, m in enumerate(firsts)}

    def member(self, k: int) -> MemberUpdater:
        return MemberUpdater(self, k, self.actors[k])

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """mu(s) of every member, actors in eval mode: obs (K, B, obs_dim) -> (K, B, act_dim)."""
        with torch.no_grad():
            return forward(self.actor_plan, obs, training=False)

    def _q(self, state_plan, joint_plan, obs, action, tape_s=None, tape_j=None, training=True):
        h = forward(state_plan, obs, tape_s, training)
        return forward(joint_plan, torch.cat([h, action], dim=2), tape_j, training).squeeze(2)

    def __call__(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """One update of every member on its own batch: each tensor of `batch` has a leading
        member dimension (K, B, ...). Returns STATS (K, 3) and the TD errors (K, B)."""
        obs, action, reward = batch["obs"], batch["action"], batch["reward"]
        next_obs, terminated = batch["next_obs"], batch["terminated"]
        discount, weights = batch.get("discount"), batch.get("weights")
        b = obs.shape[1]
        with torch.no_grad():
            train_t = not self.bootstrap_eval
            next_a = forward(self.t_actor_plan, next_obs, training=train_t)
            next_q = self._q(
                self.t_critic_state_plan, self.t_critic_joint_plan, next_obs, next_a, training=train_t
            )
            y = rules.bellman_target(reward, next_q, terminated, discount, self.gamma, self.reward_scale)

            tape_s: list = []
            tape_j: list = []
            q = self._q(self.critic_state_plan, self.critic_joint_plan, obs, action, tape_s, tape_j)
            diff = q - y
            wdiff = diff if weights is None else diff * weights
            torch.mean(wdiff * diff, dim=1, out=self.stats[:, 0])
            torch.mean(q, dim=1, out=self.stats[:, 2])
            g = wdiff.mul(2.0 / b).unsqueeze(2)
            g_h = backward(self.critic_joint_plan, tape_j, g, slice(0, self.h_dim))
            assert g_h is not None
            backward(self.critic_state_plan, tape_s, g_h, None)
            self.critic_opt.step()
            refresh_(self.wide_critic)

            tape_a: list = []
            tape_j = []
            a = forward(self.actor_plan, obs, tape_a)
            q_pi = self._q(self.critic_state_plan, self.critic_joint_plan, obs, a, None, tape_j)
            torch.mean(q_pi, dim=1, out=self.stats[:, 1]).neg_()
            g = torch.full((self.K, b, 1), -1.0 / b, device=obs.device)
            g_a = backward(self.critic_joint_plan, tape_j, g, slice(self.h_dim, None), param_grads=False)
            assert g_a is not None
            backward(self.actor_plan, tape_a, g_a, None)
            self.actor_opt.step()
            refresh_(self.wide_actor)

            if self.targets:
                rules.polyak_(self.target_flat, self.flat, self.tau)
            for target, online_stat in self.bn_pairs:
                rules.polyak_(target, online_stat, self.tau)
        return self.stats, diff
