"""population.size: K runs in lockstep, one stacked update (ddpg_cli/population.py,
ddpg_cli/agent/stacked.py)."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from ddpg_cli.agent.ddpg import DDPG
from ddpg_cli.agent.stacked import StackedUpdate
from ddpg_cli.agent.update import Nets, Settings
from ddpg_cli.config import typed
from ddpg_cli.runs import find_runs
from tests.conftest import ACT, CURVE, OBS, cancelled_by_batch_norm, compose, curve, random_batch

POP = [
    "env=pendulum",
    "train.frames=1600",
    "agent.warmup_frames=1000",
    "eval.every=400",
    "eval.episodes=1",
    "checkpoint.every=400",
    "logger.progress=false",
    "logger.tensorboard=false",
]


def _nets(agent: DDPG) -> Nets:
    if agent.target_networks:
        return Nets(agent.actor, agent.critic, agent.actor_target, agent.critic_target)
    return Nets(agent.actor, agent.critic)


@pytest.mark.parametrize(
    "overrides",
    [
        [],  # the paper preset
        # variant=dpg has no batch norm either, and bn_output with dpg_bn the output's: fast
        pytest.param(["network.batch_norm=false"], marks=pytest.mark.thorough),
        ["variant=dpg_bn"],  # batch norm, no targets
        ["variant=dpg"],
        ["agent.bootstrap_bn=eval"],
        ["agent.critic_weight_decay_scope=all"],
        pytest.param(["network.bn_output=true"], marks=pytest.mark.thorough),
        ["network.bn_output=true", "variant=dpg_bn"],
    ],
)
def test_population_update_equals_separate_updates(overrides):
    """Three members (their own initial networks and batches, tau and learning rates of
    their own) updated by one StackedUpdate for 12 updates: every parameter, batch-norm
    buffer, target and Adam moment equals that of three separate fused agents, to float
    tolerance, and so do the stats and TD errors."""
    seeds, taus, lrs = [0, 1, 2], [0.001, 0.01, 0.1], [1e-4, 3e-4, 1e-4]
    separate, members, settings = [], [], []
    for seed, tau, lr in zip(seeds, taus, lrs, strict=True):
        cfg = typed(compose([*overrides, f"agent.tau={tau}", f"agent.actor_lr={lr}"]))
        for out in (separate, members):
            torch.manual_seed(seed)
            out.append(DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu")))
        settings.append(Settings.of(cfg.agent))
    stacked = StackedUpdate([_nets(a) for a in members], settings, torch.device("cpu"))
    for i in range(12):
        batches = [random_batch(seed=10 * i + k) for k in range(3)]
        for b in batches:
            b["terminated"][:4] = 1.0
        stats, td = stacked({key: torch.stack([b[key] for b in batches]) for key in batches[0]})
        for k, (agent, b) in enumerate(zip(separate, batches, strict=True)):
            s, t = agent.update(b)
            torch.testing.assert_close(stats[k], s, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(td[k], t, atol=1e-5, rtol=1e-5)
    for k, (agent, member) in enumerate(zip(separate, members, strict=True)):
        assert_same_state(agent, member, stacked, k)


def assert_same_state(agent: DDPG, member: DDPG, stacked: StackedUpdate, k: int) -> None:
    """Member k of `stacked` holds what the separate `agent` holds: parameters, buffers,
    targets, Adam moments (less the biases batch norm cancels: rounding-level gradients,
    which Adam scales up)."""
    for name, module in agent.modules().items():
        other = member.modules()[name].state_dict()
        skip = cancelled_by_batch_norm(module)
        for key, value in module.state_dict().items():
            if key not in skip:
                torch.testing.assert_close(
                    other[key], value, atol=1e-5, rtol=0, msg=f"member {k} {name}.{key}"
                )
    for opt, net in (("actor_opt", agent.actor), ("critic_opt", agent.critic)):
        mine, theirs = getattr(stacked, opt).member(k).state_dict(), getattr(agent, opt).state_dict()
        assert float(mine["step"]) == float(theirs["step"])
        skip = cancelled_by_batch_norm(net)
        names = [n for n, _ in net.named_parameters()]
        for key in ("exp_avg", "exp_avg_sq"):
            for n, a, b in zip(names, mine[key], theirs[key], strict=True):
                if n not in skip:
                    torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-4, msg=f"{opt} {key} {n}")


@pytest.mark.parametrize("overrides", [[], ["network.batch_norm=false"]])
def test_a_stacked_update_of_one_is_the_fused_update_bit_for_bit(overrides):
    """K=1: 12 stacked updates leave every parameter and buffer equal to a fused agent's,
    bit for bit, and so are the stats and TD errors (the layers at offsets of the flat
    gradient that are not 16-byte aligned are where AVX2's matrix kernel once differed)."""
    cfg = typed(compose(overrides))
    agents = []
    for _ in range(2):
        torch.manual_seed(3)
        agents.append(DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu")))
    fused, member = agents
    stacked = StackedUpdate([_nets(member)], [Settings.of(cfg.agent)], torch.device("cpu"))
    for i in range(12):
        batch = random_batch(seed=i)
        stats, td = fused.update(batch)
        s, t = stacked({key: value.unsqueeze(0) for key, value in batch.items()})
        assert torch.equal(s[0], stats) and torch.equal(t[0], td), i
        for name, module in fused.modules().items():
            other = member.modules()[name].state_dict()
            for key, value in module.state_dict().items():
                assert torch.equal(other[key], value), (i, name, key)


def test_a_population_of_100_fits_the_stacked_update():
    """K=100 (small networks, as a GPU population would use the paper's): one update of
    all members at once, each member's equal to its own separate update."""
    overrides = ["network.hidden_sizes=[16,12]"]
    cfg = typed(compose(overrides))
    separate, members = [], []
    for seed in range(100):
        for out in (separate, members):
            torch.manual_seed(seed)
            out.append(DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu")))
    stacked = StackedUpdate([_nets(a) for a in members], [Settings.of(cfg.agent)] * 100, torch.device("cpu"))
    batches = [random_batch(seed=k) for k in range(100)]
    stats, _ = stacked({key: torch.stack([b[key] for b in batches]) for key in batches[0]})
    assert stats.shape == (100, 3)
    # a bias just before a batch norm has an exact gradient of zero, which Adam's first step
    # turns into a step of float noise: those are left out, as in the test above
    cancelled = cancelled_by_batch_norm(members[0].actor)
    for k in (0, 37, 99):
        torch.testing.assert_close(stats[k], separate[k].update(batches[k])[0], atol=1e-5, rtol=1e-5)
        pairs = zip(members[k].actor.named_parameters(), separate[k].actor.parameters(), strict=True)
        checked = [(p, q) for (name, p), q in pairs if name not in cancelled]
        assert len(checked) >= 10  # every weight and the batch norms' scales and shifts
        for p, q in checked:
            torch.testing.assert_close(p, q, atol=1e-6, rtol=0)


def test_members_must_share_what_the_update_has_one_of():
    from ddpg_cli.errors import UserError

    a, b = (typed(compose([f"agent.gamma={g}"])) for g in (0.99, 0.9))
    agents = []
    for cfg in (a, b):
        torch.manual_seed(0)
        agents.append(DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu")))
    with pytest.raises(UserError, match="gamma differs"):
        StackedUpdate(
            [_nets(x) for x in agents], [Settings.of(a.agent), Settings.of(b.agent)], torch.device("cpu")
        )


@pytest.mark.thorough
def test_a_population_of_one_is_a_plain_run_exactly(ddpg_here, tmp_path):
    """population.seeds=[3] writes RUN_DIR/seed=3/ whose metrics equal, frame for frame and
    bit for bit, those of `ddpg train seed=3` (wall-clock columns aside)."""
    code, err = ddpg_here(["train", *POP, "seed=3", f"hydra.run.dir={tmp_path}/single"])
    assert code == 0, err
    code, err = ddpg_here(["train", *POP, "population.seeds=[3]", f"hydra.run.dir={tmp_path}/pop"])
    assert code == 0, err
    single, member = curve(tmp_path / "single"), curve(tmp_path / "pop" / "seed=3")
    assert len(single) > 8 and any(r[CURVE.index("critic_loss")] for r in single)
    assert member == single


@pytest.mark.thorough
def test_members_write_what_separate_runs_write(ddpg_here, tmp_path):
    """population.size=2: two member directories with a separate run's files, columns and
    schedule, each one's config that of `ddpg train seed=K`; plot and summarize see the two
    members, not the population's own directory; per-member keys land in their configs."""
    code, err = ddpg_here(
        ["train", *POP, "population.size=2", "population.tau=[0.001,0.01]", f"hydra.run.dir={tmp_path}/pop"]
    )
    assert code == 0, err
    code, err = ddpg_here(["train", *POP, "seed=1", "agent.tau=0.01", f"hydra.run.dir={tmp_path}/single"])
    assert code == 0, err
    pop = tmp_path / "pop"
    names = sorted(p.name for p in pop.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert names == ["seed=0,agent.tau=0.001", "seed=1,agent.tau=0.01"]
    member, single = pop / names[1], tmp_path / "single"
    for rel in (
        "metrics.csv",
        "status.json",
        ".hydra/config.yaml",
        ".hydra/overrides.yaml",
        "checkpoints/last.pt",
    ):
        assert (member / rel).is_file(), rel
    header = lambda d: (d / "metrics.csv").read_text().splitlines()[0]  # noqa: E731
    assert header(member) == header(single)
    schedule = lambda d: [(r[0], r[1]) for r in curve(d)]  # noqa: E731
    assert schedule(member) == schedule(single)
    cfg_m, cfg_s = (OmegaConf.load(d / ".hydra" / "config.yaml") for d in (member, single))
    assert cfg_m.seed == 1 and cfg_m.agent.tau == 0.01 and cfg_m.population.size == 1
    assert OmegaConf.to_container(cfg_m) == OmegaConf.to_container(cfg_s)
    assert "agent.tau=0.01" in OmegaConf.load(member / ".hydra" / "overrides.yaml")
    assert sorted(r.path.name for r in find_runs(pop)) == names
    code, err = ddpg_here(["summarize", str(pop)])
    assert code == 0, err


@pytest.mark.thorough
def test_stopping_and_resuming_a_population_restores_every_member(ddpg_here, tmp_path):
    """Two members trained to 1200 frames, then `resume=` to 1600, end where an
    uninterrupted population ends, member for member."""
    code, err = ddpg_here(["train", *POP, "population.size=2", f"hydra.run.dir={tmp_path}/whole"])
    assert code == 0, err
    short = [o for o in POP if not o.startswith("train.frames")]
    code, err = ddpg_here(
        ["train", *short, "train.frames=1200", "population.size=2", f"hydra.run.dir={tmp_path}/cut"]
    )
    assert code == 0, err
    code, err = ddpg_here(["train", f"resume={tmp_path}/cut", "train.frames=1600"])
    assert code == 0, err
    for name in ("seed=0", "seed=1"):
        assert curve(tmp_path / "cut" / name) == curve(tmp_path / "whole" / name), name
    # the new count is the run's now: the population's config and each member's say so
    for d in (tmp_path / "cut", tmp_path / "cut" / "seed=0", tmp_path / "cut" / "seed=1"):
        assert OmegaConf.load(d / ".hydra" / "config.yaml").train.frames == 1600, d


@pytest.mark.parametrize(
    "args, message",
    [
        (["env=cartpole_balance", "variant=pixels"], "state observations"),
        (["agent.critics=2", "agent.update=autograd"], "not agent.critics>1"),
        (["population.seeds=[0,0]", "population.size=2"], "repeats a seed"),
        (["population.tau=[0.1]"], "one per member"),
    ],
)
def test_population_refuses_what_it_cannot_run_in_one_line(ddpg_here, tmp_path, args, message):
    code, err = ddpg_here(["train", *POP, "population.size=2", *args, f"hydra.run.dir={tmp_path}/x"])
    assert code != 0 and message in err, err
    assert "Traceback" not in err
