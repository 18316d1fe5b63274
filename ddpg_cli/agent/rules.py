"""The update's rules, written once: what every implementation (agent.update=autograd, fused,
and a population's stacked update) computes, DDPG (Lillicrap et al., 2015) with TD3's changes
(Fujimoto et al., 2018):

    target_action   a' = clip(mu'(s') + clip(eps, -c, c), -1, 1), eps ~ N(0, sigma^2)
    clipped_min     Q'(s', a') = min_i Q'_i(s', a') over the target critics
    bellman_target  y = k r + g (1 - d) Q'(s', a'), g = gamma^m per sample (n-step) or gamma
    critic_loss     sum_i mean_b w_b l(Q_i(s, a) - y) (w = 1 unless prioritized), l(d) = d^2,
                    or with Huber's threshold h: d^2 for |d| <= h, else 2 h |d| - h^2
    actor_loss      -mean_b Q_1(s, mu(s)) + p mean(z^2), mu(s) = tanh(z)
    actor_steps     the actor (and the soft update) steps after every `delay`-th critic step
    polyak_         theta' <- theta' + tau (theta - theta'), for every target

The autograd update differentiates critic_loss and actor_loss; the fused and stacked engines
write those gradients out by hand for speed (the restatement): tests/test_reference.py checks
every engine against an update written independently from the same equations, and
tests/test_rules.py checks each rule here against its equation.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def target_action(next_a: torch.Tensor, sigma: float, clip: float) -> torch.Tensor:
    """mu'(s') with TD3's clipped smoothing noise (sigma = 0: unchanged), kept in [-1, 1].
    Draws from torch's default generator: every implementation draws the same numbers."""
    if sigma <= 0:
        return next_a
    eps = (torch.randn_like(next_a) * sigma).clamp_(-clip, clip)
    return (next_a + eps).clamp_(-1.0, 1.0)


def clipped_min(qs: torch.Tensor | list[torch.Tensor]) -> torch.Tensor:
    """The minimum over the target critics (dim 0: one per critic); one critic: its Q'."""
    if isinstance(qs, list):
        return qs[0] if len(qs) == 1 else torch.stack(qs).min(dim=0).values
    return qs.min(dim=0).values


def bellman_target(reward, next_q, terminated, discount, gamma: float, reward_scale: float):
    """y = k r + g (1 - d) Q'(s', a'), elementwise over any leading shape; `discount` is
    gamma^m per sample (n-step returns), or None for gamma."""
    if reward_scale != 1.0:
        reward = reward * reward_scale
    if discount is None:
        return torch.addcmul(reward, next_q, (1.0 - terminated), value=gamma)
    return torch.addcmul(reward, next_q, (1.0 - terminated) * discount)


def td_loss(diff: torch.Tensor, huber: float) -> torch.Tensor:
    """l(d) per sample: d^2, or (huber > 0) d^2 within +-huber and 2 huber |d| - huber^2
    beyond (torch's Huber loss times 2, so that both agree for small errors)."""
    if huber <= 0:
        return diff * diff
    size = diff.abs()
    return torch.where(size <= huber, diff * diff, (2.0 * huber) * size - huber * huber)


def td_slope(diff: torch.Tensor, huber: float) -> torch.Tensor:
    """dl/dd / 2: d, or d clipped to +-huber (what a hand-written engine back-propagates)."""
    return diff if huber <= 0 else diff.clamp(-huber, huber)


def critic_loss(
    q: torch.Tensor, y: torch.Tensor, weights: torch.Tensor | None, huber: float = 0.0
) -> torch.Tensor:
    """Each critic's mean (importance-weighted) TD loss l(q - y), summed over the critics;
    `q` is (batch,) for one critic or (critics, batch)."""
    if huber > 0:
        per = td_loss(q - y, huber)
        per = per if weights is None else weights * per
        return per.mean(dim=-1).sum() if q.dim() == 2 else per.mean()
    if q.dim() == 2:
        sq = (q - y) ** 2 if weights is None else weights * (q - y) ** 2
        return sq.mean(dim=1).sum()
    return F.mse_loss(q, y) if weights is None else (weights * (q - y) ** 2).mean()


def actor_loss(q: torch.Tensor, pre: torch.Tensor | None, penalty: float) -> torch.Tensor:
    """-mean Q_1(s, mu(s)), plus penalty * mean(z^2) of the actor's pre-tanh output z."""
    loss = -q.mean()
    return loss + penalty * pre.square().mean() if pre is not None and penalty else loss


def actor_steps(updates: int, delay: int) -> bool:
    """Whether critic update number `updates` (counted from 1) is followed by an actor step."""
    return updates % delay == 0


def polyak_(targets, online, tau) -> None:
    """theta' <- theta' + tau (theta - theta') in place: tensors, or lists of them."""
    if isinstance(targets, list):
        torch._foreach_lerp_(targets, online, tau)
    else:
        targets.lerp_(online, tau)


def categorical_projection(
    atoms: torch.Tensor, probs: torch.Tensor, v_min: float, v_max: float
) -> torch.Tensor:
    """C51's projection (Bellemare et al. 2017, Algorithm 1): the distribution that puts
    probs_j at atoms_j (the target's atoms k r + g (1 - d) z_j, clipped to [v_min, v_max]),
    split between the two support points either side of each, in proportion to closeness,
    on the support of `probs.shape[-1]` points evenly spaced on [v_min, v_max]. Mass is
    kept, and so is the mean of atoms inside the support."""
    bins = probs.shape[-1]
    dz = (v_max - v_min) / (bins - 1)
    b = (atoms.clamp(v_min, v_max) - v_min) / dz
    low, high = b.floor().long(), b.ceil().long()
    w_high = b - low  # 0 where b sits on a support point: all of it then goes to `low`
    out = torch.zeros_like(probs)
    out.scatter_add_(-1, low, probs * (1.0 - w_high))
    out.scatter_add_(-1, high, probs * w_high)
    return out


def categorical_loss(
    logits: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None
) -> torch.Tensor:
    """Cross-entropy -sum_i target_i log softmax(logits)_i, (importance-weighted) mean over the
    batch, summed over the critics where `logits` is (critics, batch, bins)."""
    per = -(target * torch.log_softmax(logits, dim=-1)).sum(dim=-1)  # (batch,) or (critics, batch)
    if weights is not None:
        per = per * weights
    return per.mean(dim=-1).sum() if per.dim() == 2 else per.mean()
