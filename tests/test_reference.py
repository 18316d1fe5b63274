"""Every update implementation against tests/reference.py, the update written once more from
the papers' equations and sharing no code with ddpg_cli: tens of updates from the same
networks and batches, every parameter of every network and target compared."""

from __future__ import annotations

import pytest
import torch

from ddpg_cli.config import typed
from tests.conftest import ACT, OBS, agent_for, cancelled_by_batch_norm, compose, random_batch
from tests.reference import Reference

UPDATES = 24


def reference_for(agent, overrides) -> Reference:
    a = typed(compose(list(overrides))).agent
    return Reference(
        agent.actor,
        agent.critic,
        agent.actor_target if agent.target_networks else None,
        agent.critic_target if agent.target_networks else None,
        gamma=a.gamma,
        tau=a.tau,
        actor_lr=a.actor_lr,
        critic_lr=a.critic_lr,
        weight_decay=a.critic_weight_decay,
        decay_scope=str(a.critic_weight_decay_scope),
        reward_scale=a.reward_scale,
        target_noise=a.target_noise,
        noise_clip=a.target_noise_clip,
        delay=a.actor_delay,
        penalty=a.actor_pre_tanh_penalty,
        huber=a.huber,
        joint=str(a.bootstrap_bn) == "joint",
        **categorical_of(overrides),
    )


def categorical_of(overrides) -> dict:
    net = typed(compose(list(overrides))).network
    return (
        {"bins": net.critic_bins, "v_min": net.critic_vmin, "v_max": net.critic_vmax}
        if net.critic_bins
        else {}
    )


def batch(i: int, n_step: bool, weighted: bool) -> dict[str, torch.Tensor]:
    b = random_batch(seed=100 + i)
    b["terminated"][:5] = 1.0
    g = torch.Generator().manual_seed(200 + i)
    if n_step:  # gamma^m, m = 1..3 steps to the bootstrap
        b["discount"] = 0.99 ** torch.randint(1, 4, (len(b["reward"]),), generator=g).float()
    if weighted:
        b["weights"] = 0.2 + 0.8 * torch.rand(len(b["reward"]), generator=g)
    return b


def assert_same_networks(agent, ref: Reference, atol: float) -> None:
    pairs = [("actor", agent.actor, ref.actor), ("critic", agent.critic, ref.critic)]
    if agent.target_networks:
        pairs += [
            ("actor_target", agent.actor_target, ref.actor_t),
            ("critic_target", agent.critic_target, ref.critic_t),
        ]
    for name, mine, theirs in pairs:
        skip = cancelled_by_batch_norm(mine)  # zero exact gradient: Adam turns rounding into steps
        for (key, p), q in zip(mine.named_parameters(), theirs.parameters(), strict=True):
            if f".{key}" in {s[s.index(".") :] for s in skip} or key in skip:
                continue
            torch.testing.assert_close(
                p, q, atol=atol, rtol=1e-4, msg=lambda m, k=key, n=name: f"{n}.{k}: {m}"
            )


CASES = {
    # DDPG: the paper's numbers with and without target networks, batch norm, decay scopes
    "target": ["variant=target"],
    "target_bn": ["variant=target_bn"],
    "dpg": ["variant=dpg"],
    "decay_all_reward_scale": [
        "variant=target",
        "agent.critic_weight_decay_scope=all",
        "agent.reward_scale=0.5",
    ],
    "decay_weights": ["variant=target", "agent.critic_weight_decay_scope=weights"],
    # TD3: twin critics, target smoothing, the delay, the pre-tanh penalty; with n-step returns
    "td3": ["preset=td3"],
    "td3_no_layernorm_tau": ["preset=td3", "network.critic_layer_norm=false", "agent.tau=0.1"],
    # MR.Q's Huber loss; at threshold 0.5 about 60% of these batches' TD errors lie beyond it
    "td3_huber": ["preset=td3", "agent.huber=0.5"],
    "td3_delay3_noise": [
        "preset=td3",
        "agent.actor_delay=3",
        "agent.target_noise=0.5",
        "agent.target_noise_clip=0.3",
    ],
    # CrossQ's joint pass with batch norm in the critic: without target networks (CrossQ) and
    # with them (XQC's target critic on the joint batch); the autograd update only
    "joint_dpg_bn": ["variant=dpg_bn", "network.bn_scope=all", "agent.bootstrap_bn=joint"],
    "joint_target_bn": ["variant=target_bn", "network.bn_scope=critic", "agent.bootstrap_bn=joint"],
    "joint_td3": [
        "preset=td3",
        "network.batch_norm=true",
        "network.bn_scope=critic",
        "agent.bootstrap_bn=joint",
    ],
}
CASES["critic_sizes"] = ["variant=target_bn", "network.critic_hidden_sizes=[48,24,24]"]  # XQC's wider critic
# the categorical critic (C51's, XQC's): a few atoms, rewards scaled into the support so that
# clipping at both ends and atoms between support points both occur
CATEGORICAL = [
    "network.critic_bins=11",
    "network.critic_vmin=-2",
    "network.critic_vmax=2",
    "agent.reward_scale=0.7",
]
CASES |= {
    "categorical_target": ["variant=target", *CATEGORICAL],
    "categorical_td3": ["preset=td3", *CATEGORICAL],
    "categorical_joint_target_bn": [
        "variant=target_bn",
        "network.bn_scope=critic",
        "agent.bootstrap_bn=joint",
        *CATEGORICAL,
    ],
}
JOINT = {c for c in CASES if c.startswith(("joint", "categorical"))}  # autograd only


# make test-fast runs the default engine (fused) on the cases whose rules differ most, with
# n-step discounts and importance weights; the rest are `thorough`
FAST = {("fused", c, "n_step_weighted") for c in ("target_bn", "dpg", "td3", "td3_delay3_noise")}
FAST |= {("fused", "td3_huber", "n_step_weighted"), ("autograd", "td3_huber", "n_step_weighted")}
FAST |= {("autograd", "td3", "n_step_weighted"), ("fused", "decay_all_reward_scale", "n_step_weighted")}
FAST |= {("autograd", c, "n_step_weighted") for c in ("joint_dpg_bn", "joint_target_bn", "joint_td3")}
FAST |= {("autograd", c, "n_step_weighted") for c in ("categorical_td3", "categorical_joint_target_bn")}


def _tiered(update: str, case: str, extras: str):
    marks = () if (update, case, extras) in FAST else (pytest.mark.thorough,)
    return pytest.param(update, case, extras, marks=marks, id=f"{update}-{case}-{extras}")


@pytest.mark.parametrize(
    ("update", "case", "extras"),
    [
        _tiered(u, c, e)
        for u in ("autograd", "fused")
        for c in CASES
        for e in ("plain", "n_step_weighted")
        if not (u == "fused" and c in JOINT)  # the fused update refuses it (test below)
    ],
)
def test_every_update_computes_the_reference(update, case, extras):
    # tau 0.1 without LayerNorm carries float32 rounding furthest: 4.8e-5 in 23 of the actor's
    # 65536 second-layer weights on the Intel Xeon (AVX-512), for both updates alike, so this
    # case compares the maths in float64 (there both agree with the reference to 6e-17)
    # so too the categorical critic: the reference projects atom by atom in Python floats, the
    # update in one scatter, 1-3e-5 apart in one weight of a thousand after 24 float32 updates
    dtype = (
        torch.float64 if case == "td3_no_layernorm_tau" or case.startswith("categorical") else torch.float32
    )
    before = torch.get_default_dtype()
    torch.set_default_dtype(dtype)  # networks, batches and noise alike
    try:
        overrides = [*CASES[case], f"agent.update={update}"]
        if not case.startswith(("td3", "categorical_td3")):
            overrides.append("agent.tau=0.05")  # targets that move enough to be seen in 24 updates
        agent = agent_for(*overrides)
        ref = reference_for(agent, overrides)
        for i in range(UPDATES):
            b = batch(i, n_step=extras != "plain", weighted=extras != "plain")
            torch.manual_seed(1000 + i)  # the target smoothing noise: the same draws on both sides
            agent.update(b)
            torch.manual_seed(1000 + i)
            keys = ("obs", "action", "reward", "next_obs", "terminated")
            ref.update(*(b[k] for k in keys), discount=b.get("discount"), weights=b.get("weights"))
        assert next(agent.actor.parameters()).dtype == dtype
        assert_same_networks(agent, ref, atol=2e-5)
    finally:
        torch.set_default_dtype(before)


@pytest.mark.parametrize(
    "case",
    [
        "target_bn",
        *(pytest.param(c, marks=pytest.mark.thorough) for c in ("target", "dpg", "decay_all_reward_scale")),
    ],
)
def test_a_population_computes_the_reference_for_each_member(case):
    """The stacked update (populations) of two members, each with its own networks, tau and
    batches, against one reference each."""
    from ddpg_cli.agent.ddpg import DDPG
    from ddpg_cli.agent.stacked import StackedUpdate
    from ddpg_cli.agent.update import Nets, Settings

    members, refs, settings = [], [], []
    for k, tau in enumerate((0.05, 0.2)):
        overrides = [*CASES[case], f"agent.tau={tau}"]
        cfg = typed(compose(overrides))
        torch.manual_seed(k)
        agent = DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu"))
        members.append(agent)
        refs.append(reference_for(agent, overrides))
        settings.append(Settings.of(cfg.agent))
    nets = [
        Nets(a.actor, a.critic, a.actor_target, a.critic_target)
        if a.target_networks
        else Nets(a.actor, a.critic)
        for a in members
    ]
    stacked = StackedUpdate(nets, settings, torch.device("cpu"))
    keys = ("obs", "action", "reward", "next_obs", "terminated")
    for i in range(UPDATES):
        batches = [batch(10 * i + k, n_step=True, weighted=False) for k in range(2)]
        stacked({key: torch.stack([b[key] for b in batches]) for key in (*keys, "discount")})
        for ref, b in zip(refs, batches, strict=True):
            ref.update(*(b[k] for k in keys), discount=b["discount"])
    for agent, ref in zip(members, refs, strict=True):
        # batch norm in the actor carries float32 rounding further: 2.6e-5 seen after 24 updates
        assert_same_networks(agent, ref, atol=5e-5 if "bn" in case else 2e-5)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["agent.update=fused"], "runs in agent.update=autograd or compiled"),
        (["agent.update=autograd", "variant=pixels", "env=cartpole_balance"], "network.kind=mlp"),
    ],
)
def test_the_joint_pass_is_refused_where_it_cannot_run_in_one_line(args, message):
    from ddpg_cli.errors import UserError

    with pytest.raises(UserError, match=message):
        agent_for("variant=dpg_bn", "network.bn_scope=all", "agent.bootstrap_bn=joint", *args)


def test_a_population_refuses_the_joint_pass():
    from ddpg_cli.config import stacked_unsupported

    cfg = typed(compose(["variant=dpg_bn", "network.bn_scope=all", "agent.bootstrap_bn=joint"]))
    assert stacked_unsupported(cfg.agent, cfg.network) == ["agent.bootstrap_bn=joint"]


def test_the_learning_rate_decay_is_the_linear_schedule_of_its_definition():
    """agent.lr_decay=0.1 (XQC's 3e-4 -> 3e-5): at progress p each Adam step uses
    lr (1 - 0.9 p), actor and critic alike; the reference, given those rates by hand, ends
    on the same networks. Refused where it cannot run."""
    from ddpg_cli.errors import UserError

    overrides = ["variant=target_bn", "agent.update=autograd", "agent.lr_decay=0.1", "agent.tau=0.05"]
    agent = agent_for(*overrides)
    ref = reference_for(agent, overrides)
    a = typed(compose(overrides)).agent
    keys = ("obs", "action", "reward", "next_obs", "terminated")
    for i in range(UPDATES):
        p = i / (UPDATES - 1)
        agent.updater.schedule(p)
        for opt, lr in ((ref.actor_opt, a.actor_lr), (ref.critic_opt, a.critic_lr)):
            for group in opt.param_groups:
                group["lr"] = lr * (1 - 0.9 * p)
        b = batch(i, n_step=True, weighted=False)
        agent.update(b)
        ref.update(*(b[k] for k in keys), discount=b["discount"])
    assert agent.updater.critic_opt.opt.param_groups[0]["lr"] == pytest.approx(a.critic_lr * 0.1)
    assert_same_networks(agent, ref, atol=2e-5)
    with pytest.raises(UserError, match="agent.update=autograd, not fused"):
        agent_for("agent.lr_decay=0.1", "agent.update=fused")


def test_a_run_decays_its_learning_rates_with_its_frames(tmp_path):
    """In a run the schedule follows frame / train.frames: the last update's rate is the one
    its frame gives."""
    from ddpg_cli.train import Trainer

    cfg = compose(
        [
            "env=pendulum",
            "network.hidden_sizes=[16,16]",
            "agent.update=autograd",
            "agent.lr_decay=0.25",
            "agent.warmup_frames=100",
            "train.frames=300",
            "eval.every=1000",
            "eval.episodes=1",
            "logger.progress=false",
            "logger.tensorboard=false",
        ]
    )
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    last = 300 / 300  # the last update follows the step that reaches frame 300
    lr = trainer.agent.updater.actor_opt.opt.param_groups[0]["lr"]
    assert lr == pytest.approx(cfg.agent.actor_lr * (1 - 0.75 * last))
