"""Metric sinks (CSV, TensorBoard, Weights & Biases) and the rich console: progress bar and
summary table.

Every row goes through `Metrics.write` to every sink, and every eval video through
`Metrics.video`; a tracking sink that fails mid-run is dropped with one warning, never the run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import uuid
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from ddpg_cli.config import LoggerConfig

CSV_COLUMNS = [
    "frame",
    "kind",
    "episode",
    "episodes",
    "wall_time",
    "return",
    "length",
    "critic_loss",
    "actor_loss",
    "q_mean",
    "sps",
]

# soft_wrap: a message is one line however narrow the terminal (rich would break it at the
# width, and a user's grep or a test would see two); tables still fit the width
console = Console(stderr=True, soft_wrap=True)
if not console.is_terminal and "COLUMNS" not in os.environ:
    console = Console(stderr=True, width=160, soft_wrap=True)  # logs and pipes: room for the tables


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


def upgrade_row(row: dict[str, str]) -> dict[str, str]:
    """A metrics.csv row written before the `frame` and `episodes` columns, in today's: `step`
    is `frame`; an eval row's `length` (its number of episodes) is `episodes`."""
    row = dict(row)
    if "step" in row:
        row["frame"] = row.pop("step")
    if row.get("kind") == "eval" and "episodes" not in row:
        row["episodes"], row["length"] = row.get("length", ""), ""
    return row


def replace_file(path: Path, write) -> None:
    """`write(f)` into PATH.tmp (text, newline="" as csv wants), then one rename over `path`:
    a reader sees the old file or the new one, never half of it."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        write(f)
    os.replace(tmp, path)


def write_csv(path: Path, fields, rows) -> None:
    """A whole CSV (header and rows) written over `path` by `replace_file`."""

    def write(f) -> None:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)

    replace_file(path, write)


def upgrade_csv(path: Path) -> None:
    """An older metrics.csv (a run being resumed) rewritten in today's columns (`upgrade_row`)."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames == CSV_COLUMNS:
            return
        rows = [upgrade_row(r) for r in reader]
    write_csv(path, CSV_COLUMNS, rows)


class CSVSink:
    """metrics.csv: one row per train episode (kind=train) and per evaluation (kind=eval)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            upgrade_csv(self.path)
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


SCALARS = ("return", "length", "episodes", "critic_loss", "actor_loss", "q_mean", "sps")
"""The columns the tracking sinks log, as `<kind>/<column>` against the frame."""


def scalars(row: dict[str, Any]) -> dict[str, float]:
    values = {f"{row['kind']}/{key}": row.get(key) for key in SCALARS}
    return {k: v for k, v in values.items() if isinstance(v, int | float) and not math.isnan(v)}


class TensorBoardSink:
    def __init__(self, log_dir: Path, purge_step: int | None = None) -> None:
        from torch.utils.tensorboard import SummaryWriter

        # purge_step drops events logged past a resumed checkpoint
        self._writer = SummaryWriter(log_dir=str(log_dir), purge_step=purge_step)

    def write(self, row: dict[str, Any]) -> None:
        for tag, value in scalars(row).items():
            self._writer.add_scalar(tag, value, int(row["frame"]))

    def video(self, tag: str, path: Path, frames: list, fps: int, step: int) -> None:
        """An animated GIF in the images tab (torch's add_video needs moviepy)."""
        from tensorboard.compat.proto.summary_pb2 import Summary

        from ddpg_cli.video import gif_bytes

        height, width = frames[0].shape[:2]
        image = Summary.Image(
            height=height, width=width, colorspace=3, encoded_image_string=gif_bytes(frames, fps)
        )
        self._writer._get_file_writer().add_summary(
            Summary(value=[Summary.Value(tag=tag, image=image)]), step
        )

    def close(self) -> None:
        self._writer.close()


class WandbSink:
    """A W&B run named after the run directory, holding the resolved config; its files go
    under RUN_DIR/wandb/. The run's id is kept in RUN_DIR/wandb.json, so `resume=RUN_DIR`
    continues the same W&B run. Rows are logged against `frame`; rows a resume redoes are
    logged again (W&B cannot drop them as CSV and TensorBoard do)."""

    STATE = "wandb.json"

    def __init__(self, run_dir: Path, logger_cfg: LoggerConfig, config: dict) -> None:
        import wandb

        from ddpg_cli.errors import UserError, first_line

        state_path = run_dir / self.STATE
        state = json.loads(state_path.read_text()) if state_path.is_file() else {}
        run_id = state.get("id") or uuid.uuid4().hex[:8]
        group = state.get("group", logger_cfg.wandb_group)
        mode = str(logger_cfg.wandb_mode)
        try:
            self.run = wandb.init(
                project=logger_cfg.wandb_project,
                entity=logger_cfg.wandb_entity,
                group=group,
                tags=[str(t) for t in logger_cfg.wandb_tags],
                name=run_dir.name,
                id=run_id,
                resume="allow",
                dir=str(run_dir),
                mode=mode,  # type: ignore[arg-type]
                config=config,
                settings=wandb.Settings(console="off"),
            )
        except Exception as err:  # wandb raises its own kinds for no key, no network, ...
            raise UserError(
                f"W&B did not start in {mode} mode ({type(err).__name__}: {first_line(err)}); "
                "nothing was trained. Rerun with logger.wandb_mode=offline (sync it later with "
                "`wandb sync`) or logger.wandb=false"
            ) from None
        state_path.write_text(json.dumps({"id": run_id, "group": group}) + "\n")
        self.run.define_metric("frame")
        self.run.define_metric("*", step_metric="frame")

    def write(self, row: dict[str, Any]) -> None:
        self.run.log({"frame": int(row["frame"]), **scalars(row)})

    def video(self, tag: str, path: Path, frames: list, fps: int, step: int) -> None:
        import wandb

        self.run.log({"frame": step, tag: wandb.Video(str(path), format="mp4")})

    def close(self) -> None:
        self.run.finish()


class Metrics:
    """Fan one row (or video) out to every sink: CSV always, TensorBoard and W&B as
    `logger` says. `config` is the resolved config W&B records."""

    def __init__(
        self,
        run_dir: Path,
        logger_cfg: LoggerConfig,
        purge_step: int | None = None,
        config: dict | None = None,
    ) -> None:
        self.sinks: list[Any] = [CSVSink(run_dir / "metrics.csv")]
        if logger_cfg.tensorboard:
            self.sinks.append(TensorBoardSink(run_dir / "tb", purge_step))
        if logger_cfg.wandb:
            self.sinks.append(WandbSink(run_dir, logger_cfg, config or {}))

    def _each(self, method: str, *args) -> None:
        for sink in list(self.sinks):
            if not hasattr(sink, method):
                continue
            if isinstance(sink, CSVSink):
                getattr(sink, method)(*args)  # the run's own record: its errors stop the run
                continue
            try:
                getattr(sink, method)(*args)
            except Exception as err:
                self.sinks.remove(sink)
                console.print(
                    f"[yellow]warning:[/] {type(sink).__name__} failed ({type(err).__name__}: {err}); "
                    "training goes on without it (metrics.csv has every row)"
                )

    def write(self, row: dict[str, Any]) -> None:
        self._each("write", row)

    def video(self, tag: str, path: Path, frames: list, fps: int, step: int) -> None:
        self._each("video", tag, path, frames, fps, step)

    def close(self) -> None:
        self._each("close")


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


def print_table(table: Table) -> None:
    """A table is drawn to the terminal's width, its title and cells wrapped to fit (messages,
    printed with the console's soft wrap, stay whole lines instead)."""
    console.print(table, soft_wrap=False)


def summary_table(title: str, rows: dict[str, Any]) -> Table:
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("key", style="bold")
    table.add_column("value", overflow="fold")
    for key, value in rows.items():
        if isinstance(value, float):  # no evaluation yet (a run stopped early): nan, -inf
            text = f"{value:.4g}" if math.isfinite(value) else "- (no evaluation yet)"
        else:
            text = str(value)
        table.add_row(key, text)
    return table
