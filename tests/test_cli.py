"""`ddpg` as a user runs it: real subprocesses, real run directories and checkpoint files.
What a user is told about bad input is checked in this process (`ddpg_here`), through the
same `main`."""

from __future__ import annotations

import csv
import json
import os

import pytest
import torch

from tests.conftest import TINY, run_ddpg


def one_error_line(result) -> str:
    """A user error: exit 2, no traceback, one `ddpg: error:` line. `result`: a finished
    subprocess, or (exit code, stderr) from `ddpg_here`."""
    code, stderr = (result.returncode, result.stderr) if hasattr(result, "returncode") else result
    assert code == 2, (code, stderr[-2000:])
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.startswith("ddpg: error:")]
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.mark.thorough
def test_help_lists_commands(tmp_path):
    proc = run_ddpg(["--help"], tmp_path)
    assert proc.returncode == 0
    assert "train" in proc.stdout and "eval" in proc.stdout


def test_unknown_command(ddpg_here):
    line = one_error_line(ddpg_here(["trian"]))
    assert "unknown command 'trian'" in line and "train" in line


@pytest.mark.thorough
def test_train_writes_a_complete_run_dir_and_eval_reads_it(tiny_run, tmp_path):
    run_dir = tiny_run()
    for name in (
        ".hydra/config.yaml",
        ".hydra/overrides.yaml",
        "metrics.csv",
        "checkpoints/last.pt",
        "checkpoints/best.pt",
    ):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tb").iterdir())  # TensorBoard events
    rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
    evals = [r for r in rows if r["kind"] == "eval"]
    trains = [r for r in rows if r["kind"] == "train"]
    assert [int(r["frame"]) for r in evals] == [200, 300]
    assert [int(r["frame"]) for r in trains] == [200]  # Pendulum-v1: 200-frame episodes
    assert trains[0]["critic_loss"] and trains[0]["q_mean"]
    ckpt = torch.load(run_dir / "checkpoints/last.pt", weights_only=True)
    assert ckpt["step"] == 300 and ckpt["config"]["env"]["id"] == "Pendulum-v1"
    assert ckpt["config"]["agent"]["tau"] == 0.001

    out = tmp_path / "ev"
    proc = run_ddpg(
        [
            "eval",
            f"checkpoint={run_dir}/checkpoints/last.pt",
            "episodes=2",
            "video=true",
            f"hydra.run.dir={out}",
        ],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "eval.json").read_text())
    assert result["episodes"] == 2 and len(result["returns"]) == 2
    assert result["mean"] == pytest.approx(sum(result["returns"]) / 2)
    assert (out / "videos" / "eval.mp4").stat().st_size > 10_000
    assert "mean return" in proc.stderr + proc.stdout


@pytest.mark.thorough
def test_eval_override_changes_env_seed(tiny_run, tmp_path):
    ckpt = tiny_run() / "checkpoints" / "last.pt"
    results = []
    for seed in (1, 1, 2):
        out = tmp_path / f"ev{len(results)}"
        proc = run_ddpg(
            [
                "eval",
                f"checkpoint={ckpt}",
                "episodes=1",
                f"env.seed={seed}",
                f"hydra.run.dir={out}",
            ],
            tmp_path,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        results.append(json.loads((out / "eval.json").read_text())["mean"])
    assert results[0] == results[1] != results[2]


@pytest.mark.thorough
def test_dm_control_train_run(tmp_path):
    run_dir = tmp_path / "dmc"
    proc = run_ddpg(
        [
            "train",
            "env=cartpole_swingup",
            "train.frames=1000",
            "agent.warmup_frames=200",
            "eval.every=1000",
            "eval.episodes=1",
            "logger.tensorboard=false",
            f"hydra.run.dir={run_dir}",
        ],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
    assert [(r["frame"], r["kind"], r["length"], r["episodes"]) for r in rows] == [
        ("1000", "train", "1000", ""),  # an episode of 1000 frames
        ("1000", "eval", "", "1"),  # an evaluation of 1 episode
    ]
    assert "frames/s" in proc.stderr  # the end-of-run table


@pytest.mark.thorough
def test_action_repeat_counts_frames_in_the_run(tmp_path):
    run_dir = tmp_path / "ar"
    proc = run_ddpg(
        [
            "train",
            "env=cartpole_balance",
            "env.action_repeat=4",
            "train.frames=1000",
            "agent.warmup_frames=200",
            "eval.every=500",
            "eval.episodes=1",
            "logger.tensorboard=false",
            f"hydra.run.dir={run_dir}",
        ],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
    assert [(r["frame"], r["kind"]) for r in rows] == [("500", "eval"), ("1000", "train"), ("1000", "eval")]


@pytest.mark.thorough
def test_hydra_flags_keep_working(tmp_path):
    proc = run_ddpg(["train", "--cfg", "job", "agent.tau=0.01"], tmp_path)
    assert proc.returncode == 0 and "tau: 0.01" in proc.stdout
    proc = run_ddpg(["train", "--help"], tmp_path)
    assert proc.returncode == 0 and "env:" in proc.stdout and "cartpole_swingup" in proc.stdout
    proc = run_ddpg(["eval", "--info", "config"], tmp_path)
    assert proc.returncode == 0 and "episodes" in proc.stdout
    assert not (tmp_path / "outputs").exists()  # nothing ran


@pytest.mark.thorough
def test_multirun_sweeps(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_ddpg(
        [
            "train",
            "-m",
            "env=pendulum",
            *TINY,
            "train.frames=200",
            "logger.tensorboard=false",
            "seed=0,1",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if (p / "metrics.csv").is_file())
    assert [p.name.rsplit(",", 1)[-1] for p in jobs] == ["seed=0", "seed=1"]
    for job in jobs:
        assert (job / "checkpoints" / "last.pt").is_file()


@pytest.mark.thorough
def test_a_sweep_whose_jobs_fail_runs_every_job_then_exits_1(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_ddpg(
        [
            "train",
            "-m",
            "env=pendulum",
            *TINY,
            "logger.tensorboard=false",
            "seed=0,1,2",
            "agent.tau=0.01,2",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    statuses = {
        p.name: json.loads((p / "status.json").read_text())["status"]
        for p in sweep.iterdir()
        if (p / "status.json").is_file()
    }
    assert len(statuses) == 6  # every job ran
    assert sorted(statuses.values()) == ["done"] * 3 + ["failed"] * 3
    summary = proc.stderr.strip().splitlines()[-1]
    assert summary.startswith("ddpg: error: 3 of 6 sweep jobs failed")
    assert all(("agent.tau=2" in name) == (name in summary) for name in statuses)


def test_hydra_flag_errors_are_one_line(ddpg_here):
    line = one_error_line(ddpg_here(["train", "-m", "seed=0,1", "--cfg", "job"]))
    assert "Only one of --run, --multirun, --cfg" in line


@pytest.mark.thorough
def test_shell_completion(tmp_path):
    proc = run_ddpg(["-sc", "install=bash"], tmp_path)
    assert proc.returncode == 0 and "complete" in proc.stdout and "ddpg" in proc.stdout
    env = {"COMP_LINE": "ddpg tr", "COMP_POINT": "7"}
    proc = run_ddpg(["-sc", "query=bash"], tmp_path, env=env)
    assert proc.stdout.split() == ["train"]
    env = {"COMP_LINE": "ddpg train env=cartpole_s", "COMP_POINT": "25"}
    proc = run_ddpg(["-sc", "query=bash"], tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "env=cartpole_swingup" in proc.stdout.split()
    env = {"COMP_LINE": "ddpg eval epi", "COMP_POINT": "13"}
    proc = run_ddpg(["-sc", "query=bash"], tmp_path, env=env)
    assert "episodes=" in proc.stdout.split()


@pytest.mark.parametrize(
    "args,message",
    [
        (["env=gym", "env.id=CartPole-v1"], "Discrete action space"),
        (["env=gym", "env.id=HalfCheetah-v0"], "unknown gymnasium id"),
        (["env.id=cartpole-flip"], "unknown dm_control task"),
        (["device=cuda"] if not torch.cuda.is_available() else ["device=tpu"], "device"),
        (["agent.tau=0"], "agent.tau=0"),
        (["agent.gamma=1.0"], "agent.gamma=1.0"),
        (["train.frames=-5"], "train.frames=-5"),
        (["train.frames=0"], "train.frames=0 is out of range; allowed: > 0"),
        (["agent.batch_size=0"], "agent.batch_size=0"),
        (["buffer.capacity=0"], "buffer.capacity=0"),
        (["agent.tau=1.5"], "agent.tau=1.5 is out of range; allowed: (0, 1]"),
        (["agent.gamma=-0.1"], "allowed: [0, 1)"),
        (["agent.taux=0.1"], "Could not override 'agent.taux'"),
        (["agent.tau=fast"], "agent.tau=fast"),
        (["noise=pink"], "Could not find 'noise/pink'; choose one of: gaussian, none, ou"),
        (["env=gym"], "missing required value(s): env.id"),
        (["env=pendulum", "env.pixels=true"], "env.pixels=true is supported for dm_control"),
        (["buffer.capacity=1000000000000"], "buffer.capacity=1000000000000 but only"),
        (["train.steps=500"], "train.steps is now train.frames (it counts environment frames)"),
        (["agent.warmup_steps=50"], "agent.warmup_steps is now agent.warmup_frames"),
    ],
)
def test_train_user_errors(ddpg_here, tmp_path, args, message):
    line = one_error_line(ddpg_here(["train", *TINY, *args, f"hydra.run.dir={tmp_path}/r"]))
    assert message in line


@pytest.mark.thorough
def test_train_user_errors_as_a_subprocess(tmp_path):
    """The same path end to end once, as the installed console script."""
    line = one_error_line(run_ddpg(["train", *TINY, "agent.tau=0", f"hydra.run.dir={tmp_path}/r"], tmp_path))
    assert "agent.tau=0" in line


def test_a_value_out_of_range_makes_no_run_dir(ddpg_here, tmp_path):
    """Checked when the config is first composed, before Hydra makes the run's directory."""
    line = one_error_line(ddpg_here(["train", "agent.tau=0", f"hydra.run.dir={tmp_path}/r"]))
    assert "agent.tau=0.0 is out of range" in line
    assert not (tmp_path / "r").exists()


def test_unknown_env_option_lists_choices(ddpg_here, tmp_path):
    line = one_error_line(ddpg_here(["train", "env=cartpol"]))
    assert "Could not find 'env/cartpol'" in line and "cartpole_swingup" in line
    assert not (tmp_path / "outputs").exists()  # a compose error leaves no run dir


def test_failed_start_marks_the_run_dir(ddpg_here, tmp_path):
    one_error_line(ddpg_here(["train", "env.id=cartpole-flip", f"hydra.run.dir={tmp_path}/r"]))
    status = json.loads((tmp_path / "r" / "status.json").read_text())
    assert status["status"] == "failed" and "cartpole-flip" in status["error"]
    from ddpg_cli.runs import cpu_model

    assert status["cpu"] == cpu_model() and status["cpu"]  # the machine that wrote it


@pytest.mark.thorough
def test_eval_user_errors(ddpg_here, tiny_run, tmp_path):
    line = one_error_line(ddpg_here(["eval", f"checkpoint={tmp_path}/missing.pt"]))
    assert "checkpoint not found" in line
    junk = tmp_path / "junk.pt"
    junk.write_bytes(os.urandom(256))
    line = one_error_line(ddpg_here(["eval", f"checkpoint={junk}"]))
    assert "junk.pt" in line
    ckpt = tiny_run() / "checkpoints" / "last.pt"  # Pendulum-v1: 3 obs, 1 action
    line = one_error_line(
        ddpg_here(["eval", f"checkpoint={ckpt}", "env.suite=dm_control", "env.id=cheetah-run"])
    )
    assert "checkpoint expects observations (3,)" in line and "(17,)" in line


def test_a_test_not_marked_thorough_cannot_run_ddpg_as_a_subprocess():
    """The fast tier's guard (conftest.no_unmarked_subprocess): tiers are kept by marks."""
    import subprocess

    from tests.conftest import DDPG

    with pytest.raises(RuntimeError, match="mark it @pytest.mark.thorough"):
        subprocess.run([*DDPG, "--help"], capture_output=True)
    assert subprocess.run(["true"]).returncode == 0  # other programs run as ever
