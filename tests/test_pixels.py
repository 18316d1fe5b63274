"""Pixels: real dm_control renders, frame stacking, action repeat, frame-once replay."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from torch import nn

from ddpg_cli.agent.ddpg import DDPG
from ddpg_cli.agent.replay import FrameReplayBuffer, check_fits, make_buffer
from ddpg_cli.envs import make_env
from ddpg_cli.errors import UserError
from tests.conftest import compose, run_ddpg


def pixel_cfg(*overrides: str):
    from ddpg_cli.config import typed

    return typed(compose(["variant=pixels", *overrides]))


def test_pixel_observations_are_stacked_uint8_renders():
    cfg = pixel_cfg("env=cartpole_swingup", "env.pixel_obs=stack")
    env = make_env(cfg.env, run_seed=0)
    obs, _ = env.reset()
    assert obs.shape == (9, 64, 64) and obs.dtype == np.uint8
    # at an episode start the stack repeats the first frame
    np.testing.assert_array_equal(obs[0:3], obs[6:9])
    frames = [obs[6:9]]
    for _ in range(3):
        obs, *_ = env.step(np.ones(1, dtype=np.float32))
        frames.append(obs[6:9])
    # oldest first: after three steps the stack is frames 1, 2, 3
    np.testing.assert_array_equal(obs, np.concatenate(frames[1:4]))
    assert not np.array_equal(frames[0], frames[3])  # the cart moved


def test_pixel_action_repeat_is_three_frames():
    cfg = pixel_cfg("env=cartpole_balance")
    assert cfg.env.action_repeat == 3
    env = make_env(cfg.env, run_seed=0)
    env.reset()
    base = env.unwrapped._env
    t0 = base.physics.data.time
    env.step(np.zeros(1, dtype=np.float32))
    assert base.physics.data.time - t0 == pytest.approx(3 * base.control_timestep())


def drawn_by_dm_control(task: str, seed: int):
    """dm_control's own env of `task` at make_env's seed, and a function drawing its current
    frame with physics.render (CHW), as the project's camera must."""
    from dm_control import suite

    from ddpg_cli.envs.dmc import fast_render_settings

    domain, task_name = task.split("-")
    dm_env = suite.load(domain, task_name, task_kwargs={"random": seed})
    fast_render_settings(dm_env.physics.model)

    def drawn():
        return dm_env.physics.render(height=64, width=64, camera_id=0).transpose(2, 0, 1)

    return dm_env, drawn


def count_renders(env) -> list[int]:
    """A one-element counter of the env's renders (reset it by assigning [0] = 0)."""
    base = env.unwrapped
    render_frame, counter = base.render_frame, [0]

    def counted(*args):
        counter[0] += 1
        return render_frame(*args)

    base.render_frame = counted
    return counter


def test_paper_observation_is_the_three_renders_of_one_repeated_step():
    """env.pixel_obs=repeat (the pixel variant's default): each agent step renders its 3
    physics frames and observes them, oldest first; at a reset the first frame fills the
    stack; the episode's last step runs 1 frame and observes it beside the 2 before it."""
    from ddpg_cli.envs.dmc import rescale_action

    cfg = pixel_cfg("env=cartpole_balance")
    assert cfg.env.pixel_obs == "repeat" and cfg.env.frame_stack == cfg.env.action_repeat == 3
    env = make_env(cfg.env, run_seed=5)
    dm_env, drawn = drawn_by_dm_control("cartpole-balance", 5)
    renders = count_renders(env)
    obs, _ = env.reset()
    dm_env.reset()
    np.testing.assert_array_equal(obs, np.concatenate([drawn()] * 3))
    low, high = dm_env.action_spec().minimum, dm_env.action_spec().maximum
    rng = np.random.default_rng(0)
    history = [drawn()] * 3
    for step in range(334):
        action = rng.uniform(-1, 1, 1).astype(np.float32)
        renders[0] = 0
        obs, reward, terminated, truncated, info = env.step(action)
        assert renders[0] == info["frames"]
        checked = step % 23 == 0 or step >= 332  # the last step observes 2 frames of the one before
        total = 0.0
        for _ in range(info["frames"]):
            total += dm_env.step(rescale_action(action, low, high)).reward
            if checked:  # dm_control's own drawing is the slow part: only where compared
                history.append(drawn())
        assert reward == total
        if checked and step != 332:
            np.testing.assert_array_equal(obs, np.concatenate(history[-3:]))
    assert truncated and info["frames"] == 1
    assert not np.array_equal(obs[0:3], obs[6:9])  # distinct frames, 1 physics frame apart


def test_paper_observation_replay_stores_each_observation_once_and_returns_it():
    """With pixel_obs=repeat successive observations share no frame: the replay keeps a whole
    observation a slot (the next one beside it) and gives back exactly what the env gave,
    across episode ends."""
    from ddpg_cli.envs import replay_frame_stack

    cfg = pixel_cfg("env=cartpole_swingup", "buffer.capacity=50")
    assert replay_frame_stack(cfg.env) == 1 and replay_frame_stack(pixel_cfg("env.pixel_obs=stack").env) == 3
    env = make_env(cfg.env, run_seed=0)
    buf = make_buffer(
        cfg.buffer, (9, 64, 64), 1, 0, np.uint8, frame_stack=replay_frame_stack(cfg.env), gamma=0.99
    )
    assert buf.frames.shape == (50, 9, 64, 64)
    rng = np.random.default_rng(1)
    truth = {}
    obs, _ = env.reset()
    for _ in range(90):
        action = rng.uniform(-1, 1, 1).astype(np.float32)
        next_obs, reward, terminated, _, _ = env.step(action)
        done = rng.random() < 0.1
        truth[buf.pos] = (obs, next_obs)
        buf.add(obs, action, reward, next_obs, terminated, done)
        obs = env.reset()[0] if done else next_obs
    batch = buf.sample(64, torch.device("cpu"))
    idx = buf.sample_indices(64)
    for i in idx:
        o, no = truth[int(i)]
        nxt = np.array([(i + 1) % buf.capacity])
        np.testing.assert_array_equal(buf._stack(np.array([i]), buf.back[[i]])[0], o)
        np.testing.assert_array_equal(buf._stack(nxt, buf.back[nxt])[0], no)
    assert batch["obs"].shape == (64, 9, 64, 64)


def test_action_repeat_renders_only_the_observed_frame_and_the_frames_are_unchanged():
    """With env.pixel_obs=stack a repeat of 3 renders once (its last frame), and the frames
    the agent sees are those of dm_control's own env stepped frame by frame and drawn by
    physics.render after every frame, as before the repeat skipped renders (and the env kept
    its camera), across an episode end (the last action runs for the one frame left)."""
    from ddpg_cli.envs.dmc import rescale_action

    cfg = pixel_cfg("env=cartpole_balance", "env.pixel_obs=stack")
    env = make_env(cfg.env, run_seed=5)
    dm_env, drawn = drawn_by_dm_control("cartpole-balance", 5)
    renders = count_renders(env)
    rng = np.random.default_rng(0)
    obs, _ = env.reset()
    dm_env.reset()
    np.testing.assert_array_equal(obs[6:9], drawn())
    assert renders[0] == 1
    low, high = dm_env.action_spec().minimum, dm_env.action_spec().maximum
    for step in range(334):
        action = rng.uniform(-1, 1, 1).astype(np.float32)
        renders[0] = 0
        obs, reward, terminated, truncated, info = env.step(action)
        assert renders[0] == 1
        total = 0.0
        for _ in range(info["frames"]):
            time_step = dm_env.step(rescale_action(action, low, high))
            total += time_step.reward
        assert reward == total
        if step % 37 == 0 or truncated:
            np.testing.assert_array_equal(obs[6:9], drawn())
    assert truncated and info["frames"] == 1


def test_conv_encoder_computes_the_nchw_convolutions_and_flattens_in_nchw_order():
    """The encoder runs its convolutions on NHWC memory (channels_last) for speed; what it
    computes is the plain NCHW stack of conv, batch norm and ReLU, flattened channel-major."""
    import torch.nn.functional as F

    from ddpg_cli.agent.networks import ConvEncoder

    torch.manual_seed(0)
    encoder = ConvEncoder((9, 64, 64), filters=32, layers=3, batch_norm=True)
    x = torch.rand(5, 9, 64, 64)
    h = x
    convs = [m for m in encoder.net if isinstance(m, nn.Conv2d)]
    norms = [m for m in encoder.net if isinstance(m, nn.BatchNorm2d)]
    assert len(convs) == len(norms) == 3
    for conv, bn in zip(convs, norms, strict=True):
        h = F.relu(
            F.batch_norm(
                F.conv2d(h, conv.weight, conv.bias, stride=2),
                None,
                None,
                bn.weight,
                bn.bias,
                training=True,
                eps=bn.eps,
            )
        )
    torch.testing.assert_close(encoder(x), h.reshape(5, -1), rtol=1e-4, atol=1e-5)
    assert convs[0].weight.is_contiguous()  # the weights stay as stored


def test_frame_replay_rebuilds_the_env_stacks_across_episodes_and_wrap_around():
    cfg = pixel_cfg("env=cartpole_swingup", "env.pixel_obs=stack")
    env = make_env(cfg.env, run_seed=0)
    rng = np.random.default_rng(0)
    buf = FrameReplayBuffer(60, (9, 64, 64), 1, seed=0, frame_stack=3)
    truth = {}
    obs, _ = env.reset()
    for _ in range(150):
        action = rng.uniform(-1, 1, 1).astype(np.float32)
        next_obs, reward, terminated, _, _ = env.step(action)
        done = rng.random() < 0.08  # end episodes at random points
        slot = buf.pos
        buf.add(obs, action, reward, next_obs, terminated, done)
        truth[slot] = (obs, next_obs, float(reward))
        obs = env.reset()[0] if done else next_obs
    assert buf.frames.nbytes == 60 * 3 * 64 * 64  # one frame per slot, not 2 x 9 channels
    idx = buf.sample_indices(400)
    assert buf.valid[idx].all()
    nxt = (idx + 1) % buf.capacity
    stacks = buf._stack(idx, buf.back[idx])
    next_stacks = buf._stack(nxt, buf.back[nxt])
    for i, s, ns in zip(idx, stacks, next_stacks, strict=True):
        o, no, r = truth[int(i)]
        np.testing.assert_array_equal(s, o)
        np.testing.assert_array_equal(ns, no)
        assert buf.reward[i] == np.float32(r)
    batch = buf.sample(16, torch.device("cpu"))
    assert batch["obs"].shape == (16, 9, 64, 64) and batch["obs"].dtype == torch.uint8


def test_memory_check_says_what_fits():
    with pytest.raises(UserError, match=r"needs 11\.5 GiB .* buffer.capacity=\d+ would fit"):
        check_fits(
            FrameReplayBuffer.bytes_needed(1_000_000, (9, 64, 64), 1, 3), 1_000_000, available=4 * 2**30
        )
    check_fits(10**6, 1000, available=4 * 2**30)  # fits: no error


def test_pixel_agent_uses_conv_nets_and_uint8_storage():
    # the readings (docs/results/pixel_readings): the actor on the critic's features, batch
    # norm before its tanh, no decay on the critic (one asked for reaches its conv kernels only)
    chosen = pixel_cfg()
    assert chosen.network.actor_encoder == "critic" and chosen.network.bn_output
    decay = chosen.agent
    assert decay.critic_weight_decay == 0 and decay.critic_weight_decay_scope == "conv_weights"
    # the paper's layout: an encoder of the actor's own
    cfg = pixel_cfg("network.actor_encoder=own", "network.bn_output=false")
    assert cfg.network.kind == "conv" and cfg.agent.batch_size == 16
    assert cfg.network.final_init == 3e-4 and list(cfg.network.hidden_sizes) == [200, 200]
    agent = DDPG(cfg.agent, cfg.network, (9, 64, 64), 1, torch.device("cpu"))
    convs = [m for m in agent.actor.modules() if isinstance(m, nn.Conv2d)]
    assert len(convs) == 3 and all(c.out_channels == 32 for c in convs)
    assert not any(isinstance(m, nn.MaxPool2d | nn.AvgPool2d) for m in agent.actor.modules())
    # batch norm as network.bn_scope places it: the actor's (the preset), or both (`all`)
    assert any(isinstance(m, nn.BatchNorm2d) for m in agent.actor.modules())
    assert not any(isinstance(m, nn.BatchNorm2d | nn.BatchNorm1d) for m in agent.critic.modules())
    all_cfg = pixel_cfg("network.bn_scope=all")
    both = DDPG(all_cfg.agent, all_cfg.network, (9, 64, 64), 1, torch.device("cpu"))
    assert any(isinstance(m, nn.BatchNorm2d) for m in both.critic.modules())
    with pytest.raises(UserError, match="bn_scope=input is for network=mlp"):
        DDPG(cfg.agent, pixel_cfg("network.bn_scope=input").network, (9, 64, 64), 1, torch.device("cpu"))
    # none before the actor's tanh unless network.bn_output asks (and the actor has batch norm)
    assert [type(m).__name__ for m in agent.actor.head][-2:] == ["Linear", "Tanh"]
    own_bn_out = pixel_cfg("network.actor_encoder=own")
    out_bn = DDPG(cfg.agent, own_bn_out.network, (9, 64, 64), 1, torch.device("cpu"))
    assert [type(m).__name__ for m in out_bn.actor.head][-3:] == ["Linear", "BatchNorm1d", "Tanh"]
    assert out_bn.actor.head[-2].num_features == 1
    pre = out_bn.actor.train().pre_tanh(torch.rand(8, 9, 64, 64))  # centred over the batch
    assert abs(float(pre.mean())) < 1e-7
    critic_only = pixel_cfg("network.actor_encoder=own", "network.bn_scope=critic")
    no_actor_bn = DDPG(critic_only.agent, critic_only.network, (9, 64, 64), 1, torch.device("cpu"))
    assert [type(m).__name__ for m in no_actor_bn.actor.head][-2:] == ["Linear", "Tanh"]
    assert hasattr(agent, "critic_target")
    buf = make_buffer(cfg.buffer, (9, 64, 64), 1, 0, np.uint8, frame_stack=3, gamma=0.99)
    assert isinstance(buf, FrameReplayBuffer) and buf.frames.dtype == np.uint8
    assert agent.act(np.zeros((9, 64, 64), np.uint8)).shape == (1,)


@pytest.mark.thorough
def test_pixels_train_run(tmp_path):
    run_dir = tmp_path / "px"
    proc = run_ddpg(
        [
            "train",
            "env=cartpole_swingup",
            "variant=pixels",
            "train.frames=600",
            "agent.warmup_frames=150",
            "eval.every=600",
            "eval.episodes=1",
            "buffer.capacity=2000",
            "logger.tensorboard=false",
            f"hydra.run.dir={run_dir}",
        ],
        tmp_path,
        env={"MUJOCO_GL": "egl"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
    assert [(r["frame"], r["kind"]) for r in rows] == [("600", "eval")]  # 200 steps x 3 frames
    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["obs_shape"] == [9, 64, 64] and ckpt["obs_dtype"] == "uint8"
    # bench/diagnose_policy.py reads a pixel checkpoint too (scaled frames, the conv actor)
    from tests.test_bench import diagnose

    out = diagnose(run_dir / "checkpoints" / "last.pt")
    assert 0.0 <= out["saturated"] <= 1.0 and out["q_range"] >= 0.0
    assert out["features_on"] > 0 and out["features_varying"] > 0
    assert len(out["kernel_rms"]) == 3 and min(out["kernel_rms"]) > 0
    # an encoder with its kernels at zero and no bias above it sees nothing: the reading says so
    from ddpg_cli import checkpoint

    blind = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    for name, value in blind["agent"]["critic"].items():
        if name.startswith("encoder."):
            value.zero_()
    checkpoint.save(run_dir / "checkpoints" / "blind.pt", blind)
    out = diagnose(run_dir / "checkpoints" / "blind.pt")
    assert out["features_on"] == 0.0 and out["features_varying"] == 0.0
    assert out["kernel_rms"] == [0.0, 0.0, 0.0]


def test_a_config_stored_before_pixel_obs_resumes_stacking_agent_steps():
    from ddpg_cli.config import load_train_config, to_dict

    stored = to_dict(pixel_cfg())
    assert load_train_config(stored).env.pixel_obs == "repeat"
    del stored["env"]["pixel_obs"]
    assert load_train_config(stored).env.pixel_obs == "stack"
