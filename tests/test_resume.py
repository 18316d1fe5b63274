"""Runs that survive: kill -9 and resume, signals, determinism, divergence, full disks."""

from __future__ import annotations

import gc
import json
import os
import random
import resource
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from ddpg_cli import checkpoint
from ddpg_cli.errors import Diverged
from ddpg_cli.train import StopRequest, Trainer
from tests.conftest import (
    DDPG,
    REPO,
    SMALL,
    STEPS,
    compose,
    curve,
    last_step,
    run_ddpg,
    start,
    wait_for,
)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of STEPS frames."""
    tmp = tmp_path_factory.mktemp("ref")
    proc = run_ddpg(["train", *SMALL, f"train.frames={STEPS}", f"hydra.run.dir={tmp}/ref"], tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "ref"


@pytest.mark.thorough
def test_same_seed_same_curve_bit_for_bit(reference, tmp_path):
    proc = run_ddpg(["train", *SMALL, f"train.frames={STEPS}", f"hydra.run.dir={tmp_path}/again"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert curve(tmp_path / "again") == curve(reference)
    proc = run_ddpg(
        ["train", *SMALL, f"train.frames={STEPS}", "seed=1", f"hydra.run.dir={tmp_path}/other"], tmp_path
    )
    assert curve(tmp_path / "other") != curve(reference)


@pytest.mark.thorough
def test_kill_9_at_random_points_then_resume_gives_the_same_curve(reference, tmp_path):
    run_dir = tmp_path / "killed"
    rng = random.Random(0)
    kills, during_write = 0, 0
    args = ["train", *SMALL, f"train.frames={STEPS}", f"hydra.run.dir={run_dir}"]
    while kills < 6:
        write_kill = kills == 2  # this one lands inside a checkpoint write
        env = {"DDPG_SAVE_DELAY_S": "0.5"} if write_kill else None
        before = last_step(run_dir) if (run_dir / "checkpoints" / "last.pt").exists() else -1
        child = start(args, tmp_path, env)
        ckpts = run_dir / "checkpoints"
        if write_kill:
            assert wait_for(lambda c=ckpts: any(c.glob(".*.tmp")))
            during_write += 1
        else:
            wait_for(lambda c=ckpts, b=before: (c / "last.pt").exists() and last_step(run_dir) > b)
            time.sleep(rng.uniform(0.0, 0.6))
        child.send_signal(signal.SIGKILL)
        child.communicate()
        kills += 1
        args = ["train", f"resume={run_dir}"]
        assert checkpoint.load(ckpts / "last.pt")["step"] >= 0  # always a complete last.pt
    assert during_write == 1
    proc = run_ddpg(args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed" in proc.stderr and "frames logged after it are redone" in proc.stderr
    assert curve(run_dir) == curve(reference)
    assert sorted((ckpts).glob("buffer-*.npz")) == [ckpts / f"buffer-{STEPS}.npz"]
    assert not any(ckpts.glob(".*.tmp"))  # the killed write's partial file is gone


@pytest.mark.thorough
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_checkpoints_and_exits_0_then_resume_continues(tmp_path, sig):
    run_dir = tmp_path / "sig"
    child = start(["train", *SMALL, "train.frames=100000", f"hydra.run.dir={run_dir}"], tmp_path)
    assert wait_for(lambda: (run_dir / "checkpoints" / "last.pt").exists())
    child.send_signal(sig)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 0, err[-2000:]
    assert f"Resume with: ddpg train resume={run_dir}" in err.replace("\n", "")
    status = json.loads((run_dir / "status.json").read_text())
    assert status["status"] == "interrupted" and status["signal"] == signal.Signals(sig).name
    stopped = last_step(run_dir)
    assert stopped == status["frames"]
    target = stopped + 600
    proc = run_ddpg(["train", f"resume={run_dir}", f"train.frames={target}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = curve(run_dir)
    keys = [(r[0], r[1]) for r in rows]
    assert len(keys) == len(set(keys))  # no step logged twice
    assert max(int(r[0]) for r in rows) == target
    assert json.loads((run_dir / "status.json").read_text())["status"] == "done"


@pytest.mark.thorough
def test_a_signal_stops_a_local_sweep_with_the_job_it_interrupted(tmp_path):
    """In a sweep run in this process (the basic launcher), Ctrl-C or SIGTERM checkpoints the
    running job and starts no other: before, the next job began as if nothing had happened."""
    sweep = tmp_path / "sweep"
    child = start(
        ["train", "-m", *SMALL, "train.frames=100000", "seed=0,1", f"hydra.sweep.dir={sweep}"], tmp_path
    )
    assert wait_for(lambda: any(sweep.glob("*seed=0/checkpoints/last.pt")))
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 0, err[-2000:]
    (first,) = sweep.glob("*seed=0")
    assert json.loads((first / "status.json").read_text())["status"] == "interrupted"
    assert not list(sweep.glob("*seed=1")), "the next job started"
    assert f"the sweep stops with job 0 ({first.name})" in err.replace("\n", "")
    assert "Traceback" not in err


@pytest.mark.thorough
def test_second_sigint_stops_at_once_keeping_the_previous_checkpoint(tmp_path):
    run_dir = tmp_path / "twice"
    child = start(
        ["train", *SMALL, "train.frames=100000", f"hydra.run.dir={run_dir}"],
        tmp_path,
        {"DDPG_SAVE_DELAY_S": "1.5"},
    )
    ckpts = run_dir / "checkpoints"
    assert wait_for(lambda: (ckpts / "last.pt").exists(), every=0.01)
    assert wait_for(lambda: not any(ckpts.glob(".*.tmp")), every=0.01)
    good = last_step(run_dir)
    child.send_signal(signal.SIGINT)
    assert wait_for(lambda: any(ckpts.glob(".*.tmp")))  # its checkpoint is being written
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130 and "interrupted twice" in err
    assert "Traceback" not in err
    assert last_step(run_dir) == good and not any(ckpts.glob(".*.tmp"))


def test_a_second_sigint_inside_a_replay_write_leaves_no_finalizer_traceback(tmp_path, monkeypatch):
    """CI's failure at stop 45: the second Ctrl-C landed inside np.savez's ZipFile(), whose
    __del__ on the half-made object printed a traceback after the one-line message."""
    reported = []
    monkeypatch.setattr(sys, "unraisablehook", reported.append)
    init = zipfile.ZipFile.__init__

    class Interrupting:  # ZipFile() reads .name just after it has set .fp, before ._writing
        def __init__(self, file):
            self._file = file

        def __getattr__(self, attr):
            if attr == "name":
                signal.raise_signal(signal.SIGINT)  # the second Ctrl-C
            return getattr(self._file, attr)

    def interrupted(self, file, *args, **kwargs):
        init(self, Interrupting(file), *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "__init__", interrupted)
    with StopRequest(), pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)  # the first: stop after this step
        checkpoint.save_arrays(tmp_path / "replay.npz", {"obs": np.zeros(3)})
    gc.collect()  # the half-made ZipFile goes with the traceback that held it
    assert reported == [] and list(tmp_path.iterdir()) == []  # nor a temp file


@pytest.mark.thorough
def test_divergence_stops_with_a_clear_error(tmp_path):
    proc = run_ddpg(
        [
            "train",
            *SMALL,
            "train.frames=1000",
            "agent.critic_lr=1e15",
            "agent.actor_lr=1e15",
            f"hydra.run.dir={tmp_path}/nan",
        ],
        tmp_path,
    )
    assert proc.returncode == 3 and "Traceback" not in proc.stderr
    assert "ddpg: error: training diverged at frame" in proc.stderr
    assert json.loads((tmp_path / "nan" / "status.json").read_text())["status"] == "failed"


def test_non_finite_parameters_never_reach_a_checkpoint(tmp_path):
    cfg = compose([*SMALL, "train.frames=400"])
    trainer = Trainer(cfg, tmp_path)
    trainer.save_last(mid_episode=False)
    good = (tmp_path / "checkpoints" / "last.pt").read_bytes()
    with torch.no_grad():
        next(trainer.agent.critic.parameters()).view(-1)[0] = float("nan")
    with pytest.raises(Diverged, match="critic parameters; last good checkpoint"):
        trainer.save_last(mid_episode=False)
    assert (tmp_path / "checkpoints" / "last.pt").read_bytes() == good


@pytest.mark.thorough
def test_full_disk_while_checkpointing_keeps_the_previous_checkpoint(tmp_path):
    run_dir = tmp_path / "full"
    limit = 120_000  # bytes per file: last.pt (16-16 nets) fits, the buffer file outgrows it

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [
            *DDPG,
            "train",
            *SMALL,
            "network.hidden_sizes=[16,16]",
            "train.frames=20000",
            "eval.every=100000",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        preexec_fn=small_files,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("ddpg: error:")]
    assert len(line) == 1 and "cannot write checkpoint file" in line[0]
    assert "File too large" in line[0] and "left as they were" in line[0]
    data = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    assert 0 < data["step"] < 20000
    assert not list((run_dir / "checkpoints").glob(".*.tmp"))
    proc = run_ddpg(["train", f"resume={run_dir}", f"train.frames={data['step'] + 400}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]


@pytest.mark.thorough
@pytest.mark.parametrize(
    "args,message",
    [
        (["agent.tau=0.1"], "'agent.tau=0.1' would change the run being resumed"),
        (["env=cartpole_swingup"], "'env=cartpole_swingup' would change the run"),
    ],
)
def test_resume_refuses_overrides_that_change_the_run(reference, tmp_path, args, message):
    proc = run_ddpg(["train", f"resume={reference}", *args], tmp_path)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.thorough
def test_resume_dir_must_be_a_run_dir(tmp_path):
    proc = run_ddpg(["train", f"resume={tmp_path}"], tmp_path)
    assert proc.returncode == 2
    assert f"resume={tmp_path} is not a run directory" in proc.stderr
    assert not (tmp_path / "outputs").exists()  # nothing half-written


@pytest.mark.thorough
def test_a_second_writer_is_refused_while_the_run_trains(tmp_path):
    """`ddpg train resume=DIR` while DIR is still training: refused in one line naming the
    live pid and host; the live run's files are left alone and it finishes normally."""
    run_dir = tmp_path / "live"
    child = start(["train", *SMALL, "train.frames=100000", f"hydra.run.dir={run_dir}"], tmp_path)
    try:
        assert wait_for(lambda: (run_dir / "checkpoints" / "last.pt").exists(), every=0.01)
        proc = run_ddpg(["train", f"resume={run_dir}"], tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        line = [ln for ln in proc.stderr.splitlines() if ln.startswith("ddpg: error:")]
        assert len(line) == 1 and f"pid {child.pid} on host {os.uname().nodename}" in line[0]
        assert json.loads((run_dir / "status.json").read_text())["status"] == "running"
    finally:
        child.send_signal(signal.SIGTERM)
        child.communicate(timeout=60)
    assert child.returncode == 0
    assert json.loads((run_dir / "status.json").read_text())["status"] == "interrupted"


@pytest.mark.thorough
def test_a_sweep_job_directory_resumes_by_its_path(tmp_path):
    """A sweep job's directory is named by its overrides ('=' and ','), which Hydra's
    override grammar would misread unquoted: `resume=` takes the path as given, or quoted."""
    run_dir = tmp_path / "agent.tau=0.01,noise=ou,seed=0"
    proc = run_ddpg(["train", *SMALL, "train.frames=800", f"hydra.run.dir='{run_dir}'"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for given in (str(run_dir), f"'{run_dir}'"):
        proc = run_ddpg(["train", f"resume={given}", f"train.frames={last_step(run_dir) + 400}"], tmp_path)
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert last_step(run_dir) == 1600


@pytest.mark.thorough
def test_a_resume_that_moves_train_frames_records_it_in_the_run_config(tmp_path):
    """`resume=DIR train.frames=N` makes the run one of N frames: its .hydra/config.yaml says
    N afterwards, so the printed `ddpg train resume=DIR` of an interrupted extension goes on
    to N, not to the first count."""
    from omegaconf import OmegaConf

    run_dir = tmp_path / "run"
    proc = run_ddpg(["train", *SMALL, "train.frames=800", f"hydra.run.dir={run_dir}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    config = run_dir / ".hydra" / "config.yaml"
    assert OmegaConf.load(config).train.frames == 800
    proc = run_ddpg(["train", f"resume={run_dir}", "train.frames=1200"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert OmegaConf.load(config).train.frames == 1200 and last_step(run_dir) == 1200
    proc = run_ddpg(["train", f"resume={run_dir}"], tmp_path)  # as an interrupted run prints
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert OmegaConf.load(config).train.frames == 1200 and last_step(run_dir) == 1200


def test_a_metrics_csv_from_before_the_frame_column_is_upgraded_when_a_run_goes_on(tmp_path):
    """Resuming a run written before `frame` and `episodes`: its rows are kept, renamed, and
    the new rows line up under the same header."""
    from ddpg_cli.metrics import CSV_COLUMNS, CSVSink, read_csv
    from ddpg_cli.runs import row_frame

    path = tmp_path / "metrics.csv"
    path.write_text(
        "step,kind,episode,wall_time,return,length,critic_loss,actor_loss,q_mean,sps\n"
        "1000,train,1,3.5,120.5,1000,0.1,-0.2,0.3,290\n"
        "1000,eval,1,4.0,130.25,10,,,,\n"
    )
    sink = CSVSink(path)
    sink.write({"frame": 2000, "kind": "eval", "episode": 2, "episodes": 10, "return": 140.0})
    sink.close()
    assert path.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    rows = read_csv(path)
    assert [(r["frame"], r["kind"], r["length"], r["episodes"]) for r in rows] == [
        ("1000", "train", "1000", ""),
        ("1000", "eval", "", "10"),
        ("2000", "eval", "", "10"),
    ]
    assert row_frame({"step": "7"}) == 7 and row_frame({"frame": "8"}) == 8  # either kind of run
