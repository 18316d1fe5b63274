"""Process-wide setup shared by the commands: device, threads, seeds, value checks."""

from __future__ import annotations

import random

import numpy as np
import torch

from ddpg_cli.config import TrainConfig, check_choice, check_range, typed

__all__ = ["check_choice", "check_range", "validate_train"]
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


def validate_train(cfg) -> TrainConfig:
    """The train config, typed and checked (config.typed): one line for what is wrong."""
    return typed(cfg)
