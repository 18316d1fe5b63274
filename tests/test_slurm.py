"""Sweeps through a real SLURM: the one-node cluster of tests/slurm/one_node.sh (munge,
slurmctld and slurmd on this host), jobs submitted with sbatch by `hydra/launcher=slurm`.

Where the node cannot start here (not root, no apt-get) these tests skip, with the script's
one line saying why; with DDPG_REQUIRE_SLURM=1 (CI sets it) that skip is a failure instead.
They share one node, so they run in one pytest-xdist worker (`xdist_group`, `--dist loadgroup`).
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import re
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import DDPG, REPO, SMALL, curve, run_ddpg, wait_for

SCRIPT = REPO / "tests" / "slurm" / "one_node.sh"
pytestmark = [pytest.mark.thorough, pytest.mark.xdist_group("slurm")]

# one CPU and 1 GB a job: the node has 2 CPUs, so two jobs run at a time
LAUNCHER = ["hydra/launcher=slurm", "hydra.launcher.mem_gb=1", "hydra.launcher.timeout_min=10"]
# a run long enough to be stopped by hand after 1000 frames (15-25 s under SLURM on an idle
# core of the AMD EPYC), bit-exact on resume
FRAMES = 20000
RUN = [*SMALL, f"train.frames={FRAMES}", "seed=3"]
# SLURM sends a time limit's warning at its first time-limit check (every 30 s) that falls
# within 30 s of the warning's time: with a 2-minute limit and signal_delay_s=90, 0-30 s after
# the job starts. The time-limited run must outlast that on a fast machine: 80k frames (about
# 60 s on an idle core of the AMD EPYC; 20k frames ended before the warning in 2 of 6 tries)
FRAMES_LIMITED = 80000
RUN_LIMITED = [
    *(a for a in SMALL if not a.startswith("checkpoint.every=")),
    "checkpoint.every=4000",
    f"train.frames={FRAMES_LIMITED}",
    "seed=3",
]
# seconds a requeued job stays pending before the test starts it (see until_done)
REQUEUE_SETTLE_S = 3.0


@pytest.fixture(scope="module")
def slurm(tmp_path_factory) -> dict:
    """The environment a SLURM client needs (SLURM_CONF), once the node is idle; the node is
    stopped afterwards if this fixture started it."""
    env = {**os.environ, "DDPG_SLURM_DIR": os.environ.get("DDPG_SLURM_DIR", "/tmp/ddpg-slurm")}
    lock = Path(env["DDPG_SLURM_DIR"] + ".lock")
    with lock.open("w") as f:  # one `up` at a time, whatever else runs the tests here
        fcntl.flock(f, fcntl.LOCK_EX)
        proc = subprocess.run([str(SCRIPT), "up"], env=env, capture_output=True, text=True, timeout=600)
    line = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or ["(no output)"]
    if proc.returncode != 0:
        if os.environ.get("DDPG_REQUIRE_SLURM") == "1":
            pytest.fail(f"DDPG_REQUIRE_SLURM=1 but {line[0]}")
        pytest.skip(line[0])
    conf = {"SLURM_CONF": f"{env['DDPG_SLURM_DIR']}/slurm.conf"}
    yield conf
    if "already up" not in line[0]:
        subprocess.run([str(SCRIPT), "down"], env=env, capture_output=True, timeout=120)


def slurm_cmd(slurm: dict, *args: str, check: bool = True) -> str:
    """A SLURM client command's output; with check=False its errors too, and no exception."""
    proc = subprocess.run(
        list(args), env={**os.environ, **slurm}, capture_output=True, text=True, timeout=60, check=check
    )
    return proc.stdout + ("" if check else proc.stderr)


def the_job(sweep: Path) -> Path:
    jobs = [p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith(".")]
    assert len(jobs) == 1, [p.name for p in jobs]
    return jobs[0]


def status(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "status.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def frames_logged(run_dir: Path) -> int:
    rows = (
        list(csv.DictReader((run_dir / "metrics.csv").open())) if (run_dir / "metrics.csv").is_file() else []
    )
    return int(rows[-1]["frame"]) if rows else 0


def job_ids(sweep: Path) -> list[str]:
    """The SLURM job ids submitit ran (a folder per job, named by its id, holding its logs;
    an array's own folder holds only the submission script)."""
    folders = (sweep / ".submitit").iterdir() if (sweep / ".submitit").is_dir() else []
    return sorted(p.name for p in folders if (p / f"{p.name}_0_log.out").is_file())


def job_field(slurm: dict, job: str, key: str) -> str:
    out = slurm_cmd(slurm, "scontrol", "show", "job", job)
    found = re.search(rf"\b{key}=(\S+)", out)
    return found.group(1) if found else ""


def trained_in_one_go(tmp_path_factory, run: list[str]) -> list[tuple]:
    """RUN's curve trained in one go, outside SLURM: what a pre-empted job must end with."""
    root = tmp_path_factory.mktemp("uninterrupted")
    proc = run_ddpg(["train", *run, "threads=1", f"hydra.run.dir={root / 'run'}"], root, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return curve(root / "run")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> list[tuple]:
    return trained_in_one_go(tmp_path_factory, RUN)


@pytest.fixture(scope="module")
def uninterrupted_limited(tmp_path_factory) -> list[tuple]:
    return trained_in_one_go(tmp_path_factory, RUN_LIMITED)


def test_a_sweep_through_sbatch_writes_local_run_dirs_and_names_its_failed_job(slurm, tmp_path):
    """Two real jobs, one of them diverging: each writes the run directory a local sweep
    writes, the sweep's multirun.yaml comes back, the failed job is named in one line and
    the exit code is 1; `ddpg summarize` and `ddpg plot` read the sweep."""
    sweep = tmp_path / "sweep"
    tiny = [*SMALL, "train.frames=600", "seed=0"]
    proc = run_ddpg(
        ["train", "-m", *LAUNCHER, *tiny, "agent.critic_lr=0.001,1e15", f"hydra.sweep.dir={sweep}"],
        tmp_path,
        timeout=600,
        env=slurm,
    )
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "ddpg: error: 1 of 2 sweep jobs failed" in proc.stderr
    assert (sweep / "multirun.yaml").is_file()
    ids = job_ids(sweep)
    assert len(ids) == 2 and all(re.fullmatch(r"\d+_\d+", i) for i in ids), ids  # one SLURM array
    for i in ids:  # SLURM ran each to its end (the result comes back before the job ends)
        assert wait_for(lambda i=i: job_field(slurm, i, "JobState") == "COMPLETED", 60, every=0.5)
    by_lr = {
        float(p.name.split(",")[0].split("=")[1]): p for p in sweep.iterdir() if (p / "status.json").is_file()
    }
    assert {lr: status(p)["status"] for lr, p in by_lr.items()} == {0.001: "done", 1e15: "failed"}
    for run_dir in by_lr.values():
        assert (run_dir / ".hydra" / "config.yaml").is_file() and (run_dir / "metrics.csv").is_file()
    assert frames_logged(by_lr[0.001]) == 600
    proc = run_ddpg(["summarize", str(sweep)], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = {float(r["agent.critic_lr"]): r for r in csv.DictReader((sweep / "summary.csv").open())}
    assert rows[0.001]["done"] == "1" and rows[1e15]["failed"] == "1", rows
    proc = run_ddpg(["plot", str(sweep), "group_by=agent.critic_lr", "random_episodes=2"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (sweep / "plot.png").is_file()


def sweep_in_background(args: list[str], cwd: Path, slurm: dict) -> tuple[subprocess.Popen, Path]:
    """`ddpg ARGS` as a background process, its output to a file (a pipe could fill up)."""
    log = cwd / f"sweep-{time.monotonic_ns()}.log"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO), **slurm}
    with log.open("w") as out:
        proc = subprocess.Popen([*DDPG, *args], cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    return proc, log


def training(sweep: Path) -> Path:
    """The sweep's one run directory, once it has logged 1000 frames."""
    assert wait_for(lambda: len(list(sweep.glob("*/metrics.csv"))) == 1, 180, every=0.2), "no job started"
    run_dir = the_job(sweep)
    assert wait_for(lambda: frames_logged(run_dir) >= 1000, 180, every=0.2), "the job never trained"
    return run_dir


def until_done(
    proc: subprocess.Popen, slurm: dict, sweep: Path, timeout: float = 600, lift_limit: bool = False
) -> None:
    """Wait for the sweep to end, starting each requeued job soon after SLURM has it pending
    again (SLURM holds a requeued job about two minutes, its BeginTime; a cluster would
    start it then: the test only shortens the wait). Not at once: slurmd refuses a job
    credential issued in the second it revoked the job's last one ("Job N already killed, do
    not launch batch job"), and SLURM then ends the job as non-startable without a result,
    which submitit cannot see here (no accounting, no sacct): the sweep would wait forever.

    lift_limit: once the run has checkpointed at a warning, give the requeued job 10 minutes,
    so that it runs to its end (one warning, checkpoint and continuation is the point, and
    each further 2-minute job would spend most of its time starting)."""
    deadline = time.time() + timeout
    pending_since: dict[tuple[str, str], float] = {}
    failed_since: dict[str, float] = {}
    while proc.poll() is None and time.time() < deadline:
        for job in job_ids(sweep):
            restarts, state = job_field(slurm, job, "Restarts"), job_field(slurm, job, "JobState")
            if restarts == "0":
                continue
            # a requeued job SLURM ended without a result: the sweep would wait the whole timeout
            # (a time limit's next warning can fail a job as it exits, after its result: the
            # sweep then ends within seconds)
            if state in ("FAILED", "NODE_FAIL", "BOOT_FAIL"):
                if time.time() - failed_since.setdefault(job, time.time()) > 60 and proc.poll() is None:
                    proc.kill()
                    pytest.fail(f"SLURM ended job {job} as {state}\n{what_slurm_says(slurm, sweep)}")
            if state != "PENDING":
                continue
            if time.time() - pending_since.setdefault((job, restarts), time.time()) >= REQUEUE_SETTLE_S:
                runs = [status(p.parent) for p in sweep.glob("*/status.json")]
                checkpointed = any(r.get("status") == "interrupted" for r in runs)
                more = ["TimeLimit=10"] if lift_limit and checkpointed else []
                # (SLURM may start it between the look and the update: "no longer pending")
                slurm_cmd(slurm, "scontrol", "update", f"jobid={job}", "StartTime=now", *more, check=False)
        time.sleep(0.5)
    if proc.poll() is None:
        proc.kill()
        pytest.fail(f"the sweep did not end in {timeout:.0f} s\n{what_slurm_says(slurm, sweep)}")


def what_slurm_says(slurm: dict, sweep: Path) -> str:
    """The sweep's jobs as scontrol shows them and the end of slurmd's log: why a job hangs."""
    jobs = "".join(slurm_cmd(slurm, "scontrol", "show", "job", j, check=False) for j in job_ids(sweep))
    log = Path(slurm["SLURM_CONF"]).with_name("slurmd.log")
    tail = log.read_text(errors="replace").splitlines()[-30:] if log.is_file() else ["(no slurmd.log)"]
    return jobs + "slurmd.log:\n" + "\n".join(tail)


@pytest.mark.parametrize("how", ["scancel_usr1", "time_limit"])
def test_a_preempted_job_checkpoints_is_requeued_and_continues_its_run(slurm, tmp_path, request, how):
    """scancel --signal=USR1 (a pre-emption), or a time limit of 2 minutes (SLURM sends
    submitit's USR2 signal_delay_s before it): the job finishes its episode, checkpoints, is
    requeued, and the requeued job continues its own run directory from last.pt, the replay
    buffer included: its metrics are the uninterrupted run's, frame for frame."""
    sweep = tmp_path / "sweep"
    limited = how == "time_limit"
    run, frames = (RUN_LIMITED, FRAMES_LIMITED) if limited else (RUN, FRAMES)
    uninterrupted = request.getfixturevalue("uninterrupted_limited" if limited else "uninterrupted")
    # (a warning that comes before ddpg has started is submitit's alone: that job is requeued
    # without a checkpoint and warned again, so it may take more than the preset's 3 requeues)
    limit = [
        "hydra.launcher.timeout_min=2",
        "hydra.launcher.signal_delay_s=90",
        "hydra.launcher.max_num_timeout=8",
    ]
    args = ["train", "-m", *LAUNCHER, *(limit if limited else []), *run, f"hydra.sweep.dir={sweep}"]
    proc, out = sweep_in_background(args, tmp_path, slurm)
    if how == "scancel_usr1":
        run_dir = training(sweep)
        (job,) = job_ids(sweep)
        slurm_cmd(slurm, "scancel", "--signal=USR1", job)
        assert wait_for(lambda: status(run_dir).get("status") == "interrupted", 120, every=0.1)
        stopped = status(run_dir)
        assert stopped["signal"] == "SIGUSR1" and 1000 <= stopped["frames"] < FRAMES, stopped
    until_done(proc, slurm, sweep, lift_limit=limited)
    assert proc.returncode == 0, out.read_text()[-3000:]
    run_dir = the_job(sweep)
    (job,) = job_ids(sweep)
    assert status(run_dir)["status"] == "done" and status(run_dir)["frames"] == frames
    assert curve(run_dir) == uninterrupted
    log = (sweep / ".submitit" / job / f"{job}_0_log.err").read_text()  # ddpg writes to stderr
    continued = re.findall(r"an earlier job stopped at frame ([\d,]+) \(interrupted\); continuing it", log)
    assert continued, log[-3000:]
    if how == "scancel_usr1":
        assert continued == [f"{stopped['frames']:,}"]
    else:
        assert "stopped by SIGUSR2" in log, log[-3000:]  # SLURM's warning, not the end of the run
    restarts = int(job_field(slurm, job, "Restarts"))
    assert restarts >= len(continued)
    assert wait_for(lambda: job_field(slurm, job, "JobState") == "COMPLETED", 60, every=0.5)
    print(f"{how}: requeued {restarts} time(s), continued at frames {continued}")


def test_a_second_copy_of_a_running_job_is_refused_and_nothing_is_lost(slurm, tmp_path, uninterrupted):
    """The same sweep submitted twice into one sweep directory while the first is training:
    the copy's job is refused by the run lock (its sweep exits 1 and says the job is running
    in another process), and the first run ends as if alone."""
    sweep = tmp_path / "sweep"
    args = ["train", "-m", *LAUNCHER, *RUN, f"hydra.sweep.dir={sweep}"]
    first, out = sweep_in_background(args, tmp_path, slurm)
    run_dir = training(sweep)
    (first_job,) = job_ids(sweep)
    second = run_ddpg(args, tmp_path, timeout=600, env=slurm)
    assert status(run_dir)["status"] == "running", "the first job ended before its copy was refused"
    assert second.returncode == 1, second.stderr[-3000:]
    assert "1 of 1 sweep jobs failed (1 still running in another process)" in second.stderr
    (copy,) = [j for j in job_ids(sweep) if j != first_job]
    log = (sweep / ".submitit" / copy / f"{copy}_0_log.err").read_text()
    assert "is being written by pid" in log and "one writer at a time" in log, log[-3000:]
    until_done(first, slurm, sweep)
    assert first.returncode == 0, out.read_text()[-3000:]
    assert status(run_dir)["status"] == "done" and curve(run_dir) == uninterrupted


def test_the_figure_is_one_array_of_jobs(slurm, tmp_path):
    """`+experiment=paper_figure hydra/launcher=slurm` on a small budget: 2 tasks x 2
    variants x 1 seed are 4 jobs of one SLURM array, each a figure cell `ddpg plot` reads."""
    sweep = tmp_path / "figure"
    t0 = time.time()
    proc = run_ddpg(
        [
            "train",
            "-m",
            "+experiment=paper_figure",
            *LAUNCHER,
            "env=pendulum_swingup,cartpole_balance",
            "variant=target,target_bn",
            "seed=200",
            "train.frames=3000",
            "agent.warmup_frames=1000",
            "eval.every=3000",
            "eval.episodes=1",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
        timeout=900,
        env=slurm,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ids = job_ids(sweep)
    assert len(ids) == 4 and len({i.split("_")[0] for i in ids}) == 1, ids  # one array, 4 tasks
    cells = {
        (status(p)["status"], frames_logged(p)) for p in sweep.iterdir() if (p / "status.json").is_file()
    }
    assert cells == {("done", 3000)}, cells
    proc = run_ddpg(["plot", str(sweep), "random_episodes=2"], tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    groups = {(r["task"], r["group"]) for r in csv.DictReader((sweep / "scores.csv").open())}
    assert len(groups) == 4, groups
    print(f"4 figure cells through SLURM in {time.time() - t0:.0f} s")
