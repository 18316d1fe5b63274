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


def report(err: BaseException) -> None:
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    print(f"ddpg: error: {text}", file=sys.stderr, flush=True)
