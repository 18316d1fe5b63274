"""Table 1 and the verdicts, from the committed runs of docs/results/paper_variants_small
(real run directories), checked against values computed here from their metrics.csv."""

from __future__ import annotations

import csv
import functools
import json
import shutil
from collections import defaultdict

import numpy as np
import pytest

from ddpg_cli import stats, table1
from ddpg_cli.plot import group_key
from ddpg_cli.runs import find_runs
from ddpg_cli.scores import random_returns
from tests.conftest import REPO

SMALL = REPO / "docs" / "results" / "paper_variants_small"


def evals(run_dir) -> list[float]:
    return [
        float(r["return"]) for r in csv.DictReader((run_dir / "metrics.csv").open()) if r["kind"] == "eval"
    ]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("table1")
    shutil.copy(SMALL / "random_returns.json", out)  # no random policy is run again
    runs = list(small_runs())
    table: dict = defaultdict(lambda: defaultdict(list))
    for run in runs:
        table[run.task][group_key(run, ["variant"])].append(run)
    randoms = random_returns(runs, out / "random_returns.json", 10)
    table1.write(table, randoms, out, reps=50)  # the CLI's 2000 take minutes; these checks need no more
    return out, json.loads((out / "table1.json").read_text())


@functools.cache
def small_runs() -> tuple:
    """The committed runs, read once (each reads its own stored config)."""
    return tuple(find_runs(SMALL / "runs"))


def cartpole(variant: str) -> list:
    """The run directories of a variant on cartpole_balance, read from their own configs."""
    runs = small_runs()
    return sorted(r.path for r in runs if r.task == "cartpole-balance" and r.value("variant") == variant)


def test_table_cells_are_the_iqm_and_best_of_the_normalised_evaluations(written):
    out, data = written
    rand = json.loads((SMALL / "random_returns.json").read_text())[
        "dm_control:cartpole-balance:repeat=3:episodes=10"
    ]
    (row,) = [r for r in data["table"] if r["task"] == "cartpole-balance"]
    for column, variant in (("lowd", "target_bn"), ("cntrl", "dpg_bn"), ("pix", "pixels")):
        runs = [evals(p) for p in cartpole(variant)]
        assert len(runs) == 3
        finals = np.array([(e[-1] - rand) / (1000 - rand) for e in runs])
        cell = row[column]
        assert cell["runs"] == 3
        assert cell["iqm"] == pytest.approx(stats.iqm(finals[:, None]))
        assert cell["low"] <= cell["iqm"] <= cell["high"]
        assert cell["best"] == pytest.approx((max(max(e) for e in runs) - rand) / (1000 - rand))
    assert (row["paper_lowd"], row["paper_pix"], row["paper_cntrl"]) == (0.951, 0.335, -0.468)
    md = (out / "table1.md").read_text()
    assert "| cartpole-balance (paper: cartpole balance) |" in md and "3 / 3 / 3 | 300,000 / 30,000 |" in md


def test_claims_are_the_pairwise_probabilities_per_task_and_over_all(written):
    _, data = written
    rand = json.loads((SMALL / "random_returns.json").read_text())[
        "dm_control:cartpole-balance:repeat=3:episodes=10"
    ]

    def finals(variant, reading):
        pick = (lambda e: e[-1]) if reading == "last" else (lambda e: np.mean(e[-5:]))
        return [(pick(evals(p)) - rand) / (1000 - rand) for p in cartpole(variant)]

    for a, b in (("target_bn", "dpg_bn"), ("target", "dpg"), ("target_bn", "target"), ("dpg_bn", "dpg")):
        (row,) = [r for r in data["claims"] if (r["a"], r["b"], r["where"]) == (a, b, "cartpole-balance")]
        said = []
        for reading in ("last", "last5"):
            x, y = finals(a, reading), finals(b, reading)
            p = np.mean([(xi > yi) + 0.5 * (xi == yi) for xi in x for yi in y])
            got = row[reading]
            assert got["p"] == pytest.approx(p)
            assert got["verdict"].startswith(table1.verdict(got["low"], got["high"], got["runs"]))
            said.append(got["verdict"])
        assert row["verdict"] == table1.both_readings(*said)
    overall = [r for r in data["claims"] if r["where"] == table1.ALL]
    assert {(r["a"], r["b"]) for r in overall} == {
        ("target_bn", "dpg_bn"),
        ("target", "dpg"),
        ("target_bn", "target"),
        ("dpg_bn", "dpg"),
    }
    assert all(r["last"]["tasks"] == ["Pendulum-v1", "cartpole-balance"] for r in overall)


def test_pixels_are_compared_at_the_frames_both_reached(written):
    out, data = written
    (row,) = data["pixels"]
    assert row["where"] == "cartpole-balance" and row["frames"] == [30_000]
    rand = json.loads((SMALL / "random_returns.json").read_text())[
        "dm_control:cartpole-balance:repeat=3:episodes=10"
    ]
    # low-dim's eval at 30k frames: its last at or before them (these runs evaluate every 25k)
    at = []
    for p in cartpole("target_bn"):
        rows = [r for r in csv.DictReader((p / "metrics.csv").open()) if r["kind"] == "eval"]
        at.append([float(r["return"]) for r in rows if int(r["frame"]) <= 30_000][-1])
    ld = np.array([(v - rand) / (1000 - rand) for v in at])
    assert row["lowd_iqm"] == pytest.approx(stats.iqm(ld[:, None]))
    assert row["lowd_iqm"] < 0 and row["ratio"] is None  # low-dim not above random: no fraction
    assert not row["above_random"]
    assert "- (low-dim not above random)" in (out / "verdicts.md").read_text()


def test_only_the_paper_variants_get_a_table():
    assert table1.applies({"target_bn", "dpg_bn"}) and table1.applies({"target_bn", "pixels"})
    assert not table1.applies({"target_bn"}) and not table1.applies({"ou", "gaussian"})


def test_a_verdict_on_fewer_than_three_runs_a_task_is_no_verdict():
    """A one-run interval is a point ([0.67, 0.67]): it must not read as "holds"."""
    assert table1.verdict(0.67, 0.67, runs=1) == "too few runs (1 per task)"
    assert table1.verdict(0.6, 0.9, runs=3) == "holds"
    assert table1.verdict(0.1, 0.4, runs=3).startswith("reversed")


class _Finals:
    """What claim_rows reads of Scores: its tasks and each group's normalised finals."""

    def __init__(self, finals: dict[str, dict[str, list[float]]]):
        self.tasks, self._finals = sorted(finals), finals

    def finals(self, task: str, group: str) -> list[float]:
        return self._finals[task].get(group, [])


def test_a_verdict_between_two_groups_at_the_random_level_says_so():
    """hopper_stand at 300k frames: every variant within 0.03 of random, and P still reads
    "holds" or "reversed"; the verdict must say that it compares noise."""
    pytest.importorskip("rliable")
    noise = [-0.002, 0.0, 0.001]
    s = _Finals(
        {
            "flat": {"target_bn": [0.02, 0.01, 0.03], "dpg_bn": noise, "target": noise, "dpg": noise},
            "learnt": {
                "target_bn": [0.8, 0.9, 0.85],
                "dpg_bn": noise,
                "target": [0.5, 0.6, 0.4],
                "dpg": noise,
            },
        }
    )
    rows = {(r["a"], r["b"], r["where"]): r for r in table1.claim_rows(s, reps=50)}
    both_flat = rows[("target", "dpg", "flat")]
    assert both_flat["above_random"] == {"target": False, "dpg": False}
    assert both_flat["verdict"].endswith("; neither above random")
    one_learnt = rows[("target_bn", "dpg_bn", "learnt")]
    assert one_learnt["above_random"] == {"target_bn": True, "dpg_bn": False}
    assert one_learnt["verdict"] == "holds"
    assert rows[("target_bn", "dpg_bn", "flat")]["above_random"]["target_bn"]  # 0.01-0.03 is above
    assert rows[("target", "dpg", table1.ALL)]["above_random"] is None


def test_a_verdict_over_all_tasks_says_whether_it_rests_on_one():
    """`holds` only where every leave-one-task-out lower bound stays above 0.5; otherwise
    "holds, resting on" the tasks whose removal breaks it (and the mirror for reversed)."""
    robust = table1.robust_verdict
    assert robust(0.6, 0.9, 3, {"a": (0.55, 0.9), "b": (0.52, 0.8)}) == "holds"
    assert robust(0.6, 0.9, 3, {"a": (0.45, 0.9), "b": (0.52, 0.8)}) == "holds, resting on a"
    assert robust(0.1, 0.4, 3, {"a": (0.1, 0.55)}).startswith("reversed") and "resting on a" in robust(
        0.1, 0.4, 3, {"a": (0.1, 0.55)}
    )
    assert robust(0.4, 0.7, 3, {"a": (0.6, 0.9)}).startswith("not shown")
    assert robust(0.6, 0.9, 3, {}) == "holds"  # fewer than 3 tasks: nothing to leave out


def test_the_row_over_all_tasks_leaves_out_flat_tasks_and_reports_leave_one_out():
    pytest.importorskip("rliable")
    noise = [-0.002, 0.0, 0.001]
    s = _Finals(
        {
            "a": {"target_bn": [0.8, 0.9, 0.85], "dpg_bn": [0.1, 0.2, 0.15]},
            "b": {"target_bn": [0.5, 0.55, 0.6], "dpg_bn": [0.52, 0.5, 0.58]},
            "c": {"target_bn": [0.3, 0.31, 0.29], "dpg_bn": [0.32, 0.3, 0.28]},
            "flat": {"target_bn": noise, "dpg_bn": [0.001, -0.001, 0.0]},
        }
    )
    rows = table1.claim_rows(s, reps=200)
    over = next(r for r in rows if r["where"] == table1.ALL)
    assert over["tasks"] == ["a", "b", "c"] and over["left_out"] == ["flat"]
    assert set(over["left_one_out"]) == {"a", "b", "c"} and over["holds_alone_on"] == ["a"]
    lows = [lo for lo, _ in over["left_one_out"].values()]
    assert over["loo_low_range"] == [min(lows), max(lows)]
    assert over["left_one_out"]["a"][0] < 0.5 < over["left_one_out"]["c"][0]  # a carries it
    loo = {t: tuple(v) for t, v in over["left_one_out"].items()}
    assert over["verdict"] == table1.robust_verdict(over["low"], over["high"], over["runs"], loo)
    assert over["verdict"].startswith("not shown")  # 0.70 [0.46, 0.89] over a, b, c
    assert [r["where"] for r in rows] == [table1.ALL, "a", "b", "c", "flat"]
    text = "\n".join(table1.verdict_markdown(table1.side_by_side({"last": rows, "last5": rows}), []))
    assert "left out, neither above random: flat" in text and "alone on 1 of 3 (a)" in text


def test_two_runs_a_task_give_a_verdict_over_all_tasks_only_when_pooled():
    """A two-seed replication (seeds 203-204): each task's own row stays "too few runs", and
    the row over all tasks reads P(A > B) pooled over them only under pooled_min_runs=2."""
    pytest.importorskip("rliable")
    tasks = {t: {"target_bn": [0.8 + t / 100, 0.9], "dpg_bn": [0.1, 0.2 + t / 100]} for t in range(6)}
    s = _Finals({f"t{t}": groups for t, groups in tasks.items()})
    for least, said in ((3, "too few runs (2 per task)"), (2, "holds")):
        rows = table1.claim_rows(s, reps=0, pooled_min_runs=least)
        over = next(r for r in rows if r["where"] == table1.ALL and r["a"] == "target_bn")
        assert over["runs"] == 2 and over["verdict"] == said
        assert {r["verdict"] for r in rows if r["where"] != table1.ALL} == {"too few runs (2 per task)"}
    assert table1.pooled_text(2).startswith("and the row over all tasks gives one on 2 runs")


def test_a_claim_holds_only_where_it_holds_under_both_readings():
    both = table1.both_readings
    assert both("holds", "holds") == "holds"
    assert both("holds, resting on a", "holds").startswith("holds under both (last: holds, resting on a;")
    assert both("holds", "not shown (the interval includes 0.5)").startswith("depends on the reading")
    assert both("not shown (x)", None).startswith("depends on the reading")
    assert both("reversed (B is better)", "reversed (B is better)") == "reversed (B is better)"


def test_the_last_five_reading_is_the_mean_of_the_last_five_evaluations():
    from omegaconf import OmegaConf

    from ddpg_cli.runs import Run

    evals_ = [(f * 1000, float(v)) for f, v in enumerate([0, 10, 20, 30, 40, 50, 60], start=1)]
    run = Run(REPO, OmegaConf.create({}), [], {}, "done", evals_)
    assert table1.score_at(run) == 60.0
    assert table1.score_at(run, reading="last5") == pytest.approx(np.mean([20, 30, 40, 50, 60]))
    assert table1.score_at(run, frame=4000, reading="last5") == pytest.approx(np.mean([0, 10, 20, 30]))
    assert table1.score_at(run, frame=500) is None
