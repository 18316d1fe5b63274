"""The loop's behaviour, in process on real envs: what it stores is what the env gave, across a
stop mid-episode and its resume (single runs and populations, 1-step and n-step); warm-up,
exploration, updates and evaluation happen when and as the config says."""

from __future__ import annotations

import csv
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from ddpg_cli.train import Trainer
from tests import paths
from tests.conftest import compose

GAMMA = 0.9
SMALL = [
    "env=pendulum",  # 200-frame episodes, truncated by the time limit
    "network.hidden_sizes=[32,32]",
    "agent.warmup_frames=100",
    f"agent.gamma={GAMMA}",
    "noise.sigma=1.0",  # mu(s) + noise often leaves [-1, 1]: the behaviour action is clipped
    "eval.every=100",
    "eval.episodes=1",
    "checkpoint.every=100",
    "logger.progress=false",
    "logger.tensorboard=false",
]


class Recorder(gym.Wrapper):
    """Every episode the env gave: its observations, and per step (action, reward,
    terminated, truncated)."""

    def __init__(self, env: gym.Env, episodes: list) -> None:
        super().__init__(env)
        self.episodes = episodes

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.episodes.append({"obs": [obs.copy()], "steps": []})
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        episode = self.episodes[-1]
        episode["obs"].append(obs.copy())
        episode["steps"].append((np.array(action), float(reward), terminated, truncated))
        return obs, reward, terminated, truncated, info


def recorded(trainer: Trainer, episodes: list) -> Trainer:
    trainer.collector.env = Recorder(trainer.collector.env, episodes)
    return trainer


def with_frames(cfg, frames: int):
    cfg.train.frames = frames
    return cfg


def stopped_mid_episode_then_resumed(overrides, run_dir, stop: int, total: int, episodes: list) -> Trainer:
    """A run to `stop` frames (mid-episode: last.pt says so), then resumed to `total`; both
    parts' episodes recorded into `episodes`. Returns the resumed Trainer."""
    first = recorded(Trainer(with_frames(compose(overrides), stop), run_dir), episodes)
    first.run()
    assert torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["mid_episode"]
    resumed = recorded(Trainer(with_frames(compose(overrides), total), run_dir), episodes)
    resumed.run(resume=True)
    return resumed


def stored(buffer) -> list[tuple]:
    """The buffer's transitions, oldest first (no wrap-around in these runs)."""
    n = len(buffer)
    return [
        (buffer.obs[i], buffer.action[i], buffer.reward[i], buffer.next_obs[i], buffer.terminated[i])
        + (buffer.discount[i],)
        for i in range(n)
    ]


def check_stored_is_what_the_env_gave(buffer, episodes: list, n_step: int) -> None:
    """Each stored transition starts at one step of one recorded episode and ends m <= n
    steps later in the same episode: its action, its discounted reward sum, gamma^m and the
    termination are the env's. Every step the env ran is the start of exactly one."""
    where = {}
    for e, episode in enumerate(episodes):
        for t, obs in enumerate(episode["obs"][:-1]):
            where[obs.tobytes()] = (e, t)
    starts = set()
    for obs, action, reward, next_obs, terminated, discount in stored(buffer):
        e, t = where[obs.astype(np.float32).tobytes()]
        episode = episodes[e]
        m = round(math.log(discount) / math.log(GAMMA))
        assert 1 <= m <= n_step and t + m <= len(episode["steps"])
        np.testing.assert_array_equal(next_obs, episode["obs"][t + m], err_msg=f"episode {e} step {t}")
        np.testing.assert_allclose(action, np.clip(episode["steps"][t][0], -1, 1), atol=0)
        want = sum(GAMMA**k * episode["steps"][t + k][1] for k in range(m))
        assert reward == pytest.approx(want, rel=1e-5, abs=1e-5)
        assert bool(terminated) == episode["steps"][t + m - 1][2]
        ended = episode["steps"][t + m - 1][2] or episode["steps"][t + m - 1][3]
        assert m == n_step or ended or t + m == len(episode["steps"]), "a transition cut short mid-episode"
        starts.add((e, t))
    steps = {(e, t) for e, ep in enumerate(episodes) for t in range(len(ep["steps"]))}
    assert starts == steps, f"{len(steps - starts)} steps stored by no transition"


@pytest.mark.parametrize("overrides", paths.cases(paths.LOOP))
def test_what_the_loop_stores_is_what_the_env_gave_across_a_stop_mid_episode(tmp_path, overrides):
    """train.frames=300 stops 100 frames into the second episode (last.pt written
    mid-episode); the resumed run starts a new episode. No stored transition joins two. On
    each path of tests/paths.py's matrix: each replay, and the presets that change what a
    step is (tuned: 2 frames an agent step) and what the noise and the n-step sum are."""
    run = paths.over([*SMALL, "eval.every=1000"], overrides)  # evaluations: not this test's
    cfg = compose(run)
    repeat = int(cfg.env.action_repeat)
    episodes: list = []
    resumed = stopped_mid_episode_then_resumed(run, tmp_path, 300, 500, episodes)
    steps = 200 // repeat  # Pendulum's 200-frame episodes, in agent steps
    assert [len(e["steps"]) for e in episodes] == [steps, 300 // repeat - steps, 200 // repeat]
    buffer = resumed.collector.buffer
    assert len(buffer) == 500 // repeat
    check_stored_is_what_the_env_gave(buffer, episodes, int(cfg.buffer.n_step))
    actions = buffer.action[: len(buffer)]
    assert np.abs(actions).max() == 1.0 and (np.abs(actions) == 1.0).mean() > 0.05  # clipped, not dropped


def test_a_populations_members_store_what_their_envs_gave_across_a_stop_mid_episode(tmp_path):
    from ddpg_cli.config import typed
    from ddpg_cli.population import Population

    n_step = 3
    overrides = [*SMALL, f"buffer.n_step={n_step}", "population.size=2"]
    logs: list[list] = [[], []]
    pop = Population(typed(compose([*overrides, "train.frames=300"])), tmp_path)
    for member, log in zip(pop.members, logs, strict=True):
        recorded(member, log)
    pop.run()
    pop = Population(typed(compose([*overrides, "train.frames=500"])), tmp_path)
    for member, log in zip(pop.members, logs, strict=True):
        recorded(member, log)
    pop.run(resume=True)
    for member, log in zip(pop.members, logs, strict=True):
        assert [len(e["steps"]) for e in log] == [200, 100, 200]
        check_stored_is_what_the_env_gave(member.collector.buffer, log, n_step)
    first, second = (m.collector.buffer.obs[:500] for m in pop.members)
    assert not np.array_equal(first, second)  # each member its own seed


def test_warm_up_acts_uniformly_and_updates_start_after_it(tmp_path):
    """Uniform actions over [-1, 1] until agent.warmup_frames; from then on
    agent.updates_per_step updates after every agent step."""
    episodes: list = []
    cfg = compose([*SMALL, "agent.warmup_frames=150", "agent.updates_per_step=2", "train.frames=250"])
    trainer = recorded(Trainer(cfg, tmp_path), episodes)
    before = {k: v.clone() for k, v in trainer.agent.actor.state_dict().items()}
    trainer.run()
    actions = np.concatenate([np.stack([s[0] for s in e["steps"]]) for e in episodes])
    warm = actions[:150]
    assert warm.min() < -0.9 and warm.max() > 0.9 and abs(warm.mean()) < 0.15
    assert trainer.agent.updater.updates == 2 * (250 - 150 + 1)  # steps ending at frame >= 150
    after = trainer.agent.actor.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)


def test_each_episode_starts_its_exploration_afresh(tmp_path):
    trainer = Trainer(compose([*SMALL, "noise=ou", "train.frames=250"]), tmp_path)
    trainer.run()
    noise = trainer.collector.noise
    assert not np.allclose(noise.x, noise.mu)  # wandered during the episode
    trainer.collector.begin_episode()
    np.testing.assert_array_equal(noise.x, np.full(1, noise.mu))


@pytest.mark.parametrize("overrides", paths.cases(paths.EVAL))
def test_evaluation_is_the_deterministic_policy_on_an_env_seeded_apart(tmp_path, overrides):
    """An evaluation is the mean return of eval.episodes episodes of mu(s), without noise,
    on the eval env (seed + 10000), the video's episode among them; with eval.q_stride the
    critic's estimates of each of those episodes go to q.csv.gz; best.pt is the best
    evaluation's agent. On each path of tests/paths.py's matrix: the video off and on, the
    estimates off, TD3's two critics, pixels."""
    from ddpg_cli.envs import env_rng_state, set_env_rng_state
    from ddpg_cli.metrics import Metrics
    from ddpg_cli.q_estimates import read_rows
    from ddpg_cli.rollout import run_episodes

    cfg = compose(paths.over([*SMALL, "eval.episodes=3", "train.frames=300"], overrides))
    trainer = Trainer(cfg, tmp_path)
    evaluator = trainer.evaluator
    train_obs = trainer.collector.env.reset()[0]
    saved = env_rng_state(evaluator.env)
    assert not np.array_equal(evaluator.env.reset()[0], train_obs)
    set_env_rng_state(evaluator.env, saved)
    (tmp_path / "first").mkdir()  # the metrics of this evaluation, apart from the run's
    value = evaluator.evaluate(0, Metrics(tmp_path / "first", cfg.logger))
    set_env_rng_state(evaluator.env, saved)
    n = int(cfg.eval.episodes)
    episodes = run_episodes(trainer.agent.act, evaluator.env, n)
    assert value == pytest.approx(float(np.mean(episodes)))
    stride = int(cfg.eval.q_stride)
    recorded_episodes = {row["episode"] for row in read_rows(tmp_path)}
    assert recorded_episodes == (set(range(n)) if stride else set())
    (tmp_path / "q.csv.gz").unlink(missing_ok=True)
    video = tmp_path / "videos" / "eval-0.mp4"
    assert video.is_file() == bool(cfg.eval.video)
    if cfg.eval.video:  # the first episode's frames: its reset and each of its steps
        import imageio.v3 as iio

        clip = iio.imread(video)
        assert clip.shape[1:3] == (cfg.eval.video_size, cfg.eval.video_size) and len(clip) > 1
    trainer.run()
    rows = [r for r in csv.DictReader((tmp_path / "metrics.csv").open()) if r["kind"] == "eval"]
    returns = [float(r["return"]) for r in rows]
    best = torch.load(tmp_path / "checkpoints" / "best.pt", weights_only=True)
    assert len(returns) == cfg.train.frames // cfg.eval.every
    assert best["best_eval"] == pytest.approx(max(returns), rel=1e-5)
    assert best["step"] == int(rows[int(np.argmax(returns))]["frame"])
    assert {int(r["episodes"]) for r in rows} == {n}
    estimates = read_rows(tmp_path)
    assert sorted({(r["frame"], r["episode"]) for r in estimates}) == (
        [(float(r["frame"]), float(e)) for r in rows for e in range(n)] if stride else []
    )
    assert sorted(p.name for p in (tmp_path / "videos").glob("eval-*.mp4")) == (
        sorted(["eval-0.mp4", *(f"eval-{r['frame']}.mp4" for r in rows)]) if cfg.eval.video else []
    )


def test_prioritized_replay_in_the_loop_learns_priorities_and_gives_new_ones_the_largest(tmp_path):
    cfg = compose([*SMALL, "buffer=prioritized", "train.frames=300"])
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    buffer = trainer.collector.buffer
    prio = buffer.prio
    p = prio.tree.get(np.arange(len(buffer)))
    assert len(np.unique(p)) > 50  # TD errors written back
    assert prio.max_priority > 1.0  # pendulum's TD errors exceed the initial 1
    slot = buffer.pos
    buffer.add(np.zeros(3, np.float32), np.zeros(1, np.float32), 0.0, np.zeros(3, np.float32), False, False)
    assert prio.tree.get([slot])[0] == pytest.approx(prio.max_priority**prio.alpha)


@pytest.mark.parametrize("n_step", [1, 3])
@pytest.mark.parametrize("gamma", [0.5, 0.9])
def test_agent_gamma_is_the_one_discount_of_the_bellman_target(tmp_path, gamma, n_step):
    """agent.gamma reaches the stored discount (gamma^m after m rewards) and the target the
    update regresses on: y = r + gamma^m (1 - d) Q'(s', mu'(s')), read back from its TD errors."""
    import copy

    cfg = compose([*SMALL, f"agent.gamma={gamma}", f"buffer.n_step={n_step}", "train.frames=150"])
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    agent = trainer.agent
    batch = trainer.collector.buffer.sample(64, torch.device("cpu"))
    m = torch.log(batch["discount"]) / math.log(gamma)
    torch.testing.assert_close(m, torch.round(m), atol=1e-4, rtol=0)
    assert set(torch.round(m).tolist()) <= set(range(1, n_step + 1))
    nets = {name: copy.deepcopy(net) for name, net in agent.modules().items()}  # as before the update
    with torch.no_grad():
        q = nets["critic"](batch["obs"], batch["action"])
        next_q = nets["critic_target"](batch["next_obs"], nets["actor_target"](batch["next_obs"]))
    _, td_error = agent.update(batch)
    y = q - td_error
    want = batch["reward"] + gamma ** torch.round(m) * (1 - batch["terminated"]) * next_q
    torch.testing.assert_close(y, want, rtol=1e-4, atol=1e-4)


@pytest.mark.thorough
@pytest.mark.parametrize("mode", ["repeat", "stack"])
def test_a_pixel_run_stopped_mid_episode_stores_what_the_env_gave_when_resumed(tmp_path, mode):
    """variant=pixels through the Trainer: stopped 500 frames into its second episode, then
    resumed (a new episode); every transition the frame replay gives back is one the env gave,
    in both observations. Collection only (no update before frame 10^6): the replay is the
    subject."""
    overrides = [
        "variant=pixels",
        "env=cartpole_balance",
        f"env.pixel_obs={mode}",
        "agent.warmup_frames=1000000",
        "buffer.capacity=2000",
        "eval.every=100000",
        "eval.episodes=1",
        "checkpoint.every=100000",
        "logger.progress=false",
        "logger.tensorboard=false",
    ]
    episodes: list = []
    resumed = stopped_mid_episode_then_resumed(overrides, tmp_path, 1500, 2100, episodes)
    truth = {}
    for episode in episodes:
        for t, (_action, reward, _, _) in enumerate(episode["steps"]):
            truth.setdefault(episode["obs"][t].tobytes(), []).append((episode["obs"][t + 1], reward))
    buffer = resumed.collector.buffer
    slots = np.flatnonzero(buffer.valid)
    assert len(slots) == sum(len(e["steps"]) for e in episodes) == 334 + 167 + 200
    for slot in slots:
        nxt = np.array([(slot + 1) % buffer.capacity])
        obs = buffer._stack(np.array([slot]), buffer.back[[slot]])[0]
        next_obs = buffer._stack(nxt, buffer.back[nxt])[0]
        assert any(
            np.array_equal(next_obs, want) and buffer.reward[slot] == np.float32(r)
            for want, r in truth[obs.tobytes()]
        ), f"slot {slot}: a transition the env never gave"
