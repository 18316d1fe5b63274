"""Does the README's five-minute block run as pasted, and how long does it take?

Clones this checkout's HEAD into a temporary directory (a clean clone, as a newcomer has),
runs `make install` there (timed apart: it is the set-up, not the block), then runs the
README's block, the lines between `<!-- five-minutes -->` and `<!-- /five-minutes -->`, one
after another in one bash session at the clone's root, exactly as written. Prints a table
of each command's wall time and exit status, and writes bench/results/readme_block.json
(with the CPU, and the load beside it: a busy machine makes it slower).

    .venv/bin/python bench/readme_block.py            # exit 1 if a command fails
    .venv/bin/python bench/readme_block.py --keep     # leave the clone for a look
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ddpg_cli.runs import cpu_model  # noqa: E402


def block(readme: str) -> list[str]:
    """The README's five-minute commands, as written (indented code, four spaces)."""
    found = re.search(r"<!-- five-minutes -->\n(.*?)<!-- /five-minutes -->", readme, re.S)
    if not found:
        raise SystemExit("README.md has no <!-- five-minutes --> block")
    return [line[4:] for line in found.group(1).splitlines() if line.startswith("    ")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", action="store_true", help="keep the clone")
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "readme_block.json"))
    args = parser.parse_args()
    commands = block((ROOT / "README.md").read_text())
    tmp = Path(tempfile.mkdtemp(prefix="readme-"))
    clone = tmp / "ddpg"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=clone, capture_output=True, text=True)
    head = rev.stdout.strip()
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    t0 = time.perf_counter()
    install = subprocess.run(["make", "install"], cwd=clone, env=env, capture_output=True, text=True)
    install_s = time.perf_counter() - t0
    rows = [{"command": "make install", "seconds": install_s, "rc": install.returncode}]
    if install.returncode == 0:
        # one bash session, so that `. .venv/bin/activate` holds for the lines after it
        script = "set -e\n" + "".join(
            f's=$(date +%s.%N); {c}; echo "__timed__ $(date +%s.%N) $s" >&2\n' for c in commands
        )
        t1 = time.perf_counter()
        proc = subprocess.run(["bash", "-c", script], cwd=clone, env=env, capture_output=True, text=True)
        block_s = time.perf_counter() - t1
        times = [float(a) - float(b) for a, b in re.findall(r"__timed__ (\S+) (\S+)", proc.stderr)]
        for i, command in enumerate(commands):
            ran = i < len(times)
            failed = not ran and i == len(times)
            rows.append(
                {
                    "command": command,
                    "seconds": times[i] if ran else None,
                    "rc": 0 if ran else (proc.returncode if failed else None),
                }
            )
        if proc.returncode:
            print(proc.stderr[-3000:], file=sys.stderr)
    else:
        block_s = None
        print(install.stderr[-3000:], file=sys.stderr)
    load = os.getloadavg()[0]
    print(f"{'seconds':>8}  rc  command")
    for row in rows:
        sec = "-" if row["seconds"] is None else f"{row['seconds']:.1f}"
        rc = "-" if row["rc"] is None else str(row["rc"])
        print(f"{sec:>8}  {rc:>2}  {row['command']}")
    total = "-" if block_s is None else f"{block_s:.1f}"
    print(f"the block: {total} s; make install: {install_s:.1f} s; {cpu_model()}; load {load:.1f}")
    ok = all(row["rc"] == 0 for row in rows)
    result = {
        "commit": head,
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "load_average_1min_at_end": load,
        "block_seconds": block_s,
        "install_seconds": install_s,
        "commands": rows,
        "all_ran": ok,
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    if args.keep:
        print(f"clone kept: {clone}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
