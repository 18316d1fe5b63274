"""`ddpg plot` on run directories made by real short runs, a crashed one among them."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from ddpg_cli.runs import find_runs
from tests.conftest import DDPG, REPO, TINY, run_ddpg


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """variant=target,target_bn x seed=0,1 on cartpole_balance, plus one run killed with -9."""
    tmp = tmp_path_factory.mktemp("plot")
    root = tmp / "sweep"
    proc = run_ddpg(
        [
            "train",
            "-m",
            "env=cartpole_balance",
            *TINY,
            "logger.tensorboard=false",
            "variant=target,target_bn",
            "seed=0,1",
            f"hydra.sweep.dir={root}",
        ],
        tmp,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    crashed = root / "crashed"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    child = subprocess.Popen(
        [
            *DDPG,
            "train",
            "env=cartpole_balance",
            "variant=target",
            "seed=2",
            "train.frames=100000",
            "agent.warmup_frames=100",
            "eval.every=200",
            "eval.episodes=1",
            "logger.progress=false",
            "logger.tensorboard=false",
            f"hydra.run.dir={crashed}",
        ],
        cwd=tmp,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline:
        metrics = crashed / "metrics.csv"
        if metrics.is_file() and metrics.read_text().count(",eval,") >= 2:
            break
        time.sleep(0.5)
    child.send_signal(signal.SIGKILL)
    child.wait()
    return root


def final_evals(run_dir) -> float:
    rows = [r for r in csv.DictReader((run_dir / "metrics.csv").open()) if r["kind"] == "eval"]
    return float(rows[-1]["return"])


@pytest.mark.thorough
def test_find_runs_reads_status_and_groups(sweep):
    runs = find_runs(sweep)
    assert len(runs) == 5
    status = {r.path.name: r.status for r in runs}
    assert status.pop("crashed") == "crashed"
    assert set(status.values()) == {"done"}
    assert sorted(r.value("variant") for r in runs) == ["target"] * 3 + ["target_bn"] * 2


@pytest.mark.thorough
def test_plot_writes_figure_and_table_matching_the_csvs(sweep, tmp_path):
    proc = run_ddpg(["plot", str(sweep), "random_episodes=3"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # target_bn has two runs (seeds 0, 1), target three (with the crashed one): only the
    # former's intervals are flagged, on the console and in stats.md
    out = " ".join((proc.stdout + proc.stderr).split())
    assert "fewer than 3 runs behind these intervals: cartpole-balance / target_bn (2)" in out
    assert "target_bn across cartpole-balance (2 per task)" in out
    assert "/ target (" not in out
    png = sweep / "plot.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 10_000
    randoms = json.loads((sweep / "random_returns.json").read_text())
    ((key, rand),) = randoms.items()
    assert key.startswith("dm_control:cartpole-balance") and 0 < rand < 1000
    rows = {r["group"]: r for r in csv.DictReader((sweep / "scores.csv").open())}
    assert set(rows) == {"target", "target_bn"}
    for group, extra in (("target_bn", []), ("target", ["crashed"])):
        dirs = [p for p in sorted(sweep.iterdir()) if f"variant={group}" in p.name.split(",")]
        dirs += [sweep / e for e in extra]
        finals = np.array([final_evals(d) for d in dirs])
        row = rows[group]
        assert int(row["runs"]) == len(dirs)
        assert float(row["final_mean"]) == pytest.approx(finals.mean(), rel=1e-5)
        assert float(row["final_best"]) == pytest.approx(finals.max(), rel=1e-5)
        assert float(row["norm_mean"]) == pytest.approx((finals.mean() - rand) / (1000 - rand), rel=1e-5)
    assert rows["target"]["done"] == "2"
    md = (sweep / "scores.md").read_text()
    assert "| cartpole-balance | target | 1 crashed, 2 done |" in md
    from ddpg_cli import stats

    result = json.loads((sweep / "stats.json").read_text())
    for group, extra in (("target_bn", []), ("target", ["crashed"])):
        dirs = [p for p in sorted(sweep.iterdir()) if f"variant={group}" in p.name.split(",")]
        finals = [final_evals(d) for d in dirs + [sweep / e for e in extra]]
        (row,) = [r for r in result["per_task"] if r["group"] == group]
        assert row["iqm"] == pytest.approx(stats.iqm(np.array([finals]).T))
        assert row["low"] <= row["iqm"] <= row["high"]
    (pair,) = result["improvement"]  # the paper's pair present here: target_bn against target
    assert (pair["a"], pair["b"]) == ("target_bn", "target") and 0 <= pair["p"] <= 1
    assert "## Probability of improvement" in (sweep / "stats.md").read_text()
    assert "no interval worth reading: cartpole-balance / target_bn (2)" in (sweep / "stats.md").read_text()
    assert (sweep / "profile.png").stat().st_size > 10_000  # rliable's performance profiles
    # Fig. 3 from the runs' q.csv.gz: target_bn's panel, the bias and correlation per group
    assert (sweep / "fig3.png").stat().st_size > 10_000
    from ddpg_cli import fig3
    from ddpg_cli.q_estimates import TAIL_MAX, compare, read_rows

    estimates = {r["group"]: r for r in json.loads((sweep / "q_estimates.json").read_text())}
    assert set(estimates) == {"target", "target_bn"}
    dirs = [p for p in sorted(sweep.iterdir()) if "variant=target_bn" in p.name.split(",")]
    final = []
    for d in dirs:
        rows = [r for r in read_rows(d) if r["tail"] <= TAIL_MAX]
        final += [r for r in rows if r["frame"] == max(x["frame"] for x in rows)]
    want = compare(final, TAIL_MAX)
    got = estimates["target_bn"]["final"]
    assert got["n"] == want["n"] > 0 and got["bias"] == pytest.approx(want["bias"])
    assert estimates["target_bn"]["runs"] == 2 and fig3.PANEL_GROUP == "target_bn"
    assert "| cartpole-balance | target_bn | 2 of 2 |" in (sweep / "q_estimates.md").read_text()
    # a second plot reuses the cached random returns
    mtime = (sweep / "random_returns.json").stat().st_mtime
    assert run_ddpg(["plot", str(sweep), "random_episodes=3", "band=minmax"], tmp_path).returncode == 0
    assert (sweep / "random_returns.json").stat().st_mtime == mtime


@pytest.mark.thorough
def test_plot_user_errors(tmp_path):
    proc = run_ddpg(["plot", str(tmp_path / "nowhere")], tmp_path)
    assert proc.returncode == 2 and "not a directory" in proc.stderr
    proc = run_ddpg(["plot", str(tmp_path)], tmp_path)
    assert proc.returncode == 2 and "no training runs" in proc.stderr
    (tmp_path / "a.b").mkdir()
    proc = run_ddpg(["plot", str(tmp_path), str(tmp_path / "a.b")], tmp_path)
    assert proc.returncode == 2 and "takes one directory" in proc.stderr and "a.b" in proc.stderr, proc.stderr
    proc = run_ddpg(["plot", str(tmp_path), "pooled_min_runs=1"], tmp_path)
    assert proc.returncode == 2 and "pooled_min_runs=1: at least 2" in proc.stderr, proc.stderr


def test_only_a_bare_second_directory_counts_as_one(tmp_path, monkeypatch):
    """`ddpg plot A B` is refused; a flag's value that happens to name a folder is not."""
    from ddpg_cli.cli import more_directories

    monkeypatch.chdir(tmp_path)
    for name in ("a", "b", "job"):
        (tmp_path / name).mkdir()
    assert more_directories(["dir=a", "b", "group_by=agent.tau"]) == ["b"]
    assert more_directories(["dir=a", "--cfg", "job"]) == []
    assert more_directories(["dir=a", "--cfg", "job", "b"]) == ["b"]
    assert more_directories(["dir=a", "missing", "~b"]) == []


def test_a_key_an_older_run_lacks_reads_as_the_value_it_ran_with():
    """Runs written before network.bn_scope / bn_output / agent.bootstrap_bn existed group with the runs
    that set them to their defaults (what the older code did), not as 'None'."""
    from pathlib import Path

    from ddpg_cli.runs import find_runs

    old = Path(__file__).resolve().parents[1] / "docs" / "results" / "paper_readings" / "runs"
    runs = find_runs(old)
    assert runs and all("bn_scope" not in r.config.network for r in runs)
    assert {r.value("network.bn_scope") for r in runs} == {"all"}
    assert {r.value("network.bn_output") for r in runs} == {"False"}
    assert {r.value("agent.bootstrap_bn") for r in runs} == {"train"}
    # what the run did set still reads as set; a legacy config without the scope decayed `all`
    assert {r.value("env.action_repeat") for r in runs} == {"1", "3"}


def test_the_figure_title_names_the_directory_even_when_given_as_dot(tmp_path, monkeypatch):
    from ddpg_cli.plot import figure_title

    sweep = tmp_path / "tau_sweep"
    sweep.mkdir()
    monkeypatch.chdir(sweep)
    assert figure_title(Path("."), ["agent.tau"]) == "tau_sweep: grouped by agent.tau"
    assert figure_title(sweep, ["variant", "noise"]) == "tau_sweep: grouped by variant,noise"
    assert figure_title(sweep, ["agent.tau"], "tau 0.01 against 0.005") == (
        "tau 0.01 against 0.005: grouped by agent.tau"
    )


def test_a_group_keeps_one_colour_on_every_panel():
    from matplotlib.colors import to_hex

    from ddpg_cli.plot import PAPER_COLOURS, group_colours

    # reacher_easy has no 0.0 group: 0.001 must not take 0.0's colour there
    table = {"cheetah-run": {"0.0": [], "0.001": [], "0.01": []}, "reacher-easy": {"0.001": [], "0.01": []}}
    colours = group_colours(table)
    assert set(colours) == {"0.0", "0.001", "0.01"}
    assert len(set(colours.values())) == 3
    # the paper's variants keep the paper's colours, and no other group takes one of theirs
    # (pixels' blue is the cycle's first colour)
    paper = group_colours({"t": {"pixels": [], "target": [], "other": []}})
    assert paper["pixels"] == PAPER_COLOURS["pixels"] and paper["target"] == PAPER_COLOURS["target"]
    assert to_hex(paper["other"]) not in {PAPER_COLOURS["pixels"], PAPER_COLOURS["target"]}


def test_probability_of_improvement_is_given_over_the_tasks_and_on_each():
    """compare=A:B gives P(A > B) over the tasks both groups have and, where that is more than
    one, on each task: A above B on one task and below on the other reads 1, 0 and 0.5."""
    pytest.importorskip("rliable")
    from ddpg_cli.plot import statistics_rows

    norm = {
        "A": {"t1": [0.9, 0.8, 0.85], "t2": [0.1, 0.2, 0.15]},
        "B": {"t1": [0.5, 0.4, 0.45], "t2": [0.6, 0.7, 0.65]},
    }
    rows = {r["tasks"]: r for r in statistics_rows({}, norm, [("A", "B")], reps=50)["improvement"]}
    assert set(rows) == {"t1, t2", "t1", "t2"}
    assert rows["t1"]["p"] == 1.0 and rows["t2"]["p"] == 0.0 and rows["t1, t2"]["p"] == 0.5
    assert [rows[t]["over"] for t in ("t1, t2", "t1", "t2")] == ["all", "task", "task"]
    single = statistics_rows({}, {"A": {"t1": [0.9, 0.8]}, "B": {"t1": [0.5, 0.4]}}, [("A", "B")], reps=50)
    assert [(r["tasks"], r["over"]) for r in single["improvement"]] == [("t1", "all")]


def test_compare_names_groups_of_several_keys():
    """group_by=k1,k2 makes group names with commas in them: one pair needs no separator,
    several are separated by ';'; plain names keep `A:B,C:D`; a name that is no group is
    refused with the groups there."""
    from ddpg_cli.errors import UserError
    from ddpg_cli.plot import parse_pairs

    j, t, a = "bn=all,boot=joint", "bn=all,boot=train", "bn=actor,boot=train"
    groups = {j, t, a}
    assert parse_pairs(f"{j}:{t}", groups) == [(j, t)]
    assert parse_pairs(f"{j}:{t};{a}:{t}", groups) == [(j, t), (a, t)]
    assert parse_pairs("A:B,C:A", {"A", "B", "C"}) == [("A", "B"), ("C", "A")]
    with pytest.raises(UserError, match=r"separated by ';'\); groups here: bn=actor,boot=train \| "):
        parse_pairs(f"{j}:{t},{a}:{t}", groups)


def test_a_task_with_too_few_runs_leaves_the_rows_across_tasks():
    """A task with one run would cut every task of an across-task row to one run (an interval
    of a point: P = 0.67 [0.67, 0.67]); while other tasks have 3, the rows leave it out and name
    the tasks they hold; on its own it keeps its per-task rows."""
    pytest.importorskip("rliable")
    from ddpg_cli.plot import statistics_rows, thin_intervals

    norm = {
        "A": {"t1": [0.9, 0.8, 0.85], "t2": [0.1, 0.7, 0.4], "t3": [0.5]},
        "B": {"t1": [0.5, 0.4, 0.45], "t2": [0.6, 0.2, 0.3], "t3": [0.2]},
    }
    result = statistics_rows({}, norm, [("A", "B")], reps=50)
    assert [(r["group"], r["tasks"], r["runs"]) for r in result["overall"]] == [
        ("A", "t1, t2", 3),
        ("B", "t1, t2", 3),
    ]
    over = {r["over"]: r for r in result["improvement"] if r["over"] == "all"}["all"]
    assert over["tasks"] == "t1, t2" and over["low"] < over["high"]
    assert sorted(r["tasks"] for r in result["improvement"] if r["over"] == "task") == ["t1", "t2", "t3"]
    assert thin_intervals(result) == []  # per-task rows of t3 are not in `table`: none thin here
    only_thin = statistics_rows({}, {"A": {"t1": [0.9], "t2": [0.1]}}, [], reps=50)
    assert [(r["tasks"], r["runs"]) for r in only_thin["overall"]] == [("t1, t2", 1)]
    assert thin_intervals(only_thin) == ["A across t1, t2 (1 per task)"]


@pytest.mark.thorough
def test_plot_leaves_out_a_run_resumed_without_its_replay_unless_told(sweep, tmp_path):
    import shutil

    root = tmp_path / "sweep"
    shutil.copytree(sweep, root)
    lost = next(p for p in sorted(root.iterdir()) if "variant=target_bn" in p.name.split(","))
    entries = json.loads((lost / "provenance.json").read_text())
    resumed = {"from_frame": 200, "replay_restored": 0, "replay_had": 200, "replay_lost": True}
    entries.append({**entries[0], **resumed})
    (lost / "provenance.json").write_text(json.dumps(entries))
    proc = run_ddpg(["plot", str(root), "random_episodes=3"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = " ".join(proc.stderr.split())
    assert f"left out: {lost} (resumed at frame 200 with less replay than it had)" in out
    rows = {r["group"]: r for r in csv.DictReader((root / "scores.csv").open())}
    assert rows["target_bn"]["runs"] == "1"
    assert "left out, resumed with less replay than it had" in (root / "scores.md").read_text()
    proc = run_ddpg(["plot", str(root), "random_episodes=3", "keep_replay_lost=true"], tmp_path)
    assert proc.returncode == 0 and "kept (keep_replay_lost=true)" in " ".join(proc.stderr.split())
    rows = {r["group"]: r for r in csv.DictReader((root / "scores.csv").open())}
    assert rows["target_bn"]["runs"] == "2"


def test_plot_names_groups_whose_runs_mix_commits_cpus_or_uncommitted_code(tmp_path):
    from omegaconf import OmegaConf

    from ddpg_cli.plot import provenance_notes
    from ddpg_cli.runs import Run

    def run(name: str, *entries: dict) -> Run:
        path = tmp_path / name
        path.mkdir()
        if entries:
            (path / "provenance.json").write_text(json.dumps(list(entries)))
        return Run(path, OmegaConf.create({"env": {"id": "cartpole-swingup"}}), [], {}, "done")

    a = {"from_frame": 0, "commit": "a" * 40, "dirty": False, "cpu": "AMD EPYC"}
    b = {**a, "commit": "b" * 40}
    intel = {**a, "cpu": "Intel Xeon"}
    avx512 = {**a, "cpu_capability": "AVX512"}  # same model name, torch's kernels told apart
    table = {
        "cartpole-swingup": {
            "same": [run("s1", a), run("s2", a)],
            "commits": [run("c1", a), run("c2", b)],
            "resumed elsewhere": [run("r1", a, {**intel, "from_frame": 100}), run("r2", a)],
            "dirty": [run("d1", {**a, "dirty": True}), run("d2", a)],
            "old": [run("o1"), run("o2", a)],
            "isa": [run("i1", avx512), run("i2", a)],
            "same isa": [run("j1", avx512), run("j2", avx512)],
        }
    }
    notes = "\n".join(provenance_notes(table))
    assert "/ same" not in notes
    assert "commits: 2 commits (aaaaaaa, bbbbbbb)" in notes
    assert "resumed elsewhere: 2 CPUs (AMD EPYC, Intel Xeon)" in notes
    assert "dirty: 1 of 2 runs with uncommitted changes" in notes
    assert "old: 1 of 2 runs record no provenance" in notes
    assert "isa: 2 CPUs (AMD EPYC, AMD EPYC (AVX512))" in notes
    assert "same isa" not in notes


def test_a_run_resumed_with_less_replay_is_left_out_unless_kept(tmp_path):
    from omegaconf import OmegaConf

    from ddpg_cli.plot import without_replay_lost
    from ddpg_cli.runs import Run

    def run(name: str, *entries: dict) -> Run:
        path = tmp_path / name
        path.mkdir()
        (path / "provenance.json").write_text(json.dumps(list(entries)))
        return Run(path, OmegaConf.create({"env": {"id": "cartpole-swingup"}}), [], {}, "done")

    start = {"from_frame": 0, "commit": "a" * 40, "cpu": "AMD EPYC"}
    whole = run("whole", start, {**start, "from_frame": 300, "replay_restored": 90, "replay_had": 90})
    whole_entries = [start, {**start, "from_frame": 300, "replay_lost": False}]
    (whole.path / "provenance.json").write_text(json.dumps(whole_entries))
    lost = run("lost", start, {**start, "from_frame": 386_087, "replay_restored": 0, "replay_lost": True})
    kept, lines = without_replay_lost([whole, lost], keep=False)
    assert kept == [whole]
    assert lines == [f"{lost.path} (resumed at frame 386,087 with less replay than it had)"]
    kept, lines = without_replay_lost([whole, lost], keep=True)
    assert kept == [whole, lost] and len(lines) == 1
