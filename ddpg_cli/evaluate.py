"""`ddpg eval`: rebuild env and actor from a checkpoint alone, run deterministic episodes."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import cast

import numpy as np
from omegaconf import OmegaConf

from ddpg_cli import checkpoint
from ddpg_cli.agent.ddpg import build_agent
from ddpg_cli.config import TrainConfig, load_train_config
from ddpg_cli.envs import env_shapes, make_env
from ddpg_cli.errors import UserError
from ddpg_cli.metrics import console, summary_table
from ddpg_cli.rollout import run_episodes
from ddpg_cli.runtime import resolve_device, seed_everything, setup_torch
from ddpg_cli.video import VideoRecorder


def stored_config(data: dict, env_overrides) -> TrainConfig:
    """The training config from the checkpoint (keys it lacks at their defaults) with the
    non-null `env.*` overrides applied, typed and checked."""
    stored = copy.deepcopy(data["config"])
    for key, value in cast(dict, OmegaConf.to_container(env_overrides)).items():
        if value is not None:
            stored["env"][key] = value
    return load_train_config(stored)


def check_shapes(data: dict, env) -> None:
    obs_shape, act_dim = env_shapes(env)
    if list(obs_shape) != list(data["obs_shape"]) or act_dim != int(data["act_dim"]):
        raise UserError(
            f"checkpoint expects observations {tuple(data['obs_shape'])} and {data['act_dim']} "
            f"action dims; env gives {tuple(obs_shape)} and {act_dim}"
        )


def checkpoint_path(given: str) -> Path:
    """checkpoint=: a checkpoint file, or a run directory (its checkpoints/last.pt, the
    policy the run ended with; checkpoints/best.pt names its best evaluation's)."""
    path = Path(given)
    if path.is_dir():
        for candidate in (path / "checkpoints" / "last.pt", path / "last.pt"):
            if candidate.is_file():
                return candidate
        raise UserError(f"checkpoint={given} is a directory without checkpoints/last.pt (a run dir has one)")
    return path


def evaluate(cfg, run_dir: Path) -> float:
    if cfg.episodes < 1:
        raise UserError(f"episodes={cfg.episodes} is out of range; allowed: >= 1")
    setup_torch(cfg.threads)
    device = resolve_device(cfg.device)
    ckpt = checkpoint_path(cfg.checkpoint)
    data = checkpoint.load(ckpt, map_location=device)
    train_cfg = stored_config(data, cfg.env)
    seed_everything(int(train_cfg.seed))
    env = make_env(train_cfg.env, int(train_cfg.seed), evaluation=True)
    try:
        check_shapes(data, env)
        agent = build_agent(train_cfg, tuple(data["obs_shape"]), int(data["act_dim"]), device)
        agent.load_state_dict(data["agent"], actor_only=True)
        returns = []
        if cfg.video:
            recorder = VideoRecorder(cfg.video_size)
            returns += run_episodes(agent.act, env, 1, frame_hook=recorder)
            video_path = Path(run_dir) / "videos" / "eval.mp4"
            recorder.save(video_path)
        returns += run_episodes(agent.act, env, cfg.episodes - len(returns))
    finally:
        env.close()
    result = {
        "checkpoint": str(ckpt.resolve()),
        "env": train_cfg.env.id,
        "step": int(data["step"]),
        "episodes": len(returns),
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "min": float(np.min(returns)),
        "max": float(np.max(returns)),
        "returns": [float(r) for r in returns],
    }
    if cfg.video:
        result["video"] = str(video_path)
    out = Path(run_dir) / "eval.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(
        summary_table(
            f"ddpg eval: {train_cfg.env.id} @ {result['step']:,} frames",
            {
                "episodes": result["episodes"],
                "mean return": result["mean"],
                "std": result["std"],
                "min": result["min"],
                "max": result["max"],
                "eval.json": str(out),
                **({"video": result["video"]} if cfg.video else {}),
            },
        )
    )
    return float(np.mean(returns))
