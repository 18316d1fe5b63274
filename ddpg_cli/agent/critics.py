"""The critic's passes that CrossQ and XQC add to the autograd update (agent/update.py):
`joint_q_and_target`, one training-mode pass of [(s, a); (s', a')] through a batch-normalised
critic (agent.bootstrap_bn=joint), and `categorical_q_and_loss`, a categorical critic's
cross-entropy to its projected target (network.critic_bins). Each takes the update's
networks (`nets`: update.Nets) and numbers (`s`: update.Settings)."""

from __future__ import annotations

import torch

from ddpg_cli.agent import rules


def joint_q_and_target(nets, s, obs, action, reward, next_obs, terminated, discount=None):
    """agent.bootstrap_bn=joint: Q(s, a) and the Bellman target from one training-mode pass
    of [(s, a); (s', a')] through the critic, so that batch norm normalises both halves
    with the same statistics. Q(s', a') is its second half, detached; with target networks
    the target critic's second half of the same joint batch (in training mode too)."""
    actor_t, critic_t = nets.bootstrap()
    with torch.no_grad():
        next_a = rules.target_action(actor_t(next_obs), s.target_noise, s.target_noise_clip)
    n = obs.shape[0]
    both_obs, both_a = torch.cat([obs, next_obs]), torch.cat([action, next_a])
    q_both = nets.critic(both_obs, both_a)  # (2 batch,), or (critics, 2 batch)
    q, next_q = q_both[..., :n], q_both[..., n:].detach()
    if critic_t is not nets.critic:
        with torch.no_grad():
            next_q = critic_t(both_obs, both_a)[..., n:]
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
    support = support
    n, bins = obs.shape[0], support.shape[0]
    eval_mode = s.bootstrap_bn == "eval"
    if eval_mode:
        actor_t.eval()
        critic_t.eval()
    with torch.no_grad():
        next_a = rules.target_action(actor_t(next_obs), s.target_noise, s.target_noise_clip)
    if s.bootstrap_bn == "joint":
        both_obs, both_a = torch.cat([obs, next_obs]), torch.cat([action, next_a])
        both = critic.logits(both_obs, both_a)
        logits, next_logits = both[..., :n, :], both[..., n:, :].detach()
        if critic_t is not critic:
            with torch.no_grad():
                next_logits = critic_t.logits(both_obs, both_a)[..., n:, :]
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
