"""A newcomer's first mistakes, in this process through the CLI's own `main` (`ddpg_here`):
an outputs/ with a run that never started still plots and summarizes; a grouping key or an
override that is a typo gets the closest names; `ddpg eval` takes a run directory; a stopped
run's summary shows no nan or -inf."""

from __future__ import annotations

import json

import pytest

from tests.test_cli import one_error_line

TINY_PENDULUM = [
    "env=pendulum",
    "network.hidden_sizes=[16,16]",
    "train.frames=400",
    "agent.warmup_frames=100",
    "eval.every=200",
    "eval.episodes=1",
    "checkpoint.every=200",
    "logger.progress=false",
    "logger.tensorboard=false",
]


@pytest.fixture
def messy_outputs(ddpg_here, tmp_path):
    """outputs/ as a newcomer leaves it: one run that trained, one whose env id was a typo."""
    code, err = ddpg_here(["train", *TINY_PENDULUM, "hydra.run.dir=outputs/good"])
    assert code == 0, err[-2000:]
    typo = ["train", "env=gym", "env.id=HalfCheeta-v5", "hydra.run.dir=outputs/typo"]
    line = one_error_line(ddpg_here(typo))
    assert "HalfCheetah-v5" in line
    assert (tmp_path / "outputs" / "typo" / ".hydra" / "config.yaml").is_file()  # Hydra made it
    return tmp_path / "outputs"


@pytest.mark.thorough  # a run of 400 frames and a plot: about 15 s
def test_plot_and_summarize_skip_a_run_that_never_started_and_say_so(ddpg_here, messy_outputs):
    for command in (["plot", str(messy_outputs), "random_episodes=1"], ["summarize", str(messy_outputs)]):
        code, err = ddpg_here(command)
        assert code == 0, err[-2000:]
        text = " ".join(err.split())
        assert f"skipped 1 run directory under {messy_outputs} that never started" in text
        assert "unknown gymnasium id 'HalfCheeta-v5'" in text
    assert (messy_outputs / "plot.png").is_file() and (messy_outputs / "summary.csv").is_file()


@pytest.mark.thorough
def test_a_grouping_key_no_run_has_is_refused_with_the_closest_names(ddpg_here, messy_outputs):
    summary = messy_outputs / "summary.csv"
    before = summary.stat().st_mtime if summary.exists() else None
    line = one_error_line(ddpg_here(["plot", str(messy_outputs), "group_by=agent.taux"]))
    assert "group_by=agent.taux: no run here has that group or key; did you mean agent.tau" in line
    line = one_error_line(ddpg_here(["summarize", str(messy_outputs), "by=nois"]))
    assert "by=nois" in line and "did you mean noise" in line
    assert not (messy_outputs / "plot.png").exists()  # nothing overwritten
    after = summary.stat().st_mtime if summary.exists() else None
    assert before == after
    code, err = ddpg_here(["summarize", str(messy_outputs), "by=agent.tau"])  # a real key is fine
    assert code == 0, err[-2000:]


@pytest.mark.parametrize(
    ("override", "suggested"),
    [("noize=ou", "noise"), ("agent.tua=0.1", "agent.tau"), ("train.frams=10", "train.frames")],
)
def test_an_unknown_override_suggests_the_closest_keys(ddpg_here, override, suggested):
    line = one_error_line(ddpg_here(["train", override]))
    assert f"did you mean {suggested}" in line


@pytest.mark.thorough
def test_eval_takes_a_run_directory_and_a_stopped_summary_has_no_nan(ddpg_here, messy_outputs):
    run_dir = messy_outputs / "good"
    code, err = ddpg_here(["eval", f"checkpoint={run_dir}", "episodes=1", "hydra.run.dir=outputs/ev"])
    assert code == 0, err[-2000:]
    result = json.loads((messy_outputs / "ev" / "eval.json").read_text())
    assert result["checkpoint"] == str((run_dir / "checkpoints" / "last.pt").resolve())
    line = one_error_line(ddpg_here(["eval", f"checkpoint={messy_outputs}"]))
    assert "is a directory without checkpoints/last.pt" in line

    from ddpg_cli.metrics import summary_table

    table = summary_table("t", {"final eval return": float("nan"), "best eval return": float("-inf")})
    cells = [str(c) for col in table.columns for c in col._cells]
    assert "- (no evaluation yet)" in cells and not any(c in ("nan", "-inf") for c in cells)


def test_help_gives_each_keys_meaning_from_the_schema(ddpg_here, capsys):
    from ddpg_cli.config import key_docs

    docs = key_docs()
    assert docs["agent.tau"].startswith("Soft target update rate")
    assert docs["eval.q_stride"].startswith("Every this many agent steps")
    from hydra.core.global_hydra import GlobalHydra

    from ddpg_cli.cli import main

    ddpg_here(["train", "noize=1"])  # the fixture's set-up (cwd, env, argv)
    GlobalHydra.instance().clear()
    capsys.readouterr()
    main(["train", "--help"])
    GlobalHydra.instance().clear()
    out = capsys.readouterr().out
    assert "\n  tau: 0.001  # Soft target update rate" in out  # agent.tau, under agent:
    assert "\n  gamma: 0.99  # Discount factor" in out
    assert "\n  tau: []  # Per member agent.tau" in out  # population.tau: the path decides


def test_eval_with_a_train_env_group_says_what_to_write(ddpg_here):
    line = one_error_line(ddpg_here(["eval", "checkpoint=x.pt", "env=walker_walk"]))
    assert "takes its env from the checkpoint" in line and "env.seed=5" in line
