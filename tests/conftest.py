"""Shared helpers: Hydra's own compose over the real conf/ tree, and real `ddpg` subprocesses."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
# The installed console script, exactly what a user types; `python -m` only outside a venv.
_SCRIPT = Path(sys.executable).parent / "ddpg"
DDPG = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "ddpg_cli.cli"]

# A run small enough for a test: a few hundred frames, tiny eval, no TensorBoard.
TINY = [
    "train.frames=300",
    "agent.warmup_frames=100",
    "eval.every=200",
    "eval.episodes=1",
    "checkpoint.every=200",
    "logger.progress=false",
]


_COMPOSED: dict[tuple, object] = {}


def compose(overrides: list[str] | None = None, config_name: str = "train"):
    """Hydra's compose of conf/ with `overrides`, as `ddpg` composes it. Each distinct call is
    composed once per process (about a second each, most of a small run's test) and handed
    out as a deep copy, so no caller sees another's changes."""
    import copy

    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from ddpg_cli.cli import conf_dir
    from ddpg_cli.config import register

    key = (config_name, *(overrides or []))
    if key not in _COMPOSED:
        register()
        with initialize_config_dir(config_dir=conf_dir(), version_base="1.3"):
            _COMPOSED[key] = hydra_compose(config_name=config_name, overrides=overrides or [])
    return copy.deepcopy(_COMPOSED[key])


# ---- tiers ----------------------------------------------------------------------------------
# `make test-fast` (-m "not slow and not thorough") runs every test not marked `slow` (learning
# checks) or `thorough` (runs `ddpg` or python as a subprocess, or takes many seconds). The
# marks are written on the tests; a test without them that runs `ddpg` as a subprocess fails
# (no_unmarked_subprocess), so a missing mark shows in the fast tier instead of slowing it.


@pytest.fixture(autouse=True)
def no_unmarked_subprocess(request, monkeypatch):
    if request.node.get_closest_marker("thorough") or request.node.get_closest_marker("slow"):
        yield
        return
    popen_init = subprocess.Popen.__init__

    def refuse(self, args, *rest, **kwargs):
        argv = str(args).split() if isinstance(args, str | os.PathLike) else [str(a) for a in args]
        if any(Path(a).name == "ddpg" or "ddpg_cli" in a for a in argv):
            raise RuntimeError(
                f"{request.node.nodeid} runs ddpg as a subprocess: mark it @pytest.mark.thorough"
            )
        popen_init(self, args, *rest, **kwargs)

    monkeypatch.setattr(subprocess.Popen, "__init__", refuse)
    yield


def pytest_configure(config):
    """Under pytest-xdist each worker takes its share of the cores for torch's threads: two
    workers of two threads each on two cores made the population tests 7-10x slower (34 s
    against 3-5 s), OpenMP's threads waiting on each other."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if workers > 1:
        torch.set_num_threads(max(1, len(os.sched_getaffinity(0)) // workers))


@pytest.fixture(autouse=True)
def torch_threads():
    """A Trainer built in process sets torch's thread count (train.threads, runtime.py); each
    test gets back the count it started with, so no test's numbers depend on the order."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def ddpg_here(tmp_path, monkeypatch, capsys):
    """`ddpg ARGS` in this process, through the CLI's own `main`, from tmp_path: returns
    (exit code, stderr). For the checks of what a user is told, without a subprocess."""
    from absl import logging as absl_logging
    from hydra.core.global_hydra import GlobalHydra

    from ddpg_cli.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr(sys, "argv", ["ddpg"])

    def call(args: list[str]) -> tuple[int, str]:
        GlobalHydra.instance().clear()
        capsys.readouterr()
        # Hydra's logging set-up closes every existing handler; absl's closes its stream
        # unless that is sys.stderr, and it holds whatever stderr was when absl first logged
        # (pytest's own capture, in some test orders): this test's stderr while main runs
        absl_handler = absl_logging.get_absl_handler().python_handler
        absl_stream, absl_handler.stream = absl_handler.stream, sys.stderr
        code = 0
        try:
            main(list(args))
        except SystemExit as exit_:
            code = exit_.code if isinstance(exit_.code, int) else 1
        finally:
            GlobalHydra.instance().clear()
            absl_handler.stream = absl_stream
        return code, capsys.readouterr().err

    return call


def run_ddpg(args: list[str], cwd: Path, timeout: float = 300, env: dict | None = None):
    """Run `ddpg ARGS` as a user would; returns the CompletedProcess (text, both streams)."""
    full_env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO), **(env or {})}
    full_env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [*DDPG, *args], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture
def tiny_run(tmp_path):
    """A real `ddpg train` of a few hundred frames on a gymnasium Pendulum; returns its run dir."""

    def make(*overrides: str, env_name: str = "pendulum") -> Path:
        run_dir = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        proc = run_ddpg(["train", f"env={env_name}", *TINY, f"hydra.run.dir={run_dir}", *overrides], tmp_path)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return run_dir

    return make


# ---- resumable runs (test_resume, test_replay) --------------------------------------------
SMALL = [
    "env=pendulum",
    "agent.warmup_frames=300",
    "eval.every=400",
    "eval.episodes=1",
    "checkpoint.every=400",
    "logger.progress=false",
    "logger.tensorboard=false",
    "network.hidden_sizes=[64,64]",
]
# long enough that six kills land before the run ends, even on a machine 3x faster than
# this 2-core one (~600 frames/s with these small networks)
STEPS = 10000
CURVE = ["frame", "kind", "episode", "episodes", "return", "length", "critic_loss", "actor_loss", "q_mean"]


def curve(run_dir: Path) -> list[tuple]:
    """metrics.csv without the wall-clock columns."""
    rows = csv.DictReader((run_dir / "metrics.csv").open())
    return [tuple(r[c] for c in CURVE) for r in rows]


def start(args: list[str], cwd: Path, env: dict | None = None) -> subprocess.Popen:
    full = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.Popen(
        [*DDPG, *args], cwd=cwd, env=full, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def wait_for(pred, timeout: float = 120, every: float = 0.002) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return True
        time.sleep(every)
    return False


def last_step(run_dir: Path) -> int:
    return int(torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["step"])


# ---- agents on random batches (test_agent, test_replay) -----------------------------------
OBS, ACT = 5, 2


def agent_for(*overrides: str):
    """The agent `ddpg train OVERRIDES` would build, for OBS-dim states and ACT-dim actions."""
    from ddpg_cli.agent.ddpg import DDPG
    from ddpg_cli.config import typed

    cfg = typed(compose(list(overrides)))
    torch.manual_seed(0)
    return DDPG(cfg.agent, cfg.network, (OBS,), ACT, torch.device("cpu"))


def random_batch(n: int = 64, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "obs": torch.randn(n, OBS, generator=g),
        "action": torch.rand(n, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(n, generator=g),
        "next_obs": torch.randn(n, OBS, generator=g),
        "terminated": (torch.rand(n, generator=g) < 0.3).float(),
    }


def cancelled_by_batch_norm(module) -> set[str]:
    """Biases that shift the input of a batch norm by a constant (directly, or through one
    linear layer): the batch norm removes the shift, so their exact gradient is zero; and
    the running mean of that batch norm, which follows the shift. Every Sequential inside
    `module` is read, a `Critics`' heads too."""
    names = []
    for prefix, seq in module.named_modules():
        layers = list(seq.named_children()) if isinstance(seq, torch.nn.Sequential) else []
        for i, (n, m) in enumerate(layers):
            after = [type(x) for _, x in layers[i + 1 : i + 3]]
            if not hasattr(m, "bias") or m.bias is None or not after:
                continue
            if after[0] is torch.nn.BatchNorm1d or after[:2] == [torch.nn.Linear, torch.nn.BatchNorm1d]:
                bn = layers[i + 1][0] if after[0] is torch.nn.BatchNorm1d else layers[i + 2][0]
                names += [f"{prefix}.{n}.bias", f"{prefix}.{bn}.running_mean"]
    return set(names)
