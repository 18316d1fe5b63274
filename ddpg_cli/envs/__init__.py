"""make_env(cfg) -> gymnasium.Env with float32 observations and actions in [-1, 1]."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from ddpg_cli.envs.factory import (  # noqa: E402
    env_rng_state,
    env_seed,
    env_shapes,
    make_env,
    replay_frame_stack,
    set_env_rng_state,
)

__all__ = ["make_env", "env_seed", "env_rng_state", "set_env_rng_state", "replay_frame_stack", "env_shapes"]
