"""Metric sinks (CSV, TensorBoard) and the rich console: progress bar and summary table."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

CSV_COLUMNS = [
    "step",
    "kind",
    "episode",
    "wall_time",
    "return",
    "length",
    "critic_loss",
    "actor_loss",
    "q_mean",
    "sps",
]

console = Console(stderr=True)
if not console.is_terminal and "COLUMNS" not in os.environ:
    console = Console(stderr=True, width=160)  # logs and pipes: room for the tables


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


class CSVSink:
    """metrics.csv: one row per train episode (kind=train) and per evaluation (kind=eval)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._file = self.path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: _fmt(row.get(k, "")) for k in CSV_COLUMNS})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class TensorBoardSink:
    def __init__(self, log_dir: Path, purge_step: int | None = None) -> None:
        from torch.utils.tensorboard import SummaryWriter

        # purge_step drops events logged past a resumed checkpoint
        self._writer = SummaryWriter(log_dir=str(log_dir), purge_step=purge_step)

    def write(self, row: dict[str, Any]) -> None:
        kind, step = row["kind"], int(row["step"])
        for key in ("return", "length", "critic_loss", "actor_loss", "q_mean", "sps"):
            value = row.get(key)
            if isinstance(value, int | float) and not math.isnan(value):
                self._writer.add_scalar(f"{kind}/{key}", value, step)

    def close(self) -> None:
        self._writer.close()


class Metrics:
    """Fan one row out to every sink."""

    def __init__(self, run_dir: Path, tensorboard: bool, purge_step: int | None = None) -> None:
        self.sinks: list[Any] = [CSVSink(run_dir / "metrics.csv")]
        if tensorboard:
            self.sinks.append(TensorBoardSink(run_dir / "tb", purge_step))

    def write(self, row: dict[str, Any]) -> None:
        for sink in self.sinks:
            sink.write(row)

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


def read_csv(path: Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def progress_bar(total: int, enabled: bool) -> Progress:
    return Progress(
        TextColumn("[bold]train[/]"),
        BarColumn(),
        TextColumn("{task.completed:>9,}/{task.total:,} frames"),
        TextColumn("{task.fields[sps]:>6.0f} sps"),
        TextColumn("ep {task.fields[ep_return]}"),
        TextColumn("eval {task.fields[eval_return]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=not enabled,
        refresh_per_second=4,
    )


def summary_table(title: str, rows: dict[str, Any]) -> Table:
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("key", style="bold")
    table.add_column("value", overflow="fold")
    for key, value in rows.items():
        table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
    return table
