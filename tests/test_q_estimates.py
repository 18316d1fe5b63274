"""The paper's Fig. 3 data (q_estimates.py): what an evaluation records of the critic's Q beside
the observed return, checked against the critic and the rewards by hand, and that recording
changes nothing else in a run."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ddpg_cli.config import typed
from ddpg_cli.envs import make_env
from ddpg_cli.q_estimates import QRecorder, compare, discounted_returns, read_rows, truncate
from ddpg_cli.rollout import run_episodes
from ddpg_cli.train import Trainer
from tests.conftest import compose, curve
from tests.test_run_state import assert_same

RUN = [
    "env=pendulum",
    "network.hidden_sizes=[32,32]",
    "agent.warmup_frames=100",
    "train.frames=400",
    "eval.every=200",
    "eval.episodes=2",
    "checkpoint.every=200",
    "logger.progress=false",
    "logger.tensorboard=false",
]


def test_discounted_returns_by_hand():
    r = np.array([1.0, 0.0, 2.0, 3.0])
    g = 0.9
    want = [1 + g * 0 + g**2 * 2 + g**3 * 3, 0 + g * 2 + g**2 * 3, 2 + g * 3, 3.0]
    np.testing.assert_allclose(discounted_returns(r, g), want)


def test_compare_by_hand():
    rows = [
        {"q": 2.0, "ret": 1.0, "tail": 0.0},
        {"q": 4.0, "ret": 3.0, "tail": 0.01},
        {"q": 9.0, "ret": 5.0, "tail": 0.0},
        {"q": 100.0, "ret": 0.0, "tail": 0.5},  # its return is cut: left out
    ]
    out = compare(rows, tail_max=0.05)
    assert out["n"] == 3
    assert out["bias"] == pytest.approx(5.0 - 3.0)
    assert out["bias_rel"] == pytest.approx(2.0 / 3.0)
    q, ret = np.array([2.0, 4.0, 9.0]), np.array([1.0, 3.0, 5.0])
    want_r = ((q - q.mean()) * (ret - ret.mean())).sum() / math.sqrt(
        ((q - q.mean()) ** 2).sum() * ((ret - ret.mean()) ** 2).sum()
    )
    assert out["r"] == pytest.approx(want_r)
    assert compare(rows[3:], 0.05)["n"] == 0


class Recorded:
    """A trace beside the recorder: the raw steps, for computing by hand."""

    def __init__(self, inner: QRecorder) -> None:
        self.inner, self.steps, self.ends = inner, [], []

    def on_step(self, obs, action, reward):
        self.steps.append((np.array(obs), np.array(action), reward))
        self.inner.on_step(obs, action, reward)

    def on_end(self, last_obs, terminated):
        self.ends.append((np.array(last_obs), terminated, len(self.steps)))
        self.inner.on_end(last_obs, terminated)


@pytest.mark.parametrize(
    ("overrides", "env_name"),
    [
        (["agent.reward_scale=0.1"], "pendulum"),  # one critic, scaled rewards, a time limit
        (["preset=td3"], "pendulum"),  # two critics: the first
        (["variant=target_bn", "network.bn_scope=all"], "inverted_pendulum"),  # BN in Q; terminates
    ],
)
def test_recorded_q_is_the_first_critic_in_eval_mode_and_ret_the_discounted_rewards(overrides, env_name):
    from ddpg_cli.agent.ddpg import build_agent
    from ddpg_cli.envs import env_shapes

    cfg = typed(compose([f"env={env_name}", "network.hidden_sizes=[16,16]", *overrides]))
    env = make_env(cfg.env, 0, evaluation=True)
    obs_shape, act_dim = env_shapes(env)
    torch.manual_seed(0)
    agent = build_agent(cfg, obs_shape, act_dim, torch.device("cpu"))
    for m in agent.critic.modules():  # running statistics that are not the identity
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.5, 2)
    gamma, stride = 0.9, 3
    trace = Recorded(QRecorder(agent, gamma, stride, frame=123))
    before = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    rng_before = torch.random.get_rng_state()
    returns = run_episodes(agent.act, env, 2, trace=trace)
    assert torch.equal(torch.random.get_rng_state(), rng_before)  # no draw
    assert all(m.training for m in agent.critic.modules())  # left in train mode, as it was
    assert_same(before, agent.critic.state_dict(), "critic")  # no statistics moved

    rows, start = trace.inner.rows, 0
    expected = []
    for episode, (_, terminated, end) in enumerate(trace.ends):
        steps = trace.steps[start:end]
        n = len(steps)
        assert sum(r for _, _, r in steps) == pytest.approx(returns[episode])
        if env_name == "inverted_pendulum":
            assert terminated
        for t in range(0, n, stride):
            obs, action, _ = steps[t]
            ret = sum(gamma**j * steps[t + j][2] for j in range(n - t))
            agent.critic.eval()
            with torch.no_grad():
                q = agent.critic(torch.as_tensor(obs[None]), torch.as_tensor(action[None]))
            agent.critic.train()
            q = float(q.reshape(-1)[0]) / cfg.agent.reward_scale  # the first critic's
            tail = 0.0 if terminated else gamma ** (n - t)
            expected.append((123, episode, t, q, ret, tail))
        start = end
    got = [(r["frame"], r["episode"], r["t"], r["q"], r["ret"], r["tail"]) for r in rows]
    assert [g[:3] for g in got] == [e[:3] for e in expected]
    np.testing.assert_allclose([g[3:] for g in got], [e[3:] for e in expected], rtol=1e-5, atol=1e-6)
    if env_name == "pendulum":  # truncated: the critic at the last state, on mu's action
        last_obs = trace.ends[-1][0]
        agent.critic.eval()
        with torch.no_grad():
            mu = torch.as_tensor(agent.act(last_obs)[None])
            q_end = agent.critic(torch.as_tensor(last_obs[None]), mu).reshape(-1)[0]
        agent.critic.train()
        assert rows[-1]["q_end"] == pytest.approx(float(q_end) / cfg.agent.reward_scale, rel=1e-5)
    else:
        assert all(math.isnan(r["q_end"]) for r in rows)


@pytest.mark.parametrize("preset", ["paper", "td3"])
def test_a_run_that_records_is_the_run_that_does_not(tmp_path, preset):
    """The same seed with eval.q_stride=0 and =4: the same metrics and the same final state
    (agent, noise, replay, every RNG); q.csv.gz holds each evaluation's episodes."""
    trainers = {}
    for stride in (0, 4):
        (tmp_path / str(stride)).mkdir()
        t = Trainer(compose([*RUN, f"preset={preset}", f"eval.q_stride={stride}"]), tmp_path / str(stride))
        t.run()
        trainers[stride] = t
    assert curve(tmp_path / "0") == curve(tmp_path / "4")
    states = [trainers[s].checkpoints.state() for s in (0, 4)]
    for s in states:
        s.pop("wall_time")
    assert_same(*states)
    assert not (tmp_path / "0" / "q.csv.gz").exists()
    rows = read_rows(tmp_path / "4")
    evals = sorted({int(r["frame"]) for r in rows})
    assert evals == [200, 400]
    for frame in evals:  # 2 episodes of pendulum's 200 steps at stride 4
        assert len([r for r in rows if r["frame"] == frame]) == 2 * 50
    truncate(tmp_path / "4", 200)
    assert sorted({int(r["frame"]) for r in read_rows(tmp_path / "4")}) == [200]
