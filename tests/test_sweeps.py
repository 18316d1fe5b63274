"""Sweeps through real launchers and sweepers, then `ddpg summarize` / `ddpg plot` on them."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from tests.conftest import TINY, run_ddpg

TINY_SWEEP = ["env=pendulum", *TINY, "train.frames=200", "eval.every=200", "logger.tensorboard=false"]


def final_eval(run_dir) -> float:
    rows = [r for r in csv.DictReader((run_dir / "metrics.csv").open()) if r["kind"] == "eval"]
    return float(rows[-1]["return"])


def job_dir(sweep, *items: str):
    """The one job directory of `sweep` whose name has every `key=value` of `items`."""
    found = [p for p in sweep.iterdir() if p.is_dir() and set(items) <= set(p.name.split(","))]
    assert len(found) == 1, (items, [p.name for p in sweep.iterdir()])
    return found[0]


def summary(sweep, tmp_path, *args) -> list[dict]:
    proc = run_ddpg(["summarize", str(sweep), *args], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return list(csv.DictReader((sweep / "summary.csv").open()))


@pytest.mark.thorough
def test_joblib_sweep_names_jobs_readably_and_summarize_matches(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_ddpg(
        [
            "train",
            "-m",
            *TINY_SWEEP,
            "agent.tau=0.001,0.01",
            "seed=0,1",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    names = sorted(p.name for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    # Hydra's override_dirname (the overrides, sorted), then the seed
    assert len(names) == 4 and all(n.startswith("agent.tau=0.0") for n in names)
    assert sorted(n.rsplit(",", 1)[1] for n in names) == ["seed=0", "seed=0", "seed=1", "seed=1"]
    rows = summary(sweep, tmp_path)
    assert [r["rank"] for r in rows] == ["1", "2"]
    assert float(rows[0]["mean"]) >= float(rows[1]["mean"])  # ranked best first
    for row in rows:
        finals = np.array(
            [final_eval(job_dir(sweep, f"agent.tau={row['agent.tau']}", f"seed={s}")) for s in (0, 1)]
        )
        assert row["done"] == "2" and row["failed"] == "0"
        assert float(row["mean"]) == pytest.approx(finals.mean(), rel=1e-5)
        assert float(row["std"]) == pytest.approx(finals.std(), rel=1e-4, abs=1e-6)
        assert float(row["best"]) == pytest.approx(finals.max(), rel=1e-5)
        assert row["frames"] == "200"
    proc = run_ddpg(["plot", str(sweep), "group_by=agent.tau", "random_episodes=2"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    groups = {r["group"] for r in csv.DictReader((sweep / "scores.csv").open())}
    assert groups == {"0.001", "0.01"}


@pytest.mark.thorough
def test_one_failing_job_does_not_stop_the_sweep(tmp_path):
    sweep = tmp_path / "sweep"
    # a critic learning rate of 1e15 diverges at once: that job fails with NaN, the others run
    proc = run_ddpg(
        ["train", "-m", *TINY_SWEEP, "agent.critic_lr=0.001,1e15", "seed=0", f"hydra.sweep.dir={sweep}"],
        tmp_path,
        timeout=600,
    )
    # every job ran; the sweep's exit status says one failed
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "training diverged" in proc.stderr
    assert "ddpg: error: 1 of 2 sweep jobs failed" in proc.stderr
    status = {
        float(p.name.split(",")[0].split("=")[1]): json.loads((p / "status.json").read_text())["status"]
        for p in sweep.iterdir()
        if (p / "status.json").exists()
    }
    assert status == {0.001: "done", 1e15: "failed"}
    rows = {float(r["agent.critic_lr"]): r for r in summary(sweep, tmp_path)}
    assert rows[1e15]["failed"] == "1" and rows[1e15]["mean"] == "nan"
    assert rows[0.001]["rank"] == "1" and rows[0.001]["done"] == "1"


@pytest.mark.thorough
def test_optuna_maximises_the_returned_eval_return(tmp_path):
    sweep = tmp_path / "optuna"
    proc = run_ddpg(
        [
            "train",
            "-m",
            *TINY_SWEEP,
            "hydra/sweeper=optuna",
            "hydra.sweeper.n_trials=3",
            "agent.tau=interval(0.0005,0.05)",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = OmegaConf.load(sweep / "optimization_results.yaml")
    jobs = [p for p in sweep.iterdir() if (p / "metrics.csv").exists()]
    assert len(jobs) == 3
    finals = [final_eval(p) for p in jobs]
    assert result.best_value == pytest.approx(max(finals), rel=1e-5)  # maximised, not minimised


@pytest.mark.thorough
def test_submitit_local_runs_a_job(tmp_path):
    sweep = tmp_path / "submitit"
    proc = run_ddpg(
        [
            "train",
            "-m",
            *TINY_SWEEP,
            "seed=0",
            "hydra/launcher=submitit_local",
            "hydra.launcher.timeout_min=5",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    job = job_dir(sweep, "seed=0")
    assert json.loads((job / "status.json").read_text())["status"] == "done"
    assert final_eval(job) < 0


@pytest.mark.thorough
def test_launcher_presets_compose(tmp_path):
    proc = run_ddpg(
        ["train", "hydra/launcher=slurm", "hydra.launcher.partition=gpu", "--cfg", "hydra"], tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    launcher = OmegaConf.create(proc.stdout).hydra.launcher
    assert launcher.partition == "gpu" and launcher.cpus_per_task == 1
    assert "SlurmLauncher" in launcher._target_


@pytest.mark.thorough
def test_summarize_keeps_a_mixed_history_readable(tmp_path):
    """Four runs that differ in five keys: at most three key columns, the rest in one wrapped
    column, and the number of groups said; the CSV keeps every key."""
    root = tmp_path / "history"
    varied = [
        ("agent.tau", "0.001", "0.002", "0.003", "0.004"),
        ("agent.batch_size", "16", "32", "48", "64"),
        ("noise.sigma", "0.1", "0.2", "0.1", "0.2"),
        ("agent.actor_lr", "0.001", "0.001", "0.0001", "0.0001"),
        ("buffer.capacity", "1000", "1000", "1000", "2000"),
    ]
    for i in range(4):
        proc = run_ddpg(
            ["train", *TINY_SWEEP, *(f"{k}={v[i]}" for k, *v in varied), f"hydra.run.dir={root}/run{i}"],
            tmp_path,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
    wide = run_ddpg(["summarize", str(root)], tmp_path, env={"COLUMNS": "250"})
    assert wide.returncode == 0, wide.stderr[-2000:]
    header = next(ln for ln in wide.stderr.splitlines() if "done/runs" in ln)
    assert "other overrides" in header and "4 groups of 4 runs" in wide.stderr
    assert sum(f" {key} " in header for key, *_ in varied) == 3
    assert "buffer.capacity=" in wide.stderr  # a folded key is named in its cell
    for width in (120, 80):  # the whole table fits the terminal, cells folded as needed
        lines = run_ddpg(["summarize", str(root)], tmp_path, env={"COLUMNS": str(width)}).stderr.splitlines()
        # the closing message names a file: it stays one line, whole, so the path can be copied
        assert lines[-1].endswith(f"wrote {root / 'summary.csv'}")
        assert max(len(ln) for ln in lines[:-1]) <= width, "\n".join(lines)
        border = next(ln for ln in lines if ln.startswith("┏"))
        assert border.endswith("┓")
    rows = list(csv.DictReader((root / "summary.csv").open()))
    assert len(rows) == 4 and all(key in rows[0] for key, *_ in varied)


@pytest.mark.thorough
def test_summarize_of_a_directory_without_runs_is_one_line(tmp_path):
    proc = run_ddpg(["summarize", str(tmp_path)], tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"ddpg: error: no training runs (directories with .hydra/config.yaml) under {tmp_path}"
    ]
