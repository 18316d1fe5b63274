"""Process-wide setup shared by the commands: device, threads, seeds, value checks."""

from __future__ import annotations

import random

import numpy as np
import torch
from omegaconf import OmegaConf

from ddpg_cli.agent.networks import DECAY_SCOPES
from ddpg_cli.agent.update import update_kind
from ddpg_cli.errors import UserError


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(f"device={name} but no CUDA GPU is available; use device=cpu or auto")
    if name != "cpu" and not name.startswith("cuda"):
        raise UserError(f"device must be auto, cpu or cuda, got '{name}'")
    return torch.device(name)


def setup_torch(threads: int) -> None:
    if threads < 1:
        raise UserError(f"threads must be >= 1, got {threads}")
    torch.set_num_threads(threads)
    # Subnormal floats in Adam moments and small gradients cost x86 ~100x per op.
    torch.set_flush_denormal(True)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def global_rng_state() -> dict:
    """torch, numpy and python's global random states, as plain values and tensors."""
    _, keys, pos, has_gauss, cached = np.random.get_state()  # type: ignore[misc]
    version, internal, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "keys": np.asarray(keys).tolist(),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "python": {"version": version, "internal": list(internal), "gauss": gauss},
    }


def set_global_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(
        ("MT19937", np.asarray(n["keys"], dtype=np.uint32), n["pos"], n["has_gauss"], n["cached"])
    )
    p = state["python"]
    random.setstate((p["version"], tuple(p["internal"]), p["gauss"]))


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


def check_known_keys(cfg) -> None:
    """Refuse, in one line, a key the schema does not have (e.g. `+agent.no_such_key=3`)."""
    import difflib

    from ddpg_cli.config import unknown_keys

    found = unknown_keys(cfg)
    if found:
        name, fields = found[0]
        close = difflib.get_close_matches(name.rsplit(".", 1)[-1], fields, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UserError(
            f"unknown config key '{name}' (a '+' override added it; the schema has no such key){hint}"
        )


def check_wandb(logger_cfg) -> None:
    """logger.wandb=true: a known mode, and wandb importable (before anything starts)."""
    check_choice("logger.wandb_mode", logger_cfg.get("wandb_mode", "online"), WANDB_MODES)
    try:
        import wandb  # noqa: F401
    except ImportError:
        raise UserError(
            "logger.wandb=true needs the wandb package: pip install 'ddpg[wandb]', "
            "or run with logger.wandb=false"
        ) from None


WANDB_MODES = ("online", "offline", "disabled")


def validate_train(cfg) -> None:
    check_known_keys(cfg)
    check_range("train.steps", cfg.train.steps, low=0, low_open=True)
    check_range("agent.batch_size", cfg.agent.batch_size, low=0, low_open=True)
    check_range("buffer.capacity", cfg.buffer.capacity, low=0, low_open=True)
    check_range("agent.tau", cfg.agent.tau, low=0, high=1, low_open=True)
    check_range("agent.gamma", cfg.agent.gamma, low=0, high=1, high_open=True)
    check_range("agent.actor_lr", cfg.agent.actor_lr, low=0, low_open=True)
    check_range("agent.critic_lr", cfg.agent.critic_lr, low=0, low_open=True)
    check_range("agent.critic_weight_decay", cfg.agent.critic_weight_decay, low=0)
    check_range("agent.reward_scale", cfg.agent.reward_scale, low=0, low_open=True)
    check_range("agent.warmup_steps", cfg.agent.warmup_steps, low=0)
    check_range("agent.updates_per_step", cfg.agent.updates_per_step, low=0)
    check_range("eval.every", cfg.eval.every, low=0, low_open=True)
    check_range("eval.episodes", cfg.eval.episodes, low=0, low_open=True)
    check_range("checkpoint.every", cfg.checkpoint.every, low=0, low_open=True)
    check_range("env.action_repeat", cfg.env.action_repeat, low=1)
    check_range("noise.sigma", cfg.noise.sigma, low=0)
    check_range("buffer.n_step", cfg.buffer.n_step, low=1)
    check_range("buffer.alpha", cfg.buffer.alpha, low=0)
    check_range("buffer.beta0", cfg.buffer.beta0, low=0, high=1)
    check_range("buffer.eps", cfg.buffer.eps, low=0, low_open=True)
    for choice_key, allowed in (
        ("noise.kind", ("ou", "gaussian", "none")),
        ("buffer.kind", ("uniform", "prioritized")),
        ("agent.critic_weight_decay_scope", DECAY_SCOPES),
        ("network.kind", ("mlp", "conv")),
        ("env.suite", ("dm_control", "gym")),
        ("train.objective", ("final", "best")),
    ):
        check_choice(choice_key, OmegaConf.select(cfg, choice_key), allowed)
    update_kind(cfg.agent, str(cfg.network.kind))  # a known implementation that can run
    if cfg.logger.get("wandb", False):
        check_wandb(cfg.logger)
    if cfg.eval.get("video", False):
        check_range("eval.video_size", cfg.eval.video_size, low=16)
    if len(cfg.network.hidden_sizes) < 2 or min(cfg.network.hidden_sizes) < 1:
        raise UserError(
            "network.hidden_sizes needs at least two positive sizes "
            f"(the action enters the critic's 2nd layer), got {list(cfg.network.hidden_sizes)}"
        )
