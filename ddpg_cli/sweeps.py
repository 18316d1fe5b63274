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
        failed = []
        for job in jobs:
            status = status_of(job)
            if status not in ("done", "interrupted"):
                failed.append(job.name)
        SweepReport.failed = failed
        if failed:
            print(
                f"ddpg: error: {len(failed)} of {len(jobs)} sweep jobs failed (their "
                f"status.json says why): {'; '.join(failed)}",
                file=sys.stderr,
                flush=True,
            )
