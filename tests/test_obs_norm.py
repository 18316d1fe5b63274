"""network.obs_norm: running statistics of the training states, applied to every input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddpg_cli.agent.obs_norm import RunningNorm
from ddpg_cli.config import typed
from ddpg_cli.errors import UserError
from ddpg_cli.train import Trainer
from tests.conftest import compose

RUN = [
    "env=pendulum",
    "network.obs_norm=true",
    "network.hidden_sizes=[32,32]",
    "agent.warmup_frames=100",
    "eval.every=300",
    "eval.episodes=1",
    "checkpoint.every=300",
    "logger.progress=false",
    "logger.tensorboard=false",
]


def test_running_norm_is_the_mean_and_variance_of_what_it_saw():
    rng = np.random.default_rng(0)
    xs = rng.normal([3.0, -2.0, 100.0], [0.1, 5.0, 30.0], size=(500, 3))
    norm = RunningNorm(3)
    for x in xs:
        norm.observe(x.astype(np.float32))
    seen = xs.astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), seen.mean(0), rtol=1e-12)
    np.testing.assert_allclose((norm.m2 / norm.count).numpy(), seen.var(0), rtol=1e-10)
    x = torch.as_tensor(xs[:7], dtype=torch.float32)
    want = (xs[:7] - seen.mean(0)) / np.sqrt(seen.var(0) + 1e-8)
    np.testing.assert_allclose(norm(x).numpy(), want, rtol=1e-5, atol=1e-5)
    # a copy through its state dict goes on exactly as the original
    copy = RunningNorm(3)
    copy.load_state_dict(norm.state_dict())
    for n in (norm, copy):
        n.observe(xs[0])
    assert torch.equal(copy.shift, norm.shift) and torch.equal(copy.scale, norm.scale)


def test_training_counts_every_training_state_and_no_evaluation_state(tmp_path):
    trainer = Trainer(compose([*RUN, "train.frames=600"]), tmp_path)
    met: list[np.ndarray] = []
    reset, step = trainer.collector.env.reset, trainer.collector.env.step

    def recorded_reset(*a, **k):
        obs, info = reset(*a, **k)
        met.append(np.array(obs))
        return obs, info

    def recorded_step(action):
        out = step(action)
        met.append(np.array(out[0]))
        return out

    trainer.collector.env.reset, trainer.collector.env.step = recorded_reset, recorded_step
    trainer.run()
    norm = trainer.agent.obs_norm
    assert norm is not None and int(norm.count) == len(met) > 600  # the eval episodes not among them
    seen = np.stack(met).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), seen.mean(0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose((norm.m2 / norm.count).numpy(), seen.var(0), rtol=1e-8)
    # what the networks are given, acting and learning alike
    x = torch.as_tensor(seen[:5], dtype=torch.float32)
    want = (x - norm.shift) * norm.scale
    assert torch.equal(trainer.agent._prep(x), want)
    assert not torch.allclose(want, x, atol=0.1)


@pytest.mark.thorough  # the fast tier has it in test_run_state's preset=td3_obs_norm row
def test_a_resumed_run_continues_the_statistics_and_the_curve(tmp_path):
    for name in ("whole", "cut"):
        (tmp_path / name).mkdir()
    whole = Trainer(compose([*RUN, "train.frames=800"]), tmp_path / "whole")
    whole.run()
    Trainer(compose([*RUN, "train.frames=400"]), tmp_path / "cut").run()  # cut at an episode end
    resumed = Trainer(compose([*RUN, "train.frames=800"]), tmp_path / "cut")
    resumed.run(resume=True)
    a, b = whole.agent.obs_norm, resumed.agent.obs_norm
    assert a is not None and b is not None
    assert torch.equal(a.count, b.count) and torch.equal(a.mean, b.mean) and torch.equal(a.m2, b.m2)
    for p, q in zip(whole.agent.actor.parameters(), resumed.agent.actor.parameters(), strict=True):
        assert torch.equal(p, q)


def test_evaluation_loads_the_statistics_with_the_actor(tmp_path):
    trainer = Trainer(compose([*RUN, "train.frames=300"]), tmp_path)
    trainer.run()
    from ddpg_cli.agent.ddpg import build_agent

    state = trainer.agent.state_dict()
    fresh = build_agent(trainer.cfg, (3,), 1, torch.device("cpu"))
    fresh.load_state_dict(state, actor_only=True)
    obs = np.array([0.3, -0.9, 2.0], np.float32)
    assert np.array_equal(fresh.act(obs), trainer.agent.act(obs))
    plain = build_agent(typed(compose(RUN[:1] + RUN[2:3])), (3,), 1, torch.device("cpu"))
    plain.actor.load_state_dict(trainer.agent.actor.state_dict())
    assert not np.array_equal(plain.act(obs), trainer.agent.act(obs))  # without it: another action


def test_obs_norm_is_refused_for_pixels_and_populations():
    from ddpg_cli.agent.ddpg import build_agent
    from ddpg_cli.population import check_population

    cfg = typed(compose(["variant=pixels", "network.obs_norm=true"]))
    with pytest.raises(UserError, match="network.obs_norm is for flat state observations"):
        build_agent(cfg, (9, 64, 64), 1, torch.device("cpu"))
    with pytest.raises(UserError, match="not network.obs_norm"):
        check_population(typed(compose(["network.obs_norm=true"])))


SIMBA = [
    "network=simba",
    "network.width=32",
    "network.blocks=2",
    "network.actor_width=16",
    "agent.update=autograd",
]


def test_simba_networks_have_the_papers_shape_and_train(tmp_path):
    from ddpg_cli.agent.networks import ResidualBlock, SimbaActor, SimbaCritic, build_networks

    cfg = typed(compose([*SIMBA, "preset=td3"]))
    actor, critic = build_networks(cfg.network, (5,), 2, critics=2)
    assert isinstance(actor, SimbaActor) and all(isinstance(h, SimbaCritic) for h in critic.heads)
    blocks = [m for m in critic.heads[0].modules() if isinstance(m, ResidualBlock)]
    assert len(blocks) == 2 and blocks[0].mlp[1].out_features == 4 * 32
    assert sum(isinstance(m, ResidualBlock) for m in actor.modules()) == 1
    block = blocks[0]
    x = torch.randn(7, 32)
    assert torch.allclose(block(x), x + block.mlp(x))  # the skip connection
    obs, act = torch.randn(7, 5), torch.rand(7, 2) * 2 - 1
    assert critic(obs, act).shape == (2, 7)
    assert torch.allclose(actor(obs), torch.tanh(actor.pre_tanh(obs)))
    trainer = Trainer(
        compose([*RUN, *SIMBA, "preset=td3", "agent.warmup_frames=100", "train.frames=300"]), tmp_path
    )
    trainer.run()
    assert trainer.agent.obs_norm is not None  # network=simba normalises its inputs
    assert (tmp_path / "checkpoints" / "last.pt").is_file()


def test_simba_is_refused_where_it_cannot_run():
    from ddpg_cli.agent.ddpg import build_agent

    with pytest.raises(
        UserError,
        match=r"not network.kind=simba; use agent.update=autograd \(and network.batch_norm=false",
    ):
        build_agent(typed(compose(["network=simba", "agent.update=fused"])), (5,), 2, torch.device("cpu"))
    with pytest.raises(UserError, match="network.kind=simba has no batch norm"):
        build_agent(typed(compose([*SIMBA, "network.batch_norm=true"])), (5,), 2, torch.device("cpu"))
