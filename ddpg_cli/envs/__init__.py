"""make_env(cfg) -> gymnasium.Env with float32 observations and actions in [-1, 1]."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from ddpg_cli.envs.factory import env_seed, make_env  # noqa: E402

__all__ = ["make_env", "env_seed"]
