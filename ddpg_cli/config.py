"""Typed schemas for every config group, registered in Hydra's ConfigStore.

Each field is one key of the config tree; the docstring under it is its documentation,
and its range check sits beside it, in its class's `__post_init__`. A wrong key, a value of
the wrong type or an unknown kind fails at compose time with Hydra's own message; a value
out of range fails when the composed config becomes these dataclasses (`typed`), which is
what every command then uses: `cfg: TrainConfig`, attributes, no defaults repeated.
`load_train_config` does the same for a config stored by an older version (a checkpoint, a
run being resumed), filling in the keys it lacks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, is_dataclass
from enum import StrEnum
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from ddpg_cli.errors import UserError


def check_range(key: str, value, low, high=None, low_open=False, high_open=False) -> None:
    """Fail with one line naming `key` if `value` is outside the interval from `low` to `high`."""
    ok = value > low if low_open else value >= low
    if high is not None:
        ok = ok and (value < high if high_open else value <= high)
    if ok:
        return
    if high is None:
        allowed = f"{'>' if low_open else '>='} {low}"
    else:
        allowed = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    raise UserError(f"{key}={value} is out of range; allowed: {allowed}")


def check_choice(key: str, value, allowed: tuple[str, ...]) -> None:
    """Fail with one line naming `key` if `value` is not one of `allowed`."""
    if value not in allowed:
        raise UserError(f"{key}='{value}' is not allowed; choose one of: {', '.join(allowed)}")


def check_update(update: str, net_kind: str) -> None:
    """agent.update names a known implementation that can run these networks."""
    check_choice("agent.update", update, tuple(Update))
    if update == Update.fused and net_kind == NetworkKind.simba:
        raise UserError(
            "agent.update=fused is written for plain MLP networks, not network.kind=simba; "
            "use agent.update=autograd (and network.batch_norm=false: SimBa has LayerNorms instead)"
        )
    if update == Update.fused and net_kind != NetworkKind.mlp:
        raise UserError(
            f"agent.update=fused is written for MLP networks, not network.kind={net_kind}; "
            "use agent.update=autograd or agent.update=compiled"
        )


def stacked_unsupported(agent: AgentConfig, network: NetworkConfig) -> list[str]:
    """What a population's stacked update does not compute, of what the fused update does:
    TD3's changes (one critic, the action at the critic's second layer), LayerNorm and the
    pre-tanh penalty."""
    return [
        name
        for name, on in (
            ("network.trunk_dim>0", network.trunk_dim > 0),
            ("network.critic_layer_norm", network.critic_layer_norm),
            ("network.obs_norm", network.obs_norm),
            ("agent.actor_pre_tanh_penalty>0", agent.actor_pre_tanh_penalty > 0),
            ("agent.huber>0", agent.huber > 0),
            ("agent.critics>1", agent.critics > 1),
            ("agent.target_noise>0", agent.target_noise > 0),
            ("agent.actor_delay>1", agent.actor_delay > 1),
            ("network.critic_action_layer=1", network.critic_action_layer == 1),
            ("agent.bootstrap_bn=joint", agent.bootstrap_bn == BootstrapBN.joint),
            ("agent.lr_decay<1", agent.lr_decay < 1),
            ("network.batch_renorm", network.batch_renorm),
            ("network.weight_norm", network.weight_norm),
            ("network.critic_bins>0", network.critic_bins > 0),
            ("network.critic_bn_every_layer", network.critic_bn_every_layer),
        )
        if on
    ]


class Suite(StrEnum):
    dm_control = "dm_control"
    gym = "gym"


class DecayScope(StrEnum):
    all = "all"
    weights = "weights"
    hidden_weights = "hidden_weights"
    conv_weights = "conv_weights"


class Update(StrEnum):
    autograd = "autograd"
    fused = "fused"
    compiled = "compiled"


class NetworkKind(StrEnum):
    mlp = "mlp"
    conv = "conv"
    simba = "simba"


class NoiseKind(StrEnum):
    ou = "ou"
    gaussian = "gaussian"
    none = "none"


class BufferKind(StrEnum):
    uniform = "uniform"
    prioritized = "prioritized"


class Objective(StrEnum):
    final = "final"
    best = "best"


class Init(StrEnum):
    fan_in = "fan_in"
    orthogonal = "orthogonal"


class ActorEncoder(StrEnum):
    own = "own"
    critic = "critic"


class BNScope(StrEnum):
    all = "all"
    actor = "actor"
    critic = "critic"
    input = "input"


class Precision(StrEnum):
    fp32 = "fp32"
    bf16 = "bf16"


class BootstrapBN(StrEnum):
    train = "train"
    eval = "eval"
    joint = "joint"


class ActorCriticBN(StrEnum):
    train = "train"
    eval = "eval"


class PixelObs(StrEnum):
    repeat = "repeat"
    stack = "stack"


class WandbMode(StrEnum):
    online = "online"
    offline = "offline"
    disabled = "disabled"


@dataclass
class EnvConfig:
    suite: Suite = Suite.dm_control
    """`dm_control` (domain-task ids) or `gym` (any gymnasium id with a Box action space)."""
    id: str = MISSING
    """The task: `cartpole-swingup` for dm_control, `Pendulum-v1` for gymnasium."""
    seed: int | None = None
    """Seed of the training env; null means the run's `seed`. The eval env uses seed + 10000."""
    action_repeat: int = 1
    """Each agent action is applied for this many simulator frames (rewards summed)."""
    pixels: bool = False
    """Observe rendered RGB frames instead of the state vector."""
    frame_stack: int = 3
    """With pixels: how many frames make one observation (their RGB channels stacked)."""
    pixel_obs: PixelObs = PixelObs.repeat
    """With pixels, which frames: `repeat` (the paper's) renders every physics frame and
    observes the last frame_stack of them, so with frame_stack = action_repeat the observation
    is the renders of one repeated step, 1 physics frame apart; `stack` (DrQ-v2's) renders only
    the last frame of each agent step and stacks those of the last frame_stack agent steps,
    action_repeat frames apart, at a third of the rendering. A config stored before this key
    existed stacked (`stack`)."""
    image_size: int = 64
    """With pixels: frames are image_size x image_size."""
    camera_id: int = 0
    """Camera used for pixels and for videos."""
    max_episode_steps: int | None = None
    """gymnasium only: override the registered time limit (frames)."""

    def __post_init__(self) -> None:
        check_range("env.action_repeat", self.action_repeat, low=1)
        check_range("env.frame_stack", self.frame_stack, low=1)
        if self.pixels and self.suite != Suite.dm_control:
            raise UserError("env.pixels=true is supported for dm_control tasks only")


@dataclass
class AgentConfig:
    actor_lr: float = 1e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    critic_weight_decay: float = 1e-2
    """L2 weight decay on the critic (coupled into Adam, as `torch.optim.Adam(weight_decay)`);
    the actor has none."""
    critic_weight_decay_scope: DecayScope = DecayScope.hidden_weights
    """Which critic parameters the decay shrinks: `hidden_weights` (the hidden layers' weight
    matrices only, as OpenAI baselines' DDPG; the paper preset), `weights` (every layer's
    weight matrix), `all` (biases, batch-norm scale and shift and the output layer too) or
    `conv_weights` (network=conv only: the conv kernels, none of the fully connected layers
    that see the action; issue 39's reading). A checkpoint written before this key existed
    decayed `all`, and resumes so."""
    reward_scale: float = 1.0
    """The critic learns Q of reward * reward_scale; returns and evals stay unscaled."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 1e-3
    """Soft target update rate: target <- tau * online + (1 - tau) * target."""
    batch_size: int = 64
    """Minibatch size of each update."""
    warmup_frames: int = 1000
    """Frames of uniform random actions before the actor acts and updates start (called
    agent.warmup_steps before)."""
    updates_per_step: int = 1
    """Gradient updates per agent step once warm-up is over."""
    target_networks: bool = True
    """Keep target copies of actor and critic; false bootstraps from the online networks."""
    update: Update = Update.fused
    """How the update is computed, never what: `fused` (MLP networks only: written out by
    hand, the same arithmetic, ~1.4x faster on a CPU), `autograd` (autograd + torch.optim,
    the reference; what conv networks use) or `compiled` (the autograd update under
    torch.compile)."""
    precision: Precision = Precision.fp32
    """The update's matmuls: `fp32`, or `bf16` (agent.update=fused: the wide hidden layers
    multiply in bf16 on AMX / AVX512-BF16 units; weights, gradients, Adam state and
    batch-norm statistics stay fp32, and acting is fp32). Where it cannot apply (no bf16
    units, another update) the run says so in one line and multiplies in fp32."""
    cudagraphs: bool = False
    """device=cuda: capture replay sampling + the fused update as one CUDA graph."""
    critics: int = 1
    """1: DDPG's critic. 2: TD3's clipped double Q: the Bellman target takes the minimum of
    the target critics, every critic learns it, the actor follows the first."""
    target_noise: float = 0.0
    """TD3's target policy smoothing: Gaussian noise of this std (action units) on the
    target action, clipped to +-target_noise_clip, the action clipped to [-1, 1]. 0: none."""
    target_noise_clip: float = 0.5
    """The clip of the target action's noise."""
    actor_delay: int = 1
    """TD3's delay: the actor and the target networks step once every this many critic
    updates (1: every update, as DDPG)."""
    actor_pre_tanh_penalty: float = 0.0
    """The actor's loss adds this times the mean square of its pre-tanh outputs u: an actor
    saturated at |a| = 1 (tanh passes no gradient there; what leaves cartpole_swingup's
    stuck runs pushing into the wall) is pulled back into tanh's range. 0: none (the
    paper's, TD3's)."""
    huber: float = 0.0
    """The critic's loss per sample: 0, the squared TD error d^2 (the paper's); delta > 0,
    Huber's with this threshold, scaled to match it below: d^2 where |d| <= delta, else
    2 delta |d| - delta^2 (its gradient 2 clip(d, -delta, delta): MR.Q's loss, which keeps a
    rare large error from dominating a step)."""
    bootstrap_bn: BootstrapBN = BootstrapBN.train
    """With batch norm, how the Bellman target's networks normalise: `train` (the
    statistics of the batch of s', as every network of the update does) or `eval` (their
    running statistics, as when acting; the target networks' running statistics then
    follow the online ones by the soft update, like their weights), or `joint` (CrossQ's,
    Bhatt et al. 2024: (s, a) and (s', a') through the critic as one batch in training mode,
    so both halves are normalised by the same statistics; Q(s', a') is that pass's second
    half, detached, or with target networks the target critic's on the same joint batch,
    as XQC runs it; agent.update=autograd or compiled only)."""
    actor_critic_bn: ActorCriticBN = ActorCriticBN.train
    """With batch norm in the critic, how it normalises in the actor's loss Q(s, mu(s)):
    `train` (the statistics of that batch, which the pass also folds into the running ones:
    the runner's DDPG) or `eval` (the running statistics, which the critic's own passes keep,
    as CrossQ's and XQC's code read the critic for the actor; agent.update=autograd only)."""
    lr_decay: float = 1.0
    """Both learning rates fall linearly over training, from actor_lr and critic_lr at frame 0
    to this fraction of them at train.frames: lr(f) = lr (1 - (1 - lr_decay) f / train.frames)
    (XQC's: 0.1, 3e-4 to 3e-5). 1: constant (the paper's). agent.update=autograd only."""

    def __post_init__(self) -> None:
        check_range("agent.critics", self.critics, low=1)
        check_range("agent.lr_decay", self.lr_decay, low=0, high=1)
        check_range("agent.target_noise", self.target_noise, low=0)
        check_range("agent.target_noise_clip", self.target_noise_clip, low=0, low_open=True)
        check_range("agent.actor_delay", self.actor_delay, low=1)
        check_range("agent.actor_pre_tanh_penalty", self.actor_pre_tanh_penalty, low=0)
        check_range("agent.huber", self.huber, low=0)
        check_range("agent.actor_lr", self.actor_lr, low=0, low_open=True)
        check_range("agent.critic_lr", self.critic_lr, low=0, low_open=True)
        check_range("agent.critic_weight_decay", self.critic_weight_decay, low=0)
        check_range("agent.reward_scale", self.reward_scale, low=0, low_open=True)
        check_range("agent.gamma", self.gamma, low=0, high=1, high_open=True)
        check_range("agent.tau", self.tau, low=0, high=1, low_open=True)
        check_range("agent.batch_size", self.batch_size, low=0, low_open=True)
        check_range("agent.warmup_frames", self.warmup_frames, low=0)
        check_range("agent.updates_per_step", self.updates_per_step, low=0)


@dataclass
class NetworkConfig:
    kind: NetworkKind = NetworkKind.mlp
    """`mlp` for state observations, `conv` for pixels."""
    hidden_sizes: list[int] = field(default_factory=lambda: [400, 300])
    """Units of the hidden layers; the action enters the critic at the second."""
    critic_hidden_sizes: list[int] | None = None
    """mlp only: the critic's hidden layers, where they differ from the actor's (XQC's 4 x 512
    critic beside a 4 x 256 actor); None: hidden_sizes for both."""
    batch_norm: bool = True
    """Batch norm, where `bn_scope` puts it (the preset: the actor's state input and layers)."""
    critic_action_layer: int = 2
    """mlp only: the critic's layer the action joins: 2 (the paper's: the first hidden layer
    sees the state alone) or 1 (state and action together at the input, as TD3's and Spinning
    Up's critics)."""
    bn_scope: BNScope = BNScope.actor
    """With batch_norm, where batch norm goes. `actor` (the paper preset's: the state input
    and every layer of the actor, none in the critic: a departure from the text, which the
    critic's batch norm keeps from learning dm_control tasks, docs/paper.md "Readings"), `all`
    (the text's: the actor's and the critic's state input and layers before the action),
    `critic` (the critic's as in `all`, none in the actor), `input` (mlp only: the state
    input of both, nothing else). Conv networks (pixels) follow `actor`, `all` and
    `critic` in their conv and fully connected layers. A config stored before this key
    existed had `all`, and loads so."""
    actor_encoder: ActorEncoder = ActorEncoder.own
    """conv only: `own` (the paper's: the actor has a conv encoder of its own, which learns
    through dQ/da alone) or `critic` (DrQ-v2's: the actor's fully connected layers read the
    critic's conv features, detached; the encoder learns from the TD loss only, and each
    update runs it once on s and the target critic's once on s', not five times)."""
    bn_output: bool = True
    """With batch norm in the actor (`bn_scope` `actor` or `all`): batch norm on
    the actor's output layer too, before its tanh (the preset's reading of the text's "all
    layers of the mu network": without it the actor saturates and cartpole_balance is not
    held, docs/paper.md "Readings"). A config stored before this key existed had none, and loads
    so."""
    bn_momentum: float = 0.1
    """Batch norm's running-statistics rate: running <- (1 - m) running + m batch (torch's
    default 0.1; TensorFlow's batch_norm decay 0.999 is m = 0.001)."""
    bn_eps: float = 1e-5
    """Batch norm's epsilon, added to the variance (torch's default; TensorFlow's is 1e-3)."""
    batch_renorm: bool = False
    """mlp only: every batch norm layer is batch renormalisation instead (Ioffe 2017, CrossQ's
    critic): in training the batch's statistics corrected towards the running ones (r and d,
    clipped at 3 and 5), after `renorm_warmup` passes of plain batch norm. agent.update=autograd."""
    renorm_warmup: int = 100000
    """Training-mode passes of each layer with plain batch norm before the correction starts
    (CrossQ's 100k)."""
    final_init: float = 3e-3
    """Final layers are initialised U[-final_init, final_init]."""
    filters: int = 32
    """conv only: filters of each conv layer."""
    conv_layers: int = 3
    """conv only: conv layers (3x3, stride 2, no pooling)."""
    trunk_dim: int = 0
    """mlp only: an input trunk of this width, Linear + LayerNorm + tanh (DrQ-v2's), in front
    of the hidden layers of actor and critic; 0: none."""
    critic_layer_norm: bool = False
    """mlp only: LayerNorm after each of the critic's hidden linear layers, before its ReLU
    (after batch norm where both are on)."""
    critic_bn_every_layer: bool = False
    """mlp only, with batch norm in the critic (`bn_scope` all or critic): batch norm after
    every hidden layer of the critic, those after the action joins too (CrossQ's and XQC's
    critics), not only before it joins (the paper's)."""
    critic_bins: int = 0
    """mlp only: 0, a critic with one output, Q (the paper's); N >= 2, a categorical critic
    (C51's, as XQC's: 101) over N atoms evenly spaced on [critic_vmin, critic_vmax]: Q is
    the expectation of its softmax, and it learns by cross-entropy to the target
    distribution k r + gamma^m (1 - d) z projected onto the atoms. The returns must fit the
    support: agent.reward_scale brings them there (a dm_control return of up to 100 at
    gamma 0.99: 0.05). agent.update=autograd."""
    critic_vmin: float = -5.0
    """The categorical critic's lowest atom (XQC's -5)."""
    critic_vmax: float = 5.0
    """The categorical critic's highest atom (XQC's 5)."""
    weight_norm: bool = False
    """mlp only: after each of the critic's Adam steps, every row of the weight matrices that
    batch norm follows (the layers whose output does not depend on the rows' lengths) is
    scaled back to unit length, so the step size sets the rate at which their direction
    turns (CrossQ + WN, Palenicek et al. 2025; normalize-and-project, Lyle et al. 2024).
    Needs batch norm in the critic; agent.update=autograd."""
    weight_norm_output: bool = False
    """With network.weight_norm: the critic's output layer's rows too (each output's weights,
    not its bias) kept at unit length, as XQC's code does (its norm_network projects the last
    layer by default). This layer is not followed by batch norm: the projection bounds the
    outputs (a categorical critic's logits) by the length of the features they read."""
    width: int = 512
    """simba only: the critic's width (its residual blocks' input and output)."""
    blocks: int = 2
    """simba only: the critic's residual blocks."""
    actor_width: int = 128
    """simba only: the actor's width."""
    actor_blocks: int = 1
    """simba only: the actor's residual blocks."""
    expansion: int = 4
    """simba only: a residual block's inner width, as a multiple of its width."""
    obs_norm: bool = False
    """Flat states only: the networks see each state normalised by the running mean and
    variance of the states the agent was given in training (SimBa's RSNorm;
    agent/obs_norm.py), kept in checkpoints."""
    init: Init = Init.fan_in
    """`fan_in`: the paper's U[-1/sqrt(f), 1/sqrt(f)] with final layers U[-final_init,
    final_init]; `orthogonal`: every linear weight orthogonal (gain 1), biases 0 (DrQ-v2's;
    final_init is then unused)."""

    def __post_init__(self) -> None:
        check_range("network.trunk_dim", self.trunk_dim, low=0)
        check_choice("network.critic_action_layer", str(self.critic_action_layer), ("1", "2"))
        check_range("network.bn_momentum", self.bn_momentum, low=0, high=1, low_open=True)
        check_range("network.bn_eps", self.bn_eps, low=0, low_open=True)
        check_range("network.renorm_warmup", self.renorm_warmup, low=0)
        if self.weight_norm_output and not self.weight_norm:
            raise UserError("network.weight_norm_output=true needs network.weight_norm=true")
        if self.critic_bins == 1 or self.critic_bins < 0:
            raise UserError(f"network.critic_bins must be 0 (one output) or >= 2, got {self.critic_bins}")
        if self.critic_bins and not self.critic_vmin < self.critic_vmax:
            raise UserError("network.critic_vmin must be below network.critic_vmax")
        for key in ("width", "blocks", "actor_width", "actor_blocks", "expansion"):
            check_range(f"network.{key}", getattr(self, key), low=1)
        critic_sizes = self.critic_hidden_sizes
        if critic_sizes is not None and (len(critic_sizes) < 2 or min(critic_sizes) < 1):
            raise UserError(
                f"network.critic_hidden_sizes needs at least two positive sizes, got {list(critic_sizes)}"
            )
        if self.kind != NetworkKind.simba and (len(self.hidden_sizes) < 2 or min(self.hidden_sizes) < 1):
            raise UserError(
                "network.hidden_sizes needs at least two positive sizes "
                f"(the action enters the critic's 2nd layer), got {list(self.hidden_sizes)}"
            )


@dataclass
class NoiseConfig:
    kind: NoiseKind = NoiseKind.ou
    """`ou` (Ornstein-Uhlenbeck), `gaussian` or `none`."""
    theta: float = 0.15
    """OU mean reversion rate."""
    sigma: float = 0.2
    """Noise scale (OU sigma or Gaussian standard deviation), in action units of [-1, 1]."""
    mu: float = 0.0
    """OU long-run mean."""
    dt: float = 1.0
    """OU time step."""
    sigma_end: float | None = None
    """Scheduled exploration: sigma goes linearly from `sigma` to this over the first
    `schedule_frames` frames, then stays (Gaussian and OU alike); null: a constant sigma.
    It follows the frame count, so a resumed run continues it."""
    schedule_frames: int = 100_000
    """Frames over which sigma anneals to sigma_end."""

    def __post_init__(self) -> None:
        check_range("noise.sigma", self.sigma, low=0)
        if self.sigma_end is not None:
            check_range("noise.sigma_end", self.sigma_end, low=0)
            check_range("noise.schedule_frames", self.schedule_frames, low=0, low_open=True)


@dataclass
class BufferConfig:
    kind: BufferKind = BufferKind.uniform
    """`uniform`: a preallocated ring buffer sampled uniformly; `prioritized`: the same
    storage sampled proportionally to |TD error| (a sum tree)."""
    capacity: int = 1_000_000
    """Transitions kept; the oldest is overwritten first."""
    n_step: int = 1
    """n-step returns: store sum_k gamma^k r over up to n steps and bootstrap with gamma^n."""
    alpha: float = 0.6
    """prioritized: P(i) proportional to priority^alpha (0 = uniform)."""
    beta0: float = 0.4
    """prioritized: importance-weight exponent at the start, annealed linearly to 1."""
    eps: float = 1e-6
    """prioritized: priority = |TD error| + eps, so no transition is never sampled."""

    def __post_init__(self) -> None:
        check_range("buffer.capacity", self.capacity, low=0, low_open=True)
        check_range("buffer.n_step", self.n_step, low=1)
        check_range("buffer.alpha", self.alpha, low=0)
        check_range("buffer.beta0", self.beta0, low=0, high=1)
        check_range("buffer.eps", self.eps, low=0, low_open=True)


@dataclass
class TrainLoopConfig:
    frames: int = 1_000_000
    """Environment frames to train for (with action repeat k, one agent step is k frames).
    Called train.steps before: that name is refused with this one as the hint."""
    objective: Objective = Objective.final
    """What the run returns to a sweeper: the `final` or the `best` eval return."""

    def __post_init__(self) -> None:
        check_range("train.frames", self.frames, low=0, low_open=True)


POPULATION_VARIED = {
    "tau": "agent.tau",
    "actor_lr": "agent.actor_lr",
    "critic_lr": "agent.critic_lr",
    "sigma": "noise.sigma",
}
"""What may differ between a population's members: population.<key> -> the config key."""


@dataclass
class PopulationConfig:
    size: int = 1
    """Members trained in lockstep in this one process (1: a plain run). Each member is a
    whole run of its own (env, noise, replay, networks, Adam state) written to
    RUN_DIR/<member>/ exactly as a separate run writes its directory; their networks are
    stacked, so that one batched update serves them all (agent.update=fused's arithmetic)."""
    seeds: list[int] = field(default_factory=list)
    """The members' seeds; empty: seed, seed + 1, ..., seed + size - 1."""
    tau: list[float] = field(default_factory=list)
    """Per member agent.tau (empty: every member takes agent.tau)."""
    actor_lr: list[float] = field(default_factory=list)
    """Per member agent.actor_lr (empty: agent.actor_lr)."""
    critic_lr: list[float] = field(default_factory=list)
    """Per member agent.critic_lr (empty: agent.critic_lr)."""
    sigma: list[float] = field(default_factory=list)
    """Per member noise.sigma (empty: noise.sigma)."""

    def __post_init__(self) -> None:
        check_range("population.size", self.size, low=1)
        lists = {"seeds": self.seeds, **{k: getattr(self, k) for k in POPULATION_VARIED}}
        for key, values in lists.items():
            if values and len(values) != self.size:
                raise UserError(
                    f"population.{key} has {len(values)} values for population.size={self.size}; "
                    "give one per member (or none)"
                )
        if self.seeds and len(set(self.seeds)) != len(self.seeds):
            raise UserError(f"population.seeds repeats a seed: {list(self.seeds)}")


@dataclass
class EvalConfig:
    every: int = 10_000
    """Evaluate every this many frames (and once at the end)."""
    episodes: int = 10
    """Deterministic episodes (no noise) per evaluation, on a separate env."""
    video: bool = False
    """Record each evaluation's first episode as videos/eval-<frame>.mp4 (and log it to
    TensorBoard and W&B when they are on)."""
    video_size: int = 256
    """Video frames are video_size x video_size (a gymnasium env's renders resized to it)."""
    q_stride: int = 5
    """Every this many agent steps of each eval episode, the critic's Q(s, a) beside the observed
    discounted return goes to q.csv.gz (the paper's Fig. 3; `ddpg plot` draws it); 0: off.
    Reads only: a run records the same curve with it as without."""

    def __post_init__(self) -> None:
        check_range("eval.every", self.every, low=0, low_open=True)
        check_range("eval.q_stride", self.q_stride, low=0)
        check_range("eval.episodes", self.episodes, low=0, low_open=True)
        check_range("eval.video_size", self.video_size, low=16)


@dataclass
class CheckpointConfig:
    every: int = 10_000
    """Write checkpoints/last.pt every this many frames (at the next episode end) and at the end."""
    buffer: bool = True
    """Save the replay buffer with every last.pt (as .npz arrays) so a resume continues exactly;
    false: only with the last.pt a stop signal writes (SIGINT, SIGTERM, SIGUSR1/2), so a stopped
    or requeued run still continues exactly, and a resume from any other (a kill) starts empty."""

    def __post_init__(self) -> None:
        check_range("checkpoint.every", self.every, low=0, low_open=True)


@dataclass
class LoggerConfig:
    tensorboard: bool = True
    """Write TensorBoard event files into the run directory."""
    progress: bool = True
    """Show the rich progress bar."""
    wandb: bool = False
    """Also log to Weights & Biases (the `wandb` extra: pip install 'ddpg[wandb]')."""
    wandb_project: str = "ddpg"
    """W&B project."""
    wandb_entity: str | None = None
    """W&B entity (user or team); null: the account's default."""
    wandb_group: str | None = None
    """W&B group; null: the sweep directory for a `-m` sweep, none for a single run."""
    wandb_tags: list[str] = field(default_factory=list)
    """W&B tags, e.g. `logger.wandb_tags=[paper,balance]`."""
    wandb_mode: WandbMode = WandbMode.online
    """`online`, `offline` (written under the run directory; `wandb sync` it later) or
    `disabled`."""

    def __post_init__(self) -> None:
        if not self.wandb:
            return
        try:
            import wandb  # noqa: F401
        except ImportError:
            raise UserError(
                "logger.wandb=true needs the wandb package: pip install 'ddpg[wandb]', "
                "or run with logger.wandb=false"
            ) from None


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    train: TrainLoopConfig = field(default_factory=TrainLoopConfig)
    population: PopulationConfig = field(default_factory=PopulationConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0
    """Fixes torch, numpy, python's random, the env and the noise."""
    device: str = "auto"
    """`auto` (cuda if present), `cpu` or `cuda`."""
    threads: int = 1
    """torch.set_num_threads for this run (one core is fastest for 400-300 nets at batch 64)."""
    resume: str | None = None
    """A run directory to continue from its checkpoints/last.pt, with its own config."""

    def __post_init__(self) -> None:
        """What involves more than one group."""
        check_update(str(self.agent.update), str(self.network.kind))
        if self.agent.critic_weight_decay_scope == DecayScope.conv_weights and self.network.kind != "conv":
            raise UserError(
                "agent.critic_weight_decay_scope=conv_weights decays conv kernels: it needs "
                f"network.kind=conv (pixels), not {self.network.kind}"
            )
        if self.network.actor_encoder == ActorEncoder.critic and self.network.kind != "conv":
            raise UserError(
                "network.actor_encoder=critic shares a conv critic's encoder: it needs "
                f"network.kind=conv (pixels), not {self.network.kind}"
            )


@dataclass
class EvalEnvOverrides:
    """Keys that replace the env config stored in the checkpoint (null keeps it)."""

    suite: str | None = None
    id: str | None = None
    seed: int | None = None
    action_repeat: int | None = None
    camera_id: int | None = None
    max_episode_steps: int | None = None


@dataclass
class EvalCommandConfig:
    checkpoint: str = MISSING
    """A checkpoint written by `ddpg train` (.../checkpoints/last.pt or best.pt), or a run
    directory (its checkpoints/last.pt)."""
    episodes: int = 10
    """Deterministic episodes to run."""
    video: bool = False
    """Record the first episode as videos/eval.mp4 in this eval's run directory."""
    video_size: int = 256
    """Video frames are video_size x video_size."""
    env: EvalEnvOverrides = field(default_factory=EvalEnvOverrides)
    device: str = "auto"
    """`auto`, `cpu` or `cuda`."""
    threads: int = 1
    """torch.set_num_threads."""


@dataclass
class PlotCommandConfig:
    dir: str = MISSING
    """A run or sweep directory (positional: `ddpg plot DIR`)."""
    group_by: str = "variant"
    """Comma-separated group names (`variant`, `noise`) or config keys (`agent.tau`)."""
    band: str = "std"
    """Shaded band over seeds: `std` (mean +- std) or `minmax`."""
    out: str | None = None
    """Where plot.png, scores.md and scores.csv go; null means DIR itself."""
    random_episodes: int = 10
    """Episodes of the uniform random policy that defines score 0 (cached in OUT)."""
    compare: str | None = None
    """Pairs `A:B,C:D` of groups for the probability of improvement P(A > B) in stats.md;
    null: the paper's pairs among the groups present (target_bn:dpg_bn, target:dpg, ...).
    Groups of several keys have commas in their names: separate their pairs by `;`."""
    title: str | None = None
    """The figure's title, before the grouping keys; null: the name of DIR."""
    keep_replay_lost: bool = False
    """Keep runs whose resume restored less replay than they had (provenance.json's
    replay_lost: not the run their command gives); false: named, and left out of everything."""
    pooled_min_runs: int = 3
    """The runs a task the verdicts over all tasks need (a task's own verdict always needs 3):
    2 reads a two-seed replication pooled over tasks."""


@dataclass
class SummarizeCommandConfig:
    dir: str = MISSING
    """A sweep directory (positional: `ddpg summarize DIR`)."""
    by: str | None = None
    """Comma-separated keys to group by; null means every override that varies (not seed)."""
    objective: str = "final"
    """Rank by each run's `final` or `best` eval return."""


def register() -> None:
    """Register the primary schemas; group yaml files merge into their typed nodes."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="eval_schema", node=EvalCommandConfig)
    cs.store(name="plot_schema", node=PlotCommandConfig)
    cs.store(name="summarize_schema", node=SummarizeCommandConfig)


def job_dir(override_dirname: str, seed) -> str:
    """A sweep job's directory name: its overrides (seed excluded) then the seed."""
    return f"{override_dirname},seed={seed}" if override_dirname else f"seed={seed}"


def register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("ddpg_job_dir"):
        OmegaConf.register_new_resolver("ddpg_job_dir", job_dir)


def unknown_keys(cfg: Any, prefix: str = "") -> list[tuple[str, list[str]]]:
    """Keys of a composed config that its schema does not have (a `+key=value` override
    adds them past Hydra's own check), each with the schema's keys at that level."""
    import dataclasses

    from omegaconf import DictConfig, OmegaConf

    schema = OmegaConf.get_type(cfg)
    if not dataclasses.is_dataclass(schema):
        return []
    fields = [f.name for f in dataclasses.fields(schema)]
    found = []
    for key in cfg.keys():
        name = f"{prefix}{key}"
        if key not in fields:
            found.append((name, fields))
        elif isinstance(cfg._get_node(key), DictConfig):
            found += unknown_keys(cfg[key], f"{name}.")
    return found


def to_dict(cfg: Any) -> dict:
    """A plain, resolved dict of a config, a DictConfig or a typed one (what checkpoints and
    W&B store: kinds as their names)."""
    from omegaconf import OmegaConf

    node = OmegaConf.structured(cfg) if is_dataclass(cfg) else cfg
    return OmegaConf.to_container(node, resolve=True, enum_to_str=True)  # type: ignore[return-value]


def typed(cfg: Any) -> TrainConfig:
    """The composed train config as TrainConfig: every key checked (unknown keys added with
    `+`, ranges, what spans groups). A typed config is returned as it is; any other (a
    stored one) goes through `load_train_config`."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, TrainConfig):
        return cfg
    if not isinstance(cfg, DictConfig) or OmegaConf.get_type(cfg) is not TrainConfig:
        return load_train_config(cfg)
    check_known_keys(cfg)
    out = OmegaConf.to_object(cfg)
    assert isinstance(out, TrainConfig)
    return out


RENAMED = {
    ("train", "steps"): ("train", "frames"),
    ("agent", "warmup_steps"): ("agent", "warmup_frames"),
}
"""Keys renamed to say that they count frames: old name -> new name."""


def renamed_hint(args: list[str]) -> str | None:
    """The one line for an override that uses a renamed key (`train.steps=...`), else None."""
    for arg in args:
        key = arg.lstrip("+~").split("=", 1)[0]
        group, _, name = key.rpartition(".")
        if (group, name) in RENAMED:
            new = ".".join(RENAMED[(group, name)])
            return f"{key} is now {new} (it counts environment frames): use {new}={arg.split('=', 1)[-1]}"
    return None


LEGACY_AGENT_KEYS = ("fused", "compile")
"""Agent keys of configs from before `agent.update`, which names the same choice."""


def load_train_config(stored: Any) -> TrainConfig:
    """A stored train config (a checkpoint's dict, a run's .hydra/config.yaml) as TrainConfig,
    keys it lacks filled with their defaults. What older versions named otherwise is
    carried over: agent.fused / agent.compile become agent.update; a config without
    agent.critic_weight_decay_scope decayed every critic parameter (`all`), one without
    network.bn_scope had batch norm in the actor and the critic (`all`), one without
    network.bn_output had none before the actor's tanh, and one without env.pixel_obs
    stacked the last frames of agent steps (`stack`)."""
    from omegaconf import OmegaConf

    if not isinstance(stored, dict):
        stored = OmegaConf.to_container(OmegaConf.create(stored), resolve=True)
    assert isinstance(stored, dict)
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in stored.items()}
    agent = data.setdefault("agent", {})
    if "update" not in agent:
        net_kind = data.get("network", {}).get("kind", "mlp")
        if agent.get("compile", False):
            agent["update"] = "compiled"
        else:
            agent["update"] = "fused" if agent.get("fused", True) and net_kind == "mlp" else "autograd"
    agent.setdefault("critic_weight_decay_scope", "all")
    network = data.setdefault("network", {})
    network.setdefault("bn_scope", "all")  # batch norm in both, then
    network.setdefault("bn_output", False)  # and none before the actor's tanh
    data.setdefault("env", {}).setdefault("pixel_obs", "stack")  # pixels stacked agent steps
    for (group, old), (_, new) in RENAMED.items():
        section = data.get(group)
        if isinstance(section, dict) and old in section:
            section.setdefault(new, section.pop(old))
    for key in LEGACY_AGENT_KEYS:
        agent.pop(key, None)
    schema = OmegaConf.structured(TrainConfig)
    try:
        merged = OmegaConf.merge(schema, data)
    except Exception as err:
        from ddpg_cli.errors import first_line

        raise UserError(f"this stored config does not fit this version of ddpg: {first_line(err)}") from None
    return typed(merged)


def check_known_keys(cfg) -> None:
    """Refuse, in one line, a key the schema does not have (e.g. `+agent.no_such_key=3`)."""
    import difflib

    found = unknown_keys(cfg)
    if found:
        name, fields = found[0]
        close = difflib.get_close_matches(name.rsplit(".", 1)[-1], fields, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UserError(
            f"unknown config key '{name}' (a '+' override added it; the schema has no such key){hint}"
        )


def key_docs(root: type | None = None) -> dict[str, str]:
    """Each dotted key of a command's schema (TrainConfig by default) and the first sentence
    of its docstring (the string under the field in this file): what `--help` shows."""
    import ast
    import inspect

    root = root or TrainConfig
    tree = ast.parse(inspect.getsource(inspect.getmodule(root)))  # type: ignore[arg-type]
    docs: dict[str, dict[str, str]] = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            body, fields_doc = node.body, {}
            for a, b in zip(body, body[1:], strict=False):
                named = isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                said = isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                if named and said and isinstance(b.value.value, str):  # type: ignore[attr-defined]
                    text = " ".join(b.value.value.split())  # type: ignore[attr-defined]
                    fields_doc[a.target.id] = text.split(". ")[0].rstrip(".")  # type: ignore[attr-defined]
            docs[node.name] = fields_doc

    return {
        key: docs[owner.__name__][f.name]
        for key, owner, f in schema_fields(root)
        if f.name in docs.get(owner.__name__, {})
    }


def schema_fields(root: type) -> list[tuple[str, type, dataclasses.Field]]:
    """Every key of a schema, nested groups and their keys included, as (dotted key, the
    dataclass it is a field of, the field): what --help annotates and typos are matched to."""
    out: list[tuple[str, type, dataclasses.Field]] = []

    def walk(cls: type, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            out.append((prefix + f.name, cls, f))
            factory = f.default_factory  # a nested group: its dataclass
            if isinstance(factory, type) and dataclasses.is_dataclass(factory):
                walk(factory, f"{prefix}{f.name}.")

    walk(root, "")
    return out
