"""The mutation check: does `make test-fast` catch a plausible mistake? The first 12 mutants
are wrong rules in the update that runs by default (agent.update=fused, with the rules it
shares in agent/rules.py); the others are mistakes on the rest of a transition's path: the
loop, the envs and their wrappers, the replay buffers (uniform, prioritized, n-step, frames),
the exploration noise, how the agent is built, evaluation, and checkpoint and resume. Each
mutant changes one place in a copy of this checkout; the fast tier runs on it (stopping at
its first failure) and must fail. Exit 1 if any survives.

    make mutants                        # all of them, two at a time
    .venv/bin/python bench/mutants.py [--only NAME ...] [--jobs N] [--out FILE]

A copy per mutant (the tracked files, git ls-files), run with this venv; the copy's own
ddpg_cli is the one imported (python -m pytest from the copy). The table gives, per mutant,
whether it was caught, by which test first, and how long the fast tier ran on it. Writes
bench/results/mutants.json.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "mutants.json"
FUSED = "ddpg_cli/agent/fused.py"
RULES = "ddpg_cli/agent/rules.py"  # the rules every implementation shares
COLLECT, LEARN, LOOP = "ddpg_cli/collector.py", "ddpg_cli/learner.py", "ddpg_cli/train.py"
REPLAY, NOISE = "ddpg_cli/agent/replay.py", "ddpg_cli/agent/noise.py"
DMC, WRAPPERS = "ddpg_cli/envs/dmc.py", "ddpg_cli/envs/factory.py"
EVAL, STATE = "ddpg_cli/evaluator.py", "ddpg_cli/run_state.py"
Q_EST = "ddpg_cli/q_estimates.py"
RUNS = "ddpg_cli/runs.py"
CRITICS = "ddpg_cli/agent/critics.py"
# name: (file, the text as it is, the text mutated); each text appears exactly once
MUTANTS = {
    "clipped double Q takes the max": (
        RULES,
        "else torch.stack(qs).min(dim=0).values",
        "else torch.stack(qs).max(dim=0).values",
    ),
    "target smoothing noise not clipped": (
        RULES,
        "eps = (torch.randn_like(next_a) * sigma).clamp_(-clip, clip)",
        "eps = torch.randn_like(next_a) * sigma",
    ),
    "the second critic's target never soft-updated": (
        FUSED,
        "            rules.polyak_(self.target_flat, self.flat, self.tau)",
        "            k = self.n_actor + (self.flat.numel() - self.n_actor) // len(self.critics)\n"
        "            rules.polyak_(self.target_flat[:k], self.flat[:k], self.tau)",
    ),
    "actor delay ignored": (FUSED, "if rules.actor_steps(self.updates, self.actor_delay):", "if True:"),
    "n-step bootstrap discounted by gamma, not gamma**n": (
        RULES,
        "return torch.addcmul(reward, next_q, (1.0 - terminated) * discount)",
        "return torch.addcmul(reward, next_q, (1.0 - terminated), value=gamma)",
    ),
    "the pre-tanh penalty's sign flipped": (
        FUSED,
        "add_(u, alpha=2.0 * self.pre_tanh_penalty / u.numel())",
        "add_(u, alpha=-2.0 * self.pre_tanh_penalty / u.numel())",
    ),
    "termination does not stop the bootstrap (n-step)": (
        RULES,
        "return torch.addcmul(reward, next_q, (1.0 - terminated) * discount)",
        "return torch.addcmul(reward, next_q, discount)",
    ),
    "reward scale ignored": (RULES, "        reward = reward * reward_scale\n", "        reward = reward\n"),
    "importance weights ignored": (
        FUSED,
        "wdiff = diff if weights is None else diff * weights",
        "wdiff = diff",
    ),
    "soft update at 1 - tau": (
        FUSED,
        "            rules.polyak_(self.target_flat, self.flat, self.tau)",
        "            rules.polyak_(self.target_flat, self.flat, 1.0 - self.tau)",
    ),
    "the Huber loss's slope not clipped (agent.huber)": (
        RULES,
        "return diff if huber <= 0 else diff.clamp(-huber, huber)",
        "return diff",
    ),
    "actor follows the last critic, not the first": (
        FUSED,
        "        head = self.critics[0]\n        q_pi",
        "        head = self.critics[-1]\n        q_pi",
    ),
    # ---- the rest of the path: the loop ------------------------------------------------
    "a time-limit truncation stored as a termination": (
        COLLECT,
        "self.buffer.add(obs, action, reward, next_obs, terminated, done)",
        "self.buffer.add(obs, action, reward, next_obs, done, done)",
    ),
    "the behaviour action not clipped to [-1, 1]": (
        COLLECT,
        "return np.clip(mu + self.noise.sample(), -1.0, 1.0).astype(np.float32)",
        "return (mu + self.noise.sample()).astype(np.float32)",
    ),
    "warm-up actions drawn from [0, 1]": (
        COLLECT,
        "self.rng.uniform(-1.0, 1.0, self.act_dim)",
        "self.rng.uniform(0.0, 1.0, self.act_dim)",
    ),
    "the noise not restarted at an episode's start": (COLLECT, "        self.noise.reset()\n", ""),
    "a resume mid-episode leaves the replay's episode open": (COLLECT, "        self.buffer.cut()\n", ""),
    "updates start before warm-up ends": (
        LEARN,
        "self.can_update_after = max(int(cfg.agent.warmup_frames), self.batch_size)",
        "self.can_update_after = self.batch_size",
    ),
    "a resume without its replay updates before it holds a batch": (
        LOOP,
        "return all(len(t.collector.buffer) >= t.learner.batch_size for t in members)",
        "return True",
    ),
    "agent.updates_per_step ignored": (
        LOOP,
        "for _ in range(updates_per_step):",
        "for _ in range(1):",
    ),
    # ---- the replay buffers ------------------------------------------------------------
    "PER priorities never written back": (
        LEARN,
        'self.buffer.update_priorities(batch["idx"], td_error.abs())',
        "pass",
    ),
    "PER gives new transitions priority 1, not the largest": (
        REPLAY,
        "self.tree.set(slots, self.max_priority**self.alpha)",
        "self.tree.set(slots, 1.0)",
    ),
    "n-step rewards summed undiscounted": (REPLAY, "ret += self.gamma**k * r", "ret += r"),
    "an n-step truncation stops the bootstrap": (
        REPLAY,
        "out.append(self._emit(next_obs, terminated))",
        "out.append(self._emit(next_obs, True))",
    ),
    "a pixel stack reaches into the previous episode": (
        REPLAY,
        "            self.back[i] = 0\n",
        "            pass\n",
    ),
    "a pixel checkpoint mid-episode leaves out the last frame": (
        REPLAY,
        "return min(self.size + int(self._in_episode), self.capacity)",
        "return self.size",
    ),
    # ---- the exploration noise ---------------------------------------------------------
    "OU noise driven away from mu": (
        NOISE,
        "self.theta * (self.mu - self.x)",
        "self.theta * (self.x - self.mu)",
    ),
    "a resumed OU process forgets where it was": (
        NOISE,
        'self.x = np.asarray(state["x"], dtype=np.float64)',
        "self.x = np.full(self.act_dim, self.mu)",
    ),
    # ---- the envs and their wrappers ---------------------------------------------------
    "a dm_control time limit reported as a termination": (
        DMC,
        "terminated = bool(time_step.last() and time_step.discount == 0.0)",
        "terminated = bool(time_step.last())",
    ),
    "action repeat keeps only the last frame's reward": (
        WRAPPERS,
        "            total += reward\n",
        "            total = reward\n",
    ),
    "the eval env seeded as the training env": (
        WRAPPERS,
        "return base + (EVAL_SEED_OFFSET if evaluation else 0)",
        "return base",
    ),
    "the paper's pixel observation stacks agent steps instead": (
        WRAPPERS,
        "renders_each_frame = env_cfg.pixels and env_cfg.pixel_obs == PixelObs.repeat",
        "renders_each_frame = False",
    ),
    # ---- how the agent is built --------------------------------------------------------
    "the actor's target built afresh, not copied": (
        "ddpg_cli/agent/ddpg.py",
        "self.actor_target, self.critic_target = _frozen_copies(self.actor, self.critic)",
        "self.actor_target, self.critic_target = _frozen_copies(\n"
        "                build_networks(net_cfg, obs_shape, act_dim)[0].to(device), self.critic\n"
        "            )",
    ),
    "the critic learns at the actor's rate": (
        "ddpg_cli/agent/update.py",
        "critic_lr=float(agent_cfg.critic_lr),",
        "critic_lr=float(agent_cfg.actor_lr),",
    ),
    "the pixel critic's conv-only decay covers its fully connected weights too": (
        "ddpg_cli/agent/networks.py",
        'if scope != "conv_weights" or isinstance(m, nn.Conv2d)}',
        "}",
    ),
    "the target actor and critic copied apart (the target actor on an encoder of its own)": (
        "ddpg_cli/agent/ddpg.py",
        "targets = copy.deepcopy((actor, critic))",
        "targets = (copy.deepcopy(actor), copy.deepcopy(critic))",
    ),
    # ---- evaluation --------------------------------------------------------------------
    "an evaluation reports its first episode only": (
        EVAL,
        "self.last = float(np.mean(returns))",
        "self.last = float(returns[0])",
    ),
    "best.pt rewritten at every evaluation": (EVAL, "if self.last > self.best:", "if True:"),
    # ---- checkpoint and resume ---------------------------------------------------------
    "resume leaves the eval env's random state as built": (
        EVAL,
        'set_env_rng_state(self.env, state["eval_env_rng"])',
        "pass",
    ),
    "resume leaves the warm-up RNG as built": (
        COLLECT,
        'self.rng.bit_generator.state = state["trainer_rng"]',
        "pass",
    ),
    "resume keeps the rows logged after the checkpoint": (
        STATE,
        'redone = truncate_metrics(run_dir / "metrics.csv", frame)',
        "redone = 0",
    ),
    # ---- stopping and requeueing ----------------------------------------------------------
    "SLURM's warning stops the run at once, mid-episode": (
        LOOP,
        "if episode_over or signal.Signals(self.signum).name not in self.WARNINGS:",
        "if True:",
    ),
    "a stop's checkpoint leaves the replay out (checkpoint.buffer=false)": (
        LOOP,
        "if not (was_saved and t.checkpoints.save_buffer):",
        "if not was_saved:",
    ),
    "a requeued sweep job trains its interrupted run afresh": (
        "ddpg_cli/runs.py",
        'stopped = status in ("interrupted", "crashed", "running")',
        "stopped = False",
    ),
    "Fig. 3's Q read with the critic in train mode": (
        Q_EST,
        "    critic.eval()\n",
        "",
    ),
    "Fig. 3's observed return undiscounted": (
        Q_EST,
        "acc = float(rewards[t]) + gamma * acc",
        "acc = float(rewards[t]) + acc",
    ),
    "Fig. 3's cut-off weight one step short": (
        Q_EST,
        "tail = 0.0 if terminated else self.gamma ** (n - int(t))",
        "tail = 0.0 if terminated else self.gamma ** (n - int(t) - 1)",
    ),
    "Fig. 3's Q not divided by reward_scale": (
        Q_EST,
        "/ float(agent.cfg.reward_scale)).astype",
        ").astype",
    ),
    "a resume without its replay is not flagged": (
        STATE,
        "return self.restored < self.had if self.had is not None else self.restored == 0",
        "return False",
    ),
    "the last-five reading takes the last four": (
        "ddpg_cli/table1.py",
        "float(np.mean(values[-5:]))",
        "float(np.mean(values[-4:]))",
    ),
    "the exact bootstrap counts ties as wins": (
        "ddpg_cli/stats.py",
        "s = 2 * (x[:, None] > y[None, :]) + (x[:, None] == y[None, :])",
        "s = 2 * (x[:, None] >= y[None, :])",
    ),
    "plot keeps a run resumed without its replay": (
        "ddpg_cli/plot.py",
        "        if keep or not lost:\n",
        "        if True:\n",
    ),
    # ---- the path matrix's rows (tests/paths.py) ----
    "uniform sampling never draws the newest slot": (
        REPLAY,
        "        return self.rng.integers(0, self.size, size=batch_size)\n",
        "        return self.rng.integers(0, max(self.size - 1, 1), size=batch_size)\n",
    ),
    "PER's beta not annealed towards 1": (
        REPLAY,
        "return self.beta0 + (1.0 - self.beta0) * min(max(progress, 0.0), 1.0)",
        "return self.beta0",
    ),
    "a stale pixel slot keeps its priority": (REPLAY, "            self.prio.removed(stale)\n", ""),
    "PER's largest priority is the last batch's": (
        REPLAY,
        "self.max_priority = max(self.max_priority, float(priority.max()))",
        "self.max_priority = float(priority.max())",
    ),
    "an n-step cut stored as a termination": (
        REPLAY,
        "            out.append(self._emit(self.last_next_obs, False))",
        "            out.append(self._emit(self.last_next_obs, True))",
    ),
    "a resumed n-step replay forgets its last observation": (
        REPLAY,
        'self.last_next_obs = arrays["nstep_next_obs"] if "nstep_next_obs" in arrays else None',
        "self.last_next_obs = None",
    ),
    "a resumed prioritized replay forgets its largest priority": (
        REPLAY,
        'self.prio.max_priority = float(arrays["max_priority"])',
        "self.prio.max_priority = 1.0",
    ),
    "resume leaves torch's random stream as built (TD3's target noise)": (
        "ddpg_cli/runtime.py",
        '    torch.set_rng_state(state["torch"])\n',
        "",
    ),
    # (on a GPU a load also copies the statistics back to the host arrays; on the CPU the
    # buffers are those arrays, so a mistake there cannot show without a GPU)
    "a checkpoint leaves obs_norm's count out": (
        "ddpg_cli/agent/obs_norm.py",
        'persistent=name not in ("shift", "scale")',
        'persistent=name not in ("shift", "scale", "count")',
    ),
    "with a video the evaluation runs one episode more": (
        EVAL,
        "self.env, self.episodes - len(returns), trace=trace)",
        "self.env, self.episodes, trace=trace)",
    ),
    "the video's episode leaves out the critic's estimates": (
        EVAL,
        "run_episodes(self.agent.act, self.env, 1, frame_hook=recorder, trace=trace)",
        "run_episodes(self.agent.act, self.env, 1, frame_hook=recorder)",
    ),
    "a gymnasium video at the render's size, not eval.video_size": (
        "ddpg_cli/video.py",
        "self.frames.append(resized(np.asarray(frame), self.size))",
        "self.frames.append(np.asarray(frame))",
    ),
    "a crashed sweep job's run trained afresh": (
        RUNS,
        'stopped = status in ("interrupted", "crashed", "running")',
        'stopped = status in ("interrupted",)',
    ),
    "a population goes on with a member's checkpoint missing": (
        RUNS,
        'if stopped and all((d / "checkpoints" / "last.pt").is_file() for d in checkpoint_dirs):',
        'if stopped and any((d / "checkpoints" / "last.pt").is_file() for d in checkpoint_dirs):',
    ),
    "an untracked file makes the source dirty": (
        RUNS,
        'status = ["git", "status", "--porcelain", "--untracked-files=no"]',
        'status = ["git", "status", "--porcelain"]',
    ),
    "a resume's provenance keeps the entries of what it redoes": (
        RUNS,
        'entries = [e for e in entries if e.get("from_frame", 0) < frame]',
        "entries = list(entries)",
    ),
    "IQM as the plain mean": (
        "ddpg_cli/stats.py",
        "return float(metrics.aggregate_iqm(scores))",
        "return float(np.mean(scores))",
    ),
    "scores normalised against 0, not the random return": (
        "ddpg_cli/scores.py",
        "return lambda value: (value - rand) / (r_max - rand)",
        "return lambda value: value / r_max",
    ),
    "the joint pass runs (s, a) apart from (s', a')": (
        CRITICS,
        "now, nxt = out.narrow(dim, 0, n), out.narrow(dim, n, n).detach()",
        "now, nxt = online(obs, action), out.narrow(dim, n, n).detach()",
    ),
    "the joint pass bootstraps from the online critic with target networks": (
        CRITICS,
        "    if target is not None:\n",
        "    if False:\n",
    ),
    "the learning rate decays to lr_decay of itself at half of training": (
        "ddpg_cli/agent/update.py",
        "scale = 1.0 - (1.0 - self.s.lr_decay) * min(max(progress, 0.0), 1.0)",
        "scale = 1.0 - (1.0 - self.s.lr_decay) * min(max(2 * progress, 0.0), 1.0)",
    ),
    "batch renorm's r not clipped": (
        "ddpg_cli/agent/networks.py",
        "r = (std / running_std).clamp(1.0 / self.R_MAX, self.R_MAX)",
        "r = std / running_std",
    ),
    "batch renorm's warm-up never ends": (
        "ddpg_cli/agent/networks.py",
        "if int(self.num_batches_tracked) < self.warmup:",
        "if True:",
    ),
    "weight norm projects the rows only at the start": (
        "ddpg_cli/agent/update.py",
        "        if self._unit_rows:\n            project_rows_(self._unit_rows)\n",
        "",
    ),
    "weight norm projects columns, not rows": (
        "ddpg_cli/agent/networks.py",
        "w.div_(w.norm(dim=1, keepdim=True).clamp_min(1e-12))",
        "w.div_(w.norm(dim=0, keepdim=True).clamp_min(1e-12))",
    ),
    "the C51 projection gives an atom wholly to its lower neighbour": (
        RULES,
        "    w_high = b - low  # 0 where b sits on a support point: all of it then goes to `low`\n",
        "    w_high = torch.zeros_like(b)\n",
    ),
    "the categorical target bootstraps through a termination": (
        CRITICS,
        "g * (1.0 - terminated[:, None]) * support",
        "g * support",
    ),
    "weight norm leaves the critic's output layer free (weight_norm_output)": (
        "ddpg_cli/agent/networks.py",
        "return scale_invariant_rows(module) + (output_rows(module) if output else [])",
        "return scale_invariant_rows(module)",
    ),
    "the actor's loss reads the critic in train mode under actor_critic_bn=eval": (
        "ddpg_cli/agent/update.py",
        'if self.s.actor_critic_bn != "eval":',
        "if True:",
    ),
    "the verdict over all tasks ignores pooled_min_runs": (
        "ddpg_cli/table1.py",
        '"verdict": robust_verdict(low, high, runs, loo, least),',
        '"verdict": robust_verdict(low, high, runs, loo),',
    ),
    "leave-one-task-out keeps the task it leaves out": (
        "ddpg_cli/table1.py",
        "loo = {t: _improvement(s, a, b, [u for u in tasks if u != t], reps)[1:3] for t in tasks}",
        "loo = {t: _improvement(s, a, b, list(tasks), reps)[1:3] for t in tasks}",
    ),
}


# the fast tier runs on each mutant: these files first, so that a caught one stops early
FIRST = (
    "tests/test_reference.py",
    "tests/test_td3.py",
    "tests/test_agent.py",
    "tests/test_loop.py",
    "tests/test_run_state.py",
    "tests/test_q_estimates.py",
    "tests/test_table1.py",
    "tests/test_stats.py",
    "tests/test_plot.py",
    "tests/test_properties.py",
    "tests/test_requeue.py",
)


def copy_tree(dest: Path) -> None:
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files"], check=True, capture_output=True, text=True)
    for name in files.stdout.splitlines():
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def run_mutant(name: str, tmp: Path, threads: int | None = None) -> dict:
    path, old, new = MUTANTS[name]
    tree = tmp / re.sub(r"\W+", "_", name)
    copy_tree(tree)
    source = (tree / path).read_text()
    if source.count(old) != 1:
        raise SystemExit(f"mutant '{name}': its text is in {path} {source.count(old)} times, not once")
    (tree / path).write_text(source.replace(old, new))
    t0 = time.perf_counter()
    env = {"PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl", "PYTHONPATH": str(tree), "HOME": str(tmp)}
    if threads:  # several mutants at once: each its share of the cores
        env["OMP_NUM_THREADS"] = str(threads)
    fast = [
        sys.executable,
        "-m",
        "pytest",
        "-x",
        "-q",
        "-p",
        "no:cacheprovider",
        "-m",
        "not slow and not thorough",
    ]
    # the update's and the loop's own test files first, so that a caught mutant stops early;
    # then the whole tier
    for paths in (FIRST, ("tests",)):
        proc = subprocess.run([*fast, *paths], cwd=tree, env=env, capture_output=True, text=True)
        if proc.returncode:
            break
    # a test that fails, or errors in its setup (a fixture the mutant breaks); never a file
    # that does not collect (a broken copy, not a caught mutant)
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+::\S+)", proc.stdout, re.M)
    shutil.rmtree(tree)
    return {
        "mutant": name,
        "caught": proc.returncode != 0 and bool(failed),
        "by": failed[0] if failed else None,
        "seconds": round(time.perf_counter() - t0, 1),
        "tail": proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=list(MUTANTS), default=list(MUTANTS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--jobs", type=int, default=1, help="mutants run at once (each its own copy)")
    args = parser.parse_args()
    for name in args.only:  # every mutant's text is where it says, before anything runs
        path, old, _ = MUTANTS[name]
        if (ROOT / path).read_text().count(old) != 1:
            raise SystemExit(f"mutant '{name}': its text is not in {path} exactly once")
    threads = max(1, (os.cpu_count() or 1) // args.jobs) if args.jobs > 1 else None
    t0 = time.perf_counter()

    def one(name: str) -> dict:
        r = run_mutant(name, Path(tmp_name), threads)
        verdict = "caught" if r["caught"] else "SURVIVED"
        print(f"{verdict:9} {r['mutant']:58} {r['seconds']:6.1f} s  {r['by']}", flush=True)
        return r

    with tempfile.TemporaryDirectory() as tmp_name, ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, args.only))
    survivors = [r["mutant"] for r in rows if not r["caught"]]
    out = {
        "machine": {"cpu": cpu_model(), "jobs": args.jobs},
        "wall_seconds": round(time.perf_counter() - t0, 1),
        "mutants": rows,
        "survivors": survivors,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"{len(rows) - len(survivors)} of {len(rows)} caught; wrote {args.out}")
    if survivors:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
