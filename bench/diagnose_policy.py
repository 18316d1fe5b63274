"""What a trained policy does on one deterministic eval episode, and what its critic says.

    .venv/bin/python bench/diagnose_policy.py RUN/checkpoints/last.pt [more.pt ...]

For each checkpoint, state or pixel: the episode's return; the actions (mean, the fraction
beyond 0.99 in magnitude: tanh saturation, and the actor's pre-tanh outputs); the cart or
first state coordinate at the start and the end (state observations only); and, over the
states visited, the critic's Q at the actor's action, the argmax of Q over 21 actions in
[-1, 1] (one action dimension: the grid is on the first), whether it agrees in sign with the
actor, and how much Q varies across the action range (a flat Q in a gives the actor no
gradient). For a conv critic: the shares of its encoder's output features that are on (above
0) in some visited state and that are not constant across them (none: the encoder is blind,
and the critic and an actor reading its features are constant in the state), and the rms of
each conv kernel (an L2 decay that outweighs the TD gradient drives them to zero). The
networks read the observations as in training (pixels scaled, states normalised where
network.obs_norm is on); the actions are recomputed in one batch and must match those taken.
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


def diagnose(path: str) -> dict:
    """Runs the episode, prints the readings and returns them."""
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
    # pre-tanh of the actor's output: eval-mode actor without its final tanh, on the
    # observations as the networks take them (pixels scaled, states normalised by obs_norm)
    agent.actor.eval()
    with torch.no_grad():
        x = agent._prep(torch.as_tensor(obss))
        pre = agent.actor.pre_tanh(x).numpy()
    # the readings are of the policy that acted: its actions, recomputed in one batch
    gap = float(np.abs(np.tanh(pre) - acts).max())
    if gap > 1e-4:
        raise RuntimeError(f"{path}: the actor's recomputed actions differ from those taken by {gap:.2g}")
    with torch.no_grad():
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
    encoder = getattr(agent.critic, "encoder", None)
    if encoder is not None:  # a conv critic: does its encoder still see the state?
        with torch.no_grad():
            features = encoder(x)
        on = float((features > 0).any(0).float().mean())
        varying = float((features.std(0) > 0).float().mean())
        kernel_rms = [
            float(m.weight.detach().pow(2).mean().sqrt())
            for m in encoder.modules()
            if isinstance(m, torch.nn.Conv2d)
        ]
    out = {
        "return": total,
        "action_mean": float(acts.mean()),
        "saturated": float(np.mean(np.abs(acts) > 0.99)),
        "pre_tanh_median": float(np.median(np.abs(pre))),
        "q_mean": float(q_pi.mean()),
        "argmax_agrees": float(np.mean(np.sign(best_a) == np.sign(acts[:, 0]))),
        "q_range": float((qs.max(1).values - qs.min(1).values).mean()),
    }
    if encoder is not None:
        out["features_on"] = on
        out["features_varying"] = varying
        out["kernel_rms"] = kernel_rms
    print(f"{path}: step {d['step']} return {total:.1f}")
    print(
        f"  actions: mean {acts.mean():+.3f}, |a|>0.99: {np.mean(np.abs(acts) > 0.99):.2f}, "
        f"pre-tanh |median| {np.median(np.abs(pre)):.2f}, max {np.abs(pre).max():.1f}"
    )
    # a state's first coordinate (pixel observations have none to show)
    state = ""
    if obss.ndim == 2:
        cart = " (the cart position)" if "cartpole" in str(cfg.env.id) else ""
        state = f"state[0]{cart} first/last: {obss[0, 0]:+.2f} / {obss[-1, 0]:+.2f}; "
    print(
        f"  {state}Q(s,mu(s)) mean {out['q_mean']:.1f}; argmax_a Q mean {best_a.mean():+.2f}, "
        f"agree sign with mu: {out['argmax_agrees']:.2f}; "
        f"Q range over a (mean over states): {out['q_range']:.2f}"
    )
    if encoder is not None:
        print(
            f"  critic conv features: {on:.0%} of {features.shape[1]} on (> 0) in some state, "
            f"{varying:.0%} not constant across the states; "
            f"conv kernels' rms per layer {' / '.join(f'{r:.2g}' for r in kernel_rms)}"
        )
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
