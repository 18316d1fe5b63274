"""Property-based tests (hypothesis) where the inputs are a space, not a case.

The replay: random sequences of steps, episode ends (terminations and truncations), cuts (a
stop mid-episode and its resume), checkpoint round trips, priority updates and samples, run
against a plain Python model of what the replay must hold, written from the definitions
(Schaul et al. 2016's proportional prioritisation and importance weights; the n-step return
R = sum_k gamma^k r_{t+k} with the bootstrap's gamma^m; the frame replay's stacks, which
repeat an episode's first frame). The statistics: normalisation, IQM, P(A > B), the exact
bootstrap intervals and the leave-one-task-out range, against brute force on small random
tables. Examples are drawn derandomized: the same ones on every run. No float is subnormal: a Trainer
built in the same process flushes them to zero (runtime.setup_torch), for the whole process.
"""

from __future__ import annotations

import itertools
import types

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ddpg_cli import stats
from ddpg_cli.agent.replay import FrameReplayBuffer, Prioritized, ReplayBuffer
from tests import paths

SETTINGS = settings(
    max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
GAMMA, ALPHA, BETA0, EPS = 0.9, 0.6, 0.4, 1e-6

# ---- the replay against a model ------------------------------------------------------------

STEP = st.tuples(
    st.just("step"),
    st.integers(-3, 3),  # the reward
    st.sampled_from(["", "", "", "terminated", "truncated"]),  # how the step ends its episode
)
OPS = st.lists(
    st.one_of(
        STEP,
        STEP,
        STEP,
        st.tuples(st.just("cut")),
        st.tuples(st.just("save")),
        st.tuples(st.just("sample"), st.floats(0, 1, allow_subnormal=False)),
        st.tuples(
            st.just("update"), st.lists(st.floats(0, 50, allow_subnormal=False), min_size=4, max_size=4)
        ),
    ),
    max_size=70,
)


class Model:
    """What the replay must hold, from the definitions alone: every transition the steps gave
    (n-step ones summed over up to n rewards), each in the slot it was written to."""

    def __init__(self, capacity: int, n: int, frames: int | None) -> None:
        self.capacity, self.n, self.k = capacity, n, frames
        self.slots: dict[int, tuple] = {}  # clock -> transition
        self.writes: list[int] = []  # the clock of every transition written
        self.clock = 0  # the next slot, counted without wrapping
        self.priority: dict[int, float] = {}  # clock -> p^alpha
        self.max_p = 1.0
        self.counter = 0  # makes every observation distinct
        self.new_episode()

    def new_episode(self) -> None:
        self.frames_seen = [self.frame()]  # the episode's frames, its reset's first
        self.pending: list[tuple] = []  # (obs, action, reward, next_obs) not yet stored
        self.in_episode = False

    def frame(self) -> np.ndarray:
        self.counter += 1
        return np.array([self.counter // 256, self.counter % 256], dtype=np.uint8)

    def obs(self, t: int) -> np.ndarray:
        """The observation at step t of the episode: a flat state, or k stacked frames (the
        first frame repeated before the episode had k)."""
        if self.k is None:
            return self.frames_seen[t].astype(np.float32)
        ids = [max(t - j, 0) for j in range(self.k - 1, -1, -1)]
        return np.stack([self.frames_seen[i] for i in ids]).reshape(self.k, 1, 2)

    def write(self, transition: tuple) -> None:
        self.slots[self.clock] = transition
        self.writes.append(self.clock)
        self.priority[self.clock] = self.max_p**ALPHA
        self.clock += 1

    def step(self, reward: float, end: str) -> tuple:
        t = len(self.frames_seen) - 1
        obs = self.obs(t)
        self.frames_seen.append(self.frame())
        next_obs = self.obs(t + 1)
        action = np.array([t / 100.0], dtype=np.float32)
        self.in_episode = True
        self.pending.append((obs, action, float(reward), next_obs))
        if end:
            self.flush(terminated=end == "terminated")
            if self.k is not None:
                self.clock += 1  # the episode's final frame keeps a slot of its own
            self.new_episode()
        elif len(self.pending) == self.n:
            self.emit(self.pending, False)
            self.pending.pop(0)
        return obs, action, float(reward), next_obs, end == "terminated", bool(end)

    def emit(self, steps: list[tuple], terminated: bool) -> None:
        ret = sum(GAMMA**j * s[2] for j, s in enumerate(steps))
        self.write((steps[0][0], steps[0][1], ret, steps[-1][3], float(terminated), GAMMA ** len(steps)))

    def flush(self, terminated: bool) -> None:
        while self.pending:
            self.emit(self.pending, terminated)
            self.pending.pop(0)

    def cut(self) -> None:
        """A stop mid-episode: the pending starts are stored as at a truncation."""
        if self.in_episode:
            self.flush(terminated=False)
            if self.k is not None:
                self.clock += 1
        self.new_episode()

    def live(self) -> dict[int, tuple]:
        """The slots a sample may give, by clock: not overwritten, and (frames) none of the
        frames a stack reads overwritten by a later write: a write at a slot up to k before."""
        out = {}
        for c, transition in self.slots.items():
            later = [w for w in self.writes if w > c]
            if self.k is None:
                gone = c < self.clock - self.capacity
            else:
                gone = any((c - w) % self.capacity <= self.k for w in later)
            if not gone:
                out[c] = transition
        return out


def same(got: tuple, want: tuple) -> bool:
    return all(
        np.array_equal(np.asarray(g, np.float32), np.asarray(w, np.float32))
        for g, w in zip(got, want, strict=True)
    )


def check_holds(buf, model: Model) -> None:
    live = model.live()
    by_slot = {c % model.capacity: t for c, t in live.items()}
    assert len(buf) == len(live)
    for slot, want in by_slot.items():
        assert same(stored_at(buf, slot), want[: 5 if model.k is not None else 6]), f"slot {slot}"
    if buf.prio is not None:
        p = buf.prio.tree.get(np.arange(buf.capacity))
        want_p = np.zeros(buf.capacity)
        for c in live:
            want_p[c % model.capacity] = model.priority[c]
        np.testing.assert_allclose(p, want_p, rtol=1e-12)
        assert buf.prio.tree.total == pytest.approx(want_p.sum(), rel=1e-9)
        assert buf.prio.max_priority == pytest.approx(model.max_p)


def stored_at(buf, slot: int) -> tuple:
    if isinstance(buf, FrameReplayBuffer):
        nxt = np.array([(slot + 1) % buf.capacity])
        obs = buf._stack(np.array([slot]), buf.back[[slot]])[0]
        return (
            obs,
            buf.action[slot],
            buf.reward[slot],
            buf._stack(nxt, buf.back[nxt])[0],
            buf.terminated[slot],
        )
    names = ("obs", "action", "reward", "next_obs", "terminated", "discount")
    return tuple(getattr(buf, name)[slot] for name in names)


def check_sample(buf, model: Model, progress: float) -> None:

    live = model.live()
    by_slot = {c % model.capacity: c for c in live}
    rng = np.random.default_rng()
    rng.bit_generator.state = buf.rng.bit_generator.state  # the draws this sample makes
    batch = buf.sample(8, torch.device("cpu"), progress)
    names = ("obs", "action", "reward", "next_obs", "terminated")
    rows = list(zip(*(batch[k].numpy() for k in names), strict=True))
    if buf.prio is None:
        wanted = [t[:5] for t in live.values()]
        for row in rows:
            assert any(same(row, w) for w in wanted), "a sampled transition the steps never gave"
        return
    idx = batch["idx"].numpy()
    for i, row in zip(idx, rows, strict=True):
        assert same(row, live[by_slot[int(i)]][:5])
    # proportional, stratified: draw j from the j-th of 8 equal slices of the priorities' sum
    p = np.zeros(buf.capacity)
    for slot, c in by_slot.items():
        p[slot] = model.priority[c]
    total, cum = p.sum(), np.cumsum(p)
    prefix = (np.arange(8) + rng.random(8)) * (total / 8)
    want = np.searchsorted(cum, prefix, side="right")
    near = np.min(np.abs(prefix[:, None] - cum[None, :]), axis=1) < 1e-9 * total
    assert np.all((idx == want) | near)
    # importance weights (N P(i))^-beta over the batch's largest, beta annealed from beta0 to 1
    beta = BETA0 + (1 - BETA0) * progress
    w = (p[idx] / total) ** -beta
    np.testing.assert_allclose(batch["weights"].numpy(), w / w.max(), rtol=1e-5)


def make(kind: str, n: int, storage: str, capacity: int, k: int):
    prio = Prioritized(capacity, ALPHA, BETA0, EPS) if kind == "prioritized" else None
    if storage == "frames":
        return FrameReplayBuffer(capacity, (k, 1, 2), 1, seed=0, frame_stack=k, prio=prio)
    return ReplayBuffer(capacity, (2,), 1, seed=0, gamma=GAMMA, n_step=n, prio=prio)


@pytest.mark.parametrize("kind", paths.cases(paths.REPLAY))
@SETTINGS
@given(ops=OPS, capacity=st.integers(5, 12), k=st.integers(1, 3))
def test_the_replay_holds_and_samples_what_a_plain_model_of_it_holds(kind, ops, capacity, k):
    """After every operation the replay holds exactly the model's live transitions, slot by
    slot (its priorities too), and a sample gives only those: a prioritized one the slots the
    proportional, stratified draw picks, with the importance weights of the definition."""
    kind, n, storage = kind[0], int(kind[1]), kind[2]
    frames = k if storage == "frames" else None
    buf = make(kind, n, storage, capacity, k)
    model = Model(capacity, n, frames)
    for op in ops:
        if op[0] == "step":
            obs, action, reward, next_obs, terminated, done = model.step(op[1], op[2])
            buf.add(obs, action, reward, next_obs, terminated, done)
        elif op[0] == "cut":
            buf.cut()
            model.cut()
        elif op[0] == "save":  # a checkpoint written and loaded into the resumed run's buffer
            loaded = make(kind, n, storage, capacity, k)
            loaded.load_state_arrays(buf.state_arrays())
            buf = loaded
        elif op[0] == "sample" and len(buf):
            check_sample(buf, model, op[1])
        elif op[0] == "update" and len(buf) and buf.prio is not None:
            live = sorted(c % capacity for c in model.live())
            slots = np.array([live[i % len(live)] for i in range(4)])
            buf.update_priorities(slots, np.array(op[1]))
            by_slot = {c % capacity: c for c in model.live()}
            for slot, td in zip(slots, op[1], strict=True):
                model.priority[by_slot[int(slot)]] = (abs(td) + EPS) ** ALPHA
            model.max_p = max(model.max_p, max(abs(td) + EPS for td in op[1]))
        check_holds(buf, model)


@pytest.mark.parametrize("storage", ["flat", "frames"])
def test_every_live_transition_can_be_drawn(storage):
    """The sample's support is the whole live set: in 4000 draws from 10 slots each one is
    drawn (a draw that never reaches the newest slot, or an older one, fails here)."""
    model, buf = Model(12, 1, 2 if storage == "frames" else None), make("uniform", 1, storage, 12, 2)
    for r in range(9):
        obs, action, reward, next_obs, terminated, done = model.step(r, "truncated" if r == 4 else "")
        buf.add(obs, action, reward, next_obs, terminated, done)
    rewards = set(buf.sample(4000, torch.device("cpu"))["reward"].numpy().tolist())
    assert rewards == {float(t[2]) for t in model.live().values()}


# ---- the statistics against brute force ----------------------------------------------------

SCORE = st.integers(0, 4).map(float)  # a coarse grid: ties are common, so half-counts matter


def table(runs: int, tasks: int):
    return st.lists(st.lists(SCORE, min_size=tasks, max_size=tasks), min_size=runs, max_size=runs).map(
        np.array
    )


@SETTINGS
@given(rand=st.floats(-500, 900, allow_subnormal=False), value=st.floats(-2000, 2000, allow_subnormal=False))
def test_normalised_scores_are_the_formula(rand, value):
    """(R - R_random) / (R_max - R_random): random 0, the best possible return 1 (dm_control's
    1000); a gymnasium env without a known best return has none."""
    from ddpg_cli.scores import normaliser

    norm = normaliser(types.SimpleNamespace(suite="dm_control", id="x"), rand)
    assert norm(value) == pytest.approx((value - rand) / (1000 - rand))
    assert norm(rand) == pytest.approx(0, abs=1e-9) and norm(1000) == pytest.approx(1)
    assert normaliser(types.SimpleNamespace(suite="gym", id="Hopper-v5"), rand) is None


@SETTINGS
@given(scores=st.integers(1, 4).flatmap(lambda r: st.integers(1, 3).flatmap(lambda t: table(r, t))))
def test_iqm_is_the_mean_of_the_middle_half(scores):
    """The interquartile mean: of all runs' scores, sorted, the mean of those left when a
    quarter (rounded down) is cut from each end."""
    v = np.sort(scores.ravel())
    cut = len(v) // 4
    assert stats.iqm(scores) == pytest.approx(v[cut : len(v) - cut].mean())


def pairwise(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y), ties half, over every pair of one task's runs, averaged over tasks."""
    per_task = []
    for t in range(x.shape[1]):
        wins = [1.0 if a > b else 0.5 if a == b else 0.0 for a in x[:, t] for b in y[:, t]]
        per_task.append(np.mean(wins))
    return float(np.mean(per_task))


@SETTINGS
@given(data=st.data(), runs=st.integers(1, 4), tasks=st.integers(1, 3))
def test_probability_of_improvement_is_the_mean_over_tasks_of_pairwise_wins(data, runs, tasks):
    x, y = data.draw(table(runs, tasks)), data.draw(table(runs, tasks))
    assert stats.probability_of_improvement(x, y) == pytest.approx(pairwise(x, y))
    assert stats.exact_improvement_ci(x, y)[0] == pytest.approx(pairwise(x, y))


def inverse_cdf(values: list[float], q: float) -> float:
    """The smallest value whose share of the equally likely resamples at or below it reaches q."""
    v = np.sort(np.asarray(values))
    return float(v[int(np.ceil(q * len(v) - 1e-9)) - 1 if q * len(v) > 1e-9 else 0])


@settings(max_examples=25, deadline=None, derandomize=True)
@given(data=st.data(), runs=st.integers(1, 3), tasks=st.integers(1, 2))
def test_the_exact_intervals_are_the_quantiles_over_every_resample(data, runs, tasks):
    """The stratified bootstrap's 95% interval with every resample counted: each task's runs
    drawn with replacement (runs^runs equally likely tuples), independently per task and group."""
    if runs == 3 and tasks == 2:
        tasks = 1  # 27^4 resample pairs: too many to count in a fast test
    x, y = data.draw(table(runs, tasks)), data.draw(table(runs, tasks))
    draws = list(itertools.product(range(runs), repeat=runs))
    per_task = [[(x[list(i), t], y[list(j), t]) for i in draws for j in draws] for t in range(tasks)]
    values = []
    for combo in itertools.product(*per_task):
        values.append(np.mean([pairwise(a[:, None], b[:, None]) for a, b in combo]))
    _, low, high = stats.exact_improvement_ci(x, y)
    assert (low, high) == pytest.approx((inverse_cdf(values, 0.025), inverse_cdf(values, 0.975)))
    one = x[:, 0]
    iqms = [stats.iqm(one[list(i)][:, None]) for i in draws]
    point, low, high = stats.exact_iqm_ci(one)
    assert (low, high) == pytest.approx((inverse_cdf(iqms, 0.025), inverse_cdf(iqms, 0.975)))


class TableOf:
    """table1's view of runs as normalised finals per task and group: the rows _all_row reads."""

    def __init__(self, finals: dict[tuple[str, str], list[float]]) -> None:
        self.data = finals

    def finals(self, task: str, group: str) -> list[float]:
        return self.data[task, group]


@settings(max_examples=20, deadline=None, derandomize=True)
@given(data=st.data(), tasks=st.integers(3, 4))
def test_leave_one_task_out_is_the_range_over_the_tables_without_each_task(data, tasks):
    """Over tasks, each left-one-out interval is P(A > B)'s exact interval on the other tasks;
    the verdict "holds" rests on exactly the tasks whose leaving out puts its lower bound at or
    below 0.5, and the reported range is the lower bounds' min and max."""
    from ddpg_cli import table1

    x, y = data.draw(table(3, tasks)) / 4, data.draw(table(3, tasks)) / 4
    names = [f"t{i}" for i in range(tasks)]
    s = TableOf({(t, g): list(m[:, i]) for i, t in enumerate(names) for g, m in (("a", x), ("b", y))})
    per_task = [table1._task_row(s, "a", "b", t, 0, {}) for t in names]
    row = table1._all_row(s, "a", "b", per_task, 0)
    learnt = [t for t, r in zip(names, per_task, strict=True) if any(r["above_random"].values())]
    if row is None:  # no task where either group is above random: no claim over tasks
        assert learnt == []
        return
    kept = row["tasks"]
    assert kept == learnt
    if len(kept) < 3:
        assert row["left_one_out"] == {}
        return
    for t in kept:
        cols = [names.index(u) for u in kept if u != t]
        assert row["left_one_out"][t] == pytest.approx(
            list(stats.exact_improvement_ci(x[:, cols], y[:, cols])[1:])
        )
    lows = [lo for lo, _ in row["left_one_out"].values()]
    assert row["loo_low_range"] == pytest.approx([min(lows), max(lows)])
    if row["low"] > 0.5:
        resting = [t for t in kept if row["left_one_out"][t][0] <= 0.5]
        assert row["verdict"] == ("holds, resting on " + ", ".join(resting) if resting else "holds")


# ---- the categorical critic's projection ---------------------------------------------------


def test_the_categorical_projection_by_hand():
    """Support -1, 0, 1: an atom at 0.25 gives 3/4 of its mass to 0 and 1/4 to 1; one on a
    support point keeps it all; one beyond the support gives it all to the end."""
    from ddpg_cli.agent.rules import categorical_projection

    atoms = torch.tensor([[0.25, 1.0, -3.0]])
    probs = torch.tensor([[0.2, 0.5, 0.3]])
    got = categorical_projection(atoms, probs, -1.0, 1.0)
    torch.testing.assert_close(got, torch.tensor([[0.3, 0.15, 0.5 + 0.05]]))


@SETTINGS
@given(
    data=st.data(),
    bins=st.integers(2, 9),
    scale=st.floats(0.1, 2.0, allow_subnormal=False),
    shift=st.floats(-3.0, 3.0, allow_subnormal=False),
)
def test_the_categorical_projection_keeps_the_mass_and_the_mean_inside_the_support(data, bins, scale, shift):
    """C51's projection: any distribution of atoms keeps its total mass; one whose atoms all lie
    inside [v_min, v_max] keeps its mean too (each atom split between its neighbours in
    proportion to closeness), and every projected probability is non-negative."""
    from ddpg_cli.agent.rules import categorical_projection

    raw = data.draw(st.lists(st.floats(0.01, 1.0, allow_subnormal=False), min_size=bins, max_size=bins))
    probs = torch.tensor([raw], dtype=torch.float64)
    probs = probs / probs.sum()
    z = torch.linspace(-2.0, 2.0, bins, dtype=torch.float64)
    atoms = (shift + scale * z)[None, :]
    out = categorical_projection(atoms, probs, -2.0, 2.0)
    assert float(out.sum()) == pytest.approx(1.0)
    assert (out >= 0).all()
    clipped = atoms.clamp(-2.0, 2.0)
    assert float(out @ z) == pytest.approx(float((probs * clipped).sum()), abs=1e-9)
