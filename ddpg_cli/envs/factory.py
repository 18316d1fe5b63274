"""Build the env a config asks for: dm_control or gymnasium, plus action repeat and frame stack.

With pixels the order of the two wrappers is the choice `env.pixel_obs` names:
`repeat` (the paper's) stacks inside the repeat, ActionRepeat(FrameStack(env)), so every
physics frame is rendered and the observation is the last frame_stack of them (the renders of
one repeated step when frame_stack = action_repeat); `stack` (DrQ-v2's) stacks outside it,
FrameStack(ActionRepeat(env)), so only each agent step's last frame is rendered and the
observation holds the last frames of frame_stack agent steps.
"""

from __future__ import annotations

import difflib
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ddpg_cli.config import EnvConfig, PixelObs
from ddpg_cli.envs.dmc import DMCEnv, fast_render_settings, rescale_action
from ddpg_cli.errors import UserError

EVAL_SEED_OFFSET = 10_000


def env_seed(env_cfg, run_seed: int, evaluation: bool = False) -> int:
    base = run_seed if env_cfg.seed is None else int(env_cfg.seed)
    return base + (EVAL_SEED_OFFSET if evaluation else 0)


class ActionRepeat(gym.Wrapper):
    """Apply each action for k frames, summing rewards; stops early at an episode end.

    info["frames"] says how many frames the step ran (fewer than k only at an episode end).
    Over a dm_control env only the repeat's last frame is observed (DMCEnv.advance): with
    pixels, the k-1 frames before it were rendered only to be dropped.
    """

    def __init__(self, env: gym.Env, k: int) -> None:
        super().__init__(env)
        self.k = k
        self._lazy = isinstance(env, DMCEnv)

    def step(self, action):
        env: Any = self.env
        total = 0.0
        for frames in range(1, self.k + 1):  # noqa: B007 (the count is the result)
            if self._lazy:
                reward, terminated, truncated, info = env.advance(action)
            else:
                obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            if terminated or truncated:
                break
        if self._lazy:
            obs = env.observation()
        return obs, total, terminated, truncated, {**info, "frames": frames}


class FrameStack(gym.Wrapper):
    """HxWx3 uint8 frames -> (3k)xHxW uint8 observations of the last k frames, oldest first."""

    def __init__(self, env: gym.Env, k: int) -> None:
        super().__init__(env)
        shape = env.observation_space.shape
        assert shape is not None and len(shape) == 3, "frames must be HxWx3"
        h, w, c = shape
        self.k = k
        self._frames: deque[np.ndarray] = deque(maxlen=k)
        self.observation_space = spaces.Box(0, 255, shape=(c * k, h, w), dtype=np.uint8)

    def _obs(self) -> np.ndarray:
        return np.concatenate(list(self._frames), axis=0)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        frame = obs.transpose(2, 0, 1)
        for _ in range(self.k):
            self._frames.append(frame)
        return self._obs(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frames.append(obs.transpose(2, 0, 1))
        return self._obs(), reward, terminated, truncated, info


class UnitActions(gym.ActionWrapper):
    """The agent acts in [-1, 1]; the env receives actions rescaled to its own bounds."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.action_space
        assert isinstance(space, spaces.Box)
        self._low = space.low.astype(np.float64)
        self._high = space.high.astype(np.float64)
        self._dtype = space.dtype
        self.action_space = spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32)

    def action(self, action):
        return rescale_action(action, self._low, self._high).astype(self._dtype)


class Float32Obs(gym.ObservationWrapper):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=env.observation_space.shape, dtype=np.float32
        )

    def observation(self, observation):
        return np.asarray(observation, dtype=np.float32)


def _gym_ids() -> list[str]:
    return sorted(gym.envs.registry.keys())


def make_gym_env(env_cfg, seed: int) -> gym.Env:
    env_id = env_cfg.id
    if env_id not in gym.envs.registry:
        close = difflib.get_close_matches(env_id, _gym_ids(), n=8, cutoff=0.5)
        hint = ("closest: " + ", ".join(close)) if close else "see gymnasium.pprint_registry()"
        raise UserError(f"unknown gymnasium id '{env_id}' (env.id); {hint}")
    kwargs: dict[str, Any] = {"render_mode": "rgb_array"}
    if env_cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(env_cfg.max_episode_steps)
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as err:
        raise UserError(f"cannot make gymnasium env '{env_id}': {err}") from None
    space = env.action_space
    if not isinstance(space, spaces.Box):
        env.close()
        raise UserError(
            f"gymnasium env '{env_id}' has a {type(space).__name__} action space; "
            "DDPG needs a continuous Box action space"
        )
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        env.close()
        raise UserError(f"gymnasium env '{env_id}' has an unbounded action space; DDPG needs finite bounds")
    if not isinstance(env.observation_space, spaces.Box):
        env = gym.wrappers.FlattenObservation(env)
    model = getattr(env.unwrapped, "model", None)
    if model is not None and hasattr(model, "vis"):
        fast_render_settings(model)
    env = UnitActions(env)
    env = Float32Obs(env)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def make_env(env_cfg: EnvConfig, run_seed: int, evaluation: bool = False) -> gym.Env:
    """The env of `env_cfg` (checked by EnvConfig), seeded from the run seed; eval envs get
    a disjoint seed."""
    seed = env_seed(env_cfg, run_seed, evaluation)
    if env_cfg.suite == "dm_control":
        env: gym.Env = DMCEnv(
            env_cfg.id,
            seed=seed,
            pixels=env_cfg.pixels,
            image_size=env_cfg.image_size,
            camera_id=env_cfg.camera_id,
        )
    else:
        env = make_gym_env(env_cfg, seed)
    renders_each_frame = env_cfg.pixels and env_cfg.pixel_obs == PixelObs.repeat
    if renders_each_frame:
        env = FrameStack(env, env_cfg.frame_stack)
    if env_cfg.action_repeat > 1:
        env = ActionRepeat(env, env_cfg.action_repeat)
    if env_cfg.pixels and not renders_each_frame:
        env = FrameStack(env, env_cfg.frame_stack)
    return env


def env_shapes(env: gym.Env) -> tuple[tuple[int, ...], int]:
    """An env's observation shape and action dimension (what the agent is built for)."""
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    return tuple(obs_shape), int(act_shape[0])


def replay_frame_stack(env_cfg: EnvConfig) -> int | None:
    """How many of an observation's frames the pixel replay rebuilds from single stored
    frames (None: flat states). With `stack` consecutive observations share all but one
    frame, each stored once; with `repeat` they share none, and a whole observation is one
    stored frame."""
    if not env_cfg.pixels:
        return None
    return env_cfg.frame_stack if env_cfg.pixel_obs == PixelObs.stack else 1


def env_rng_state(env: gym.Env) -> dict:
    """The env's own random state (initial states, task noise) as plain values."""
    base = env.unwrapped
    if isinstance(base, DMCEnv):
        _, keys, pos, has_gauss, cached = base.task_random.get_state()  # type: ignore[misc]
        return {
            "kind": "RandomState",
            "keys": np.asarray(keys).tolist(),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        }
    return {"kind": "Generator", "state": base.np_random.bit_generator.state}


def set_env_rng_state(env: gym.Env, state: dict) -> None:
    base: Any = env.unwrapped
    if state["kind"] == "RandomState":
        keys = np.asarray(state["keys"], dtype=np.uint32)
        base.task_random.set_state(("MT19937", keys, state["pos"], state["has_gauss"], state["cached"]))
    else:
        base.np_random.bit_generator.state = state["state"]
