"""Compose tests: every config group through Hydra's own compose and the typed schema."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ValidationError

from ddpg_cli.cli import conf_dir
from tests.conftest import REPO, compose

CONF = Path(conf_dir())


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def test_paper_defaults():
    cfg = compose()
    a = cfg.agent
    assert (a.actor_lr, a.critic_lr, a.critic_weight_decay) == (1e-4, 1e-3, 1e-2)
    assert (a.gamma, a.tau, a.batch_size) == (0.99, 1e-3, 64)
    assert a.updates_per_step == 1 and a.target_networks is True
    assert cfg.buffer.capacity == 1_000_000 and cfg.buffer.kind == "uniform"
    assert list(cfg.network.hidden_sizes) == [400, 300] and cfg.network.batch_norm is True
    assert cfg.network.final_init == 3e-3
    assert (cfg.noise.kind, cfg.noise.theta, cfg.noise.sigma, cfg.noise.dt) == ("ou", 0.15, 0.2, 1.0)
    assert cfg.env.suite == "dm_control" and cfg.env.id == "cartpole-swingup"
    # readings of what the paper leaves open (docs/paper.md): L2 on the hidden layers' weights,
    # rewards as they come, dm_control actions repeated 3 frames, gymnasium's not at all
    assert (a.critic_weight_decay_scope, a.reward_scale) == ("hidden_weights", 1.0)
    assert cfg.env.action_repeat == 3 and compose(["env=pendulum"]).env.action_repeat == 1


def test_issue_env_presets_exist():
    wanted = {
        "cartpole_swingup",
        "cartpole_balance",
        "pendulum_swingup",
        "reacher_easy",
        "cheetah_run",
        "walker_walk",
        "hopper_stand",
        "finger_spin",
        "ball_in_cup_catch",
        "pendulum",
        "inverted_pendulum",
        "half_cheetah",
        "gym",
    }
    assert wanted <= set(options("env"))


@pytest.mark.parametrize("name", options("env"))
def test_every_env_composes_to_a_real_task(name):
    import gymnasium as gym
    from dm_control import suite

    overrides = [f"env={name}"] + (["env.id=Pendulum-v1"] if name == "gym" else [])
    env = compose(overrides).env
    if env.suite == "dm_control":
        domain, _, task = env.id.partition("-")
        assert (domain, task) in suite.ALL_TASKS
    else:
        assert env.suite == "gym" and env.id in gym.envs.registry


@pytest.mark.parametrize("group", ["agent", "network", "noise", "buffer", "variant"])
def test_every_group_option_composes(group):
    for name in options(group):
        cfg = compose([f"{group}={name}"])
        assert cfg.agent.tau > 0


@pytest.mark.parametrize(
    "variant,batch_norm,targets",
    [("dpg", False, False), ("dpg_bn", True, False), ("target", False, True), ("target_bn", True, True)],
)
def test_variants_only_set_other_groups_keys(variant, batch_norm, targets):
    cfg = compose([f"variant={variant}"])
    assert cfg.network.batch_norm is batch_norm
    assert cfg.agent.target_networks is targets


def test_command_line_beats_variant():
    cfg = compose(["variant=dpg", "network.batch_norm=true"])
    assert cfg.network.batch_norm is True


def test_noise_presets():
    assert compose(["noise=gaussian"]).noise.kind == "gaussian"
    assert compose(["noise=none"]).noise.sigma == 0.0


def test_unknown_key_fails_at_compose():
    with pytest.raises(ConfigCompositionException):
        compose(["agent.taux=0.1"])


@pytest.mark.parametrize(
    "override, message",
    [
        ("+agent.no_such_key=3", "unknown config key 'agent.no_such_key'"),
        ("+agent.critic_lr2=3", "did you mean critic_lr"),
        ("+no_such_group_key=1", "unknown config key 'no_such_group_key'"),
    ],
)
def test_a_key_added_with_plus_that_the_schema_lacks_is_refused(override, message):
    from ddpg_cli.errors import UserError
    from ddpg_cli.runtime import validate_train

    cfg = compose(["env=pendulum", override])  # Hydra lets a '+' key through ...
    with pytest.raises(UserError, match=re.escape(message)):
        validate_train(cfg)  # ... the run refuses it before anything is built
    validate_train(compose(["env=pendulum", "+experiment=paper_variants_small"]))


def test_wrong_type_fails_at_compose():
    with pytest.raises((ConfigCompositionException, ValidationError)):
        compose(["agent.tau=fast"])


def test_unknown_group_option_fails():
    with pytest.raises(ConfigCompositionException):
        compose(["env=no_such_env"])


def test_eval_config_composes():
    cfg = compose(["checkpoint=x.pt", "episodes=3", "video=true", "env.seed=7"], "eval")
    assert (cfg.checkpoint, cfg.episodes, cfg.video, cfg.env.seed) == ("x.pt", 3, True, 7)
    assert cfg.env.id is None


def _flat(cfg, prefix: str = "") -> dict:
    from omegaconf import OmegaConf

    out = {}
    for key, value in OmegaConf.to_container(cfg, resolve=True).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out |= _flat(OmegaConf.create(value), f"{name}.")
        else:
            out[name] = value
    return out


@pytest.mark.parametrize(
    "preset, heading",
    [
        ("tuned", "## The tuned preset"),
        ("td3", "#### preset=td3's departures"),
        ("crossq", "#### preset=crossq's departures"),
        ("xqc", "#### preset=xqc's departures"),
    ],
)
def test_a_preset_differs_from_the_paper_only_where_the_readme_says(preset, heading):
    """preset=tuned and preset=td3 change exactly the keys of their tables (docs/presets.md), to the
    values those tables give, from the paper values they give; preset=paper changes
    nothing."""
    import re

    paper, other = _flat(compose()), _flat(compose([f"preset={preset}"]))
    assert _flat(compose(["preset=paper"])) == paper
    changed = {k: other[k] for k in other if other[k] != paper[k]}
    readme = (CONF.parent / "docs" / "presets.md").read_text()  # the presets' tables
    section = re.split(r"\n#{2,4} ", readme.split(heading, 1)[1], maxsplit=1)[0]
    rows = re.findall(r"^\| `([\w.]+)` \| ([^|]+) \| ([^|]+) \|", section, re.M)
    documented = {key: value.strip() for key, _, value in rows}
    assert set(documented) == set(changed), (sorted(documented), sorted(changed))
    for key, value in changed.items():
        assert documented[key] == str(value).replace("'", ""), key
    for key, paper_value, _ in rows:
        assert paper_value.strip() == str(paper[key]).replace("'", ""), key


def test_a_config_stored_by_an_older_version_loads_typed_with_defaults_filled_in():
    from ddpg_cli.config import AgentConfig, TrainConfig, load_train_config, to_dict

    old = to_dict(compose(["env=pendulum", "agent.tau=0.01"]))
    # keys this version added since: gone from the stored config, as in an old checkpoint
    keys = (
        ("agent", "critic_weight_decay_scope"),
        ("agent", "update"),
        ("eval", "video"),
        ("network", "bn_scope"),
        ("network", "bn_output"),
        ("network", "critic_layer_norm"),
    )
    for group, key in keys:
        del old[group][key]
    old["logger"] = {"tensorboard": False, "progress": True}
    old["agent"]["fused"] = False
    cfg = load_train_config(old)
    assert isinstance(cfg, TrainConfig) and isinstance(cfg.agent, AgentConfig)
    assert cfg.agent.tau == 0.01 and cfg.env.id == "Pendulum-v1"  # what it stored
    assert cfg.agent.update == "autograd"  # agent.fused=false, as it was called then
    assert cfg.agent.critic_weight_decay_scope == "all"  # what it was trained with
    assert cfg.network.bn_scope == "all" and compose().network.bn_scope == "actor"  # the same
    assert cfg.network.bn_output is False and compose().network.bn_output is True
    assert cfg.network.critic_layer_norm is False  # none before the key, and none by default
    assert cfg.eval.video is False and cfg.logger.wandb is False  # defaults filled in
    assert cfg.logger.tensorboard is False
    assert to_dict(cfg)["agent"]["update"] == "autograd"  # saved again as plain strings


def test_typed_config_checks_each_key_beside_its_field():
    from ddpg_cli.config import typed
    from ddpg_cli.errors import UserError

    cfg = typed(compose(["env=pendulum"]))
    assert cfg.agent.update == "fused" and cfg.noise.kind == "ou" and cfg.train.frames > 0
    for override, message in (
        ("agent.tau=0", "agent.tau=0.0 is out of range"),
        ("buffer.beta0=2", "buffer.beta0=2.0 is out of range"),
        ("network.hidden_sizes=[64]", "network.hidden_sizes needs at least two"),
        ("eval.episodes=0", "eval.episodes=0 is out of range"),
    ):
        with pytest.raises(UserError, match=message):
            typed(compose(["env=pendulum", override]))


def test_the_paper_figure_sweeps_every_task_and_variant_on_fresh_seeds():
    """+experiment=paper_figure and its pixel runs: every cell composes into a valid run, on
    seeds outside those the readings (0-2), probes (0-9) and issue 31's reports (100-104) used."""
    from omegaconf import OmegaConf

    from ddpg_cli.runtime import validate_train

    tasks = (
        "cartpole_balance,cartpole_swingup,pendulum_swingup,reacher_easy,cheetah_run,walker_walk,hopper_stand"
    )
    lowdim = OmegaConf.load(REPO / "conf" / "experiment" / "paper_figure.yaml").hydra.sweeper.params
    pixels = OmegaConf.load(REPO / "conf" / "experiment" / "paper_figure_pixels.yaml").hydra.sweeper.params
    assert lowdim.env == tasks and lowdim.variant == "dpg,dpg_bn,target,target_bn"
    assert set(pixels.env.split(",")) < set(tasks.split(",")) and len(pixels.env.split(",")) == 3
    for params in (lowdim, pixels):
        seeds = {int(s) for s in str(params.seed).split(",")}
        assert len(seeds) == 3 and not seeds & (set(range(10)) | set(range(100, 105)))
    # every task once and every variant once (a variant sets the same two keys on any task)
    cells = [(env, "target_bn") for env in tasks.split(",")]
    cells += [("cheetah_run", variant) for variant in lowdim.variant.split(",")]
    for env, variant in cells:
        cfg = validate_train(compose([f"env={env}", f"variant={variant}", "+experiment=paper_figure"]))
        assert cfg.train.frames == 300_000 and cfg.network.kind == "mlp" and not cfg.env.pixels
    for env in pixels.env.split(","):
        cfg = validate_train(compose([f"env={env}", "+experiment=paper_figure_pixels"]))
        assert cfg.env.pixels and cfg.network.kind == "conv" and cfg.train.frames >= 300_000
        assert cfg.agent.target_networks and cfg.network.batch_norm and cfg.network.bn_scope == "actor"


def test_the_figure_at_its_longer_budgets_keeps_the_seeds_and_one_sweep_root():
    """Issue 40's 1M-frame low-dim runs and issue 39's 500k-frame pixel cells: the figure's
    seeds, its settings but the budget, and one sweep root, so one `ddpg plot` reads both."""
    from omegaconf import OmegaConf

    from ddpg_cli.runtime import validate_train

    experiment = REPO / "conf" / "experiment"
    lowdim = OmegaConf.load(experiment / "paper_figure_1m.yaml")
    pixels = OmegaConf.load(experiment / "paper_figure_pixels_500k.yaml")
    root = "outputs/multirun/paper_figure_1m/"
    for sweep in (lowdim.hydra.sweep, pixels.hydra.sweep):
        assert OmegaConf.to_container(sweep)["dir"].startswith(root)  # unresolved: ${now:...} after
    assert str(lowdim.hydra.sweeper.params.seed) == "200,201,202"
    low = validate_train(compose(["+experiment=paper_figure_1m", "env=walker_walk", "variant=dpg"]))
    assert low.train.frames == 1_000_000 and low.network.kind == "mlp" and not low.agent.target_networks
    for env in ("cartpole_balance", "cartpole_swingup", "reacher_easy"):
        cfg = validate_train(compose(["+experiment=paper_figure_pixels_500k", f"env={env}", "seed=200"]))
        assert cfg.env.pixels and cfg.train.frames == 500_000 and cfg.checkpoint.buffer
        assert cfg.buffer.capacity * 3 >= cfg.train.frames  # no eviction: the replay of the paper's 1e6
        figure = validate_train(compose(["+experiment=paper_figure_pixels", f"env={env}"]))
        assert cfg.network == figure.network and cfg.agent == figure.agent  # the budget alone differs


def test_the_sample_efficiency_runs_keep_development_and_report_seeds_apart():
    """Issue 31's protocol: choices on seeds 0-4 of the four development tasks; reports on
    seeds 100-104 there (held-out tasks on 100-102), never a development seed."""
    from omegaconf import OmegaConf

    from ddpg_cli.runtime import validate_train

    dev = OmegaConf.load(REPO / "conf" / "experiment" / "sample_efficiency_dev.yaml").hydra.sweeper.params
    rep = OmegaConf.load(REPO / "conf" / "experiment" / "sample_efficiency_report.yaml").hydra.sweeper.params
    tasks = "cartpole_swingup,reacher_easy,cheetah_run,walker_walk"
    assert dev.env == tasks and rep.env == tasks
    dev_seeds = {int(s) for s in str(dev.seed).split(",")}
    rep_seeds = {int(s) for s in str(rep.seed).split(",")}
    assert dev_seeds == set(range(5)) and rep_seeds == set(range(100, 105))
    cfg = validate_train(
        compose(["env=cheetah_run", "+experiment=sample_efficiency_dev", "network.obs_norm=true"])
    )
    assert cfg.train.frames == 100_000 and cfg.agent.critics == 2 and cfg.network.obs_norm  # preset=td3's
    for env in ("finger_spin", "ball_in_cup_catch"):
        cfg = validate_train(compose([f"env={env}", "preset=td3", "+experiment=sample_efficiency_report"]))
        assert cfg.train.frames == 100_000 and cfg.agent.critics == 2


def test_td3_obs_norm_is_td3_with_observation_normalisation_and_nothing_else():
    """preset=td3_obs_norm (issue 31's frozen preset) is preset=td3 plus network.obs_norm: one key."""
    td3, new = _flat(compose(["preset=td3"])), _flat(compose(["preset=td3_obs_norm"]))
    assert set(new) == set(td3)
    assert {k: new[k] for k in new if new[k] != td3[k]} == {"network.obs_norm": True}
