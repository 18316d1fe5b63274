"""Shared helpers: Hydra's own compose over the real conf/ tree, and real `ddpg` subprocesses."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
# The installed console script, exactly what a user types; `python -m` only outside a venv.
_SCRIPT = Path(sys.executable).parent / "ddpg"
DDPG = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "ddpg_cli.cli"]

# A run small enough for a test: a few hundred frames, tiny eval, no TensorBoard.
TINY = [
    "train.steps=300", "agent.warmup_steps=100", "eval.every=200", "eval.episodes=1",
    "checkpoint.every=200", "logger.progress=false",
]


def compose(overrides: list[str] | None = None, config_name: str = "train"):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register

    register()
    with initialize_config_dir(config_dir=conf_dir(), version_base="1.3"):
        return hydra_compose(config_name=config_name, overrides=overrides or [])


def run_ddpg(args: list[str], cwd: Path, timeout: float = 300, env: dict | None = None):
    """Run `ddpg ARGS` as a user would; returns the CompletedProcess (text, both streams)."""
    full_env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO), **(env or {})}
    full_env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [*DDPG, *args], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture
def tiny_run(tmp_path):
    """A real `ddpg train` of a few hundred frames on a gymnasium Pendulum; returns its run dir."""

    def make(*overrides: str, env_name: str = "pendulum") -> Path:
        run_dir = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        proc = run_ddpg(
            ["train", f"env={env_name}", *TINY, f"hydra.run.dir={run_dir}", *overrides], tmp_path
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        return run_dir

    return make
