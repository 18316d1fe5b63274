"""Compare a re-run's metrics.csv with the committed run's, cell by cell.

    python compare_metrics.py runs/<run> ../runs/<run> [more pairs ...]

Wall time and frames/s are left out (they depend on the machine); every other
cell must be equal as text for the two runs to have done the same arithmetic.
Exits 1 if any pair differs.
"""

import csv
import sys
from pathlib import Path

SKIP = ("wall_time", "sps")


def compare(a: Path, b: Path) -> int:
    with open(a / "metrics.csv") as fa, open(b / "metrics.csv") as fb:
        ra, rb = list(csv.DictReader(fa)), list(csv.DictReader(fb))
    cols = [c for c in ra[0] if c not in SKIP]
    diff = [
        (i, c, x[c], y[c]) for i, (x, y) in enumerate(zip(ra, rb, strict=False)) for c in cols if x[c] != y[c]
    ]
    cells = len(cols) * min(len(ra), len(rb))
    same_len = len(ra) == len(rb)
    print(
        f"{a.name}: {len(ra)} / {len(rb)} rows, {len(cols)} columns: "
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
