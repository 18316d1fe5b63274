"""What a return is worth on a task: a uniform random policy's level (measured, cached in a
sweep's random_returns.json), the best possible return, and Table 1's normalisation between
them. `ddpg plot` and Table 1 (table1.py) both read scores through here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from ddpg_cli.metrics import console
from ddpg_cli.runs import Run

DMC_MAX_RETURN = 1000.0
# gymnasium tasks whose best possible return is known (Pendulum-v1: every reward is <= 0)
GYM_MAX_RETURN = {"Pendulum-v1": 0.0}


def max_return(env) -> float:
    if env.suite == "dm_control":
        return DMC_MAX_RETURN
    return GYM_MAX_RETURN.get(str(env.id), math.nan)


def normaliser(env, rand: float):
    """Table 1's normalisation of a return on env: (R - R_random) / (R_max - R_random), random
    0 and the best possible return 1; None where the best possible return is unknown."""
    r_max = max_return(env)
    if not math.isfinite(r_max):
        return None
    return lambda value: (value - rand) / (r_max - rand)


def random_return(env_cfg, episodes: int, seed: int = 0) -> float:
    """Mean return of uniform random actions in [-1, 1] (state observations)."""
    from ddpg_cli.config import EnvConfig
    from ddpg_cli.envs import make_env
    from ddpg_cli.rollout import run_episodes

    merged = OmegaConf.merge(OmegaConf.structured(EnvConfig), env_cfg, {"pixels": False, "seed": None})
    cfg = OmegaConf.to_object(merged)
    assert isinstance(cfg, EnvConfig)
    env = make_env(cfg, run_seed=seed)
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    try:
        returns = run_episodes(lambda _: rng.uniform(-1, 1, shape).astype(np.float32), env, episodes)
    finally:
        env.close()
    return float(np.mean(returns))


def random_returns(runs: list[Run], cache: Path, episodes: int) -> dict[str, float]:
    cached = json.loads(cache.read_text()) if cache.is_file() else {}
    out = {}
    for run in runs:
        env = run.config.env
        key = f"{env.suite}:{env.id}:repeat={env.action_repeat}:episodes={episodes}"
        if key not in cached:
            with console.status(f"measuring a random policy on {env.id} ({episodes} episodes)"):
                cached[key] = random_return(env, episodes)
            cache.write_text(json.dumps(cached, indent=2) + "\n")
        out[run.task + f":{env.action_repeat}"] = cached[key]
    return out
