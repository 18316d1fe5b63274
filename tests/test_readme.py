"""The README as a newcomer meets it: short, its links there, its five-minute block's train
commands composing as written. (That the block runs as pasted in a clean clone, and how long
it takes, is bench/readme_block.py.)"""

from __future__ import annotations

import re
import shlex
import sys

from tests.conftest import REPO, compose

sys.path.insert(0, str(REPO / "bench"))
from readme_block import block  # noqa: E402

README = (REPO / "README.md").read_text()


def test_the_readme_is_a_short_guide():
    words = len(README.split())
    assert words <= 1500, f"{words} words: the README is the short path; the rest goes to docs/"


def test_every_local_link_in_the_readme_exists():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith("http"):
            assert (REPO / target).exists(), target


def test_the_five_minute_blocks_train_commands_compose_as_written():
    commands = block(README)
    assert commands[0] == ". .venv/bin/activate" and len(commands) >= 5
    trains = [shlex.split(c) for c in commands if c.startswith("ddpg train")]
    assert trains
    for argv in trains:
        overrides = [a for a in argv[2:] if a != "-m" and not a.startswith(("hydra.", "hydra/"))]
        for i, a in enumerate(overrides):  # a sweep's comma list: its first value composes
            if "," in a and not a.startswith(("+", "[")):
                key, _, values = a.partition("=")
                overrides[i] = f"{key}={values.split(',')[0]}"
        cfg = compose(overrides)
        assert cfg.train.frames <= 20_000  # minutes, not the 1M of a real run
