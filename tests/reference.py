"""An independent DDPG / TD3 update, written from the papers' equations; it imports nothing of
ddpg_cli and takes only networks (modules with a forward) and numbers.

DDPG (Lillicrap et al., 2015, Algorithm 1) with TD3's changes (Fujimoto et al., 2018,
Algorithm 1), for a minibatch (s, a, r, s', d) with n-step discounts g (gamma^n; gamma when
none) and importance weights w (1 when none):

    a'   = clip(mu'(s') + clip(eps, -c, c), -1, 1),  eps ~ N(0, sigma^2)   (sigma = 0: mu'(s'))
    y    = k r + g (1 - d) min_i Q'_i(s', a')                               (k: reward scale)
    L_Q  = sum_i mean_b w_b l(Q_i(s, a) - y), one Adam step, with L2 decay lambda theta added
           to the gradient of each decayed critic parameter (the paper's "L2 weight decay");
           l(d) = d^2, or with a Huber threshold h (MR.Q's loss): d^2 for |d| <= h, else
           2 h |d| - h^2
    every `delay`-th critic step:
      L_mu = -mean_b Q_1(s, mu(s)) + p mean(z^2),  mu(s) = tanh(z)          (p: pre-tanh penalty)
      one Adam step of the actor, then theta' <- tau theta + (1 - tau) theta' for every
      parameter of every target network

Without target networks mu' and Q' are the online mu and Q. Every network runs in training
mode (batch norm with the batch's statistics). With `joint` (CrossQ, Bhatt et al. 2024) the
critic sees [(s, a); (s', a')] as one batch: Q(s, a) is the first half of that pass, and
Q'(s', a') its second half without gradient, or with target networks the second half of the
target critic's pass over the same joint batch. Decayed critic parameters: with `hidden_weights`,
the weight matrix of every linear layer but each critic's last; `weights`, every linear
layer's weight; `all`, every parameter.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


def _heads(critic: nn.Module) -> list[nn.Module]:
    """The critics Q_1, Q_2, ... of a module holding several (`heads`), or the one."""
    return list(critic.heads) if hasattr(critic, "heads") else [critic]


def decayed_parameters(critic: nn.Module, scope: str) -> list[nn.Parameter]:
    if scope == "all":
        return list(critic.parameters())
    chosen = []
    for head in _heads(critic):
        weights = [m.weight for m in head.modules() if isinstance(m, nn.Linear)]
        chosen += weights[:-1] if scope == "hidden_weights" else weights
    return chosen


class Reference:
    def __init__(
        self,
        actor,
        critic,
        actor_target,
        critic_target,
        *,
        gamma,
        tau,
        actor_lr,
        critic_lr,
        weight_decay,
        decay_scope,
        reward_scale=1.0,
        target_noise=0.0,
        noise_clip=0.5,
        delay=1,
        penalty=0.0,
        huber=0.0,
        joint=False,
        bins=0,
        v_min=-5.0,
        v_max=5.0,
    ):
        self.actor, self.critic = copy.deepcopy(actor), copy.deepcopy(critic)
        self.targets = actor_target is not None
        self.actor_t = copy.deepcopy(actor_target) if self.targets else self.actor
        self.critic_t = copy.deepcopy(critic_target) if self.targets else self.critic
        self.gamma, self.tau, self.reward_scale = gamma, tau, reward_scale
        self.target_noise, self.noise_clip, self.delay, self.penalty = (
            target_noise,
            noise_clip,
            delay,
            penalty,
        )
        decayed = {id(p) for p in decayed_parameters(self.critic, decay_scope)}
        groups = [
            {
                "params": [p for p in self.critic.parameters() if id(p) in decayed],
                "weight_decay": weight_decay,
            },
            {"params": [p for p in self.critic.parameters() if id(p) not in decayed], "weight_decay": 0.0},
        ]
        self.critic_opt = torch.optim.Adam([g for g in groups if g["params"]], lr=critic_lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr)
        self.steps = 0
        self.huber = huber
        self.joint = joint
        self.bins, self.v_min, self.v_max = bins, v_min, v_max

    def categorical_loss(self, obs, action, reward, next_obs, terminated, next_a, discount, weights):
        """C51 (Bellemare et al. 2017): atoms z_j evenly spaced on [v_min, v_max]; the target
        puts the bootstrap's probability p_j (of the target critic with the smaller expected
        value, per sample, where there are two) at k r + g (1 - d) z_j, clipped to the
        support and shared among the atoms by the paper's Eq. 7 (each atom z_i gets
        1 - |T z_j - z_i| / dz of it, where that is positive); cross-entropy."""
        n, bins = len(reward), self.bins
        z = torch.linspace(self.v_min, self.v_max, bins)
        dz = (self.v_max - self.v_min) / (bins - 1)
        heads, heads_t = _heads(self.critic), _heads(self.critic_t)
        if self.joint:
            s2, a2 = torch.cat([obs, next_obs]), torch.cat([action, next_a])
            both = [h.logits(s2, a2) for h in heads]
            now = [b[:n] for b in both]
            with torch.no_grad():
                nxt = [h.logits(s2, a2)[n:] for h in heads_t] if self.targets else [b[n:] for b in both]
        else:
            now = [h.logits(obs, action) for h in heads]
            with torch.no_grad():
                nxt = [h.logits(next_obs, next_a) for h in heads_t]
        with torch.no_grad():
            probs = [torch.softmax(x.detach(), dim=-1) for x in nxt]
            values = torch.stack([p @ z for p in probs])  # (heads, n)
            g = torch.full((n,), self.gamma) if discount is None else discount
            pick = values.argmin(dim=0)
            p = torch.stack([probs[int(h)][i] for i, h in enumerate(pick)])  # (n, bins)
            tz = (self.reward_scale * reward[:, None] + (g * (1.0 - terminated))[:, None] * z).clamp(
                self.v_min, self.v_max
            )
            # the paper's Eq. 7: (Phi T z)_i = sum_j [1 - |T z_j - z_i| / dz] clipped to [0, 1] p_j
            hat = (1.0 - (tz[:, None, :] - z[None, :, None]).abs() / dz).clamp(0.0, 1.0)  # (n, i, j)
            m = (hat * p[:, None, :]).sum(dim=-1)
        w = torch.ones(n) if weights is None else weights
        return sum((w * -(m * torch.log_softmax(x, dim=-1)).sum(dim=-1)).mean() for x in now)

    def loss(self, d):
        """d^2, or Huber's (times 2) beyond the threshold: 2 h |d| - h^2."""
        if self.huber <= 0:
            return d**2
        h = self.huber
        return torch.where(d.abs() <= h, d**2, 2 * h * d.abs() - h**2)

    def update(self, obs, action, reward, next_obs, terminated, discount=None, weights=None):
        with torch.no_grad():
            next_a = self.actor_t(next_obs)
            if self.target_noise > 0:
                eps = torch.randn(next_a.shape) * self.target_noise
                next_a = (next_a + eps.clamp(-self.noise_clip, self.noise_clip)).clamp(-1.0, 1.0)
        n = len(reward)
        if self.bins:
            critic_loss = self.categorical_loss(
                obs, action, reward, next_obs, terminated, next_a, discount, weights
            )
        elif self.joint:
            s2, a2 = torch.cat([obs, next_obs]), torch.cat([action, next_a])
            both = [q(s2, a2) for q in _heads(self.critic)]
            q_sa = [b[:n] for b in both]
            with torch.no_grad():
                if self.targets:  # the target critic's own pass over the joint batch
                    nxt = [q(s2, a2)[n:] for q in _heads(self.critic_t)]
                else:  # the same pass's second half
                    nxt = [b[n:] for b in both]
                next_q = torch.stack(nxt).min(dim=0).values
        else:
            q_sa = None
            with torch.no_grad():
                next_q = torch.stack([q(next_obs, next_a) for q in _heads(self.critic_t)]).min(dim=0).values
        if not self.bins:
            with torch.no_grad():
                g = self.gamma if discount is None else discount
                y = self.reward_scale * reward + g * (1.0 - terminated) * next_q.detach()
            w = torch.ones_like(reward) if weights is None else weights
            qs = q_sa if q_sa is not None else [q(obs, action) for q in _heads(self.critic)]
            critic_loss = sum((w * self.loss(q - y)).mean() for q in qs)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        self.steps += 1
        if self.steps % self.delay:
            return
        q1 = _heads(self.critic)[0]
        z = self.actor.pre_tanh(obs) if self.penalty else None
        mu = torch.tanh(z) if z is not None else self.actor(obs)
        actor_loss = -q1(obs, mu).mean() + (self.penalty * (z**2).mean() if z is not None else 0.0)
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.zero_grad(set_to_none=True)  # the actor's step leaves gradients in Q: not used
        if self.targets:
            with torch.no_grad():
                for online, target in ((self.actor, self.actor_t), (self.critic, self.critic_t)):
                    for p, p_t in zip(online.parameters(), target.parameters(), strict=True):
                        p_t.mul_(1.0 - self.tau).add_(self.tau * p)
