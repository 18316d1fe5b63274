"""The critic's estimates against the returns it predicts (the paper's Fig. 3).

At every evaluation, each test episode's steps t = 0, k, 2k, ... (k = eval.q_stride agent
steps) are written to q.csv.gz beside metrics.csv, one row each:

    frame     the evaluation's frame;  episode  the test episode (0, 1, ...);  t  its agent step
    q         Q(s_t, a_t) / agent.reward_scale: the critic (the first where there are two) in
              eval mode, as the actor acts, on the action the actor took
    ret       the observed discounted return from t to the episode's end, sum_j gamma^j r_{t+j}
              (in agent steps, rewards as the env gives them, summed over an action repeat)
    tail      the weight of what the episode's end cut off: gamma^h after a truncation (a time
              limit) with h steps left, 0 after a termination (nothing follows)
    q_end     Q(s_T, mu(s_T)) / reward_scale at the state the time limit cut the episode at

`ret` is what the critic's q estimates when `tail` is 0; after a time limit the cut-off
part is tail * V(s_T). The comparisons (`compare`, `ddpg plot`) use the steps whose tail is
at most TAIL_MAX, where the cut can move the return by at most TAIL_MAX of the largest
discounted return, and say so; `q_end` lets a reader add the critic's own tail instead.

Recording only reads: the critic's forward pass in eval mode, no autograd, no random draw,
no statistics updated, so a run that records is the run that does not, frame for frame.
"""

from __future__ import annotations

import csv
import gzip
import io
import math
from pathlib import Path

import numpy as np
import torch

FILE = "q.csv.gz"
COLUMNS = ("frame", "episode", "t", "q", "ret", "tail", "q_end")
INTS = ("frame", "episode", "t")
TAIL_MAX = 0.05
"""The comparisons keep the steps whose cut-off weight gamma^h is at most this."""


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = sum_{j >= 0} gamma^j r_{t+j} to the end of `rewards`, for every t."""
    out = np.zeros(len(rewards), dtype=np.float64)
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[t]) + gamma * acc
        out[t] = acc
    return out


@torch.no_grad()
def critic_q(agent, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Q(s, a) / reward_scale of the agent's first critic in eval mode, for a batch; each
    module is left in the mode it was in."""
    from ddpg_cli.agent.networks import Critics

    critic = agent.critic
    modes = [(m, m.training) for m in critic.modules()]
    critic.eval()
    try:
        x = agent._prep(torch.as_tensor(obs, device=agent.device))
        a = torch.as_tensor(actions, device=agent.device, dtype=torch.float32)
        q = critic(x, a)
        if isinstance(critic, Critics):
            q = q[0]
    finally:
        for m, mode in modes:
            m.training = mode
    return (q.float().cpu().numpy().reshape(-1) / float(agent.cfg.reward_scale)).astype(np.float64)


class QRecorder:
    """Collects one evaluation's episodes (`on_step`, `on_end` from rollout.run_episodes)
    and turns each into rows at its end."""

    def __init__(self, agent, gamma: float, stride: int, frame: int) -> None:
        self.agent, self.gamma, self.stride, self.frame = agent, float(gamma), int(stride), int(frame)
        self.rows: list[dict] = []
        self._episode = 0
        self._reset()

    def _reset(self) -> None:
        self._obs: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []

    def on_step(self, obs: np.ndarray, action: np.ndarray, reward: float) -> None:
        self._obs.append(np.asarray(obs))
        self._actions.append(np.asarray(action, dtype=np.float32))
        self._rewards.append(float(reward))

    def on_end(self, last_obs: np.ndarray, terminated: bool) -> None:
        n = len(self._rewards)
        ret = discounted_returns(np.asarray(self._rewards), self.gamma)
        ts = np.arange(0, n, self.stride)
        obs, actions = np.stack([self._obs[t] for t in ts]), np.stack([self._actions[t] for t in ts])
        q = critic_q(self.agent, obs, actions)
        q_end = math.nan
        if not terminated:
            last = np.asarray(last_obs)[None]
            mu = self.agent.act(np.asarray(last_obs))[None]
            q_end = float(critic_q(self.agent, last, mu)[0])
        for k, t in enumerate(ts):
            tail = 0.0 if terminated else self.gamma ** (n - int(t))
            self.rows.append(
                {
                    "frame": self.frame,
                    "episode": self._episode,
                    "t": int(t),
                    "q": float(q[k]),
                    "ret": float(ret[t]),
                    "tail": tail,
                    "q_end": q_end,
                }
            )
        self._episode += 1
        self._reset()


def _fmt(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _encode(rows: list[dict], header: bool) -> bytes:
    text = io.StringIO()
    writer = csv.writer(text)
    if header:
        writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_fmt(int(row[c]) if c in INTS else row[c]) for c in COLUMNS])
    return text.getvalue().encode()


def append_rows(run_dir: Path, rows: list[dict]) -> None:
    """Append rows to RUN/q.csv.gz as one gzip member (a gzip file may hold several); the
    header comes with the first."""
    path = Path(run_dir) / FILE
    new = not path.is_file() or path.stat().st_size == 0
    with path.open("ab") as f, gzip.GzipFile(fileobj=f, mode="wb", mtime=0) as gz:
        gz.write(_encode(rows, header=new))


def read_rows(run_dir: Path) -> list[dict]:
    """q.csv.gz's rows with numbers as floats ([] where a run has none)."""
    path = Path(run_dir) / FILE
    if not path.is_file():
        return []
    with gzip.open(path, "rt", newline="") as f:
        return [{k: float(v) if v != "" else math.nan for k, v in row.items()} for row in csv.DictReader(f)]


def truncate(run_dir: Path, frame: int) -> None:
    """Drop the rows of evaluations past `frame` (a resume redoes them); one rename."""
    path = Path(run_dir) / FILE
    if not path.is_file():
        return
    kept = [r for r in read_rows(run_dir) if r["frame"] <= frame]
    tmp = path.with_name(path.name + ".tmp")
    with gzip.GzipFile(tmp, mode="wb", mtime=0) as gz:
        gz.write(_encode(kept, header=True))
    tmp.replace(path)


def compare(rows: list[dict], tail_max: float = TAIL_MAX) -> dict:
    """Bias and correlation of q against ret over the rows whose tail <= tail_max: n, the mean
    bias (mean q - mean ret), the bias relative to the returns' size (over mean |ret|), and
    Pearson's r of q and ret (nan under 3 rows or without spread in either)."""
    kept = [r for r in rows if r["tail"] <= tail_max]
    n = len(kept)
    if n == 0:
        return {"n": 0, "bias": math.nan, "bias_rel": math.nan, "r": math.nan}
    q = np.array([r["q"] for r in kept])
    g = np.array([r["ret"] for r in kept])
    bias = float(q.mean() - g.mean())
    scale = float(np.abs(g).mean())
    rel = bias / scale if scale > 1e-9 else math.nan
    r = float(np.corrcoef(q, g)[0, 1]) if n >= 3 and q.std() > 1e-12 and g.std() > 1e-12 else math.nan
    return {"n": n, "bias": bias, "bias_rel": rel, "r": r}
