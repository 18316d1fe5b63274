"""The DDPG update for MLP networks written out by hand: the same arithmetic as autograd.

On a CPU the 400x300 matmuls of an update already run near the core's peak; the rest of an
eager autograd update is small-op and bookkeeping overhead (graph building, the optimiser's
Python, one kernel per parameter tensor). This module computes exactly the update of
`AutogradUpdate` (agent/update.py) with the same aten kernels autograd would call (addmm, mm,
native_batch_norm / native_layer_norm and their backwards, threshold/tanh backward) and no
graph:

- every parameter of the actor and the critic lives in one flat tensor (the modules'
  parameters are views into it), and so do their targets: the soft update is one `lerp_`;
- gradients are written straight into a flat gradient buffer (`out=`), and each network's
  Adam step is one fused kernel over its slice (`torch._fused_adam_`, the kernel
  `torch.optim.Adam(fused=True)` runs, with the same coupled L2 weight decay);
- matmuls the update does not need are skipped: the actor step needs dQ/da, not dQ/dh, so
  only the action columns of the critic's second layer are multiplied back.

Batch norm runs in train mode in every network of the update and updates running
statistics exactly as the modules would (the critic's twice: its own step and the actor's);
with agent.bootstrap_bn=eval the Bellman target's networks use their running statistics.
`tests/test_agent.py` checks parameters, buffers and Adam moments against the autograd update.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import nn

from ddpg_cli.agent import rules
from ddpg_cli.agent.networks import Critics, bn_statistics, decayed
from ddpg_cli.agent.update import Nets, Settings, adam_state, batch_args, split_like
from ddpg_cli.errors import UserError

aten = torch.ops.aten
BF16 = torch.bfloat16
# agent.precision=bf16 multiplies in bf16 only the layers with at least this many inputs and
# outputs (the 400x300 hidden layers): below it a bf16 product saves less than its casts
# cost, and the critic's output layer stays fp32, so that Q is not rounded to 8 bits.
BF16_MIN_WIDTH = 64


def wide(layer) -> bool:
    """A linear layer that agent.precision=bf16 multiplies in bf16: its weight's last two
    dims (out, in; a population's has the member dim before them) both >= BF16_MIN_WIDTH."""
    return layer.kind == "linear" and min(layer.weight.shape[-2:]) >= BF16_MIN_WIDTH


class Layer:
    """One step of a plan, holding its module's tensors (module attribute lookups are slow).
    Built after the parameters moved into their flat tensor, so it holds the views."""

    __slots__ = (
        "kind",
        "weight",
        "bias",
        "weight_grad",
        "bias_grad",
        "running_mean",
        "running_var",
        "num_batches_tracked",
        "momentum",
        "eps",
        "w16",
        "b16",
    )
    weight: torch.Tensor
    bias: torch.Tensor
    weight_grad: torch.Tensor
    bias_grad: torch.Tensor
    running_mean: torch.Tensor
    running_var: torch.Tensor
    num_batches_tracked: torch.Tensor
    momentum: float
    eps: float
    w16: torch.Tensor | None
    b16: torch.Tensor  # set with w16

    def __init__(self, kind: str, m: nn.Module | None = None) -> None:
        self.kind = kind
        self.w16 = None  # bf16 views of weight and bias (agent.precision=bf16), see low_precision_
        if m is None:
            return
        t = cast(Any, m)  # a Linear, BatchNorm1d or LayerNorm: its attributes are tensors
        self.weight, self.bias = t.weight, t.bias
        self.weight_grad, self.bias_grad = t.weight.grad, t.bias.grad
        if kind == "ln":
            self.eps = t.eps
        if kind == "bn":
            self.running_mean, self.running_var = t.running_mean, t.running_var
            self.num_batches_tracked = t.num_batches_tracked
            self.momentum, self.eps = t.momentum, t.eps


def parse(seq: nn.Sequential) -> list[Layer]:
    """A Sequential of Linear / BatchNorm1d / LayerNorm / ReLU / Tanh as a list of Layers (call it
    after `flatten_`: the layers keep the tensors they find)."""
    plan: list[Layer] = []
    for m in seq:
        if isinstance(m, nn.Linear):
            plan.append(Layer("linear", m))
        elif isinstance(m, nn.BatchNorm1d):
            plan.append(Layer("bn", m))
        elif isinstance(m, nn.LayerNorm):
            if not m.elementwise_affine or m.bias is None or len(m.normalized_shape) != 1:
                raise TypeError("the fused update has a rule for LayerNorm over one dim, with its affine")
            plan.append(Layer("ln", m))
        elif isinstance(m, nn.ReLU):
            plan.append(Layer("relu"))
        elif isinstance(m, nn.Tanh):
            plan.append(Layer("tanh"))
        else:
            raise TypeError(f"the fused update has no rule for {type(m).__name__}")
    return plan


def flatten_(modules: list[nn.Module], with_grad: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Move the parameters of `modules` into one flat tensor (and a flat gradient buffer);
    each parameter becomes a view of its slice, so modules, state dicts and optimisers see
    the same numbers."""
    params = [p for m in modules for p in m.parameters()]
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    grad = torch.zeros_like(flat) if with_grad else None
    offset = 0
    for p in params:
        n = p.numel()
        p.data = flat[offset : offset + n].view_as(p)
        if grad is not None:
            p.grad = grad[offset : offset + n].view_as(p)
        offset += n
    return flat, grad


def low_precision_(plans: list[list[Layer]], flat: torch.Tensor) -> torch.Tensor | None:
    """Give the wide linear layers of `plans` (parameters in `flat`) bf16 views of their
    weight and bias, into a bf16 copy of `flat` that is returned (None: no layer is wide
    enough). The caller refreshes the copy whenever `flat` changes."""
    layers = [layer for plan in plans for layer in plan if wide(layer)]
    if not layers:
        return None
    flat16 = flat.to(BF16)
    base = flat.storage_offset()

    def view(t: torch.Tensor) -> torch.Tensor:  # t's place in flat, in flat16
        return flat16.as_strided(t.shape, t.stride(), t.storage_offset() - base)

    for layer in layers:
        layer.w16, layer.b16 = view(layer.weight), view(layer.bias)
    return flat16


def forward(plan: list[Layer], x: torch.Tensor, tape: list | None = None) -> torch.Tensor:
    """Run `plan` in train mode (batch norm updates its running statistics); with `tape`,
    keep what the backward pass needs."""
    for layer in plan:
        kind = layer.kind
        if kind == "linear":
            if layer.w16 is None:
                y = torch.addmm(layer.bias, x, layer.weight.t())
            else:  # the product in bf16, everything outside the layer in fp32
                x = x.to(BF16)
                y = torch.addmm(layer.b16, x, layer.w16.t()).float()
        elif kind == "bn":
            y, mean, invstd = aten.native_batch_norm(
                x,
                layer.weight,
                layer.bias,
                layer.running_mean,
                layer.running_var,
                True,
                layer.momentum,
                layer.eps,
            )
            layer.num_batches_tracked.add_(1)
            if tape is not None:
                tape.append((mean, invstd))
        elif kind == "ln":
            y, mean, rstd = aten.native_layer_norm(x, layer.weight.shape, layer.weight, layer.bias, layer.eps)
            if tape is not None:
                tape.append((mean, rstd))
        elif kind == "relu":
            y = torch.relu(x)
        else:
            y = torch.tanh(x)
        if tape is not None:
            tape.append((x, y))
        x = y
    return x


def forward_eval(plan: list[Layer], x: torch.Tensor) -> torch.Tensor:
    """Run `plan` in eval mode (batch norm from running statistics), as module.eval() would.
    Always fp32: it serves acting and the Bellman target's networks, none of them bf16."""
    for layer in plan:
        kind = layer.kind
        if kind == "linear":
            x = torch.addmm(layer.bias, x, layer.weight.t())
        elif kind == "bn":
            x = aten.native_batch_norm(
                x, layer.weight, layer.bias, layer.running_mean, layer.running_var, False, 0.0, layer.eps
            )[0]
        elif kind == "ln":
            x = aten.native_layer_norm(x, layer.weight.shape, layer.weight, layer.bias, layer.eps)[0]
        elif kind == "relu":
            x = torch.relu_(x)
        else:
            x = torch.tanh_(x)
    return x


def backward(
    plan: list[Layer], tape: list, grad: torch.Tensor, input_cols: slice | None, param_grads: bool = True
) -> torch.Tensor | None:
    """Back-propagate `grad` through a forward pass recorded on `tape`. With `param_grads`,
    parameter gradients are written into the modules' `.grad` (overwritten: each parameter
    is used once per pass); without, they are not computed. Returns the gradient of the
    plan's input, restricted to `input_cols` of a first linear layer (None: not needed)."""
    for i in range(len(plan) - 1, -1, -1):
        layer = plan[i]
        kind = layer.kind
        x, y = tape.pop()
        if kind == "linear":
            if i == 0 and input_cols is None:
                _linear_param_grads(layer, x, grad, param_grads)
                return None
            grad = _linear_backward(layer, x, grad, param_grads, input_cols if i == 0 else None)
            if i == 0:
                return grad
        elif kind in ("bn", "ln"):
            mean, invstd = tape.pop()  # batch norm's per feature, layer norm's per row
            mask = [not (i == 0 and input_cols is None), param_grads, param_grads]
            if kind == "bn":
                gx, gw, gb = aten.native_batch_norm_backward(
                    grad,
                    x,
                    layer.weight,
                    layer.running_mean,
                    layer.running_var,
                    mean,
                    invstd,
                    True,
                    layer.eps,
                    mask,
                )
            else:
                gx, gw, gb = aten.native_layer_norm_backward(
                    grad, x, layer.weight.shape, mean, invstd, layer.weight, layer.bias, mask
                )
            if param_grads:
                layer.weight_grad.copy_(gw)
                layer.bias_grad.copy_(gb)
            if i == 0:
                return gx
            grad = gx
        elif kind == "relu":
            grad = aten.threshold_backward(grad, y, 0)
        else:
            grad = aten.tanh_backward(grad, y)
    return grad


def _linear_param_grads(layer: Layer, x: torch.Tensor, grad: torch.Tensor, param_grads: bool) -> torch.Tensor:
    """Write a linear layer's parameter gradients (with `param_grads`); returns `grad` as
    the layer multiplies it: bf16 for a bf16 layer, whose x is the bf16 input it multiplied
    (the products in bf16, the parameter gradients kept in fp32)."""
    low = layer.w16 is not None
    if low:
        grad = grad.to(BF16)
    if param_grads:
        if low:
            layer.weight_grad.copy_(torch.mm(grad.t(), x))
        else:
            torch.mm(grad.t(), x, out=layer.weight_grad)
        torch.sum(grad, 0, dtype=layer.bias_grad.dtype, out=layer.bias_grad)
    return grad


def _linear_backward(
    layer: Layer, x, grad: torch.Tensor, param_grads: bool, cols: slice | None
) -> torch.Tensor:
    """A linear layer's backward pass: its parameter gradients, and the gradient of its
    input (only the columns `cols` when given), in fp32."""
    grad = _linear_param_grads(layer, x, grad, param_grads)
    weight = layer.weight if layer.w16 is None else layer.w16
    out = grad.mm(weight if cols is None else weight[:, cols])
    return out if layer.w16 is None else out.float()


def critic_decay(critic: nn.Module, weight_decay: float, scope: str):
    """The critic's decay over its flat slice: a float for every element (scope `all`), else
    a per-element vector, `weight_decay` on the chosen parameters and 0 elsewhere."""
    if scope == "all" or weight_decay == 0:
        return weight_decay
    parts = [
        torch.full((p.numel(),), weight_decay if f else 0.0, device=p.device)
        for p, f in zip(critic.parameters(), decayed(critic, scope), strict=True)
    ]
    return torch.cat(parts)


def load_moments(state: dict, step, exp_avg, exp_avg_sq, params, refusal: str) -> None:
    """Copy a saved Adam state (per parameter, or flat) into a flat slice's step and moments;
    torch.optim's own form is refused with `refusal`."""
    if "exp_avg" not in state:
        raise UserError(refusal)
    step.copy_(torch.as_tensor(state["step"]))
    for dst, key in ((exp_avg, "exp_avg"), (exp_avg_sq, "exp_avg_sq")):
        parts = split_like(state[key], params)
        dst.copy_(torch.cat([t.reshape(-1).to(dst) for t in parts]))


class Adam:
    """Adam over one flat slice with the fused kernel torch.optim.Adam(fused=True) uses."""

    def __init__(
        self,
        param: torch.Tensor,
        grad: torch.Tensor,
        lr: float,
        weight_decay: float | torch.Tensor = 0.0,
        betas=(0.9, 0.999),
        eps: float = 1e-8,
        params: list[torch.Tensor] | None = None,
    ) -> None:
        """`weight_decay`: a float for every element, or a per-element tensor (the decay of
        each parameter, 0 where none applies) added to the gradient before the fused step,
        which is what the kernel does with a float. `params`: the network's parameters that
        make up the slice, in order (the state is saved per parameter)."""
        self.param, self.grad = param, grad
        self.params = params if params is not None else [param]
        self.decay_vec = weight_decay if isinstance(weight_decay, torch.Tensor) else None
        self.weight_decay = 0.0 if self.decay_vec is not None else float(weight_decay)
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        self.step_t = torch.zeros((), dtype=torch.float32, device=param.device)

    def step(self) -> None:
        self.step_t.add_(1)
        if self.decay_vec is not None:
            self.grad.addcmul_(self.param, self.decay_vec)
        torch._fused_adam_(
            [self.param],
            [self.grad],
            [self.exp_avg],
            [self.exp_avg_sq],
            [],
            [self.step_t],
            lr=self.lr,
            beta1=self.betas[0],
            beta2=self.betas[1],
            weight_decay=self.weight_decay,
            eps=self.eps,
            amsgrad=False,
            maximize=False,
        )

    def _per_param(self, flat: torch.Tensor) -> list[torch.Tensor]:
        return split_like(flat, self.params)

    def state_dict(self) -> dict:
        return adam_state(self.step_t, self._per_param(self.exp_avg), self._per_param(self.exp_avg_sq))

    def load_state_dict(self, state: dict) -> None:
        load_moments(
            state,
            self.step_t,
            self.exp_avg,
            self.exp_avg_sq,
            self.params,
            "this checkpoint's optimiser state is torch.optim's own (written before "
            "agent.update); resume it with agent.update=autograd",
        )


def heads_of(critic: nn.Module) -> list[Any]:
    """The critics of a `Critics` (TD3's twins), or the one critic."""
    return list(critic.heads) if isinstance(critic, Critics) else [critic]


class CriticPlan:
    """One critic's two plans: the state layers (empty when the action joins at the input)
    and the joint layers after the action joins; `h_dim` is the width of the state part
    of the joint input, the action's columns come after it."""

    __slots__ = ("state", "joint", "h_dim")

    def __init__(self, critic: Any, act_dim: int) -> None:
        self.state, self.joint = parse(critic.state_net), parse(critic.joint_net)
        first_joint = next(m for m in critic.joint_net if isinstance(m, nn.Linear))
        self.h_dim = first_joint.in_features - act_dim

    def q(self, obs, action, tape_state=None, tape_joint=None) -> torch.Tensor:
        h = forward(self.state, obs, tape_state)
        return forward(self.joint, torch.cat([h, action], dim=1), tape_joint).squeeze(1)

    def q_eval(self, obs, action) -> torch.Tensor:
        h = forward_eval(self.state, obs)
        return forward_eval(self.joint, torch.cat([h, action], dim=1)).squeeze(1)

    def backward(self, tape_state: list, tape_joint: list, g: torch.Tensor) -> None:
        """The critic's parameter gradients from dL/dQ (batch, 1); the state layers' only
        where there are any (the action at the input: none)."""
        cols = slice(0, self.h_dim) if self.state else None
        g_h = backward(self.joint, tape_joint, g, cols)
        if self.state:
            assert g_h is not None  # input_cols given: the input's gradient comes back
            backward(self.state, tape_state, g_h, None)

    def action_grad(self, tape_joint: list, g: torch.Tensor) -> torch.Tensor:
        """dQ/da from a joint pass recorded on `tape_joint`, no parameter gradients."""
        g_a = backward(self.joint, tape_joint, g, slice(self.h_dim, None), param_grads=False)
        assert g_a is not None
        return g_a


class FusedUpdate:
    """The update of DDPG with MLP networks, without autograd (see the module docstring),
    and TD3's changes on it: several critics with the clipped double-Q target
    (agent.critics), target policy smoothing (agent.target_noise) and the delayed actor and
    target step (agent.actor_delay), as AutogradUpdate computes them.
    It moves the networks' parameters into its flat tensors: they stay the modules'
    parameters (views), so the modules, checkpoints and `act` see every step."""

    def __init__(self, nets: Nets, settings: Settings, device: torch.device) -> None:
        self.gamma, self.tau, self.reward_scale = settings.gamma, settings.tau, settings.reward_scale
        self.target_noise, self.target_noise_clip = settings.target_noise, settings.target_noise_clip
        self.actor_delay = settings.actor_delay
        self.pre_tanh_penalty = settings.pre_tanh_penalty
        self.huber = settings.huber
        self.updates = 0  # critic updates so far: the actor steps every actor_delay of them
        actor, critic = cast(Any, nets.actor), nets.critic  # Actor, Critic or Critics
        act_dim = [m for m in actor.net if isinstance(m, nn.Linear)][-1].out_features
        n_actor = sum(p.numel() for p in actor.parameters())
        self.flat, grad = flatten_([actor, critic], with_grad=True)
        assert grad is not None
        self.grad = grad
        self.actor_plan = parse(actor.net)
        self.critics = [CriticPlan(c, act_dim) for c in heads_of(critic)]
        self.actor_opt = Adam(
            self.flat[:n_actor], self.grad[:n_actor], settings.actor_lr, params=list(actor.parameters())
        )
        self.critic_opt = Adam(
            self.flat[n_actor:],
            self.grad[n_actor:],
            settings.critic_lr,
            critic_decay(critic, settings.weight_decay, settings.decay_scope),
            params=list(critic.parameters()),
        )
        self.targets = nets.actor_target is not None
        if nets.actor_target is not None and nets.critic_target is not None:
            self.target_flat, _ = flatten_([nets.actor_target, nets.critic_target], with_grad=False)
        t_actor, t_critic = (cast(Any, m) for m in nets.bootstrap())
        self.t_actor_plan = parse(t_actor.net)
        self.t_critics = [CriticPlan(c, act_dim) for c in heads_of(t_critic)]
        self.bootstrap_eval = settings.bootstrap_bn == "eval"
        self.bn_pairs = (
            (bn_statistics([nets.actor_target, nets.critic_target]), bn_statistics([actor, critic]))
            if self.targets and self.bootstrap_eval
            else None
        )
        self.stats = torch.zeros(3, device=device)
        # agent.precision=bf16: a bf16 copy of the online parameters for the wide layers'
        # products, refreshed after each Adam step and by `parameters_written`. The targets
        # stay fp32: each of their weights is read once an update, which saves less than
        # its cast costs.
        self.n_actor = n_actor
        self.flat16 = None
        if settings.precision == "bf16":
            plans = [self.actor_plan, *(p for c in self.critics for p in (c.state, c.joint))]
            self.flat16 = low_precision_(plans, self.flat)

    def parameters_written(self) -> None:
        """Call after writing the online parameters from outside (a checkpoint load)."""
        if self.flat16 is not None:
            self.flat16.copy_(self.flat)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """mu(s) as the actor in eval mode computes it, without autograd or module calls."""
        with torch.no_grad():
            return forward_eval(self.actor_plan, obs)

    def __call__(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        return self.step(*batch_args(batch))

    def step(
        self, obs, action, reward, next_obs, terminated, discount=None, weights=None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            td_error = self._critic_step(obs, action, reward, next_obs, terminated, discount, weights)
            self.updates += 1
            if rules.actor_steps(self.updates, self.actor_delay):
                self._actor_step(obs)
        return self.stats, td_error

    def _critic_step(self, obs, action, reward, next_obs, terminated, discount, weights) -> torch.Tensor:
        """One Adam step of the critic(s) on y = r + gamma^m (1 - d) min_i Q_i'(s', a')
        (m = 1 without n-step; one critic: its own Q'); returns the first critic's TD errors.
        Each critic's gradient is that of mean w (q_i - y)^2 (w = 1 unless prioritized)."""
        batch = obs.shape[0]
        next_q = self._bootstrap_q(next_obs)
        y = rules.bellman_target(reward, next_q, terminated, discount, self.gamma, self.reward_scale)
        qs, diffs, losses = [], [], []
        for head in self.critics:
            tape_s: list = []
            tape_j: list = []
            q = head.q(obs, action, tape_s, tape_j)
            diff = q - y
            if self.huber > 0:  # l(d) = Huber's, x2: its slope d clipped (rules.td_slope)
                slope = rules.td_slope(diff, self.huber)
                wdiff = slope if weights is None else slope * weights
                loss = rules.td_loss(diff, self.huber)
                losses.append(loss if weights is None else loss * weights)
            else:
                wdiff = diff if weights is None else diff * weights
                losses.append(wdiff * diff)
            head.backward(tape_s, tape_j, wdiff.mul(2.0 / batch).unsqueeze(1))
            qs.append(q)
            diffs.append(diff)
        if len(self.critics) == 1:
            torch.mean(losses[0], dim=0, out=self.stats[0])
            torch.mean(qs[0], dim=0, out=self.stats[2])
        else:  # as AutogradUpdate sums them: each critic's mean loss, then their sum
            torch.sum(torch.stack(losses).mean(dim=1), dim=0, out=self.stats[0])
            torch.mean(torch.stack(qs), out=self.stats[2])
        self.critic_opt.step()
        if self.flat16 is not None:
            self.flat16[self.n_actor :].copy_(self.flat[self.n_actor :])
        return diffs[0]

    def _actor_step(self, obs) -> None:
        """One Adam step of the actor up the first critic's Q(s, mu(s)) (the critic as it
        now is), actor weights only; then the soft update of every target."""
        batch = obs.shape[0]
        tape_a: list = []
        tape_j: list = []
        a = forward(self.actor_plan, obs, tape_a)
        head = self.critics[0]
        q_pi = head.q(obs, a, None, tape_j)
        torch.mean(q_pi, dim=0, out=self.stats[1]).neg_()
        g_a = head.action_grad(tape_j, torch.full((batch, 1), -1.0 / batch, device=obs.device))
        if self.pre_tanh_penalty:  # + penalty * mean(u^2) over the pre-tanh output u
            u, a = tape_a.pop()
            self.stats[1].add_(torch.mean(torch.square(u)), alpha=self.pre_tanh_penalty)
            g_u = aten.tanh_backward(g_a, a).add_(u, alpha=2.0 * self.pre_tanh_penalty / u.numel())
            backward(self.actor_plan[:-1], tape_a, g_u, None)
        else:
            backward(self.actor_plan, tape_a, g_a, None)
        self.actor_opt.step()
        if self.flat16 is not None:
            self.flat16[: self.n_actor].copy_(self.flat[: self.n_actor])
        if self.targets:
            rules.polyak_(self.target_flat, self.flat, self.tau)
        if self.bn_pairs is not None:
            rules.polyak_(*self.bn_pairs, self.tau)

    def _bootstrap_q(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Q'(s', a') with a' = mu'(s') (plus clipped noise with agent.target_noise), the
        minimum over the target critics when there are several; in train mode, or from
        running statistics (bootstrap_bn=eval)."""
        run = forward_eval if self.bootstrap_eval else forward
        next_a = rules.target_action(
            run(self.t_actor_plan, next_obs), self.target_noise, self.target_noise_clip
        )
        qs = [
            c.q_eval(next_obs, next_a) if self.bootstrap_eval else c.q(next_obs, next_a)
            for c in self.t_critics
        ]
        return rules.clipped_min(qs)
