"""What a sweep says when it ends: a Hydra callback, registered in conf/train.yaml."""

from __future__ import annotations

import sys
from pathlib import Path

from hydra.experimental.callback import Callback


class SweepReport(Callback):
    """A Hydra callback (conf/train.yaml) that reads each job's status.json once a sweep
    has run every job, names the jobs that failed, and makes `ddpg train -m` exit 1."""

    failed: list[str] = []

    def on_multirun_end(self, config, **_) -> None:
        from ddpg_cli.runs import status_of

        sweep = Path(str(config.hydra.sweep.dir))
        jobs = sorted(p.parent for p in sweep.glob("*/status.json"))
        by_status: dict[str, list[str]] = {}
        for job in jobs:
            by_status.setdefault(status_of(job), []).append(job.name)
        failed = [n for s, names in by_status.items() if s not in ("done", "interrupted") for n in names]
        SweepReport.failed = failed
        stopped = by_status.get("interrupted", [])
        if stopped:
            print(
                f"ddpg: {len(stopped)} of {len(jobs)} sweep jobs stopped by a signal before their last "
                f"frame (checkpoint written; ddpg train resume=DIR continues each): {'; '.join(stopped)}",
                file=sys.stderr,
                flush=True,
            )
        if failed:
            running = by_status.get("running", [])
            also = f" ({len(running)} still running in another process)" if running else ""
            print(
                f"ddpg: error: {len(failed)} of {len(jobs)} sweep jobs failed{also} (their "
                f"status.json says why): {'; '.join(failed)}",
                file=sys.stderr,
                flush=True,
            )
