"""The mutation check: does `make test-fast` catch a wrong rule in the update that runs by
default (agent.update=fused, with the rules it shares in agent/rules.py)? Each mutant changes
one rule in a copy of this checkout; the fast tier runs on it (stopping at its first
failure) and must fail. Exit 1 if any survives.

    .venv/bin/python bench/mutants.py [--only NAME ...] [--out FILE]

A copy per mutant (the tracked files, git ls-files), run with this venv; the copy's own
ddpg_cli is the one imported (python -m pytest from the copy). The table gives, per mutant,
whether it was caught, by which test first, and how long the fast tier ran on it. Writes
bench/results/mutants.json.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "mutants.json"
FUSED = "ddpg_cli/agent/fused.py"
RULES = "ddpg_cli/agent/rules.py"  # the rules every implementation shares
# name: (file, the text as it is, the text mutated); each text appears exactly once
MUTANTS = {
    "clipped double Q takes the max": (
        RULES,
        "else torch.stack(qs).min(dim=0).values",
        "else torch.stack(qs).max(dim=0).values",
    ),
    "target smoothing noise not clipped": (
        RULES,
        "eps = (torch.randn_like(next_a) * sigma).clamp_(-clip, clip)",
        "eps = torch.randn_like(next_a) * sigma",
    ),
    "the second critic's target never soft-updated": (
        FUSED,
        "            rules.polyak_(self.target_flat, self.flat, self.tau)",
        "            k = self.n_actor + (self.flat.numel() - self.n_actor) // len(self.critics)\n"
        "            rules.polyak_(self.target_flat[:k], self.flat[:k], self.tau)",
    ),
    "actor delay ignored": (FUSED, "if rules.actor_steps(self.updates, self.actor_delay):", "if True:"),
    "n-step bootstrap discounted by gamma, not gamma**n": (
        RULES,
        "return torch.addcmul(reward, next_q, (1.0 - terminated) * discount)",
        "return torch.addcmul(reward, next_q, (1.0 - terminated), value=gamma)",
    ),
    "the pre-tanh penalty's sign flipped": (
        FUSED,
        "add_(u, alpha=2.0 * self.pre_tanh_penalty / u.numel())",
        "add_(u, alpha=-2.0 * self.pre_tanh_penalty / u.numel())",
    ),
    "termination does not stop the bootstrap (n-step)": (
        RULES,
        "return torch.addcmul(reward, next_q, (1.0 - terminated) * discount)",
        "return torch.addcmul(reward, next_q, discount)",
    ),
    "reward scale ignored": (RULES, "        reward = reward * reward_scale\n", "        reward = reward\n"),
    "importance weights ignored": (
        FUSED,
        "wdiff = diff if weights is None else diff * weights",
        "wdiff = diff",
    ),
    "soft update at 1 - tau": (
        FUSED,
        "            rules.polyak_(self.target_flat, self.flat, self.tau)",
        "            rules.polyak_(self.target_flat, self.flat, 1.0 - self.tau)",
    ),
    "the Huber loss's slope not clipped (agent.huber)": (
        RULES,
        "return diff if huber <= 0 else diff.clamp(-huber, huber)",
        "return diff",
    ),
    "actor follows the last critic, not the first": (
        FUSED,
        "        head = self.critics[0]\n        q_pi",
        "        head = self.critics[-1]\n        q_pi",
    ),
}


# the fast tier runs on each mutant: these files first, so that a caught one stops early
FIRST = ("tests/test_reference.py", "tests/test_td3.py", "tests/test_agent.py")


def copy_tree(dest: Path) -> None:
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files"], check=True, capture_output=True, text=True)
    for name in files.stdout.splitlines():
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def run_mutant(name: str, tmp: Path) -> dict:
    path, old, new = MUTANTS[name]
    tree = tmp / re.sub(r"\W+", "_", name)
    copy_tree(tree)
    source = (tree / path).read_text()
    if source.count(old) != 1:
        raise SystemExit(f"mutant '{name}': its text is in {path} {source.count(old)} times, not once")
    (tree / path).write_text(source.replace(old, new))
    t0 = time.perf_counter()
    env = {"PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl", "PYTHONPATH": str(tree), "HOME": str(tmp)}
    fast = [
        sys.executable,
        "-m",
        "pytest",
        "-x",
        "-q",
        "-p",
        "no:cacheprovider",
        "-m",
        "not slow and not thorough",
    ]
    # the update's own test files first, so that a caught mutant stops early; then the whole tier
    for paths in (FIRST, ("tests",)):
        proc = subprocess.run([*fast, *paths], cwd=tree, env=env, capture_output=True, text=True)
        if proc.returncode:
            break
    failed = re.findall(r"^FAILED (\S+)", proc.stdout, re.M)
    shutil.rmtree(tree)
    return {
        "mutant": name,
        "caught": proc.returncode != 0 and bool(failed),
        "by": failed[0] if failed else None,
        "seconds": round(time.perf_counter() - t0, 1),
        "tail": proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=list(MUTANTS), default=list(MUTANTS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        for name in args.only:
            rows.append(run_mutant(name, Path(tmp_name)))
            r = rows[-1]
            verdict = "caught" if r["caught"] else "SURVIVED"
            print(f"{verdict:9} {r['mutant']:52} {r['seconds']:6.1f} s  {r['by']}", flush=True)
    survivors = [r["mutant"] for r in rows if not r["caught"]]
    out = {"machine": {"cpu": cpu_model()}, "mutants": rows, "survivors": survivors}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"{len(rows) - len(survivors)} of {len(rows)} caught; wrote {args.out}")
    if survivors:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
