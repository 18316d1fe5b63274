"""Real dm_control and gymnasium envs through make_env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from ddpg_cli.envs import make_env
from ddpg_cli.envs.dmc import rescale_action
from ddpg_cli.errors import UserError
from tests.conftest import compose


def env_cfg(*overrides: str):
    return compose(list(overrides)).env


def test_dm_control_adapter_observations_and_actions():
    env = make_env(env_cfg("env=cartpole_swingup"), run_seed=0)
    obs, _ = env.reset()
    assert obs.dtype == np.float32 and obs.shape == (5,) == env.observation_space.shape
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    obs2, reward, terminated, truncated, _ = env.step(np.array([0.5], dtype=np.float32))
    assert obs2.shape == (5,) and isinstance(reward, float)
    assert not terminated and not truncated


def test_dm_control_time_limit_is_truncation_not_termination():
    env = make_env(env_cfg("env=cartpole_balance", "env.action_repeat=1"), run_seed=0)
    env.reset()
    flags = [env.step(np.zeros(1))[2:4] for _ in range(1000)]
    assert all(f == (False, False) for f in flags[:-1])
    assert flags[-1] == (False, True)


def test_rescale_action_to_bounds():
    low, high = np.array([-2.0, 0.0]), np.array([2.0, 10.0])
    np.testing.assert_allclose(rescale_action([1.0, -1.0], low, high), [2.0, 0.0])
    np.testing.assert_allclose(rescale_action([0.0, 0.0], low, high), [0.0, 5.0])
    np.testing.assert_allclose(rescale_action([5.0, -3.0], low, high), [2.0, 0.0])  # clipped


def test_gym_actions_are_rescaled_to_the_env_bounds():
    env = make_env(env_cfg("env=pendulum"), run_seed=0)  # Pendulum-v1 torque in [-2, 2]
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    env.reset()
    env.step(np.array([1.0], dtype=np.float32))
    assert env.unwrapped.last_u == pytest.approx(2.0)
    env.step(np.array([-0.25], dtype=np.float32))
    assert env.unwrapped.last_u == pytest.approx(-0.5)


def test_dm_control_actions_reach_the_actuators():
    env = make_env(env_cfg("env=cartpole_swingup"), run_seed=0)
    env.reset()
    env.step(np.array([0.7], dtype=np.float32))
    assert env.unwrapped._env.physics.data.ctrl.tolist() == pytest.approx([0.7])


def test_gym_termination_is_reported():
    env = make_env(env_cfg("env=inverted_pendulum"), run_seed=0)
    env.reset()
    for _ in range(1000):
        _, _, terminated, truncated, _ = env.step(np.ones(1, dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated


def test_seeding_fixes_the_initial_state():
    a = make_env(env_cfg("env=cartpole_swingup"), run_seed=3)
    b = make_env(env_cfg("env=cartpole_swingup"), run_seed=3)
    c = make_env(env_cfg("env=cartpole_swingup"), run_seed=3, evaluation=True)
    oa, ob, oc = a.reset()[0], b.reset()[0], c.reset()[0]
    np.testing.assert_array_equal(oa, ob)
    assert not np.array_equal(oa, oc)


def test_action_repeat_counts_frames():
    env = make_env(env_cfg("env=cartpole_balance", "env.action_repeat=3"), run_seed=0)
    env.reset()
    steps, frames = 0, 0
    while True:
        steps += 1
        _, _, terminated, truncated, info = env.step(np.zeros(1))
        frames += info["frames"]
        if terminated or truncated:
            break
    assert steps == 334  # ceil(1000 / 3): the last action runs for the one frame left
    assert frames == 1000 and info["frames"] == 1


@pytest.mark.parametrize(
    "overrides,message",
    [
        (["env=gym", "env.id=CartPole-v1"], "Discrete action space"),
        (["env=gym", "env.id=NoSuchEnv-v0"], "unknown gymnasium id 'NoSuchEnv-v0'"),
        (["env=gym", "env.id=Pendulm-v1"], "closest: Pendulum-v1"),
        (["env.id=cartpole-flip"], "unknown dm_control task 'cartpole-flip'"),
    ],
)
def test_bad_envs_are_user_errors(overrides, message):
    with pytest.raises(UserError, match=message):
        make_env(env_cfg(*overrides), run_seed=0)


class _Unbounded(gym.Env):
    observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32)

    def __init__(self, render_mode=None):
        self.render_mode = render_mode

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(2, dtype=np.float32), 0.0, False, False, {}


def test_unbounded_action_space_is_refused():
    gym.register(id="UnboundedTest-v0", entry_point=_Unbounded, max_episode_steps=10)
    with pytest.raises(UserError, match="unbounded action space"):
        make_env(env_cfg("env=gym", "env.id=UnboundedTest-v0"), run_seed=0)
