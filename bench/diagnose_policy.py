"""What a trained policy does on one deterministic eval episode, and what its critic says.

    .venv/bin/python bench/diagnose_policy.py RUN/checkpoints/last.pt [more.pt ...]

For each checkpoint: the episode's return; the actions (mean, the fraction beyond 0.99 in
magnitude: tanh saturation, and the actor's pre-tanh outputs); the cart or first state
coordinate at the start and the end; and, over the states visited, the critic's Q at the
actor's action, the argmax of Q over 21 actions in [-1, 1] (one action dimension: the grid
is on the first), whether it agrees in sign with the actor, and how much Q varies across the
action range (a flat Q in a gives the actor no gradient).
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from ddpg_cli import checkpoint
from ddpg_cli.agent.ddpg import build_agent
from ddpg_cli.config import load_train_config
from ddpg_cli.envs import make_env


def main(paths: list[str]) -> None:
    torch.set_num_threads(1)
    for path in paths:
        diagnose(path)


def diagnose(path: str) -> None:
    d = checkpoint.load(path)
    cfg = load_train_config(d["config"])
    env = make_env(cfg.env, cfg.seed, evaluation=True)
    agent = build_agent(cfg, tuple(d["obs_shape"]), d["act_dim"], torch.device("cpu"))
    agent.load_state_dict(d["agent"])
    obs, _ = env.reset()
    done, acts, obss, total = False, [], [], 0.0
    while not done:
        a = agent.act(obs)
        acts.append(a.copy())
        obss.append(obs.copy())
        obs, r, te, tr, _ = env.step(a)
        total += r
        done = te or tr
    acts, obss = np.array(acts), np.array(obss)
    # pre-tanh of the actor's output: eval-mode actor without its final tanh
    agent.actor.eval()
    with torch.no_grad():
        x = torch.as_tensor(obss)
        pre = agent.actor.net[:-1](x).numpy()
        # the critic's Q over an action grid at the visited states (critic in train mode = batch stats)
        grid = torch.linspace(-1, 1, 21)
        a_pi = torch.as_tensor(acts)
        qs = torch.stack(
            [
                agent.critic(x, torch.cat([torch.full_like(a_pi[:, :1], float(g)), a_pi[:, 1:]], 1))
                for g in grid
            ],
            1,
        )
        q_pi = agent.critic(x, a_pi)
    best_a = grid[qs.argmax(1)].numpy()
    print(f"{path}: step {d['step']} return {total:.1f}")
    print(
        f"  actions: mean {acts.mean():+.3f}, |a|>0.99: {np.mean(np.abs(acts) > 0.99):.2f}, "
        f"pre-tanh |median| {np.median(np.abs(pre)):.2f}, max {np.abs(pre).max():.1f}"
    )
    print(
        f"  state[0]{' (the cart position)' if 'cartpole' in str(cfg.env.id) else ''} first/last: "
        f"{obss[0, 0]:+.2f} / {obss[-1, 0]:+.2f}; "
        f"Q(s,mu(s)) mean {q_pi.mean():.1f}; argmax_a Q mean {best_a.mean():+.2f}, "
        f"agree sign with mu: {np.mean(np.sign(best_a) == np.sign(acts[:, 0])):.2f}; "
        f"Q range over a (mean over states): {(qs.max(1).values - qs.min(1).values).mean():.2f}"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
