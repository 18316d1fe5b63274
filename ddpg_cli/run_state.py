"""A run's state, written once: what checkpoints/last.pt saves and what `resume=` restores.

Each piece of a run keeps its own state behind one protocol, `state()` beside `load_state()`,
and last.pt is the header plus every piece's state under the same keys on the way out and
on the way back:

    progress   (the Trainer)  step, episode, wall_time, rng (torch, numpy and python's)
    collector                 trainer_rng (warm-up actions), noise, env_rng
    learner                   agent (networks, targets, optimisers, update count, obs_norm)
    evaluator                 best_eval, last_eval, eval_env_rng

The replay buffer goes in a file of its own, buffer-<frame>.npz, written first and named in
last.pt with its checksum (checkpoint.buffer=false: only in the last.pt a stop signal
writes, so that a stopped run still continues exactly). Every last.pt says how many
transitions the replay held (`replay_size`), written or not: a resume that restores fewer
(none, or a shorter file) is a different experiment, and says so (`ReplayRestored`) in the
run's provenance.json, where `ddpg plot` finds it. best.pt holds the header and
AGENT_KEYS only: what `ddpg eval` reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from ddpg_cli import checkpoint
from ddpg_cli.errors import Diverged, UserError
from ddpg_cli.metrics import console
from ddpg_cli.q_estimates import truncate as truncate_q_estimates
from ddpg_cli.runs import truncate_metrics

AGENT_KEYS = ("step", "episode", "best_eval", "last_eval", "agent")
"""What best.pt keeps of the run's state beside the header."""


@dataclass(frozen=True)
class ReplayRestored:
    """What a resume restored of the replay: `restored` transitions, of the `had` the run held
    at its checkpoint (None: a last.pt from before replay_size was written, without a buffer)."""

    restored: int
    had: int | None

    @property
    def lost(self) -> bool:
        """Whether the continued run learns from less than the run had: not the same run."""
        return self.restored < self.had if self.had is not None else self.restored == 0

    def record(self) -> dict:
        """Its fields in provenance.json."""
        return {"replay_restored": self.restored, "replay_had": self.had, "replay_lost": self.lost}


class Stateful(Protocol):
    def state(self) -> dict:
        """This piece's state: tensors and plain values, under keys no other piece uses."""
        ...

    def load_state(self, state: dict) -> None:
        """Restore what `state` returned (from a dict holding every piece's keys)."""
        ...


class Checkpoints:
    """A run's checkpoints/ directory, for the pieces of its state and its replay `buffer`."""

    def __init__(self, path: Path, header: dict, pieces: dict[str, Stateful], buffer, learner, save_buffer):
        self.path, self.header, self.pieces = path, header, pieces
        self.buffer, self.learner, self.save_buffer = buffer, learner, bool(save_buffer)

    def state(self) -> dict:
        """Every piece's state, one dict (the pieces' keys are disjoint)."""
        out: dict = {}
        for name, piece in self.pieces.items():
            part = piece.state()
            assert not out.keys() & part.keys(), f"{name} reuses a key of another piece"
            out |= part
        return out

    def guard(self, frame: int, row: dict | None = None) -> None:
        """Stop on a non-finite loss or parameter, before it can reach a checkpoint."""
        bad = self.learner.non_finite(row)
        if bad:
            last = self.path / "last.pt"
            kept = f"last good checkpoint: {last}" if last.exists() else "no checkpoint written"
            raise Diverged(f"training diverged at frame {frame}: non-finite {', '.join(bad)}; {kept}")

    def save_agent(self, name: str, frame: int) -> None:
        """An agent checkpoint (what `ddpg eval` needs), e.g. best.pt."""
        self.guard(frame)
        state = self.state()
        checkpoint.save(self.path / name, {**self.header, **{k: state[k] for k in AGENT_KEYS}})

    def save_last(self, frame: int, mid_episode: bool, stopping: bool = False) -> None:
        """last.pt: everything a continuation needs, the replay buffer in its own .npz
        (with checkpoint.buffer=false only when `stopping`: the checkpoint a stop signal
        asks for is the one a resume or a requeue continues from).

        The buffer file is named by frame and written first; last.pt names it and its
        checksum; older buffer files go only once the new last.pt is in place.
        """
        self.guard(frame)
        extra: dict = {}
        if self.save_buffer or stopping:
            name = f"buffer-{frame}.npz"
            sha = checkpoint.save_arrays(self.path / name, self.buffer.state_arrays())
            extra = {"buffer_file": name, "buffer_sha256": sha}
        payload = {**self.header, **self.state(), **extra, "mid_episode": mid_episode}
        payload["replay_size"] = len(self.buffer)
        checkpoint.save(self.path / "last.pt", payload)
        for old in self.path.glob("buffer-*.npz"):
            if old.name != extra.get("buffer_file"):
                old.unlink(missing_ok=True)

    def restore(self, device) -> dict:
        """Every piece and the buffer as last.pt holds them; returns what it loaded."""
        data = checkpoint.load(self.path / "last.pt", map_location=device)
        if (
            list(data["obs_shape"]) != list(self.header["obs_shape"])
            or data["act_dim"] != self.header["act_dim"]
        ):
            raise UserError("the checkpoint's shapes do not fit this run's env")
        for piece in self.pieces.values():
            piece.load_state(data)
        if "buffer_file" in data:
            arrays = checkpoint.load_arrays(self.path / data["buffer_file"], data["buffer_sha256"])
            self.buffer.load_state_arrays(arrays)
        return data

    def resume(self, device, run_dir: Path) -> ReplayRestored:
        """Restore, then cut metrics.csv and q.csv.gz back to the checkpoint's frame and clear
        partial writes (under the run's lock); says what it did. Returns what it restored of
        the replay."""
        data = self.restore(device)
        frame = int(data["step"])
        redone = truncate_metrics(run_dir / "metrics.csv", frame)
        truncate_q_estimates(run_dir, frame)
        had = data.get("replay_size")
        restored = len(self.buffer) if "buffer_file" in data else 0
        replay = ReplayRestored(restored, None if had is None else int(had))
        note = (
            ""
            if "buffer_file" in data
            else "; last.pt has no replay buffer (checkpoint.buffer=false keeps it only in the one a stop"
            " signal writes): it starts empty, and the updates wait until it holds a batch"
        )
        if replay.lost:
            had_text = "an unknown number" if replay.had is None else f"{replay.had:,}"
            note += (
                f"; the replay restored {replay.restored:,} of {had_text} transitions: the continued run"
                " is not the one its command gives (provenance.json says so; ddpg plot leaves it out)"
            )
        partial = checkpoint.remove_partial_writes(self.path)
        if partial:
            note += f"; removed {partial} partial checkpoint file(s) an interrupted write left"
        console.print(
            f"resumed {run_dir} at frame {frame:,} from last.pt; "
            f"{redone:,} frames logged after it are redone{note}"
        )
        return replay
