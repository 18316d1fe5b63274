"""What a pre-empted sweep job does, in this process: the run finishes its episode,
checkpoints, writes its status, releases its lock, and only then hands the warning to the
handler that was there before it (submitit's, under SLURM, which requeues the job); the same
job started again in its directory continues the run to the uninterrupted curve, and once
done is not trained again. tests/test_slurm.py does it through a real SLURM."""

from __future__ import annotations

import json
import signal

import pytest

from ddpg_cli.runs import RunLock, what_a_sweep_job_finds
from ddpg_cli.train import StopRequest, Trainer, ended_by, pass_on_preemption
from tests.conftest import SMALL

SWEEP = [*SMALL, "train.frames=600", "checkpoint.every=10000", "seed=1"]


def the_job(sweep):
    (job,) = [p for p in sweep.iterdir() if (p / "status.json").is_file()]
    return job


def test_a_warned_sweep_job_hands_on_the_signal_then_its_requeue_continues_the_run(
    ddpg_here, tmp_path, monkeypatch
):
    seen = []

    def submitit_like(signum, frame):  # what submitit's handler sees when it is called
        job = the_job(tmp_path / "sweep")
        with RunLock(job):  # free: the run let go of it first
            seen.append((signal.Signals(signum).name, json.loads((job / "status.json").read_text())))

    previous = signal.signal(signal.SIGUSR2, submitit_like)
    advance = Trainer.advance

    def warned_at_250(self, obs, action):
        out = advance(self, obs, action)
        if self.frame == 250:
            signal.raise_signal(signal.SIGUSR1)  # a pre-emption by hand, mid-episode
        return out

    try:
        monkeypatch.setattr(Trainer, "advance", warned_at_250)
        code, err = ddpg_here(["train", "-m", *SWEEP, f"hydra.sweep.dir={tmp_path / 'sweep'}"])
        monkeypatch.setattr(Trainer, "advance", advance)
    finally:
        signal.signal(signal.SIGUSR2, previous)
    assert code == 0, err[-3000:]
    # SIGUSR1 had no handler before the run's, so submitit's USR2 handler gets it, once,
    # after the episode's end (frame 400), the checkpoint and the status
    assert len(seen) == 1 and seen[0][0] == "SIGUSR2", seen
    assert seen[0][1]["status"] == "interrupted" and seen[0][1]["frames"] == 400
    job = the_job(tmp_path / "sweep")
    assert what_a_sweep_job_finds(job, [job])[0] == "continue"

    code, err = ddpg_here(["train", "-m", *SWEEP, f"hydra.sweep.dir={tmp_path / 'sweep'}"])  # requeued
    assert code == 0, err[-3000:]
    assert "an earlier job stopped at frame 400 (interrupted); continuing it" in err
    rows = [ln.split(",")[:2] for ln in (job / "metrics.csv").read_text().splitlines()[1:]]
    assert len(rows) == len({tuple(r) for r in rows})  # nothing logged twice (the same run:
    # tests/test_run_state.py, a warning mid-episode then resume is the uninterrupted run)
    done = json.loads((job / "status.json").read_text())
    assert done["status"] == "done" and done["frames"] == 600

    before = (job / "metrics.csv").read_text()
    code, err = ddpg_here(["train", "-m", *SWEEP, f"hydra.sweep.dir={tmp_path / 'sweep'}"])  # once more
    assert code == 0 and "is already done (600 frames): not trained again" in err, err[-3000:]
    assert (job / "metrics.csv").read_text() == before


@pytest.mark.parametrize(
    "caught, handlers, called",
    [
        ("SIGUSR2", {"SIGUSR2"}, "SIGUSR2"),  # submitit's own signal
        ("SIGUSR1", {"SIGUSR2"}, "SIGUSR2"),  # scancel --signal=USR1 under submitit
        ("SIGUSR1", {"SIGUSR1", "SIGUSR2"}, "SIGUSR1"),  # the caught one's handler first
        ("SIGUSR1", set(), None),  # a plain run: nothing to hand on to
        ("SIGTERM", {"SIGUSR2"}, None),  # only warnings are handed on
        ("SIGINT", {"SIGUSR2"}, None),
    ],
)
def test_pass_on_preemption_hands_a_warning_to_the_handler_before_the_run(caught, handlers, called):
    calls = []
    saved = {s: signal.getsignal(s) for s in (signal.SIGUSR1, signal.SIGUSR2)}
    try:
        for s in saved:
            signal.signal(
                s,
                (lambda n, f: calls.append(signal.Signals(n).name)) if s.name in handlers else signal.SIG_DFL,
            )
        StopRequest.last = getattr(signal, caught)
        pass_on_preemption()
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
    assert calls == ([called] if called else [])
    assert StopRequest.last is None


def test_what_a_sweep_job_finds_in_its_directory(tmp_path):
    from ddpg_cli.runs import write_status

    def finds(status: str | None, checkpoint: bool) -> str:
        d = tmp_path / f"{status}-{checkpoint}"
        (d / "checkpoints").mkdir(parents=True)
        if status:
            write_status(d, status, frames=400)
        if checkpoint:
            (d / "checkpoints" / "last.pt").write_bytes(b"x")
        return what_a_sweep_job_finds(d, [d])[0]

    assert finds(None, False) == "fresh"
    assert finds("interrupted", True) == "continue"
    assert finds("interrupted", False) == "fresh"  # stopped before its first checkpoint
    assert finds("running", True) == "continue"  # its process is gone: crashed, or elsewhere
    assert finds("failed", True) == "fresh"
    assert finds("done", True) == "done"
    assert finds("done", False) == "done"


def test_an_exit_before_the_loop_is_an_interruption_not_a_failure():
    """submitit's requeue exits the process (SystemExit) when SLURM's warning comes before the
    run's own handlers are set: the run is `interrupted`, so its requeue continues it."""
    assert ended_by(SystemExit(-1)) == ("interrupted", {"stopped_by": "SystemExit: -1"})
    assert ended_by(KeyboardInterrupt())[0] == "interrupted"
    assert ended_by(ValueError("bad")) == ("failed", {"error": "ValueError: bad"})
