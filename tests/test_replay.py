"""Prioritized replay and n-step returns: the sum tree, the weights, the returns, resume."""

from __future__ import annotations

import signal

import numpy as np
import pytest
import torch

from ddpg_cli.agent.replay import NStep, Prioritized, ReplayBuffer, SumTree, make_buffer
from ddpg_cli.envs import make_env
from tests.conftest import SMALL, STEPS, compose, curve, run_ddpg, start, wait_for


# ---- the sum tree -----------------------------------------------------------------------
@pytest.mark.parametrize("capacity", [1, 2, 7, 64, 1000])
def test_sum_tree_prefix_sums_match_brute_force(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    p = np.zeros(capacity)
    for _ in range(20):  # random batched updates, with repeated slots
        idx = rng.integers(0, capacity, size=rng.integers(1, 2 * capacity + 1))
        values = rng.exponential(size=len(idx)) * (rng.random(len(idx)) < 0.9)
        tree.set(idx, values)
        for i, v in zip(idx, values, strict=True):  # the last write of a slot wins
            p[i] = v
        assert tree.total == pytest.approx(p.sum(), rel=1e-12, abs=1e-12)
        np.testing.assert_array_equal(tree.get(np.arange(capacity)), p)
        # every internal node is the sum of its leaves, exactly as recomputed here
        for level in range(tree.depth):
            width = tree.leaves >> level
            leaves = np.zeros(tree.leaves)
            leaves[:capacity] = p
            sums = leaves.reshape(-1, width).sum(axis=1) if width > 1 else leaves
            nodes = tree.tree[tree.leaves // width : 2 * tree.leaves // width]
            np.testing.assert_allclose(nodes, sums, rtol=1e-12, atol=1e-12)
        # find(prefix) is the slot whose cumulative interval holds prefix
        if p.sum() > 0:
            cum = np.cumsum(p)
            prefix = rng.random(200) * cum[-1]
            expect = np.searchsorted(cum, prefix, side="right")
            np.testing.assert_array_equal(tree.find(prefix), expect)


def test_prioritized_sampling_frequencies_follow_priorities():
    """Chi-square goodness of fit over 200k draws, fixed seed: P(i) = p_i^alpha / sum."""
    from scipy.stats import chisquare

    rng = np.random.default_rng(0)
    n, alpha = 50, 0.6
    td = rng.exponential(size=n)
    prio = Prioritized(n, alpha=alpha, beta0=0.4, eps=1e-6)
    prio.update(np.arange(n), td)
    counts = np.zeros(n)
    draws = np.random.default_rng(1)
    for _ in range(2000):
        idx, _ = prio.sample(draws, 100, progress=0.0)
        np.add.at(counts, idx, 1)
    expected = (td + 1e-6) ** alpha
    expected = expected / expected.sum() * counts.sum()
    assert chisquare(counts, expected).pvalue > 0.01
    # a slot of priority zero is never drawn
    prio.tree.set([3], 0.0)
    idx, _ = prio.sample(draws, 10_000, progress=0.0)
    assert 3 not in idx


def test_importance_weights_by_hand():
    prio = Prioritized(4, alpha=1.0, beta0=0.5, eps=0.0)
    prio.update(np.arange(4), np.array([1.0, 2.0, 3.0, 4.0]))  # P = 0.1 0.2 0.3 0.4
    idx, w = prio.sample(np.random.default_rng(0), 4, progress=0.0)
    # stratified: one draw from each quarter of the total (10): slots 1, 2, 3, 3 or so;
    # w_i = (N P_i)^-beta / max_j w_j over the batch, beta = beta0 at progress 0
    p = np.array([0.1, 0.2, 0.3, 0.4])[idx]
    by_hand = (4 * p) ** -0.5 / ((4 * p) ** -0.5).max()
    np.testing.assert_allclose(w, by_hand, rtol=1e-6)
    assert prio.beta(0.0) == 0.5 and prio.beta(0.5) == 0.75 and prio.beta(1.0) == 1.0
    # beta = 1 at the end of training: full correction
    idx, w = prio.sample(np.random.default_rng(0), 4, progress=1.0)
    p = np.array([0.1, 0.2, 0.3, 0.4])[idx]
    np.testing.assert_allclose(w, p.min() / p, rtol=1e-6)
    # new transitions enter at the largest priority seen
    prio.update(np.array([0]), np.array([10.0]))
    prio.added(2)
    assert prio.tree.get([2])[0] == pytest.approx(10.0)


# ---- n-step returns ---------------------------------------------------------------------
def rollout(env, seed: int, steps: int):
    """(obs, action, reward, next_obs, terminated, truncated) of one real episode."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(action)
        out.append((obs, action, float(r), nxt, term, trunc))
        obs = nxt
        if term or trunc:
            break
    return out


def hand_n_step(episode, n: int, gamma: float):
    """The n-step transitions of one episode, written the long way."""
    out = []
    T = len(episode)
    terminated = episode[-1][4]
    for t in range(T):
        m = min(n, T - t)  # steps left in the episode from t
        ret = sum(gamma**k * episode[t + k][2] for k in range(m))
        last = episode[t + m - 1]
        term = terminated and t + m == T
        out.append((episode[t][0], episode[t][1], ret, last[3], term, gamma**m))
    return out


@pytest.mark.parametrize("ending", ["termination", "truncation"])
def test_n_step_returns_over_a_real_episode(ending):
    if ending == "termination":  # InvertedPendulum-v5 falls over under random actions
        env = make_env(compose(["env=inverted_pendulum"]).env, 0)
        episode = rollout(env, 0, 1000)
        assert episode[-1][4] and not episode[-1][5]
    else:  # Pendulum-v1 never terminates: its 200-step time limit truncates
        env = make_env(compose(["env=pendulum"]).env, 0)
        episode = rollout(env, 0, 1000)
        assert episode[-1][5] and not episode[-1][4] and len(episode) == 200
    n, gamma = 3, 0.9
    buf = ReplayBuffer(1000, env.observation_space.shape, env.action_space.shape[0], 0, gamma=gamma, n_step=n)
    for obs, action, r, nxt, term, trunc in episode:
        buf.add(obs, action, r, nxt, term, term or trunc)
    expect = hand_n_step(episode, n, gamma)
    assert len(buf) == len(episode) == len(expect)
    for i, (obs, action, ret, nxt, term, disc) in enumerate(expect):
        np.testing.assert_allclose(buf.obs[i], obs, rtol=1e-6)
        np.testing.assert_allclose(buf.action[i], action)
        assert buf.reward[i] == pytest.approx(ret, rel=1e-5, abs=1e-5)
        np.testing.assert_allclose(buf.next_obs[i], nxt, rtol=1e-6)
        assert buf.terminated[i] == float(term)
        assert buf.discount[i] == pytest.approx(disc, rel=1e-6)
    # a termination stops the bootstrap of every transition whose n steps reach it; a
    # truncation stops none
    assert buf.terminated[: len(episode)].sum() == (n if ending == "termination" else 0)
    env.close()


def test_n_step_target_uses_gamma_to_the_n():
    from tests.conftest import agent_for, random_batch

    agent = agent_for("agent.update=autograd")
    b = random_batch()
    b["discount"] = torch.full((64,), 0.99**3)
    y = agent.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"], b["discount"])
    with torch.no_grad():
        next_q = agent.critic_target(b["next_obs"], agent.actor_target(b["next_obs"]))
    torch.testing.assert_close(y, b["reward"] + 0.99**3 * (1 - b["terminated"]) * next_q)


def test_n_step_of_one_is_the_one_step_transition():
    nstep = NStep(1, 0.99)
    out = nstep.push(np.zeros(2), np.ones(1), 2.0, np.ones(2), False, False)
    assert len(out) == 1 and out[0][2] == 2.0 and out[0][5] == pytest.approx(0.99)


# ---- the agent with weights and discounts -----------------------------------------------
def test_fused_update_with_weights_and_discounts_equals_autograd():
    from tests.conftest import agent_for, cancelled_by_batch_norm, random_batch

    fused = agent_for("agent.update=fused")
    plain = agent_for("agent.update=autograd")
    g = torch.Generator().manual_seed(5)
    for i in range(10):
        b = random_batch(seed=i)
        b["weights"] = torch.rand(64, generator=g)
        b["discount"] = 0.99 ** torch.randint(1, 4, (64,), generator=g).float()
        # the stats and the TD errors
        torch.testing.assert_close(fused.update(b), plain.update(b), atol=2e-6, rtol=1e-5)
    skip = cancelled_by_batch_norm(plain.critic)  # zero exact gradient, no decay: see there
    for (k, p), (_, q) in zip(
        fused.critic.state_dict().items(), plain.critic.state_dict().items(), strict=True
    ):
        if k not in skip:
            torch.testing.assert_close(p, q, atol=2e-6, rtol=0, msg=k)


def test_weighted_critic_loss_by_hand():
    from tests.conftest import agent_for, random_batch

    agent = agent_for("agent.update=fused")
    ref = agent_for("agent.update=autograd")
    b = random_batch()
    b["weights"] = torch.linspace(0.1, 1.0, 64)
    y = ref.updater.bellman_target(b["reward"], b["next_obs"], b["terminated"])
    with torch.no_grad():
        q = ref.critic(b["obs"], b["action"])
    stats, td_error = agent.update(b)
    torch.testing.assert_close(stats[0], (b["weights"] * (q - y) ** 2).mean())
    torch.testing.assert_close(td_error, q - y)


# ---- storage, checkpoints, the command ---------------------------------------------------
def test_prioritized_buffer_state_round_trips():
    cfg = compose(["buffer=prioritized", "buffer.capacity=100", "buffer.n_step=3"])
    buf = make_buffer(cfg.buffer, (3,), 1, seed=0, gamma=0.99)
    rng = np.random.default_rng(0)
    for t in range(150):  # wraps; ends mid-episode with pending n-step steps
        buf.add(rng.random(3), rng.random(1), 1.0, rng.random(3), False, t % 40 == 39)
    sampled = buf.sample(8, torch.device("cpu"), 0.3)
    buf.update_priorities(sampled["idx"], torch.from_numpy(rng.random(8)))
    arrays = buf.state_arrays()
    other = make_buffer(cfg.buffer, (3,), 1, seed=1, gamma=0.99)
    other.load_state_arrays(arrays)
    np.testing.assert_array_equal(other.prio.tree.tree, buf.prio.tree.tree)
    assert other.prio.max_priority == buf.prio.max_priority
    assert len(other.nstep.pending) == len(buf.nstep.pending) == 2
    a = buf.sample(16, torch.device("cpu"), 0.5)
    b = other.sample(16, torch.device("cpu"), 0.5)
    for key in a:
        torch.testing.assert_close(a[key], b[key])
    uniform = make_buffer(compose(["buffer.capacity=100"]).buffer, (3,), 1, seed=0, gamma=0.99)
    with pytest.raises(Exception, match="buffer.kind"):
        uniform.load_state_arrays(arrays)


def test_prioritized_pixels_never_sample_stale_slots():
    cfg = compose(["buffer=prioritized", "buffer.capacity=30"])
    buf = make_buffer(cfg.buffer, (9, 8, 8), 1, seed=0, frame_stack=3, gamma=0.99)
    rng = np.random.default_rng(0)
    for t in range(100):
        obs = rng.integers(0, 255, (9, 8, 8), dtype=np.uint8)
        buf.add(obs, rng.random(1), 0.0, obs, False, t % 7 == 6)
        if t > 10:
            batch = buf.sample(32, torch.device("cpu"))
            assert buf.valid[batch["idx"].numpy()].all()
            assert batch["weights"].shape == (32,)
            buf.update_priorities(batch["idx"], torch.from_numpy(rng.random(32)))
    # invalid slots hold priority zero in the tree
    assert (buf.prio.tree.get(np.flatnonzero(~buf.valid)) == 0).all()


def test_n_step_with_pixels_is_refused():
    cfg = compose(["buffer.n_step=3"])
    with pytest.raises(Exception, match="n_step"):
        make_buffer(cfg.buffer, (9, 8, 8), 1, seed=0, frame_stack=3, gamma=0.99)


PER = ["buffer=prioritized", "buffer.n_step=3"]


@pytest.mark.thorough
def test_prioritized_n_step_run_resumes_to_the_same_curve(tmp_path):
    """SIGTERM mid-episode (pending n-step steps, priorities) then resume = one run."""
    args = ["train", *SMALL, *PER, f"train.frames={STEPS}"]
    proc = run_ddpg([*args, f"hydra.run.dir={tmp_path}/ref"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = tmp_path / "cut"
    child = start([*args, f"hydra.run.dir={run_dir}"], tmp_path)
    assert wait_for(
        lambda: (
            (run_dir / "metrics.csv").exists() and len((run_dir / "metrics.csv").read_text().splitlines()) > 5
        )
    )
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=120)
    assert child.returncode == 0 and "stopped by SIGTERM" in err, err[-3000:]
    proc = run_ddpg(["train", f"resume={run_dir}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert curve(run_dir) == curve(tmp_path / "ref")


def test_bad_buffer_values_are_one_line_errors(ddpg_here, tmp_path):
    for override, key in (
        ("buffer.n_step=0", "buffer.n_step"),
        ("buffer.beta0=1.5", "buffer.beta0"),
        ("buffer.kind=ranked", "buffer.kind"),
    ):
        code, stderr = ddpg_here(["train", "env=pendulum", override, f"hydra.run.dir={tmp_path}/x"])
        assert code == 2 and key in stderr, stderr[-2000:]


# ---- the device-replay path (what device=cuda and agent.cudagraphs use), run on the CPU --
def test_device_replay_samples_the_stored_rows_uniformly():
    """sample_device draws on the storage's device from a size tensor: rows equal the
    numpy storage, indices stay inside the filled part as it grows and wraps, and draws
    are uniform (chi-square, fixed seed)."""
    from scipy.stats import chisquare

    torch.manual_seed(0)
    buf = ReplayBuffer(50, (3,), 2, seed=0, gamma=0.99)
    buf.to_device(torch.device("cpu"))
    rng = np.random.default_rng(0)
    for t in range(120):
        buf.add(rng.random(3), rng.random(2), float(t), rng.random(3), t % 9 == 8, False)
        batch = buf.sample_device(16)
        # every sampled row is a stored transition (reward t identifies it)
        stored = {float(r) for r in buf.reward[: buf.size]}
        assert {float(r) for r in batch["reward"]} <= stored
        assert float(buf.size_t) == buf.size
    np.testing.assert_array_equal(buf.data_t.numpy(), buf.data)
    counts = np.zeros(50)
    for _ in range(400):
        rewards = buf.sample_device(64)["reward"].numpy()
        slots = [int(np.flatnonzero(buf.reward == r)[0]) for r in rewards]
        np.add.at(counts, slots, 1)
    assert chisquare(counts).pvalue > 0.01
    # a restored buffer refreshes its device copy
    other = ReplayBuffer(50, (3,), 2, seed=0, gamma=0.99)
    other.to_device(torch.device("cpu"))
    other.load_state_arrays(buf.state_arrays())
    np.testing.assert_array_equal(other.data_t.numpy(), buf.data)
    assert float(other.size_t) == 50


@pytest.mark.thorough
def test_cudagraphs_without_a_gpu_is_a_one_line_error(tmp_path):
    proc = run_ddpg(
        ["train", "env=pendulum", "agent.cudagraphs=true", "device=cpu", f"hydra.run.dir={tmp_path}/x"],
        tmp_path,
    )
    assert proc.returncode == 2 and "agent.cudagraphs=true needs device=cuda" in proc.stderr
