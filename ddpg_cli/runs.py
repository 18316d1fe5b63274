"""Run directories: who may write one, the files `ddpg train` keeps there, and what `ddpg
plot`, `ddpg summarize`, sweeps and bench/ read from them.

A run directory is any directory holding `.hydra/config.yaml`; a sweep directory holds many.
Only files inside the run directories are read: `.hydra/` (config, overrides, group choices),
`metrics.csv` and `status.json`. `RunLock` keeps a run directory to one writer at a time;
`write_status` / `status_of` write and read status.json, `truncate_metrics` cuts metrics.csv
back to a checkpoint, `resume_config` reads the config a resume continues with.
"""

from __future__ import annotations

import csv
import fcntl
import json
import math
import os
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from omegaconf import OmegaConf

from ddpg_cli.errors import UserError
from ddpg_cli.metrics import CSV_COLUMNS, read_csv, replace_file, write_csv


@dataclass
class Run:
    path: Path
    config: Any
    overrides: list[str]
    choices: dict[str, str]
    status: str
    evals: list[tuple[int, float]] = field(default_factory=list)
    frames: int = 0
    wall_time: float = 0.0
    _filled: Any = field(default=None, repr=False, compare=False)

    @property
    def task(self) -> str:
        return str(self.config.env.id)

    @property
    def final_eval(self) -> float | None:
        return self.evals[-1][1] if self.evals else None

    @property
    def best_eval(self) -> float | None:
        return max(v for _, v in self.evals) if self.evals else None

    def task_overrides(self) -> dict[str, str]:
        """The command line's config overrides (`key=value`), hydra's own left out."""
        out = {}
        for item in self.overrides:
            name, _, val = item.lstrip("+~").partition("=")
            if not name.startswith("hydra"):
                out[name] = val
        return out

    def value(self, key: str) -> str:
        """A group's chosen option (`variant`, `noise`) or a config value (`agent.tau`)."""
        if key in self.choices:
            return str(self.choices[key])
        value = OmegaConf.select(self.config, key, default=None)
        if value is None and key in self.task_overrides():
            return self.task_overrides()[key]
        if value is None:  # a key this run's version did not have: the value it ran with
            value = OmegaConf.select(self.filled(), key, default=None)
        return str(value)

    def filled(self):
        """The run's config with the keys its version lacked filled in as it ran
        (config.load_train_config), or as stored when it is not a train config."""
        if self._filled is None:
            from ddpg_cli.config import load_train_config, to_dict

            try:
                self._filled = OmegaConf.create(to_dict(load_train_config(self.config)))
            except Exception:  # noqa: BLE001 - not a train config: nothing to fill
                self._filled = self.config
        return self._filled


class RunLock:
    """One writer per run directory: an exclusive `flock` on DIR/.lock, held while a run
    trains or resumes. The kernel drops the lock when its process ends, however it ends
    (kill -9 included), so a lock left behind by a dead process is never an obstacle. The
    file names the holder (pid and host) for the refusal a second writer gets."""

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / ".lock"
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 256).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise UserError(
                f"{self.run_dir} is being written by {holder}: one writer at a "
                "time (let that run finish, or stop it, then resume)"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on host {socket.gethostname()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def check(self) -> None:
        """Refuse now (one line) if another process holds the lock; hold nothing after."""
        self.acquire().release()

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def row_frame(row: dict[str, str]) -> int:
    """A metrics.csv row's frame count: the `frame` column (`step` in runs from before)."""
    return int(row["frame"] if "frame" in row else row["step"])


def status_of(path: Path) -> str:
    """done, failed, running, or crashed (said running, but its process on this host is gone)."""
    return read_status(path)[0]


def read_status(path: Path) -> tuple[str, dict]:
    """status_of's answer and status.json's fields ({} and `unknown` without a readable one)."""
    file = path / "status.json"
    try:
        data = json.loads(file.read_text()) if file.is_file() else {}
    except (OSError, json.JSONDecodeError):
        data = {}
    status = str(data.get("status", "unknown"))
    if status == "running" and data.get("host") == socket.gethostname() and "pid" in data:
        if not _alive(int(data["pid"])):
            return "crashed", data
    return status, data


def what_a_sweep_job_finds(run_dir: Path, checkpoint_dirs: list[Path]) -> tuple[str, dict]:
    """What a sweep job finds in its own directory before it trains, and status.json's fields:
    `continue` (a run stopped or killed before its last frame, with checkpoints/last.pt in each
    of `checkpoint_dirs`: a SLURM job requeued after pre-emption, or the same sweep started
    again in the same hydra.sweep.dir), `done` (finished: not trained again), else `fresh`."""
    status, fields = read_status(run_dir)
    if status == "done":
        return "done", fields
    stopped = status in ("interrupted", "crashed", "running")
    if stopped and all((d / "checkpoints" / "last.pt").is_file() for d in checkpoint_dirs):
        return "continue", fields
    return "fresh", fields


def _metrics(path: Path) -> tuple[list[tuple[int, float]], int, float]:
    """Eval curve, frames reached and wall time, from metrics.csv."""
    file = path / "metrics.csv"
    if not file.is_file():
        return [], 0, 0.0
    evals, frames, wall = [], 0, 0.0
    for row in read_csv(file):
        frames = max(frames, row_frame(row))
        wall = max(wall, float(row["wall_time"] or 0.0))
        if row.get("kind") == "eval" and row.get("return"):
            evals.append((row_frame(row), float(row["return"])))
    return evals, frames, wall


def read_run(path: Path) -> Run:
    hydra_dir = path / ".hydra"
    config = OmegaConf.load(hydra_dir / "config.yaml")
    overrides_file = hydra_dir / "overrides.yaml"
    overrides = list(OmegaConf.load(overrides_file)) if overrides_file.is_file() else []
    choices: dict[str, str] = {}
    hydra_file = hydra_dir / "hydra.yaml"
    if hydra_file.is_file():
        hydra_cfg = OmegaConf.load(hydra_file)
        found = OmegaConf.select(hydra_cfg, "hydra.runtime.choices", default=None)
        if found is not None:
            found_dict = cast(dict, OmegaConf.to_container(found))
            choices = {str(k): str(v) for k, v in found_dict.items() if not str(k).startswith("hydra/")}
    evals, frames, wall = _metrics(path)
    return Run(path, config, [str(o) for o in overrides], choices, status_of(path), evals, frames, wall)


RESULT_FILES = (
    "metrics.csv",
    "status.json",
    "provenance.json",
    "q.csv.gz",
    ".hydra/config.yaml",
    ".hydra/overrides.yaml",
    ".hydra/hydra.yaml",
)
"""What a committed result keeps of a run directory (never checkpoints or replay buffers)."""


def export_runs(run_dirs: list[Path], dest: Path, names: list[str] | None = None) -> list[Path]:
    """Copy each run's RESULT_FILES into dest/<run dir name>/, or dest/<its name in names>/
    (a name seen twice is an error); returns the new directories. `ddpg plot dest` then
    reads them as it read the originals."""
    import shutil

    out = []
    for run_dir, name in zip(run_dirs, names or [Path(r).name for r in run_dirs], strict=True):
        target = Path(dest) / name
        if target in out:
            raise UserError(f"two runs named {target.name}: export them to different places")
        for name in RESULT_FILES:
            if (Path(run_dir) / name).is_file():
                (target / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(Path(run_dir) / name, target / name)
        out.append(target)
    return out


def find_runs(root: str | Path) -> list[Run]:
    """Every training run under `root` (or `root` itself), in path order."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"not a directory: {root}")
    dirs = sorted({p.parent.parent for p in root.rglob(".hydra/config.yaml")})
    runs = []
    for d in dirs:
        run = read_run(d)
        population = OmegaConf.select(run.config, "population", default=None) or {}
        if population.get("size", 1) > 1 or population.get("seeds"):
            continue  # a population's own directory: its members are the runs
        if OmegaConf.select(run.config, "env.id", default=None) is not None:
            runs.append(run)
    if not runs:
        raise UserError(f"no training runs (directories with .hydra/config.yaml) under {root}")
    return runs


def started(runs: list[Run]) -> tuple[list[Run], list[Run]]:
    """(runs that logged anything, runs that never started: no metrics.csv row, e.g. a config
    that failed validation or a run killed before its first episode)."""
    ran = [r for r in runs if r.frames > 0 or r.evals]
    return ran, [r for r in runs if r not in ran]


def skipped_line(never: list[Run], root: Path) -> str:
    """One line for the runs `started` put aside, with their errors where status.json has one."""
    errors = sorted({str(read_status(r.path)[1].get("error", "")).strip() for r in never} - {""})
    dirs = "run directory" if len(never) == 1 else "run directories"
    text = f"skipped {len(never)} {dirs} under {root} that never started"
    return text + (f" ({'; '.join(errors[:3])}{'; ...' if len(errors) > 3 else ''})" if errors else "")


def config_keys(runs: list[Run]) -> list[str]:
    """Every group name and dotted config key the runs have, or had at the values they ran
    with (what group_by= and by= take)."""

    def walk(node: dict, prefix: str) -> set[str]:
        names = set()
        for k, v in node.items():
            names.add(f"{prefix}{k}")
            if isinstance(v, dict):
                names |= walk(v, f"{prefix}{k}.")
        return names

    keys: set[str] = set()
    for run in runs:
        keys |= set(run.choices) | set(run.task_overrides())
        keys |= walk(cast(dict, OmegaConf.to_container(run.config)), "")
    if runs:  # keys the runs' version lacked, at the values they ran with (Run.filled)
        keys |= walk(cast(dict, OmegaConf.to_container(runs[0].filled())), "")
    return sorted(keys)


def check_keys(runs: list[Run], keys: list[str], what: str) -> None:
    """Refuse (one line, with the closest names) a grouping key that none of the runs has: it
    would put every run in one group named None."""
    import difflib

    known = config_keys(runs)
    for key in keys:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(close)}?" if close else "; e.g. variant, noise, agent.tau"
            raise UserError(f"{what}={key}: no run here has that group or key{hint}")


def truncate_metrics(path: Path, frame: int) -> int:
    """Drop metrics.csv rows past `frame`; returns how many frames past it had been logged."""
    if not path.is_file():
        return 0
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        fields = reader.fieldnames or CSV_COLUMNS
        rows = list(reader)
    logged = max((row_frame(r) for r in rows), default=0)
    write_csv(path, fields, [r for r in rows if row_frame(r) <= frame])
    return max(logged - frame, 0)


SAFE_RESUME_KEYS = (
    "train.frames",
    "logger.progress",
    "logger.tensorboard",
    "logger.wandb",
    "logger.wandb_project",
    "logger.wandb_entity",
    "logger.wandb_group",
    "logger.wandb_tags",
    "logger.wandb_mode",
    "eval.video",
    "eval.video_size",
    "device",
    "threads",
)


def resume_config(cfg, overrides: list[str]):
    """The run's own config for `resume=RUN_DIR`, with only the safe overrides applied."""
    run_dir = Path(cfg.resume)
    stored = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    for item in overrides:
        key = item.lstrip("+~").split("=", 1)[0]
        if key == "resume" or key.startswith("hydra"):
            continue
        if key not in SAFE_RESUME_KEYS:
            raise UserError(
                f"'{item}' would change the run being resumed; with resume= only "
                f"{', '.join(SAFE_RESUME_KEYS)} may be given"
            )
        OmegaConf.update(stored, key, OmegaConf.select(cfg, key))
    stored.resume = str(run_dir)
    from ddpg_cli.config import load_train_config

    return load_train_config(stored)


def record_frames(run_dirs: list[Path], frames: int) -> None:
    """A resume that moves `train.frames` writes the new count into each run dir's
    .hydra/config.yaml (a population's and its members'), atomically and nothing else: the
    run is now one of that many frames, so a later `resume=RUN_DIR` (the command an
    interrupted run prints) continues to it, and its config says how far it was meant to go.
    Called with the run dirs locked, after the config was validated."""
    for d in run_dirs:
        path = Path(d) / ".hydra" / "config.yaml"
        if not path.is_file():
            continue
        stored = OmegaConf.load(path)
        if OmegaConf.select(stored, "train.frames") == frames:
            continue
        OmegaConf.update(stored, "train.frames", frames)
        replace_file(path, lambda f, cfg=stored: OmegaConf.save(cfg, f))


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what platform knows."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


PROVENANCE_PACKAGES = ("torch", "mujoco", "dm-control", "numpy", "gymnasium", "hydra-core")


def source_commit(here: Path | None = None) -> tuple[str | None, bool | None]:
    """The git commit of the ddpg source that is running (of the tree at `here`), and
    whether its tracked files differ from it: an untracked file does not make it dirty (None,
    None: not a git checkout, e.g. an installed wheel)."""
    import subprocess

    # run in the source's directory, not with `git -C <path>`: the tests' guard against
    # unmarked ddpg subprocesses refuses any argument naming a directory called ddpg
    here = Path(__file__).resolve().parent.parent if here is None else here
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10
        )
        if head.returncode != 0:
            return None, None
        status = ["git", "status", "--porcelain", "--untracked-files=no"]
        changes = subprocess.run(status, cwd=here, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None, None
    return head.stdout.strip(), bool(changes.stdout.strip()) if changes.returncode == 0 else None


def cpu_capability() -> str | None:
    """The instruction set torch dispatches its CPU kernels to ("AVX512", "AVX2", ...): two
    machines that both call themselves "AMD EPYC" may differ here, and so in their floats."""
    try:
        import torch

        return str(torch.backends.cpu.get_cpu_capability())
    except (ImportError, AttributeError, RuntimeError):
        return None


def provenance() -> dict:
    """What this process trains with: the source's commit (and whether its tree was clean),
    the CPU and the instruction set torch uses on it, Python and the versions of the packages
    a learning curve depends on."""
    import sys
    from importlib import metadata

    commit, dirty = source_commit()
    versions: dict[str, str | None] = {}
    for name in PROVENANCE_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    versions["python"] = sys.version.split()[0]
    return {
        "commit": commit,
        "dirty": dirty,
        "cpu": cpu_model(),
        "cpu_capability": cpu_capability(),
        "versions": versions,
    }


def record_provenance(run_dir: Path, frame: int, replay: dict | None = None) -> None:
    """provenance.json: one entry for each time the run was (re)started, from `frame` on, with
    `provenance()` (and, for a resume, what it restored of the replay: run_state.ReplayRestored);
    a resume on another commit or machine adds its own."""
    import datetime

    path = Path(run_dir) / "provenance.json"
    entries = json.loads(path.read_text()) if path.is_file() else []
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    entries = [e for e in entries if e.get("from_frame", 0) < frame]  # a resume redoes what followed
    entries.append({"from_frame": int(frame), "started": started, **provenance(), **(replay or {})})
    text = json.dumps(entries, indent=1) + "\n"
    replace_file(path, lambda f: f.write(text))


def replay_lost_at(run_dir: Path) -> list[int]:
    """The frames at which a resume of this run restored less replay than it had (its
    provenance.json's `replay_lost`): where the run stopped being the one its command gives."""
    return [int(e.get("from_frame", 0)) for e in read_provenance(run_dir) if e.get("replay_lost")]


def read_provenance(run_dir: Path) -> list[dict]:
    """A run's provenance.json entries ([] for runs from before it was written)."""
    path = Path(run_dir) / "provenance.json"
    try:
        return json.loads(path.read_text()) if path.is_file() else []
    except (OSError, ValueError):
        return []


def write_status(run_dir: Path, status: str, **fields) -> None:
    """status.json: `running`, `done` or `failed` (with the error), replaced atomically, with
    the CPU that wrote it (a result's timings are that machine's)."""
    fields = {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in fields.items()
    }  # strict JSON: no NaN or Infinity
    text = json.dumps({"status": status, **fields, "cpu": cpu_model()}) + "\n"
    replace_file(Path(run_dir) / "status.json", lambda f: f.write(text))
