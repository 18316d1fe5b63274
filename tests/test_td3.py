"""TD3's changes and the network options, each a key that is off in preset=paper."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import nn

from tests.conftest import ACT, OBS, agent_for, cancelled_by_batch_norm, compose, random_batch

TD3 = ["agent.update=autograd", "network.batch_norm=false"]


def test_twin_critics_bootstrap_from_the_minimum_and_each_learns_it():
    agent = agent_for(*TD3, "agent.critics=2")
    heads = agent.critic.heads
    assert len(heads) == 2 and len(agent.critic_target.heads) == 2
    assert not torch.equal(heads[0].joint_net[-1].weight, heads[1].joint_net[-1].weight)  # drawn apart
    b = random_batch()
    y = agent.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    with torch.no_grad():
        a = agent.actor_target(b["next_obs"])
        q1, q2 = (h(b["next_obs"], a) for h in agent.critic_target.heads)
        expect = b["reward"] + 0.99 * (1 - b["terminated"]) * torch.minimum(q1, q2)
    torch.testing.assert_close(y, expect)
    before = copy.deepcopy(agent.critic)
    stats, td = agent.update(b)
    with torch.no_grad():
        losses = [((h(b["obs"], b["action"]) - y) ** 2).mean() for h in before.heads]
        torch.testing.assert_close(td, before.heads[0](b["obs"], b["action"]) - y)
    torch.testing.assert_close(stats[0], sum(losses))  # the critics' losses summed
    for h, old in zip(agent.critic.heads, before.heads, strict=True):  # both stepped
        assert not torch.equal(h.joint_net[-1].weight, old.joint_net[-1].weight)


def test_the_actor_follows_the_first_critic():
    agent = agent_for(*TD3, "agent.critics=2", "agent.tau=1")
    ref = copy.deepcopy(agent)
    b = random_batch()
    agent.update(b)
    # the actor's gradient, from the first critic after its step, reproduced by hand
    ref.updater.critic_step(b["obs"], b["action"], b["reward"], b["next_obs"], b["terminated"])
    loss = -ref.critic.heads[0](b["obs"], ref.actor(b["obs"])).mean()
    grads = torch.autograd.grad(loss, list(ref.actor.parameters()))
    opt = torch.optim.Adam(ref.actor.parameters(), lr=1e-4)
    for p, g in zip(ref.actor.parameters(), grads, strict=True):
        p.grad = g
    opt.step()
    for p, q in zip(agent.actor.parameters(), ref.actor.parameters(), strict=True):
        torch.testing.assert_close(p, q, atol=1e-6, rtol=1e-5)


def test_target_smoothing_adds_clipped_noise_to_the_target_action():
    agent = agent_for(*TD3, "agent.target_noise=10", "agent.target_noise_clip=0.3")
    b = random_batch()
    torch.manual_seed(7)
    y = agent.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    torch.manual_seed(7)
    with torch.no_grad():
        mu = agent.actor_target(b["next_obs"])
        a = (mu + (torch.randn_like(mu) * 10).clamp(-0.3, 0.3)).clamp(-1, 1)
        expect = b["reward"] + 0.99 * (1 - b["terminated"]) * agent.critic_target(b["next_obs"], a)
        assert ((a - mu).abs() <= 0.3 + 1e-6).all() and (a - mu).abs().max() > 0.29  # clipped, not zero
    torch.testing.assert_close(y, expect)
    plain = agent_for(*TD3)
    y0 = plain.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    assert not torch.allclose(y, y0)


@pytest.mark.parametrize("update", ["autograd", "fused"])
def test_a_delayed_actor_and_targets_step_every_d_critic_updates(update):
    keys = (f"agent.update={update}", "network.batch_norm=false", "agent.actor_delay=3")
    agent = agent_for(*keys)
    assert agent.update_kind == update
    actor0 = [p.clone() for p in agent.actor.parameters()]
    target0 = [p.clone() for p in agent.critic_target.parameters()]
    moved = []
    for i in range(6):
        agent.update(random_batch(seed=i))
        same_actor = all(torch.equal(p, q) for p, q in zip(agent.actor.parameters(), actor0, strict=True))
        same_target = all(
            torch.equal(p, q) for p, q in zip(agent.critic_target.parameters(), target0, strict=True)
        )
        assert same_actor == same_target
        moved.append(not same_actor)
        actor0 = [p.clone() for p in agent.actor.parameters()]
        target0 = [p.clone() for p in agent.critic_target.parameters()]
    assert moved == [False, False, True, False, False, True]
    # where the delay stands is part of the checkpoint
    state = agent.state_dict()
    other = agent_for(*keys)
    other.load_state_dict(state)
    assert other.updater.updates == 6


def test_scheduled_exploration_anneals_sigma_with_the_frame_count():
    from ddpg_cli.agent.noise import make_schedule
    from ddpg_cli.config import typed

    cfg = typed(
        compose(["noise=gaussian", "noise.sigma=1.0", "noise.sigma_end=0.1", "noise.schedule_frames=1000"])
    )
    schedule = make_schedule(cfg.noise)
    assert schedule is not None
    assert [schedule(f) for f in (0, 500, 1000, 5000)] == pytest.approx([1.0, 0.55, 0.1, 0.1])
    assert make_schedule(typed(compose([])).noise) is None  # off unless asked for


def test_scheduled_exploration_in_a_run_and_after_a_resume(tmp_path):
    from ddpg_cli.train import Trainer

    overrides = [
        "env=pendulum",
        "noise=ou",
        "noise.sigma=0.8",
        "noise.sigma_end=0.2",
        "noise.schedule_frames=600",
        "agent.warmup_frames=100",
        "train.frames=400",
        "eval.every=400",
        "eval.episodes=1",
        "checkpoint.every=200",
        "logger.progress=false",
        "logger.tensorboard=false",
        "network.hidden_sizes=[32,32]",
    ]
    trainer = Trainer(compose(overrides), tmp_path)
    trainer.run()
    assert trainer.collector.noise.sigma == pytest.approx(0.8 - 0.6 * 399 / 600)  # the last action's frame
    resumed = Trainer(compose([*overrides, "train.frames=800"]), tmp_path)
    resumed.checkpoints.restore(resumed.device)
    assert resumed.frame == 400
    resumed.collector.select_action(np.zeros(3, np.float32), resumed.frame)
    assert resumed.collector.noise.sigma == pytest.approx(0.8 - 0.6 * 400 / 600)  # goes on from its frame


def test_the_input_trunk_and_orthogonal_init():
    from ddpg_cli.agent.networks import build_networks
    from ddpg_cli.config import typed

    cfg = typed(
        compose(["network.batch_norm=false", "network.trunk_dim=50", "network.init=orthogonal", *TD3])
    )
    actor, critic = build_networks(cfg.network, (OBS,), ACT, critics=2)
    for seq in (actor.net, *(h.state_net for h in critic.heads)):
        assert isinstance(seq[0], nn.Linear) and seq[0].out_features == 50
        assert isinstance(seq[1], nn.LayerNorm) and isinstance(seq[2], nn.Tanh)
    for m in [*actor.modules(), *critic.modules()]:
        if isinstance(m, nn.Linear):
            w = m.weight if m.weight.shape[0] <= m.weight.shape[1] else m.weight.T
            torch.testing.assert_close(w @ w.T, torch.eye(w.shape[0]), atol=1e-5, rtol=0)
            assert torch.count_nonzero(m.bias) == 0
    out = actor(torch.randn(4, OBS))
    assert out.shape == (4, ACT) and critic(torch.randn(4, OBS), out).shape == (2, 4)


def test_the_critics_layer_norm():
    from ddpg_cli.agent.networks import build_networks
    from ddpg_cli.config import typed
    from ddpg_cli.errors import UserError

    for layer in (1, 2):
        cfg = typed(compose([f"network.critic_action_layer={layer}", "network.critic_layer_norm=true", *TD3]))
        actor, critic = build_networks(cfg.network, (OBS,), ACT, critics=2)
        assert not any(isinstance(m, nn.LayerNorm) for m in actor.modules())
        for head in critic.heads:
            kinds = [type(m) for seq in (head.state_net, head.joint_net) for m in seq]
            linears = [i for i, k in enumerate(kinds) if k is nn.Linear]
            for i in linears[:-1]:  # each hidden layer: Linear, LayerNorm, ReLU; not the output
                assert kinds[i + 1 : i + 3] == [nn.LayerNorm, nn.ReLU], kinds
            assert kinds.count(nn.LayerNorm) == 2
    with pytest.raises(UserError, match="network.critic_layer_norm is for network=mlp"):
        pixels = typed(compose(["variant=pixels", "network.critic_layer_norm=true"]))
        build_networks(pixels.network, (9, 84, 84), ACT)


FLOAT64 = "<float64>"
"""In an override list of the test below: build both agents and batches in float64."""


@pytest.mark.parametrize(
    "overrides",
    [
        ["preset=td3"],  # TD3's three changes, the action at the critic's input, its LayerNorm
        *(
            pytest.param(o, marks=pytest.mark.thorough)
            for o in (
                ["agent.critics=2"],  # with the paper preset's batch norm in the actor
                ["agent.target_noise=0.2", "agent.target_noise_clip=0.1"],
                ["agent.actor_delay=3"],
                ["network.critic_action_layer=1"],
                ["network.critic_action_layer=1", "network.bn_scope=critic"],  # batch norm on Q's input
                ["agent.critics=3", "network.bn_scope=all"],  # batch norm in every critic
                ["agent.critics=2", "agent.target_noise=0.2", "agent.bootstrap_bn=eval"],
                ["preset=td3", "agent.critic_weight_decay=0.01"],
                ["preset=td3", "variant=dpg"],  # no target networks: bootstrapped from the online nets
                # (in float64: batch norm everywhere amplifies float32 rounding past 2e-6 on an
                # AVX2 CPU, 1.3e-5 in the actor's batch-norm weight after 30 updates, while the
                # two agree to 2e-16 in float64; on the AVX-512 Xeon float32 passed)
                [
                    "network.critic_layer_norm=true",
                    "network.bn_scope=all",
                    "agent.bootstrap_bn=eval",
                    FLOAT64,
                ],
                # (with network.init=orthogonal too the two differ by 6.4e-6 after 5 updates and
                # no more after 30, against 2e-15 in float64: one float32 Adam step on a
                # gradient near zero, orthogonal init's zero biases; not a different update)
                ["preset=td3", "network.trunk_dim=50"],
                ["preset=td3", "agent.actor_pre_tanh_penalty=0.01"],
                # batch norm in the actor (with bn_output too, the bias that batch norm cancels gets
                # Adam moments of float32 noise, 1.5e-6 apart; float64: 1e-11)
                ["agent.actor_pre_tanh_penalty=0.1", "network.bn_output=false"],
            )
        ),
    ],
)
def test_fused_update_computes_td3_as_the_autograd_update_does(overrides, capsys):
    """TD3's changes through agent.update=fused (silently: nothing said) equal the autograd
    update: 30 updates on random batches (n-step discounts and prioritized weights in every
    other one), the target-smoothing noise drawn from the same generator state in both;
    every parameter, target, batch-norm buffer and Adam moment to 2e-6 (1e-12 for a case run
    in float64), losses and TD errors to 3e-6, and the actor's Adam step count is the
    delayed one."""
    dtype = torch.float64 if FLOAT64 in overrides else torch.float32
    default = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        _fused_equals_autograd([o for o in overrides if o != FLOAT64], dtype, capsys)
    finally:
        torch.set_default_dtype(default)


def _fused_equals_autograd(overrides, dtype, capsys):
    fused = agent_for(*overrides, "agent.update=fused")
    assert fused.update_kind == "fused" and capsys.readouterr().err == ""
    assert next(fused.actor.parameters()).dtype == dtype
    plain = agent_for(*overrides, "agent.update=autograd")
    delay = plain.cfg.actor_delay
    for i in range(30):
        b = {k: v.to(dtype) for k, v in random_batch(seed=i).items()}
        if i % 2:
            g = torch.Generator().manual_seed(100 + i)
            b["discount"] = (0.99 ** torch.randint(1, 4, (64,), generator=g)).to(dtype)
            b["weights"] = torch.rand(64, generator=g).to(dtype)
        torch.manual_seed(1000 + i)
        got = fused.update(b)
        got = (got[0].clone(), got[1].clone())
        torch.manual_seed(1000 + i)
        torch.testing.assert_close(got, plain.update(b), atol=3e-6, rtol=1e-5)
    assert fused.updater.updates == plain.updater.updates == 30
    for name, module in plain.modules().items():
        other = fused.modules()[name].state_dict()
        skip = cancelled_by_batch_norm(module)
        for key, value in module.state_dict().items():
            if key not in skip:
                atol = 2e-6 if dtype == torch.float32 else 1e-12
                torch.testing.assert_close(other[key], value, atol=atol, rtol=0, msg=f"{name}.{key}")
    for opt_name, steps in (("actor_opt", 30 // delay), ("critic_opt", 30)):
        state = getattr(plain, opt_name).state_dict()
        moments = getattr(fused, opt_name).state_dict()
        assert float(moments["step"]) == float(state["step"]) == steps
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(moments[key], state[key], atol=1e-7, rtol=1e-4)


@pytest.mark.parametrize("update", ["autograd", "fused"])
def test_the_pre_tanh_penalty_pulls_a_saturated_actor_back(update):
    """An actor whose output bias puts it at tanh's flat end (|a| = 1, as the stuck
    cartpole_swingup runs of preset=td3 are) gets no gradient from Q; with
    agent.actor_pre_tanh_penalty its pre-tanh outputs shrink (the loss it reports, with the
    penalty, is checked against autograd's in the fused test above)."""
    obs = random_batch(seed=0)["obs"]

    def after(*overrides: str) -> tuple[float, float]:  # mean |u| before and after 20 updates
        agent = agent_for("preset=td3", f"agent.update={update}", "agent.actor_delay=1", *overrides)
        with torch.no_grad():
            agent.actor.net[-2].bias.fill_(8.0)
            before = agent.actor.pre_tanh(obs).abs().mean().item()
        for i in range(20):
            agent.update(random_batch(seed=i))
        with torch.no_grad():
            return before, agent.actor.pre_tanh(obs).abs().mean().item()

    before, plain = after("agent.actor_pre_tanh_penalty=0")  # preset=td3 has 0.01
    assert plain > 0.95 * before  # tanh'(8) = 5e-7: Q moves nothing
    before, pulled = after("agent.actor_pre_tanh_penalty=0.01")
    assert pulled < 0.5 * before, (before, pulled)  # measured 8.0 -> 2.6 (8.0 -> 7.98 without)


def test_a_population_refuses_td3s_changes_in_one_line():
    from ddpg_cli.config import typed
    from ddpg_cli.errors import UserError
    from ddpg_cli.population import check_population

    for override in (
        "agent.critics=2",
        "agent.actor_delay=2",
        "network.critic_action_layer=1",
        "network.critic_layer_norm=true",
    ):
        cfg = typed(compose(["population.size=2", override]))
        with pytest.raises(UserError, match=f"not {override.split('=')[0]}"):
            check_population(cfg)


def test_decay_scope_with_twin_critics_spares_each_output_layer():
    from ddpg_cli.agent.networks import Critics, decayed

    agent = agent_for(*TD3, "agent.critics=2")
    assert isinstance(agent.critic, Critics)
    names = [n for n, _ in agent.critic.named_parameters()]
    flags = dict(zip(names, decayed(agent.critic, "hidden_weights"), strict=True))
    assert not flags["heads.0.joint_net.2.weight"] and not flags["heads.1.joint_net.2.weight"]
    assert flags["heads.0.state_net.0.weight"] and flags["heads.1.joint_net.0.weight"]


def test_td3_ablation_adds_one_change_at_a_time():
    """+experiment=td3_ablation: each +td3_step differs from the one before in exactly one of
    TD3's changes, and every step runs at preset=td3's settings otherwise."""
    from ddpg_cli.config import typed

    def keys(step: str) -> dict:
        cfg = typed(compose(["+experiment=td3_ablation", f"+td3_step={step}"]))
        assert (cfg.network.hidden_sizes, cfg.agent.batch_size, cfg.agent.tau) == ([256, 256], 100, 5e-3)
        assert cfg.agent.update == "fused" and not cfg.network.batch_norm and cfg.train.frames == 100_000
        assert cfg.network.critic_action_layer == 1
        assert cfg.buffer.n_step == 1  # the committed figure's settings; preset=td3 has 3
        assert not cfg.network.critic_layer_norm and cfg.agent.actor_pre_tanh_penalty == 0  # and these
        return {
            "twin": cfg.agent.critics,
            "smoothing": cfg.agent.target_noise,
            "delay": cfg.agent.actor_delay,
            "schedule": cfg.noise.sigma_end,
        }

    steps = ["ddpg", "twin", "smoothing", "delay", "schedule"]
    assert keys("ddpg") == {"twin": 1, "smoothing": 0.0, "delay": 1, "schedule": None}
    for before, after in zip(steps, steps[1:], strict=False):
        a, b = keys(before), keys(after)
        assert [k for k in a if a[k] != b[k]] == [after], (before, after)
    assert keys("delay") == {"twin": 2, "smoothing": 0.2, "delay": 2, "schedule": None}  # TD3


@pytest.mark.parametrize("preset", ["crossq", "xqc"])
def test_the_crossq_and_xqc_presets_build_what_they_say_and_train(tmp_path, preset):
    """preset=crossq: batch renormalisation after every hidden layer of a wider critic, the
    joint pass, no target networks; preset=xqc: plain batch norm with weight normalisation, a
    101-atom categorical critic on [-5, 5], targets (tau 0.005), the rate decayed to a tenth.
    A short run of each (networks made small) trains and writes its curve."""
    from ddpg_cli.agent.networks import BatchRenorm1d, CategoricalCritic
    from ddpg_cli.config import typed
    from ddpg_cli.train import Trainer

    cfg = typed(compose([f"preset={preset}"]))
    assert cfg.agent.bootstrap_bn == "joint" and cfg.agent.critics == 2 and cfg.agent.update == "autograd"
    assert cfg.network.critic_bn_every_layer and cfg.network.bn_scope == "critic"
    if preset == "crossq":
        assert not cfg.agent.target_networks and cfg.network.batch_renorm
        assert list(cfg.network.critic_hidden_sizes) == [2048, 2048]
    else:
        assert cfg.agent.target_networks and cfg.agent.tau == 0.005 and cfg.agent.lr_decay == 0.1
        assert cfg.network.weight_norm and cfg.network.critic_bins == 101 and not cfg.network.batch_renorm
        assert (
            list(cfg.network.critic_hidden_sizes) == [512] * 4 and list(cfg.network.hidden_sizes) == [256] * 4
        )
    small = ["network.hidden_sizes=[16,16]", "network.critic_hidden_sizes=[16,16]", "agent.batch_size=16"]
    run = [f"preset={preset}", "env=pendulum", *small, "agent.warmup_frames=50", "train.frames=120"]
    run += ["eval.every=120", "eval.episodes=1", "logger.progress=false", "logger.tensorboard=false"]
    trainer = Trainer(compose(run), tmp_path)
    critic = trainer.agent.critic
    assert any(isinstance(m, BatchRenorm1d) for m in critic.modules()) == (preset == "crossq")
    assert any(isinstance(m, CategoricalCritic) for m in critic.modules()) == (preset == "xqc")
    trainer.run()
    assert trainer.agent.updater.updates == 120 - 50 + 1
    assert (tmp_path / "metrics.csv").is_file()
