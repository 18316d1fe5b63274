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
from tests import paths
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


FINDS = {
    "finds=nothing": "fresh",
    "finds=done": "done",
    "finds=done_without_checkpoints": "done",  # finished: never trained again
    "finds=interrupted_with_checkpoints": "continue",
    "finds=interrupted_before_its_first_checkpoint": "fresh",
    "finds=a_member_without_its_checkpoint": "fresh",  # a population goes on only whole
    "finds=failed": "fresh",
    "finds=running_on_a_gone_process": "continue",  # crashed here: its process is gone
    "finds=running_on_another_host": "continue",  # a requeue on another node: the same run
    "finds=an_unreadable_status": "fresh",
}
"""What what_a_sweep_job_finds decides, from its docstring's definition, per matrix row."""


@pytest.mark.parametrize("found", paths.cases(paths.SWEEP_JOB))
def test_what_a_sweep_job_finds_in_its_directory(tmp_path, request, found):
    """A sweep job's directory as a stop, a crash, a failure or a finished run leaves it (a
    real status.json, real checkpoint files; a population's members each a directory), and
    what the job does with it: `continue` where every run it trains has its last.pt and the
    run stopped before its end, `done` where it finished, else `fresh`."""
    import socket

    from ddpg_cli.runs import write_status

    status, checkpoints = found
    members = [tmp_path / "seed=0", tmp_path / "seed=1"]
    for d in members:
        (d / "checkpoints").mkdir(parents=True)
    for d in members[: {"no": 0, "one": 1, "yes": 2}[checkpoints]]:
        (d / "checkpoints" / "last.pt").write_bytes(b"x")
    if status in ("done", "interrupted", "failed"):
        write_status(tmp_path, status, frames=400)
    elif status.startswith("running"):
        host = socket.gethostname() if status == "running-gone" else "another-node"
        pid = 2**22 + 7  # above Linux's largest pid (2^22): no process has it
        (tmp_path / "status.json").write_text(json.dumps({"status": "running", "host": host, "pid": pid}))
    elif status == "garbled":
        (tmp_path / "status.json").write_text('{"status": "runn')
    row = request.node.callspec.id
    assert what_a_sweep_job_finds(tmp_path, members)[0] == FINDS[row]


def test_an_exit_before_the_loop_is_an_interruption_not_a_failure():
    """submitit's requeue exits the process (SystemExit) when SLURM's warning comes before the
    run's own handlers are set: the run is `interrupted`, so its requeue continues it."""
    assert ended_by(SystemExit(-1)) == ("interrupted", {"stopped_by": "SystemExit: -1"})
    assert ended_by(KeyboardInterrupt())[0] == "interrupted"
    assert ended_by(ValueError("bad")) == ("failed", {"error": "ValueError: bad"})
