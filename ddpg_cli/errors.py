"""Errors a user can cause: reported as one line and a non-zero exit, never a traceback."""

from __future__ import annotations

import sys


class UserError(Exception):
    """Bad input from the user (config, paths, checkpoints). The message is one line."""

    exit_code = 2


def report(err: UserError) -> None:
    print(f"ddpg: error: {err}", file=sys.stderr, flush=True)
