"""What a benchmark or a recorded result was measured on (imported by the scripts beside it):
the package's own `cpu_model`, which every run's status.json records too; the versions of
the packages a result depends on; and what a committed result keeps of each run's
provenance."""

from __future__ import annotations

import json
import sys
from importlib import metadata
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ddpg_cli.runs import Run, cpu_capability, cpu_model  # noqa: E402

__all__ = ["cpu_capability", "cpu_model", "run_provenance", "versions"]

PACKAGES = ("ddpg", "torch", "numpy", "mujoco", "dm-control", "gymnasium", "hydra-core", "rliable")


def versions() -> dict[str, str | None]:
    """This machine's CPU and torch's capability on it, the versions of PACKAGES (None: not
    installed) and Python's."""
    return {
        "cpu": cpu_model(),
        "cpu_capability": cpu_capability(),
        **{p: _version(p) for p in PACKAGES},
        "python": sys.version.split()[0],
    }


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def run_provenance(run: Run) -> dict:
    """A run's status, frames, wall time and the CPU it trained on (from its status.json;
    None for runs from before status.json recorded it)."""
    path = run.path / "status.json"
    status = json.loads(path.read_text()) if path.is_file() else {}
    return {
        "status": run.status,
        "frames": run.frames,
        "wall_time_s": round(run.wall_time, 1),
        "cpu": status.get("cpu"),
    }
