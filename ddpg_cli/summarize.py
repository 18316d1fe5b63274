"""`ddpg summarize DIR [by=...]`: a ranked table of a sweep's override combinations.

Per combination (seeds pooled): runs done / failed, mean +- std and best of each run's final
(or best, `objective=best`) eval return, frames reached, mean wall time. Ranked best first;
written to DIR/summary.csv as well. Reads the run directories only (see runs.py).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from rich.table import Table

from ddpg_cli.errors import UserError
from ddpg_cli.metrics import console, print_table
from ddpg_cli.runs import Run, check_keys, find_runs, skipped_line, started
from ddpg_cli.runtime import check_choice


def varying_keys(runs: list[Run]) -> list[str]:
    """Overridden keys whose value differs between runs; seed left out (it is pooled)."""
    keys = {k for run in runs for k in run.task_overrides()} - {"seed"}
    return sorted(k for k in keys if len({run.value(k) for run in runs}) > 1)


MAX_KEY_COLUMNS = 3
"""Without `by=`, at most this many varying keys get a column of their own (the ones with
the most distinct values); the others share one wrapped column, so that the table stays
readable however many keys a mixed history varies."""


def column_keys(runs: list[Run], keys: list[str]) -> tuple[list[str], list[str]]:
    """(keys shown as columns, keys folded into the `other overrides` column)."""
    ranked = sorted(keys, key=lambda k: (-len({run.value(k) for run in runs}), k))
    return sorted(ranked[:MAX_KEY_COLUMNS]), sorted(ranked[MAX_KEY_COLUMNS:])


def summarize_runs(runs: list[Run], keys: list[str], objective: str) -> list[dict]:
    groups: dict[tuple[str, ...], list[Run]] = defaultdict(list)
    for run in runs:
        groups[tuple(run.value(k) for k in keys)].append(run)
    rows = []
    for combo, members in groups.items():
        got = [r.best_eval if objective == "best" else r.final_eval for r in members if r.status == "done"]
        values = [v for v in got if v is not None and math.isfinite(v)]
        row: dict[str, Any] = {k: v for k, v in zip(keys, combo, strict=True)}
        row |= {
            "runs": len(members),
            "done": sum(r.status == "done" for r in members),
            "failed": sum(r.status in ("failed", "crashed") for r in members),
            "mean": float(np.mean(values)) if values else math.nan,
            "std": float(np.std(values)) if values else math.nan,
            "best": float(np.max(values)) if values else math.nan,
            "frames": max(r.frames for r in members),
            "wall_time_s": float(np.mean([r.wall_time for r in members])),
        }
        rows.append(row)
    rows.sort(key=lambda r: (math.isnan(r["mean"]), -r["mean"] if not math.isnan(r["mean"]) else 0))
    for rank, row in enumerate(rows, 1):
        row["rank"] = rank
    return rows


def _f(x: float, digits: int = 1) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


def summarize(cfg) -> float:
    check_choice("objective", cfg.objective, ("final", "best"))
    root = Path(cfg.dir)
    runs, never = started(find_runs(root))
    if never:
        console.print(f"[yellow]note:[/] {skipped_line(never, root)}")
    if not runs:
        raise UserError(f"no run under {root} has logged anything yet")
    keys = [k.strip() for k in str(cfg.by).split(",") if k.strip()] if cfg.by else varying_keys(runs)
    if cfg.by:
        check_keys(runs, keys, "by")
    rows = summarize_runs(runs, keys, str(cfg.objective))
    out = root / "summary.csv"
    columns = ["rank", *keys, "runs", "done", "failed", "mean", "std", "best", "frames", "wall_time_s"]
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    shown, folded = (keys, []) if cfg.by else column_keys(runs, keys)
    table = Table(
        title=f"{root}: {cfg.objective} eval return over seeds, best first",
        caption=f"{len(rows)} groups of {len(runs)} runs (seeds pooled)"
        + (f"; grouped by {len(keys)} varying keys" if folded else ""),
    )
    table.add_column("#", no_wrap=True)
    for key in shown:
        table.add_column(key, overflow="fold")
    if folded:
        table.add_column("other overrides", overflow="fold")
    for col in ("done/runs", "mean ± std", "best", "frames", "wall s"):
        table.add_column(col, overflow="fold")
    for r in rows:
        other = [", ".join(f"{k}={r[k]}" for k in folded)] if folded else []
        runs_text = f"{r['done']}/{r['runs']}" + (f" ({r['failed']} failed)" if r["failed"] else "")
        table.add_row(
            str(r["rank"]),
            *(r[k] for k in shown),
            *other,
            runs_text,
            f"{_f(r['mean'])} ± {_f(r['std'])}",
            _f(r["best"]),
            f"{r['frames']:,}",
            f"{r['wall_time_s']:.0f}",
        )
    print_table(table)
    console.print(f"{len(rows)} groups; wrote {out}")
    return float(len(rows))
