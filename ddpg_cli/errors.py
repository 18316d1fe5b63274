"""Errors a user can cause: reported as one line and a non-zero exit, never a traceback."""

from __future__ import annotations

import sys


class DdpgError(Exception):
    """An error reported as one line `ddpg: error: ...` and exit code `exit_code`."""

    exit_code = 1


class UserError(DdpgError):
    """Bad input from the user (config, paths, checkpoints). The message is one line."""

    exit_code = 2


class Diverged(DdpgError):
    """Training produced a non-finite loss or parameter; the last good checkpoint is kept."""

    exit_code = 3


def first_line(err: BaseException) -> str:
    """An exception's message cut to its first line (its type's name if it has none)."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def report(err: BaseException) -> None:
    print(f"ddpg: error: {first_line(err)}", file=sys.stderr, flush=True)
