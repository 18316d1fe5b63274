"""The state protocol (run_state.py), in process: every piece of a run's state is listed, saved
in last.pt and restored, and a restored run draws what the run it came from would draw."""

from __future__ import annotations

import json
import random
import subprocess

import numpy as np
import pytest
import torch

from ddpg_cli.agent.replay import FrameReplayBuffer
from ddpg_cli.q_estimates import read_rows
from ddpg_cli.runs import replay_lost_at
from ddpg_cli.train import Trainer
from tests import paths
from tests.conftest import REPO, compose, curve

RUN = [
    "env=pendulum",
    "network.hidden_sizes=[32,32]",
    "network.obs_norm=true",
    "agent.warmup_frames=100",
    "buffer=prioritized",
    "buffer.n_step=3",
    "noise=ou",
    "eval.every=100",
    "eval.episodes=1",
    "checkpoint.every=200",
    "logger.progress=false",
    "logger.tensorboard=false",
]
PIECES = {
    "progress": {"step", "episode", "wall_time", "rng"},
    "collector": {"trainer_rng", "noise", "env_rng"},
    "learner": {"agent"},
    "evaluator": {"best_eval", "last_eval", "eval_env_rng"},
}
"""Every piece of a run's state and its keys in last.pt: a piece or key added without being
listed here fails test_every_piece_of_state_is_listed_saved_and_restored."""
HEADER = {"config", "obs_shape", "obs_dtype", "act_dim", "versions"}
FILE = {"format", "version", "checksum", "mid_episode", "buffer_file", "buffer_sha256", "replay_size"}


def assert_same(a, b, path="state") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b or (a != a and b != b), f"{path}: {a!r} != {b!r}"


GLOBAL = ("torch", "numpy", "python")
"""The process's random streams in `draws` (the others are a run's own)."""


def draws(trainer: Trainer) -> dict:
    """What a run draws next from every random source it owns or shares."""
    c = trainer.collector
    return {
        "warm-up": c.rng.uniform(-1, 1, 4),
        "noise": np.stack([c.noise.sample() for _ in range(3)]),
        "env": c.env.reset()[0],
        "eval env": trainer.evaluator.env.reset()[0],
        "replay": c.buffer.sample(8, torch.device("cpu"))["obs"],
        "torch": torch.rand(3),
        "numpy": np.random.rand(3),
        "python": random.random(),
        "act": trainer.agent.act(np.ones(3, np.float32)),
    }


def test_every_piece_of_state_is_listed_saved_and_restored(tmp_path):
    """A run stopped mid-episode (n-step starts pending, prioritized, obs_norm, OU noise in
    its episode) and the run restored from its last.pt: the same state, piece by piece, the
    same replay, and the same draws from every random source."""
    trainer = Trainer(compose([*RUN, "train.frames=250"]), tmp_path)
    assert {k: set(p.state()) for k, p in trainer.checkpoints.pieces.items()} == PIECES
    trainer.run()
    saved = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert set(saved) == HEADER | FILE | set().union(*PIECES.values())
    assert saved["mid_episode"] and saved["step"] == 250
    want = trainer.checkpoints.state()
    want_buffer = trainer.collector.buffer.state_arrays()
    assert int(want_buffer["nstep_len"]) == 2  # mid-episode: starts pending
    want_draws = draws(trainer)

    restored = Trainer(compose([*RUN, "train.frames=500"]), tmp_path)
    restored.checkpoints.restore(restored.device)
    got = restored.checkpoints.state()
    assert restored.wall_offset == saved["wall_time"] > 0
    for state in (want, got):
        state.pop("wall_time")
    assert_same(want, got)
    assert_same(want_buffer, restored.collector.buffer.state_arrays(), "buffer")
    assert_same(want_draws, draws(restored), "draws")


KILLED = [
    "env=pendulum",
    "network.hidden_sizes=[32,32]",
    "agent.warmup_frames=100",
    "eval.every=200",
    "eval.episodes=1",
    "checkpoint.every=200",
    "logger.progress=false",
    "logger.tensorboard=false",
    "train.frames=400",
]


@pytest.mark.parametrize("overrides", paths.cases(paths.RESUME))
def test_a_run_killed_after_its_last_checkpoint_and_resumed_is_the_uninterrupted_run(tmp_path, overrides):
    """A run killed at frame 400 before its final checkpoint, so that its last is from frame
    200 (an episode end), resumed to 400: the rows it logged after that are redone, and
    metrics.csv, the critic's estimates, the agent, the replay and every random source's
    state are those of the run that never stopped. On each path of tests/paths.py's matrix:
    the presets (TD3's draw target noise from torch's stream on every update, td3_obs_norm
    keeps running statistics), the replays, the variants without target networks or batch
    norm, pixels."""
    for name in ("whole", "cut"):
        (tmp_path / name).mkdir()
    run = paths.over(KILLED, overrides)
    cfg = compose(run)
    whole = Trainer(cfg, tmp_path / "whole")
    whole.run()
    # torch's, numpy's and python's streams are the process's: read each run's as it ends
    whole_state = whole.checkpoints.state()
    killed = Trainer(compose(run), tmp_path / "cut")
    save_last = killed.checkpoints.save_last

    def until_300(frame, mid_episode, stopping=False):
        if frame >= 300:  # the final one, at 400
            raise KeyboardInterrupt  # killed, before this checkpoint was written
        save_last(frame, mid_episode, stopping)

    killed.checkpoints.save_last = until_300  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    last = torch.load(tmp_path / "cut" / "checkpoints" / "last.pt", weights_only=True)
    assert last["step"] == 200 and not last["mid_episode"]
    assert max(int(r[0]) for r in curve(tmp_path / "cut")) == 400  # logged after last.pt
    resumed = Trainer(compose(run), tmp_path / "cut")
    resumed.run(resume=True)
    state = [whole_state, resumed.checkpoints.state()]

    assert curve(tmp_path / "cut") == curve(tmp_path / "whole")
    evals = [r for r in curve(tmp_path / "whole") if r[1] == "eval"]
    assert len(evals) == 2 and len(curve(tmp_path / "whole")) > 2  # 2 evals and the episodes
    # the critic's estimates of the evaluations after 200 were redone, not written twice
    assert read_rows(tmp_path / "cut") == read_rows(tmp_path / "whole") != []
    for s in state:
        s.pop("wall_time")
    assert_same(*state)
    assert_same(whole.collector.buffer.state_arrays(), resumed.collector.buffer.state_arrays(), "buffer")
    own = [{k: v for k, v in draws(t).items() if k not in GLOBAL} for t in (whole, resumed)]
    assert_same(*own, "draws")
    # each (re)start records what it ran on and what it restored of the replay
    entries = json.loads((tmp_path / "cut" / "provenance.json").read_text())
    assert [e["from_frame"] for e in entries] == [0, 200]
    assert entries[1]["replay_restored"] == entries[1]["replay_had"] == last["replay_size"] > 0
    assert entries[1]["replay_lost"] is False


@pytest.mark.parametrize("tree", paths.cases(paths.PROVENANCE))
def test_provenance_records_the_source_as_git_sees_it(tmp_path, monkeypatch, tree):
    """source_commit on a real git tree: HEAD's commit, and dirty exactly when a tracked
    file differs from it (an untracked file leaves it clean); (None, None) outside git."""
    from ddpg_cli.runs import source_commit

    (kind,) = tree
    repo = tmp_path / "src"
    repo.mkdir()
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))  # no repository above it
    (repo / "a.py").write_text("x = 1\n")
    if kind == "none":
        assert source_commit(repo) == (None, None)
        return

    def git(*args: str) -> str:
        env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t"}
        env |= {"GIT_COMMITTER_EMAIL": "t@t", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
        out = subprocess.run(["git", *args], cwd=repo, env=env, capture_output=True, text=True, check=True)
        return out.stdout.strip()

    git("init", "-q")
    git("add", "a.py")
    git("commit", "-q", "-m", "one")
    if kind == "dirty":
        (repo / "a.py").write_text("x = 2\n")
    if kind == "untracked":
        (repo / "b.py").write_text("y = 1\n")
    assert source_commit(repo) == (git("rev-parse", "HEAD"), kind == "dirty")


def test_a_resumes_provenance_entry_replaces_those_of_what_it_redoes(tmp_path):
    """provenance.json: an entry per (re)start, from its frame on; a resume from an earlier
    checkpoint drops the entries of the starts it redoes (their frames are run again)."""
    from ddpg_cli.runs import read_provenance, record_provenance

    record_provenance(tmp_path, 0)
    record_provenance(tmp_path, 400, {"replay_restored": 400, "replay_had": 400, "replay_lost": False})
    record_provenance(tmp_path, 800)
    record_provenance(tmp_path, 400, {"replay_restored": 0, "replay_had": 400, "replay_lost": True})
    entries = read_provenance(tmp_path)
    assert [(e["from_frame"], e.get("replay_lost")) for e in entries] == [(0, None), (400, True)]
    assert replay_lost_at(tmp_path) == [400]


def test_provenance_names_this_checkout_the_cpu_and_the_versions(tmp_path):
    """A run's provenance.json entry: this checkout's commit, the CPU, torch's instruction
    set and the versions."""
    Trainer(compose([*KILLED, "train.frames=100", "eval.every=1000"]), tmp_path).run()
    entries = json.loads((tmp_path / "provenance.json").read_text())
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True)
    commit = head.stdout.strip() if (REPO / ".git").exists() and head.returncode == 0 else None
    assert [e["commit"] for e in entries] == [commit]
    assert all(e["cpu"] and e["versions"]["torch"] == torch.__version__ for e in entries)
    assert {e["cpu_capability"] for e in entries} == {torch.backends.cpu.get_cpu_capability()}


@pytest.mark.parametrize(("save_buffer", "n_step"), [(True, 1), (False, 3)])
def test_a_resume_that_restores_less_replay_than_the_run_had_is_written_into_its_provenance(
    tmp_path, save_buffer, n_step
):
    """Killed after its periodic checkpoint at 200 and resumed: with checkpoint.buffer=false
    that last.pt has no replay, so the continued run learns from an empty one; provenance.json
    says so (replay_lost, what it restored of what it had), and replay_lost_at finds it; with
    the buffer kept, it restores all 200 transitions and is not flagged. The continued run's
    updates wait until its replay holds a batch (with n-step returns the first transitions
    are stored n - 1 steps late: an update at once drew from an empty replay and crashed)."""
    run = [*RUN, "buffer=uniform", f"buffer.n_step={n_step}", "train.frames=400"]
    run.append(f"checkpoint.buffer={str(save_buffer).lower()}")
    killed = Trainer(compose(run), tmp_path)
    save_last = killed.checkpoints.save_last

    def until_300(frame, mid_episode, stopping=False):
        if frame >= 300:
            raise KeyboardInterrupt
        save_last(frame, mid_episode, stopping)

    killed.checkpoints.save_last = until_300  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    assert torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)["replay_size"] == 200
    resumed = Trainer(compose(run), tmp_path)
    seen, update = [], resumed.learner.update

    def counted(progress):
        seen.append(len(resumed.collector.buffer))
        return update(progress)

    resumed.learner.update = counted  # type: ignore[method-assign]
    resumed.run(resume=True)
    batch = resumed.learner.batch_size
    assert resumed.frame == 400 and min(seen) >= batch
    # one update a frame from the frame that stores the batch-th transition
    assert len(seen) == 200 - (0 if save_buffer else batch + n_step - 2)
    entry = json.loads((tmp_path / "provenance.json").read_text())[-1]
    assert entry["from_frame"] == 200 and entry["replay_had"] == 200
    assert entry["replay_restored"] == (200 if save_buffer else 0)
    assert entry["replay_lost"] is (not save_buffer)
    assert replay_lost_at(tmp_path) == ([] if save_buffer else [200])


def pixel_episode(env, rng, steps: int):
    obs, _ = env.reset()
    out = []
    for _ in range(steps):
        action = rng.uniform(-1, 1, 1).astype(np.float32)
        next_obs, reward, terminated, _, _ = env.step(action)
        out.append((obs, action, reward, next_obs, terminated))
        obs = next_obs
    return out


def test_a_pixel_replay_saved_mid_episode_keeps_episodes_apart_when_resumed():
    """The frame replay (DrQ-v2's stacks and the paper's whole observations) saved in the
    middle of an episode, loaded into a new buffer, and the next episode begun as a resumed
    run begins it (`cut`): every transition gives back the observations the env gave."""
    from ddpg_cli.config import typed
    from ddpg_cli.envs import make_env, replay_frame_stack

    for mode in ("stack", "repeat"):
        cfg = typed(compose(["variant=pixels", "env=cartpole_balance", f"env.pixel_obs={mode}"]))
        k = replay_frame_stack(cfg.env)
        env = make_env(cfg.env, run_seed=0)
        rng = np.random.default_rng(0)
        first = pixel_episode(env, rng, 7)  # stopped after 7 steps, mid-episode
        buf = FrameReplayBuffer(40, (9, 64, 64), 1, seed=0, frame_stack=k)
        for obs, action, reward, next_obs, terminated in first:
            buf.add(obs, action, reward, next_obs, terminated, False)
        resumed = FrameReplayBuffer(40, (9, 64, 64), 1, seed=0, frame_stack=k)
        resumed.load_state_arrays(buf.state_arrays())
        resumed.cut()  # what Collector.begin_episode does first
        second = pixel_episode(env, rng, 5)
        for obs, action, reward, next_obs, terminated in second:
            resumed.add(obs, action, reward, next_obs, terminated, False)
        slots = [s for s in range(resumed.capacity) if resumed.valid[s]]
        assert len(slots) == len(first) + len(second)
        for slot, (obs, _, reward, next_obs, _) in zip(slots, first + second, strict=True):
            nxt = np.array([(slot + 1) % resumed.capacity])
            np.testing.assert_array_equal(resumed._stack(np.array([slot]), resumed.back[[slot]])[0], obs)
            np.testing.assert_array_equal(resumed._stack(nxt, resumed.back[nxt])[0], next_obs, err_msg=mode)
            assert resumed.reward[slot] == np.float32(reward)


@pytest.mark.parametrize("keep_buffer", ["true", "false"])
def test_a_warning_mid_episode_stops_at_its_end_and_the_resumed_run_is_the_uninterrupted_one(
    tmp_path, keep_buffer
):
    """SLURM's warning (a pre-emption, a time limit ahead) comes mid-episode, at frame 250 of
    Pendulum's 200-frame episodes: the run stops at 400, the episode's end, not at once; resumed
    to 600 it is the run that never stopped, metrics, state and replay. So too with
    checkpoint.buffer=false (the figure experiments'), where the periodic checkpoint at 400
    has no replay and the stop writes one with it. SIGTERM stops at once."""
    import os
    import signal

    for d in ("whole", "warned", "term"):
        (tmp_path / d).mkdir()
    name = "SIGUSR2"  # submitit's (SIGUSR1 through the CLI: tests/test_requeue.py)
    run = [*RUN, "buffer=uniform", "train.frames=600", "eval.every=200", f"checkpoint.buffer={keep_buffer}"]
    whole = Trainer(compose(run), tmp_path / "whole")
    whole.run()

    def signalled_at(trainer: Trainer, frame: int, sig) -> None:
        advance = trainer.advance

        def then_signal(obs, action):
            out = advance(obs, action)
            if trainer.frame == frame:
                os.kill(os.getpid(), sig)
            return out

        trainer.advance = then_signal  # type: ignore[method-assign]

    warned = Trainer(compose(run), tmp_path / "warned")
    signalled_at(warned, 250, getattr(signal, name))
    warned.run()
    assert (warned.frame, warned.interrupted) == (400, name)
    last = torch.load(tmp_path / "warned" / "checkpoints" / "last.pt", weights_only=True)
    assert last["step"] == 400 and "buffer_file" in last
    resumed = Trainer(compose(run), tmp_path / "warned")
    resumed.run(resume=True)
    assert curve(tmp_path / "warned") == curve(tmp_path / "whole")
    state = [t.checkpoints.state() for t in (whole, resumed)]
    for s in state:
        s.pop("wall_time")
    assert_same(*state)
    assert_same(whole.collector.buffer.state_arrays(), resumed.collector.buffer.state_arrays(), "buffer")
    final = torch.load(tmp_path / "warned" / "checkpoints" / "last.pt", weights_only=True)
    assert ("buffer_file" in final) == (keep_buffer == "true")  # the end's, no stop: as configured

    term = Trainer(compose(run), tmp_path / "term")
    signalled_at(term, 250, signal.SIGTERM)
    term.run()
    assert (term.frame, term.interrupted) == (250, "SIGTERM")
