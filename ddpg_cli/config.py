"""Typed schemas for every config group, registered in Hydra's ConfigStore.

Each field is one key of the config tree; the docstring under it is its documentation.
A wrong key or a value of the wrong type fails at compose time with Hydra's own message.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class EnvConfig:
    suite: str = "dm_control"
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
    """With pixels: how many consecutive frames make one observation."""
    image_size: int = 64
    """With pixels: frames are image_size x image_size."""
    camera_id: int = 0
    """Camera used for pixels and for videos."""
    max_episode_steps: int | None = None
    """gymnasium only: override the registered time limit (frames)."""


@dataclass
class AgentConfig:
    actor_lr: float = 1e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    critic_weight_decay: float = 1e-2
    """L2 weight decay on the critic (coupled into Adam, as `torch.optim.Adam(weight_decay)`);
    the actor has none."""
    critic_weight_decay_scope: str = "hidden_weights"
    """Which critic parameters the decay shrinks: `hidden_weights` (the hidden layers' weight
    matrices only, as OpenAI baselines' DDPG; the paper preset), `weights` (every layer's
    weight matrix) or `all` (biases, batch-norm scale and shift and the output layer too).
    A checkpoint written before this key existed decayed `all`, and resumes so."""
    reward_scale: float = 1.0
    """The critic learns Q of reward * reward_scale; returns and evals stay unscaled."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 1e-3
    """Soft target update rate: target <- tau * online + (1 - tau) * target."""
    batch_size: int = 64
    """Minibatch size of each update."""
    warmup_steps: int = 1000
    """Frames of uniform random actions before the actor acts and updates start."""
    updates_per_step: int = 1
    """Gradient updates per agent step once warm-up is over."""
    target_networks: bool = True
    """Keep target copies of actor and critic; false bootstraps from the online networks."""
    update: str = "fused"
    """How the update is computed, never what: `fused` (MLP networks only: written out by
    hand, the same arithmetic, ~1.4x faster on a CPU), `autograd` (autograd + torch.optim,
    the reference; what conv networks use) or `compiled` (the autograd update under
    torch.compile)."""
    cudagraphs: bool = False
    """device=cuda: capture replay sampling + the fused update as one CUDA graph."""


@dataclass
class NetworkConfig:
    kind: str = "mlp"
    """`mlp` for state observations, `conv` for pixels."""
    hidden_sizes: list[int] = field(default_factory=lambda: [400, 300])
    """Units of the hidden layers; the action enters the critic at the second."""
    batch_norm: bool = True
    """Batch norm on the state input, every actor layer and the critic layers before the action."""
    final_init: float = 3e-3
    """Final layers are initialised U[-final_init, final_init]."""
    filters: int = 32
    """conv only: filters of each conv layer."""
    conv_layers: int = 3
    """conv only: conv layers (3x3, stride 2, no pooling)."""


@dataclass
class NoiseConfig:
    kind: str = "ou"
    """`ou` (Ornstein-Uhlenbeck), `gaussian` or `none`."""
    theta: float = 0.15
    """OU mean reversion rate."""
    sigma: float = 0.2
    """Noise scale (OU sigma or Gaussian standard deviation), in action units of [-1, 1]."""
    mu: float = 0.0
    """OU long-run mean."""
    dt: float = 1.0
    """OU time step."""


@dataclass
class BufferConfig:
    kind: str = "uniform"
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


@dataclass
class TrainLoopConfig:
    steps: int = 1_000_000
    """Environment frames to train for (with action repeat k, one agent step is k frames)."""
    objective: str = "final"
    """What the run returns to a sweeper: the `final` or the `best` eval return."""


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
    """Video frames are video_size x video_size."""


@dataclass
class CheckpointConfig:
    every: int = 10_000
    """Write checkpoints/last.pt every this many frames (at the next episode end) and at the end."""
    buffer: bool = True
    """Save the replay buffer with last.pt (as .npz arrays) so a resume continues exactly."""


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
    wandb_mode: str = "online"
    """`online`, `offline` (written under the run directory; `wandb sync` it later) or
    `disabled`."""


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    train: TrainLoopConfig = field(default_factory=TrainLoopConfig)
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
    """Path of a checkpoint written by `ddpg train` (e.g. .../checkpoints/last.pt)."""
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
    null: the paper's pairs among the groups present (target_bn:dpg_bn, target:dpg, ...)."""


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
    """A plain, resolved dict of a config (what checkpoints store)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
