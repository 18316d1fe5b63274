"""Each rule of agent/rules.py against its equation, on small tensors written out here."""

from __future__ import annotations

import torch

from ddpg_cli.agent import rules


def test_target_action_adds_clipped_noise_and_stays_in_bounds():
    a = torch.tensor([[0.9, -0.2, 0.0]] * 200)
    assert rules.target_action(a, 0.0, 0.5) is a  # no smoothing: mu'(s') as it is
    torch.manual_seed(3)
    out = rules.target_action(a.clone(), 0.7, 0.3)
    torch.manual_seed(3)
    eps = torch.randn(a.shape) * 0.7
    torch.testing.assert_close(out, (a + eps.clamp(-0.3, 0.3)).clamp(-1, 1))
    assert (out - a).abs().max() <= 0.3 + 1e-6 and out.max() <= 1.0
    assert (eps.abs() > 0.3).any()  # the clip was needed


def test_clipped_min_takes_the_smaller_target_q():
    q1, q2 = torch.tensor([1.0, -2.0, 3.0]), torch.tensor([0.5, -1.0, 4.0])
    want = torch.tensor([0.5, -2.0, 3.0])
    torch.testing.assert_close(rules.clipped_min([q1, q2]), want)
    torch.testing.assert_close(rules.clipped_min(torch.stack([q1, q2])), want)
    assert rules.clipped_min([q1]) is q1


def test_bellman_target_discounts_masks_and_scales():
    r, q = torch.tensor([1.0, 2.0, -1.0]), torch.tensor([10.0, 20.0, 30.0])
    d, g = torch.tensor([0.0, 1.0, 0.0]), torch.tensor([0.99, 0.99**2, 0.99**3])
    torch.testing.assert_close(rules.bellman_target(r, q, d, None, 0.9, 1.0), r + 0.9 * (1 - d) * q)
    torch.testing.assert_close(rules.bellman_target(r, q, d, g, 0.9, 2.0), 2 * r + g * (1 - d) * q)


def test_critic_loss_sums_each_critics_weighted_mean_square():
    y, w = torch.tensor([1.0, 2.0]), torch.tensor([0.5, 1.0])
    q = torch.tensor([[1.5, 1.0], [0.0, 2.0]])
    torch.testing.assert_close(rules.critic_loss(q[0], y, None), torch.tensor((0.25 + 1.0) / 2))
    torch.testing.assert_close(rules.critic_loss(q[0], y, w), torch.tensor((0.125 + 1.0) / 2))
    torch.testing.assert_close(rules.critic_loss(q, y, w), torch.tensor((0.125 + 1.0) / 2 + (0.5 + 0.0) / 2))


def test_actor_loss_is_minus_q_plus_the_pre_tanh_penalty():
    q, z = torch.tensor([1.0, 3.0]), torch.tensor([[2.0], [0.0]])
    torch.testing.assert_close(rules.actor_loss(q, None, 0.0), torch.tensor(-2.0))
    torch.testing.assert_close(rules.actor_loss(q, z, 0.1), torch.tensor(-2.0 + 0.1 * 2.0))


def test_actor_steps_every_delay_th_critic_step():
    assert [u for u in range(1, 9) if rules.actor_steps(u, 2)] == [2, 4, 6, 8]
    assert all(rules.actor_steps(u, 1) for u in range(1, 5))


def test_polyak_moves_each_target_tau_of_the_way():
    t, o = torch.tensor([0.0, 10.0]), torch.tensor([1.0, 0.0])
    rules.polyak_(t, o, 0.1)
    torch.testing.assert_close(t, torch.tensor([0.1, 9.0]))
    ts, os_ = [torch.zeros(2), torch.ones(1)], [torch.ones(2), torch.zeros(1)]
    rules.polyak_(ts, os_, 0.5)
    torch.testing.assert_close(ts[0], torch.full((2,), 0.5))
    torch.testing.assert_close(ts[1], torch.tensor([0.5]))


def test_huber_loss_is_the_square_inside_and_linear_outside_with_a_clipped_slope():
    d = torch.tensor([-3.0, -0.5, -0.2, 0.0, 0.1, 0.5, 2.0])
    h = 0.5
    want = torch.tensor([2 * h * 3 - h * h, 0.25, 0.04, 0.0, 0.01, 0.25, 2 * h * 2 - h * h])
    torch.testing.assert_close(rules.td_loss(d, h), want)
    torch.testing.assert_close(rules.td_loss(d, 0.0), d * d)
    torch.testing.assert_close(rules.td_slope(d, h), torch.tensor([-0.5, -0.5, -0.2, 0.0, 0.1, 0.5, 0.5]))
    x = d.clone().requires_grad_(True)
    rules.td_loss(x, h).sum().backward()
    torch.testing.assert_close(x.grad, 2 * rules.td_slope(d, h))  # the slope is half the gradient
    q, y, w = torch.tensor([[1.0, 3.0], [0.0, -2.0]]), torch.tensor([0.8, 0.0]), torch.tensor([1.0, 0.5])
    per = rules.td_loss(q - y, 1.0)
    torch.testing.assert_close(rules.critic_loss(q, y, w, huber=1.0), (w * per).mean(dim=1).sum())
