"""The critic's passes that CrossQ and XQC add to the autograd update (agent/update.py):
`joint_q_and_target`, one training-mode pass of [(s, a); (s', a')] through a batch-normalised
critic (agent.bootstrap_bn=joint), and `categorical_q_and_loss`, a categorical critic's
cross-entropy to its projected target (network.critic_bins). Each takes the update's
networks (`nets`: update.Nets) and numbers (`s`: update.Settings)."""

from __future__ import annotations

import torch

from ddpg_cli.agent import rules


def joint_halves(online, target, obs, action, next_obs, next_a, dim: int):
    """One training-mode pass of `online` over [(s, a); (s', a')] (split along `dim`, the batch
    dimension of its output): its first half with gradient, and the bootstrap's second half
    without: that same pass's, or with target networks (`target`, None without) the target's
    own pass over the same joint batch."""
    n = obs.shape[0]
    both_obs, both_a = torch.cat([obs, next_obs]), torch.cat([action, next_a])
    out = online(both_obs, both_a)
    now, nxt = out.narrow(dim, 0, n), out.narrow(dim, n, n).detach()
    if target is not None:
        with torch.no_grad():
            nxt = target(both_obs, both_a).narrow(dim, n, n)
    return now, nxt


def joint_q_and_target(nets, s, obs, action, reward, next_obs, terminated, discount=None):
    """agent.bootstrap_bn=joint: Q(s, a) and the Bellman target from one training-mode pass
    of [(s, a); (s', a')] through the critic, so that batch norm normalises both halves
    with the same statistics (joint_halves)."""
    actor_t, critic_t = nets.bootstrap()
    with torch.no_grad():
        next_a = rules.target_action(actor_t(next_obs), s.target_noise, s.target_noise_clip)
    target = critic_t if critic_t is not nets.critic else None
    q, next_q = joint_halves(nets.critic, target, obs, action, next_obs, next_a, dim=-1)
    if next_q.dim() == 2:  # several critics: clipped double Q
        next_q = rules.clipped_min(next_q)
    y = rules.bellman_target(reward, next_q, terminated, discount, s.gamma, s.reward_scale)
    return q, y.detach()


def categorical_q_and_loss(nets, s, support, obs, action, reward, next_obs, terminated, discount, weights):
    """network.critic_bins: the critics' expected Q, the target distribution's mean and the
    cross-entropy loss. The target: atoms k r + g (1 - d) z_j carrying the bootstrap's
    probabilities (with several critics, per sample those of the one whose expected Q is
    smaller: clipped double Q), projected onto the support (C51's projection). The same
    passes as the scalar critic's: joint with agent.bootstrap_bn=joint, the target's in
    eval mode with bootstrap_bn=eval."""
    critic = nets.critic
    actor_t, critic_t = nets.bootstrap()
    n, bins = obs.shape[0], support.shape[0]
    if s.bootstrap_bn == "eval":
        actor_t.eval()
        critic_t.eval()
    with torch.no_grad():
        next_a = rules.target_action(actor_t(next_obs), s.target_noise, s.target_noise_clip)
    if s.bootstrap_bn == "joint":
        target = critic_t.logits if critic_t is not critic else None
        logits, next_logits = joint_halves(critic.logits, target, obs, action, next_obs, next_a, dim=-2)
    else:
        with torch.no_grad():
            next_logits = critic_t.logits(next_obs, next_a)
        logits = critic.logits(obs, action)
    actor_t.train()
    critic_t.train()
    with torch.no_grad():
        p = torch.softmax(next_logits, dim=-1)
        if p.dim() == 3:  # several critics: the smaller expected Q, per sample
            pick = (p @ support).argmin(dim=0)
            p = p.gather(0, pick[None, :, None].expand(1, n, bins))[0]
        g = s.gamma if discount is None else discount[:, None]
        atoms = s.reward_scale * reward[:, None] + g * (1.0 - terminated[:, None]) * support
        target = rules.categorical_projection(atoms, p, float(support[0]), float(support[-1]))
    loss = rules.categorical_loss(logits, target, weights)
    q = torch.softmax(logits, dim=-1) @ support  # (batch,), or (critics, batch)
    return q, target @ support, loss
