"""Unit tests of the agent's parts: noise, replay, networks, the update and its target."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from ddpg_cli.agent.ddpg import STATS, build_agent
from ddpg_cli.agent.networks import build_networks
from ddpg_cli.agent.noise import GaussianNoise, OUNoise, make_noise
from ddpg_cli.agent.replay import ReplayBuffer
from ddpg_cli.config import typed
from tests.conftest import ACT, OBS, agent_for, cancelled_by_batch_norm, compose, random_batch


# ---- noise ------------------------------------------------------------------------------
def test_ou_stationary_statistics():
    theta, sigma = 0.15, 0.2
    noise = OUNoise(1, seed=0, theta=theta, sigma=sigma, mu=0.0, dt=1.0)
    for _ in range(1000):  # burn in
        noise.sample()
    xs = np.array([noise.sample()[0] for _ in range(200_000)])
    # x' = (1 - theta) x + sigma eps: var = sigma^2 / (1 - (1 - theta)^2), lag-1 corr = 1 - theta
    var = sigma**2 / (1 - (1 - theta) ** 2)
    assert abs(xs.mean()) < 0.02
    assert xs.var() == pytest.approx(var, rel=0.05)
    corr = np.corrcoef(xs[:-1], xs[1:])[0, 1]
    assert corr == pytest.approx(1 - theta, abs=0.01)


def test_ou_reset_returns_to_mu_and_is_seeded():
    a = OUNoise(3, seed=4, theta=0.15, sigma=0.2, mu=0.5, dt=1.0)
    b = OUNoise(3, seed=4, theta=0.15, sigma=0.2, mu=0.5, dt=1.0)
    xa = [a.sample().copy() for _ in range(10)]
    xb = [b.sample().copy() for _ in range(10)]
    np.testing.assert_array_equal(xa, xb)
    a.reset()
    np.testing.assert_array_equal(a.x, np.full(3, 0.5))


def test_gaussian_and_none_noise():
    g = GaussianNoise(4, seed=0, sigma=0.3)
    xs = np.stack([g.sample() for _ in range(50_000)])
    assert xs.std() == pytest.approx(0.3, rel=0.02)
    none = make_noise(compose(["noise=none"]).noise, 4, seed=0)
    assert not none.sample().any()


# ---- replay -----------------------------------------------------------------------------
def test_buffer_wraps_around_overwriting_oldest():
    buf = ReplayBuffer(5, (2,), 1, seed=0, gamma=0.99)
    for i in range(7):
        buf.add(np.full(2, i), np.array([i]), float(i), np.full(2, i + 1), i == 6)
    assert len(buf) == 5 and buf.pos == 2
    # slots 0 and 1 now hold transitions 5 and 6; slots 2..4 still hold 2..4
    assert buf.reward.tolist() == [5, 6, 2, 3, 4]
    assert buf.next_obs[1].tolist() == [7, 7]
    assert buf.terminated.tolist() == [0, 1, 0, 0, 0]
    batch = buf.sample(1000, torch.device("cpu"))
    assert set(batch["reward"].tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}
    assert batch["obs"].shape == (1000, 2) and batch["obs"].dtype == torch.float32


def test_buffer_samples_only_filled_slots():
    buf = ReplayBuffer(100, (1,), 1, seed=0, gamma=0.99)
    for i in range(3):
        buf.add(np.array([i]), np.array([0.0]), float(i), np.array([i]), False)
    assert set(buf.sample(500, torch.device("cpu"))["reward"].tolist()) == {0.0, 1.0, 2.0}


# ---- networks ---------------------------------------------------------------------------
def test_batch_norm_placement():
    """The paper preset: batch norm on the state input and every layer of the actor, its
    output layer's too (before the tanh), none in the critic (network.bn_scope=actor,
    network.bn_output=true; the text's placement, `all`, is below)."""
    cfg = compose()
    actor, critic = build_networks(cfg.network, (OBS,), ACT)
    kinds = [type(m).__name__ for m in actor.net]
    assert kinds == [
        "BatchNorm1d",
        "Linear",
        "BatchNorm1d",
        "ReLU",
        "Linear",
        "BatchNorm1d",
        "ReLU",
        "Linear",
        "BatchNorm1d",
        "Tanh",
    ]
    assert [type(m).__name__ for m in critic.state_net] == ["Linear", "ReLU"]
    assert not any(isinstance(m, nn.BatchNorm1d) for m in critic.modules())
    # the action enters at the critic's 2nd hidden layer
    assert critic.joint_net[0].in_features == 400 + ACT


@pytest.mark.parametrize(
    "scope, actor_bn, critic_bn",
    [
        ("all", [0, 2, 5, 8], [0, 2]),
        ("actor", [0, 2, 5, 8], []),
        ("critic", [], [0, 2]),
        ("input", [0], [0]),
    ],
)
def test_bn_scope_places_batch_norm(scope, actor_bn, critic_bn):
    """network.bn_scope: which layers of actor.net and critic.state_net are batch norms."""
    actor, critic = build_networks(typed(compose([f"network.bn_scope={scope}"])).network, (OBS,), ACT)
    assert [i for i, m in enumerate(actor.net) if isinstance(m, nn.BatchNorm1d)] == actor_bn
    assert [i for i, m in enumerate(critic.state_net) if isinstance(m, nn.BatchNorm1d)] == critic_bn
    assert not any(isinstance(m, nn.BatchNorm1d) for m in critic.joint_net)


def test_bn_output_puts_batch_norm_before_the_actors_tanh_only_where_the_actor_has_it():
    """network.bn_output: one more batch norm, between the actor's output layer and tanh."""
    actor, critic = build_networks(compose(["network.bn_output=true"]).network, (OBS,), ACT)
    assert [type(m).__name__ for m in actor.net][-3:] == ["Linear", "BatchNorm1d", "Tanh"]
    assert actor.net[-2].num_features == ACT
    assert not any(isinstance(m, nn.BatchNorm1d) for m in critic.modules())
    without, _ = build_networks(compose(["network.bn_output=false"]).network, (OBS,), ACT)
    assert [type(m).__name__ for m in without.net][-3:] == ["ReLU", "Linear", "Tanh"]
    assert len(without.net) == len(actor.net) - 1
    for scope in ("critic", "input"):
        actor, _ = build_networks(
            compose(["network.bn_output=true", f"network.bn_scope={scope}"]).network, (OBS,), ACT
        )
        assert [type(m).__name__ for m in actor.net][-2:] == ["Linear", "Tanh"], scope


def test_no_batch_norm_modules_without_batch_norm():
    cfg = compose(["network.batch_norm=false"])
    for net in build_networks(cfg.network, (OBS,), ACT):
        assert not any(isinstance(m, nn.BatchNorm1d) for m in net.modules())


def test_init_ranges():
    torch.manual_seed(0)
    actor, critic = build_networks(compose().network, (OBS,), ACT)
    linears = [m for m in actor.net if isinstance(m, nn.Linear)]
    linears += [m for m in critic.state_net if isinstance(m, nn.Linear)]
    linears += [m for m in critic.joint_net if isinstance(m, nn.Linear)]
    finals = {id(linears[2]), id(linears[-1])}
    for layer in linears:
        bound = 3e-3 if id(layer) in finals else 1 / math.sqrt(layer.in_features)
        for p in (layer.weight, layer.bias):
            assert p.abs().max() <= bound
            if p.numel() >= 50:  # drawn across the whole range, not a smaller one
                assert p.abs().max() > 0.8 * bound


def test_actor_output_in_unit_box():
    agent = agent_for()
    out = agent.act(np.random.default_rng(0).normal(size=OBS).astype(np.float32) * 100)
    assert out.shape == (ACT,) and np.all(np.abs(out) <= 1)


# ---- the update -------------------------------------------------------------------------
def test_bellman_target_stops_at_termination_only():
    agent = agent_for("network.batch_norm=false", "agent.update=autograd")
    b = random_batch()
    y = agent.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    with torch.no_grad():
        next_q = agent.critic_target(b["next_obs"], agent.actor_target(b["next_obs"]))
    term = b["terminated"].bool()
    torch.testing.assert_close(y[term], b["reward"][term])
    torch.testing.assert_close(y[~term], b["reward"][~term] + 0.99 * next_q[~term])


@pytest.mark.parametrize("update", ["fused", "autograd"])
def test_soft_update_is_polyak_average(update):
    """After an update each target is tau * (the online net after its step) + (1 - tau) *
    the target before."""
    agent = agent_for("agent.tau=0.1", f"agent.update={update}")
    pairs = (("critic_target", "critic"), ("actor_target", "actor"))
    before = {t: [p.clone() for p in getattr(agent, t).parameters()] for t, _ in pairs}
    agent.update(random_batch())
    for target, online in pairs:
        for old, new, now in zip(
            before[target],
            getattr(agent, target).parameters(),
            getattr(agent, online).parameters(),
            strict=True,
        ):
            torch.testing.assert_close(new, 0.1 * now + 0.9 * old)


@pytest.mark.parametrize(
    "update", ["fused", "autograd", pytest.param("compiled", marks=pytest.mark.thorough)]
)
def test_update_matches_plain_reference(update):
    """The agent's update computes the paper's losses: compare with a hand-written one."""
    agent = agent_for("network.batch_norm=false", "agent.critic_weight_decay=0", f"agent.update={update}")
    ref = agent_for("network.batch_norm=false", "agent.critic_weight_decay=0")
    b = random_batch()
    stats = dict(zip(STATS, agent.update(b)[0], strict=True))
    with torch.no_grad():
        y = b["reward"] + 0.99 * (1 - b["terminated"]) * ref.critic_target(
            b["next_obs"], ref.actor_target(b["next_obs"])
        )
    critic_loss = ((ref.critic(b["obs"], b["action"]) - y) ** 2).mean()
    torch.testing.assert_close(stats["critic_loss"], critic_loss.detach())
    opt = torch.optim.Adam(ref.critic.parameters(), lr=1e-3)
    opt.zero_grad()
    critic_loss.backward()
    opt.step()
    for p, q in zip(agent.critic.parameters(), ref.critic.parameters(), strict=True):
        torch.testing.assert_close(p, q, atol=1e-6, rtol=1e-5)
    actor_loss = -ref.critic(b["obs"], ref.actor(b["obs"])).mean()
    torch.testing.assert_close(stats["actor_loss"], actor_loss.detach(), atol=1e-6, rtol=1e-5)
    aopt = torch.optim.Adam(ref.actor.parameters(), lr=1e-4)
    aopt.zero_grad()
    actor_loss.backward()
    aopt.step()
    for p, q in zip(agent.actor.parameters(), ref.actor.parameters(), strict=True):
        torch.testing.assert_close(p, q, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize(
    "overrides",
    [
        [],  # the paper preset: the one of these make test-fast runs
        *(
            pytest.param(o, marks=pytest.mark.thorough)
            for o in (
                ["network.batch_norm=false"],
                ["variant=dpg"],
                ["variant=dpg_bn"],
                ["agent.updates_per_step=2", "network.hidden_sizes=[64,48,32]"],
                ["agent.critic_weight_decay_scope=all"],
                ["agent.critic_weight_decay_scope=weights", "network.batch_norm=false"],
                ["agent.critic_weight_decay_scope=hidden_weights", "variant=dpg_bn"],
                ["agent.reward_scale=0.1", "network.bn_scope=all"],
                ["agent.critic_weight_decay=0"],
                ["agent.bootstrap_bn=eval"],
                ["agent.bootstrap_bn=eval", "variant=dpg_bn"],
                ["network.bn_momentum=0.001", "network.bn_eps=0.001"],
                ["network.bn_scope=input"],
                ["network.bn_scope=critic"],
                ["network.bn_output=true"],
                ["network.bn_output=true", "variant=dpg_bn"],
            )
        ),
    ],
)
def test_fused_update_equals_autograd_update(overrides):
    # Without target networks and bootstrapping in eval mode, the critic's target moves with
    # the critic, and float32's rounding grows: the two agree to 1.2e-7 after 20 updates and
    # then part to 6e-6 by 30 on the AMD EPYC (2e-6 passed on an Intel Xeon). In float64 they
    # agree to 2e-19 there: this case is compared in float64, where the maths, not the
    # rounding, has to agree.
    exact = overrides == ["agent.bootstrap_bn=eval", "variant=dpg_bn"]
    before = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64 if exact else torch.float32)
    try:
        compare_fused_with_autograd(overrides, atol=1e-12 if exact else 2e-6)
    finally:
        torch.set_default_dtype(before)


def compare_fused_with_autograd(overrides: list[str], atol: float) -> None:
    """agent.update=fused computes what the autograd + torch.optim update computes.

    30 updates on random batches from the same initial networks; every parameter, batch-norm
    buffer, target and Adam moment agrees to 2e-6 absolute (float32 rounding: the fused
    update sums the critic's second layer in another order), and the returned losses and TD
    errors to 3e-6 (the case that float32 cannot hold to that is compared in float64, above).
    Left out: biases whose gradient is zero in exact arithmetic (a constant shift that the
    next batch norm removes) and which no decay moves; Adam turns their rounding-level
    gradients into steps of up to lr, different in each implementation. The reward_scale case
    keeps batch norm in the critic too: without it the tenfold smaller critic gradients
    leave 2.6e-6 of float32 rounding in the actor after 30 updates (in float64 the two
    updates agree to 1e-19).
    """
    fused = agent_for(*overrides, "agent.update=fused")
    plain = agent_for(*overrides, "agent.update=autograd")
    assert (fused.update_kind, plain.update_kind) == ("fused", "autograd")
    for i in range(30):
        b = {k: v.to(torch.get_default_dtype()) for k, v in random_batch(seed=i).items()}
        b["terminated"][:5] = 1.0
        # the stats and the TD errors
        torch.testing.assert_close(fused.update(b), plain.update(b), atol=1.5 * atol, rtol=1e-5)
    decays_all = plain.updater.s.decay_scope == "all" and plain.cfg.critic_weight_decay > 0
    for name, module in plain.modules().items():
        other = fused.modules()[name].state_dict()
        skip = set() if name == "critic" and decays_all else cancelled_by_batch_norm(module)
        for key, value in module.state_dict().items():
            if key in skip:
                continue
            torch.testing.assert_close(other[key], value, atol=atol, rtol=0, msg=f"{name}.{key}")
    for opt_name in ("actor_opt", "critic_opt"):
        # one saved form: per parameter, in parameter order, whichever update wrote it
        state = getattr(plain, opt_name).state_dict()
        moments = getattr(fused, opt_name).state_dict()
        assert float(moments["step"]) == float(state["step"]) == 30
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(moments[key], state[key], atol=1e-7, rtol=1e-4)


@pytest.mark.parametrize(
    "scope, expect",
    [
        ("all", lambda name: True),
        ("weights", lambda name: name.endswith("weight") and not _is_bn(name)),
        (
            "hidden_weights",
            lambda name: name.endswith("weight") and not _is_bn(name) and not name.startswith("joint_net.2"),
        ),
    ],
)
def test_decay_scope_shrinks_exactly_the_chosen_parameters(scope, expect):
    """One update whose TD error is exactly zero: the critic's loss gives no gradient, so
    only the L2 decay moves a critic parameter, and it moves the chosen ones toward zero."""
    agent = agent_for(
        f"agent.critic_weight_decay_scope={scope}", "agent.update=autograd", "network.bn_scope=all"
    )
    b = random_batch()
    b["terminated"][:] = 1.0  # y = r exactly
    with torch.no_grad():
        b["reward"] = agent.critic(b["obs"], b["action"]).clone()  # train mode, as the update
    before = {n: p.detach().clone() for n, p in agent.critic.named_parameters()}
    _, td_error = agent.update(b)
    assert float(td_error.abs().max()) == 0.0
    for name, p in agent.critic.named_parameters():
        moved = p.detach() - before[name]
        if expect(name):  # toward zero; a zero (a batch norm's initial shift) stays
            assert (moved * before[name].sign() < 0)[before[name] != 0].all(), f"{name}"
            assert (moved[before[name] == 0] == 0).all()
        else:
            assert torch.equal(p.detach(), before[name]), f"{name} changed"


def _is_bn(name: str) -> bool:
    # the critic with batch norm: state_net = BN(obs), Linear, BN, ReLU
    return name.startswith(("state_net.0.", "state_net.2."))


def test_decay_scope_is_range_checked():
    from ddpg_cli.cli import check_composes
    from ddpg_cli.errors import UserError
    from ddpg_cli.runtime import validate_train

    # a kind: refused as the config composes, naming the choices
    with pytest.raises(
        UserError, match=r"scope=biases .*expected one of \[all, weights, hidden_weights, conv_weights\]"
    ):
        check_composes("train", ["agent.critic_weight_decay_scope=biases"])
    with pytest.raises(UserError, match="reward_scale"):
        validate_train(compose(["agent.reward_scale=0"]))


def test_reward_scale_scales_the_bellman_target():
    b = random_batch()
    plain = agent_for("agent.update=autograd")
    scaled = agent_for("agent.reward_scale=0.1", "agent.update=autograd")
    y1 = plain.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    y2 = scaled.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    torch.testing.assert_close(y2 - y1, (0.1 - 1.0) * b["reward"])


def test_fused_act_equals_the_actor_in_eval_mode():
    agent = agent_for("agent.update=fused")
    agent.update(random_batch())  # running statistics away from their initial values
    obs = np.random.default_rng(0).standard_normal(OBS).astype(np.float32)
    agent.actor.eval()
    with torch.no_grad():
        expect = agent.actor(torch.from_numpy(obs).unsqueeze(0)).squeeze(0).numpy()
    agent.actor.train()
    np.testing.assert_allclose(agent.act(obs), expect, atol=1e-6)


def test_no_target_networks_bootstraps_from_online_nets():
    agent = agent_for("variant=dpg", "agent.update=autograd")
    assert not hasattr(agent, "actor_target") and not hasattr(agent, "critic_target")
    assert set(agent.modules()) == {"actor", "critic"}
    b = random_batch()
    y = agent.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    with torch.no_grad():
        expect = b["reward"] + 0.99 * (1 - b["terminated"]) * agent.critic(
            b["next_obs"], agent.actor(b["next_obs"])
        )
    torch.testing.assert_close(y, expect)
    agent.update(b)  # runs without any soft update


@pytest.mark.parametrize("update", ["autograd", "fused"])
def test_update_leaves_no_gradient_on_the_critic_from_the_actor_loss(update):
    """After an update the critic's gradients are exactly those of its own loss (at the
    parameters before its step): the actor's loss, computed through the critic, added none."""
    import copy

    # no decay: the fused update adds a scoped decay into the gradient buffer, torch.optim
    # inside its step; either way the loss's own gradient is what is compared here
    agent = agent_for(f"agent.update={update}", "agent.critic_weight_decay=0")
    ref = copy.deepcopy(agent.critic)
    ref_actor_t, ref_critic_t = copy.deepcopy(agent.actor_target), copy.deepcopy(agent.critic_target)
    b = random_batch()
    agent.update(b)
    with torch.no_grad():
        y = b["reward"] + 0.99 * (1 - b["terminated"]) * ref_critic_t(
            b["next_obs"], ref_actor_t(b["next_obs"])
        )
    loss = ((ref(b["obs"], b["action"]) - y) ** 2).mean()
    grads = torch.autograd.grad(loss, list(ref.parameters()))
    for (name, p), g in zip(agent.critic.named_parameters(), grads, strict=True):
        torch.testing.assert_close(p.grad, g, atol=1e-6, rtol=1e-4, msg=name)


@pytest.mark.parametrize(
    "variant,has_bn,has_targets",
    [("dpg", False, False), ("dpg_bn", True, False), ("target", False, True), ("target_bn", True, True)],
)
def test_each_variant_builds_a_different_agent(variant, has_bn, has_targets):
    agent = agent_for(f"variant={variant}")
    mods = [m for net in agent.modules().values() for m in net.modules()]
    assert any(isinstance(m, nn.BatchNorm1d) for m in mods) is has_bn
    assert hasattr(agent, "critic_target") is has_targets
    assert ("actor_target" in agent.state_dict()) is has_targets


# ---- agent.update: which implementation ---------------------------------------------------
def test_agent_update_names_the_implementation_and_refuses_what_cannot_run():
    from ddpg_cli.cli import check_composes
    from ddpg_cli.config import load_train_config, to_dict
    from ddpg_cli.errors import UserError
    from ddpg_cli.runtime import validate_train

    assert agent_for().update_kind == "fused"  # the default for MLP networks
    assert validate_train(compose(["variant=pixels"])).agent.update == "autograd"  # what pixels set
    with pytest.raises(UserError, match="agent.update=fused is written for MLP networks"):
        validate_train(compose(["variant=pixels", "agent.update=fused"]))
    with pytest.raises(UserError, match=r"expected one of \[autograd, fused, compiled\]"):
        check_composes("train", ["agent.update=jit"])
    # configs from before agent.update (checkpoints, runs being resumed) name it the old way
    old = to_dict(compose(["env=pendulum"]))
    del old["agent"]["update"]
    for legacy, net, expect in (
        ({"fused": False}, "mlp", "autograd"),
        ({"fused": True, "compile": True}, "mlp", "compiled"),
        ({"fused": True}, "conv", "autograd"),
        ({}, "mlp", "fused"),
    ):
        stored = {**old, "agent": {**old["agent"], **legacy}, "network": {**old["network"], "kind": net}}
        assert load_train_config(stored).agent.update == expect


@pytest.mark.parametrize("first, then", [("fused", "autograd"), ("autograd", "fused")])
def test_optimiser_state_written_by_one_update_continues_in_the_other(first, then):
    """The saved Adam state has one form: a run can continue under the other implementation
    and take the same steps."""
    a = agent_for(f"agent.update={first}", "network.batch_norm=false")
    for i in range(5):
        a.update(random_batch(seed=i))
    state = a.state_dict()
    b = agent_for(f"agent.update={then}", "network.batch_norm=false")
    b.load_state_dict(state)
    c = agent_for(f"agent.update={first}", "network.batch_norm=false")
    c.load_state_dict(state)
    for i in range(5, 10):
        torch.testing.assert_close(
            b.update(random_batch(seed=i)), c.update(random_batch(seed=i)), atol=2e-6, rtol=1e-5
        )
    for name, module in c.modules().items():
        for (key, p), q in zip(
            module.state_dict().items(), b.modules()[name].state_dict().values(), strict=True
        ):
            torch.testing.assert_close(q, p, atol=2e-6, rtol=0, msg=f"{name}.{key}")


# ---- batch norm's readings (network.bn_momentum, network.bn_eps, agent.bootstrap_bn) ----
def test_bn_momentum_and_eps_reach_every_batch_norm_layer():
    agent = agent_for("network.bn_momentum=0.001", "network.bn_eps=0.001", "network.bn_scope=all")
    nets = (agent.actor, agent.critic)
    layers = [m for net in nets for m in net.modules() if isinstance(m, nn.BatchNorm1d)]
    assert len(layers) == 6  # actor: input, 2 hidden, output; critic: input + its layer before the action
    assert {(m.momentum, m.eps) for m in layers} == {(0.001, 0.001)}
    before = agent.actor.net[0].running_mean.clone()
    batch = random_batch()
    agent.update(batch)
    # one train-mode pass of the actor moves its input statistics by momentum * (batch mean - running)
    expect = before + 0.001 * (batch["obs"].mean(0) - before)
    torch.testing.assert_close(agent.actor.net[0].running_mean, expect)


@pytest.mark.parametrize(
    "key, bad", [("network.bn_momentum", 0), ("network.bn_momentum", 1.5), ("network.bn_eps", 0)]
)
def test_bn_keys_are_range_checked(key, bad):
    from ddpg_cli.config import typed
    from ddpg_cli.errors import UserError

    with pytest.raises(UserError, match=key.replace(".", r"\.")):
        typed(compose([f"{key}={bad}"]))


@pytest.mark.parametrize("update", ["autograd", "fused"])
def test_bootstrap_bn_eval_uses_running_statistics_that_follow_by_the_soft_update(update):
    """bootstrap_bn=eval: the target computation leaves the targets' statistics alone (train
    mode would move them), and the soft update moves them tau of the way to the online ones;
    the Bellman target equals Q'(s', mu'(s')) of the targets in eval mode."""
    agent = agent_for("agent.tau=0.1", "agent.bootstrap_bn=eval", f"agent.update={update}")
    with torch.no_grad():  # give the online nets statistics of their own
        for i in range(3):
            agent.actor(random_batch(seed=10 + i)["obs"] * 3 + 1)
    stats = [m for m in agent.actor_target.modules() if isinstance(m, nn.BatchNorm1d)]
    online = [m for m in agent.actor.modules() if isinstance(m, nn.BatchNorm1d)]
    before = [(m.running_mean.clone(), m.running_var.clone()) for m in stats]
    b = random_batch()
    agent.actor_target.eval()
    agent.critic_target.eval()
    with torch.no_grad():
        want = b["reward"] + 0.99 * (1 - b["terminated"]) * agent.critic_target(
            b["next_obs"], agent.actor_target(b["next_obs"])
        )
    agent.actor_target.train()
    agent.critic_target.train()
    critic_before = [p.clone() for p in agent.critic.parameters()]
    td = agent.update(b)[1]
    with torch.no_grad():  # the TD error is Q(s, a) before the step, minus y
        names = [n for n, _ in agent.critic.named_parameters()]
        old = dict(zip(names, critic_before, strict=True))
        agent_q = torch.func.functional_call(agent.critic, old, (b["obs"], b["action"]))
    # Q(s, a) in train mode normalises with the batch's statistics, whatever the running ones
    torch.testing.assert_close(td, agent_q - want, atol=2e-6, rtol=1e-5)
    for m, o, (mean, var) in zip(stats, online, before, strict=True):
        torch.testing.assert_close(m.running_mean, mean + 0.1 * (o.running_mean - mean))
        torch.testing.assert_close(m.running_var, var + 0.1 * (o.running_var - var))


def test_critic_action_layer_1_takes_the_action_at_the_input():
    """network.critic_action_layer=1: the critic's first layer sees state and action (its
    state_net is only the input batch norm, if any); 2, the paper's, adds it after layer 1."""
    two = build_networks(typed(compose(["network.batch_norm=false"])).network, (OBS,), ACT)[1]
    one = build_networks(
        typed(compose(["network.batch_norm=false", "network.critic_action_layer=1"])).network, (OBS,), ACT
    )[1]
    assert len(two.state_net) == 2 and two.joint_net[0].in_features == 400 + ACT
    assert len(one.state_net) == 0 and one.joint_net[0].in_features == OBS + ACT
    assert [m.out_features for m in one.joint_net if isinstance(m, nn.Linear)] == [400, 300, 1]
    x, a = torch.randn(4, OBS), torch.rand(4, ACT)
    assert one(x, a).shape == (4,)
    assert one(x, a).ne(one(x, -a)).all()  # the action reaches Q


@pytest.mark.parametrize("update", ["fused", "autograd"])
def test_targets_start_as_copies_and_each_optimiser_steps_at_its_own_rate(update):
    """The targets are copies of the online networks (equal values, their own storage), and
    Adam's first step moves each parameter by its network's rate (m/sqrt(v) is the sign of
    the gradient): agent.actor_lr for the actor, agent.critic_lr for the critic."""
    rates = {"actor": 3e-3, "critic": 2e-2}
    cfg = typed(
        compose(
            ["env=pendulum", f"agent.update={update}", "agent.critic_weight_decay=0"]
            + [f"agent.{name}_lr={lr}" for name, lr in rates.items()]
        )
    )
    agent = build_agent(cfg, (3,), 1, torch.device("cpu"))
    modules = agent.modules()
    for name in rates:
        online, target = modules[name].state_dict(), modules[f"{name}_target"].state_dict()
        for key, value in online.items():
            assert torch.equal(value, target[key]) and value.data_ptr() != target[key].data_ptr(), key
    before = {name: [p.detach().clone() for p in modules[name].parameters()] for name in rates}
    g = torch.Generator().manual_seed(0)
    batch = {
        "obs": torch.randn(64, 3, generator=g),
        "action": torch.rand(64, 1, generator=g) * 2 - 1,
        "reward": torch.randn(64, generator=g),
        "next_obs": torch.randn(64, 3, generator=g),
        "terminated": torch.zeros(64),
        "discount": torch.full((64,), 0.99),
    }
    agent.update(batch)
    for name, lr in rates.items():
        moved = [
            (p.detach() - q).abs().max()
            for p, q in zip(modules[name].parameters(), before[name], strict=True)
        ]
        assert float(max(moved)) == pytest.approx(lr, rel=1e-3), name


def test_conv_weights_decays_a_conv_critics_kernels_and_nothing_else():
    """Issue 39's scope for pixel critics: the conv kernels only, none of the fully connected
    layers (which see the action); refused for a critic without conv layers."""
    from torch import nn

    from ddpg_cli.agent.networks import decayed
    from ddpg_cli.errors import UserError
    from ddpg_cli.runtime import validate_train

    cfg = compose(["variant=pixels", "agent.critic_weight_decay_scope=conv_weights"])
    _, critic = build_networks(validate_train(cfg).network, (9, 64, 64), ACT)
    kernels = {id(m.weight) for m in critic.modules() if isinstance(m, nn.Conv2d)}
    flags = decayed(critic, "conv_weights")
    assert len(kernels) == 3 and sum(flags) == 3
    assert all(f == (id(p) in kernels) for p, f in zip(critic.parameters(), flags, strict=True))
    with pytest.raises(UserError, match="conv_weights decays conv kernels: it needs network.kind=conv"):
        validate_train(compose(["agent.critic_weight_decay_scope=conv_weights"]))


# ---- network.actor_encoder=critic: the actor on the critic's conv features ---------------------
PIXEL_SHAPE = (9, 32, 32)


def pixel_agent(*overrides: str, seed: int = 0):
    from ddpg_cli.agent.ddpg import DDPG

    cfg = typed(compose(["variant=pixels", "network.bn_output=true", *overrides]))
    torch.manual_seed(seed)
    return DDPG(cfg.agent, cfg.network, PIXEL_SHAPE, ACT, torch.device("cpu"))


def pixel_batch(seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    frames = lambda: torch.randint(0, 256, (16, *PIXEL_SHAPE), dtype=torch.uint8, generator=g)  # noqa: E731
    return {
        "obs": frames(),
        "action": torch.rand(16, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(16, generator=g),
        "next_obs": frames(),
        "terminated": (torch.rand(16, generator=g) < 0.3).float(),
    }


def test_actor_encoder_critic_reads_the_critics_encoder_and_its_target_the_targets():
    """The actor owns only its fully connected layers: the encoder is the critic's (one set of
    parameters, in the critic's optimiser and checkpoint entry), the target actor reads the
    target critic's, which follows the critic's by the soft update; acting goes through it."""
    from ddpg_cli.agent.networks import CriticFeatureActor
    from ddpg_cli.agent.update import CriticFeatureUpdate
    from ddpg_cli.errors import UserError
    from ddpg_cli.runtime import validate_train

    agent = pixel_agent("network.actor_encoder=critic", "agent.tau=0.1")
    assert isinstance(agent.actor, CriticFeatureActor) and isinstance(agent.updater, CriticFeatureUpdate)
    assert agent.actor.encoder is agent.critic.encoder
    assert agent.actor_target.encoder is agent.critic_target.encoder
    assert agent.critic_target.encoder is not agent.critic.encoder
    encoder = {id(p) for p in agent.critic.encoder.parameters()}
    assert not encoder & {id(p) for p in agent.actor.parameters()}
    assert not any(k.startswith("encoder") for k in agent.state_dict()["actor"])
    agent.update(pixel_batch(0))  # a first update: the target encoder starts as a copy
    old = [p.clone() for p in agent.critic_target.encoder.parameters()]
    agent.update(pixel_batch(1))
    for was, new, now in zip(
        old, agent.critic_target.encoder.parameters(), agent.critic.encoder.parameters(), strict=True
    ):
        torch.testing.assert_close(new, 0.1 * now + 0.9 * was)
        assert not torch.equal(new, was)
    obs = pixel_batch(2)["obs"][0]
    agent.actor.eval()
    with torch.no_grad():
        expect = agent.actor.head(agent.critic.encoder(agent._prep(obs.unsqueeze(0))))[0]
    agent.actor.train()
    torch.testing.assert_close(torch.as_tensor(agent.act(obs.numpy())), expect)
    with pytest.raises(UserError, match="agent.critics=2 has several"):
        pixel_agent("network.actor_encoder=critic", "agent.critics=2")
    with pytest.raises(UserError, match="actor_encoder=critic shares a conv critic's encoder"):
        validate_train(compose(["network.actor_encoder=critic"]))


@pytest.mark.parametrize("penalty", [0.0, 0.1])
def test_critic_feature_update_is_the_autograd_update_on_features_from_before_the_critic_step(penalty):
    """CriticFeatureUpdate runs each encoder once an update; what it computes is the plain
    autograd update of the same networks, with the actor's step reading the encoder as it
    was before the critic's step (DrQ-v2's order): checked over 5 updates, the critic's
    decay and batch norm in the actor on, no target networks (the targets would move with
    the encoder after its step)."""
    from ddpg_cli.agent.update import AutogradUpdate, Nets, Settings, batch_args

    over = (
        "network.actor_encoder=critic",
        "agent.target_networks=false",
        f"agent.actor_pre_tanh_penalty={penalty}",
    )
    agent, ref = pixel_agent(*over), pixel_agent(*over)
    ref.updater = AutogradUpdate(Nets(ref.actor, ref.critic), Settings.of(ref.cfg), torch.device("cpu"))
    encoder = ref.critic.encoder
    for i in range(5):
        b = pixel_batch(i)
        stats, td = agent.update(b)
        prepared = {**b, "obs": ref._prep(b["obs"]), "next_obs": ref._prep(b["next_obs"])}
        before = {k: v.clone() for k, v in encoder.state_dict().items()}
        ref_td = ref.updater.critic_step(*batch_args(prepared))
        after = {k: v.clone() for k, v in encoder.state_dict().items()}
        encoder.load_state_dict(before)
        ref.updater.actor_step(prepared["obs"])
        encoder.load_state_dict(after)
        torch.testing.assert_close(td, ref_td)
        torch.testing.assert_close(stats, ref.updater._stats)
    for name in ("actor", "critic"):
        for (key, p), q in zip(
            getattr(agent, name).named_parameters(), getattr(ref, name).parameters(), strict=True
        ):
            torch.testing.assert_close(p, q, atol=1e-6, rtol=1e-5, msg=f"{name}.{key}")
    assert not torch.equal(agent.actor.head[0].weight, pixel_agent(*over).actor.head[0].weight)


def test_an_actor_on_the_critics_encoder_is_restored_whole_from_a_checkpoint_for_acting():
    """`ddpg eval` loads the actor alone (actor_only): for this actor that includes the
    critic's encoder, or it would act through a freshly initialised one."""
    trained = pixel_agent("network.actor_encoder=critic")
    for i in range(3):
        trained.update(pixel_batch(i))
    fresh = pixel_agent("network.actor_encoder=critic", seed=1)
    obs = pixel_batch(9)["obs"][0].numpy()
    assert not np.allclose(fresh.act(obs), trained.act(obs))
    fresh.load_state_dict(trained.state_dict(), actor_only=True)
    np.testing.assert_array_equal(fresh.act(obs), trained.act(obs))


def test_batch_renorm_is_its_definition_in_training_and_batch_norm_in_eval():
    """One training pass of network.batch_renorm's layer against Ioffe's formulas by hand:
    y = w ((x - m_B) / s_B r + d) + b with r = clip(s_B / s, 1/3, 3), d = clip((m_B - m) / s,
    -5, 5) from the running statistics before the pass, r and d without gradient; plain
    batch norm during the warm-up; the running statistics as batch norm's; eval mode as
    batch norm's."""
    from ddpg_cli.agent.networks import BatchRenorm1d

    torch.manual_seed(0)
    layer = BatchRenorm1d(3, warmup=1, momentum=0.2, eps=1e-3)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([1.5, -0.5, 2.0]))
        layer.bias.copy_(torch.tensor([0.1, 0.2, -0.3]))
    x = torch.randn(16, 3) * torch.tensor([0.5, 4.0, 1.0]) + torch.tensor([3.0, -1.0, 0.0])
    plain = torch.nn.BatchNorm1d(3, momentum=0.2, eps=1e-3)
    plain.load_state_dict(layer.state_dict())
    torch.testing.assert_close(layer(x), plain(x))  # the warm-up pass: batch norm itself
    torch.testing.assert_close(layer.running_var, plain.running_var)
    m, v = layer.running_mean.clone(), layer.running_var.clone()
    x = torch.randn(16, 3) * torch.tensor([2.0, 0.1, 1.0]) + torch.tensor([-2.0, 5.0, 0.0])
    x.requires_grad_(True)
    y = layer(x)
    mb, sb = x.mean(0), torch.sqrt(x.var(0, unbiased=False) + 1e-3)
    s = torch.sqrt(v + 1e-3)
    r = (sb / s).clamp(1 / 3, 3).detach()
    d = ((mb - m) / s).clamp(-5, 5).detach()
    assert (r == 3).any() or (r == 1 / 3).any() or (d.abs() == 5).any()  # a clip is exercised
    want = layer.weight * ((x - mb) / sb * r + d) + layer.bias
    torch.testing.assert_close(y, want)
    g = torch.randn(16, 3)
    (grad,) = torch.autograd.grad(y, x, g, retain_graph=True)
    (grad_want,) = torch.autograd.grad(want, x, g)
    torch.testing.assert_close(grad, grad_want)
    torch.testing.assert_close(layer.running_mean, m + 0.2 * (mb.detach() - m))
    torch.testing.assert_close(layer.running_var, v + 0.2 * (x.detach().var(0, unbiased=True) - v))
    layer.eval()
    plain.load_state_dict(layer.state_dict())
    plain.eval()
    torch.testing.assert_close(layer(x), plain(x))


def test_network_batch_renorm_replaces_every_batch_norm_layer_and_trains():
    from ddpg_cli.agent.networks import BatchRenorm1d
    from ddpg_cli.errors import UserError

    agent = agent_for(
        "variant=dpg_bn", "network.bn_scope=all", "network.batch_renorm=true", "agent.update=autograd"
    )
    for net in (agent.actor, agent.critic):
        norms = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm1d)]
        assert norms and all(type(m) is BatchRenorm1d for m in norms)
    before = [p.clone() for p in agent.critic.parameters()]
    agent.update(random_batch())
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.critic.parameters(), strict=True))
    with pytest.raises(UserError, match="network.batch_renorm runs in agent.update=autograd"):
        agent_for("variant=dpg_bn", "network.batch_renorm=true", "agent.update=fused")


def test_weight_norm_keeps_the_rows_batch_norm_follows_at_unit_length_and_changes_no_output():
    """network.weight_norm: after each critic step every row of each matrix that batch norm
    follows has length 1, the other layers are left as Adam moved them; scaling such rows
    leaves the critic's training-mode output as it was (the reason only their direction
    matters), and the rows are unit from the start."""
    from ddpg_cli.agent.networks import project_rows_, scale_invariant_rows
    from ddpg_cli.errors import UserError

    args = ["variant=dpg_bn", "network.bn_scope=all", "network.critic_bn_every_layer=true"]
    agent = agent_for(*args, "network.weight_norm=true", "agent.update=autograd")
    rows = scale_invariant_rows(agent.critic)
    linears = [m.weight for m in agent.critic.modules() if isinstance(m, torch.nn.Linear)]
    assert len(rows) == len(linears) - 1  # every hidden layer is followed by batch norm; not the output
    for w in rows:
        torch.testing.assert_close(w.norm(dim=1), torch.ones(w.shape[0]))
    last = linears[-1].detach().clone()
    for i in range(3):
        agent.update(random_batch(seed=i))
    for w in rows:
        torch.testing.assert_close(w.norm(dim=1), torch.ones(w.shape[0]))
    assert not torch.equal(linears[-1], last)  # the output layer learns freely
    b = random_batch(seed=9)
    before = agent.critic(b["obs"], b["action"])
    with torch.no_grad():
        for w in rows:
            w.mul_(torch.rand(w.shape[0], 1) * 5 + 0.2)
    torch.testing.assert_close(agent.critic(b["obs"], b["action"]), before, atol=2e-4, rtol=1e-4)
    project_rows_(rows)
    with pytest.raises(UserError, match="needs batch norm in the critic"):
        agent_for("variant=target", "network.weight_norm=true", "agent.update=autograd")


def test_weight_norm_output_keeps_each_critics_output_rows_at_unit_length_too():
    """network.weight_norm_output (XQC's norm_network projects the last layer too): with two
    categorical critics, every output row (one a logit) of each has length 1 from the start
    and after each step, and each bias learns freely; without it the output rows drift."""
    from ddpg_cli.agent.networks import output_rows
    from ddpg_cli.errors import UserError

    args = ["variant=dpg_bn", "network.bn_scope=all", "network.critic_bn_every_layer=true"]
    args += ["agent.critics=2", "network.critic_bins=11", "agent.update=autograd", "network.weight_norm=true"]
    for output in (True, False):
        agent = agent_for(*args, f"network.weight_norm_output={str(output).lower()}")
        rows = output_rows(agent.critic)
        assert len(rows) == 2 and rows[0].shape[0] == 11
        at_start = all(torch.allclose(w.norm(dim=1), torch.ones(w.shape[0])) for w in rows)
        assert at_start is output  # the target critic is copied from these
        biases = [
            c.joint_net[-1].bias.detach().clone() for c in agent.critic.modules() if hasattr(c, "joint_net")
        ]
        for i in range(3):
            agent.update(random_batch(seed=i))
        unit = all(torch.allclose(w.norm(dim=1), torch.ones(w.shape[0])) for w in rows)
        assert unit is output
        after = [c.joint_net[-1].bias for c in agent.critic.modules() if hasattr(c, "joint_net")]
        assert all(not torch.equal(a, b) for a, b in zip(biases, after, strict=True))
    with pytest.raises(UserError, match="weight_norm_output=true needs network.weight_norm=true"):
        agent_for("variant=dpg_bn", "network.weight_norm_output=true")


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_actor_critic_bn_says_which_statistics_the_critic_reads_in_the_actors_loss(mode):
    """agent.actor_critic_bn: the actor's step is one Adam step down -Q(s, mu(s)) with the
    critic in that batch-norm mode (eval: its running statistics, as CrossQ's and XQC's code
    read the critic for the actor), and with eval it leaves the running statistics as the
    critic's own step left them; train folds the batch of (s, mu(s)) into them."""
    import copy

    from ddpg_cli.agent.networks import bn_statistics

    args = [
        "variant=dpg_bn",
        "network.bn_scope=critic",
        "agent.update=autograd",
        "network.hidden_sizes=[32,32]",
    ]
    agent = agent_for(*args, f"agent.actor_critic_bn={mode}")
    updater, seen = agent.updater, {}
    actor_step = updater.actor_step

    def snapshot(obs):
        seen["actor"], seen["critic"] = copy.deepcopy(agent.actor), copy.deepcopy(agent.critic)
        seen["stats"] = [t.clone() for t in bn_statistics([agent.critic])]
        return actor_step(obs)

    updater.actor_step = snapshot
    updater._actor_step = snapshot
    b = random_batch(seed=3)
    agent.update(b)
    actor, critic = seen["actor"], seen["critic"]
    critic.train(mode == "train")
    opt = torch.optim.Adam(actor.parameters(), lr=agent.cfg.actor_lr)
    (-critic(b["obs"], actor(b["obs"])).mean()).backward()
    opt.step()
    for want, got in zip(actor.parameters(), agent.actor.parameters(), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    after = bn_statistics([agent.critic])
    kept = all(torch.equal(a, b) for a, b in zip(seen["stats"], after, strict=True))
    assert kept is (mode == "eval") and agent.critic.training
    if mode == "eval":
        with pytest.raises(Exception, match="actor_critic_bn=eval"):
            agent_for("variant=dpg_bn", "agent.actor_critic_bn=eval", "agent.update=fused")


def test_critic_bn_every_layer_puts_batch_norm_after_every_hidden_layer_of_the_critic():
    def norms(*args):
        agent = agent_for("variant=dpg_bn", "network.bn_scope=all", "network.hidden_sizes=[8,8,8]", *args)
        return sum(isinstance(m, torch.nn.BatchNorm1d) for m in agent.critic.modules())

    assert norms() == 2  # the state input and the first layer, before the action joins
    assert norms("network.critic_bn_every_layer=true") == 4  # and each layer after it
