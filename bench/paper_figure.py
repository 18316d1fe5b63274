"""Commit a paper-figure sweep as a result: its runs, `ddpg plot`'s figure, Table 1 and
verdicts, and where and how long the runs ran.

    .venv/bin/python bench/paper_figure.py --out docs/results/paper_figure \\
        --runs outputs/multirun/paper_figure/<date>/*/*/  [--title paper_figure]

Copies each run's config and metrics (never checkpoints) into OUT/runs (runs already there
are kept: batches from several sessions accumulate), then runs `ddpg plot OUT/runs out=OUT`,
which writes plot.png, scores.md, stats.md, table1.md and verdicts.md (ddpg_cli/table1.py),
and writes OUT/provenance.json: per run, its wall time, frames, status and the CPU it trained
on (its status.json), and the package versions of the machine this script ran on.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from machine import run_provenance, versions

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ddpg_cli.runs import export_runs, find_runs  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "paper_figure")
    parser.add_argument("--title", default=None)
    args = parser.parse_args()

    dest = args.out / "runs"
    export_runs(sorted(args.runs), dest)
    ddpg = str(Path(sys.executable).parent / "ddpg")
    title = [f"title={args.title}"] if args.title else []
    subprocess.run([ddpg, "plot", str(dest), f"out={args.out}", *title], check=True, cwd=ROOT)
    provenance_path = args.out / "provenance.json"
    provenance = json.loads(provenance_path.read_text()) if provenance_path.is_file() else {"runs": {}}
    for run in find_runs(dest):
        provenance["runs"].setdefault(run.path.name, run_provenance(run))
    machines = provenance.setdefault("machines", [])
    here = versions()
    if here not in machines:
        machines.append(here)
    provenance_path.write_text(json.dumps(provenance, indent=1, sort_keys=True) + "\n")
    print(f"wrote {provenance_path}")


if __name__ == "__main__":
    main()
