"""bench/ scripts on real runs: the diagnosis reads the policy that acted."""

from __future__ import annotations

import math
import runpy
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


def diagnose(checkpoint: Path) -> dict:
    return runpy.run_path(str(BENCH / "diagnose_policy.py"))["diagnose"](str(checkpoint))


@pytest.mark.thorough
@pytest.mark.parametrize("overrides", [[], ["network.obs_norm=true"]], ids=["plain", "obs_norm"])
def test_diagnose_policy_reads_a_state_run(tiny_run, overrides):
    # with obs_norm the networks take normalised states: read on raw ones, the recomputed
    # actions would differ from those taken and the diagnosis refuses
    run_dir = tiny_run(*overrides)
    out = diagnose(run_dir / "checkpoints" / "last.pt")
    assert set(out) >= {"return", "saturated", "q_mean", "q_range", "argmax_agrees"}
    assert all(math.isfinite(v) for v in out.values())
    assert 0.0 <= out["saturated"] <= 1.0 and out["q_range"] >= 0.0
