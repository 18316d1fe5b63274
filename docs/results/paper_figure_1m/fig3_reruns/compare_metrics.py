"""Compare a re-run's metrics.csv with the committed run's, cell by cell.

    ../../../../.venv/bin/python compare_metrics.py runs/<run> ../runs/<run> [more pairs ...]

Each row is read as `ddpg plot` and bench/behaviour.py read it (ddpg_cli.metrics: an older
file's columns upgraded to today's). Wall time and frames/s are left out (they depend on
the machine); every other cell must be equal as text for the two runs to have done the same
arithmetic. Exits 1 if any pair differs.
"""

import sys
from pathlib import Path

from ddpg_cli.metrics import CSV_COLUMNS, read_csv, upgrade_row

COLUMNS = [c for c in CSV_COLUMNS if c not in ("wall_time", "sps")]


def compare(a: Path, b: Path) -> int:
    ra, rb = ([upgrade_row(r) for r in read_csv(d / "metrics.csv")] for d in (a, b))
    diff = [
        (i, c, x.get(c), y.get(c))
        for i, (x, y) in enumerate(zip(ra, rb, strict=False))
        for c in COLUMNS
        if x.get(c) != y.get(c)
    ]
    cells = len(COLUMNS) * min(len(ra), len(rb))
    same_len = len(ra) == len(rb)
    print(
        f"{a.name}: {len(ra)} / {len(rb)} rows, {len(COLUMNS)} columns: "
        f"{len(diff):,} of {cells:,} cells differ" + ("" if same_len else " (row counts differ)")
    )
    for i, c, x, y in diff[:3]:
        print(f"  row {i} {c}: {x} != {y}")
    return len(diff) + (not same_len)


if __name__ == "__main__":
    args = [Path(p) for p in sys.argv[1:]]
    if not args or len(args) % 2:
        sys.exit(__doc__)
    bad = sum(compare(args[i], args[i + 1]) for i in range(0, len(args), 2))
    sys.exit(1 if bad else 0)
