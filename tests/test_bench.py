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


def test_behaviour_keeps_a_record_for_each_cpu_capability(tmp_path, monkeypatch):
    # two machines that both read "AMD EPYC" differ in torch's capability (AVX2, AVX512) and
    # in their convolutions' floats: each gets its own record, and the record made before the
    # capability was kept is compared against, never written over
    import json

    monkeypatch.syspath_prepend(str(BENCH))
    record_for = runpy.run_path(str(BENCH / "behaviour.py"))["record_for"]
    monkeypatch.setitem(record_for.__globals__, "RECORD", tmp_path / "behaviour.json")
    old = {"cpu": "AMD EPYC", "torch": "2.13.0+cpu"}
    (tmp_path / "behaviour.json").write_text(json.dumps({"machine": old, "runs": {}}))
    avx512 = {**old, "cpu_capability": "AVX512"}
    assert record_for(avx512) == tmp_path / "behaviour.json"
    assert record_for(avx512, writing=True) == tmp_path / "behaviour_amd_avx512.json"
    (tmp_path / "behaviour_amd_avx512.json").write_text(json.dumps({"machine": avx512, "runs": {}}))
    assert record_for(avx512) == record_for(avx512, writing=True) == tmp_path / "behaviour_amd_avx512.json"
    assert record_for({**old, "cpu_capability": "AVX2"}) == tmp_path / "behaviour.json"
    assert record_for({**old, "cpu": "Intel Xeon", "cpu_capability": "AVX512"}, writing=True) == (
        tmp_path / "behaviour_intel_avx512.json"
    )
