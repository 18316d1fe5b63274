"""Checkpoint files: atomic, weights-only, and refused when they are anything else."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import torch

from ddpg_cli import checkpoint
from ddpg_cli.errors import UserError


def test_round_trip(tmp_path):
    path = tmp_path / "c" / "last.pt"
    checkpoint.save(path, {"step": 5, "weights": {"w": torch.arange(3.0)}, "config": {"a": 1}})
    data = checkpoint.load(path)
    assert data["step"] == 5 and data["format"] == checkpoint.FORMAT
    assert torch.equal(data["weights"]["w"], torch.arange(3.0))
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]  # no temp file left


def test_save_replaces_atomically(tmp_path):
    path = tmp_path / "last.pt"
    checkpoint.save(path, {"step": 1})

    class Boom:
        def __reduce__(self):
            raise RuntimeError("disk on fire")

    with pytest.raises(Exception, match="disk on fire"):
        checkpoint.save(path, {"step": 2, "bad": Boom()})
    assert checkpoint.load(path)["step"] == 1
    assert os.listdir(tmp_path) == ["last.pt"]


def test_an_interrupt_just_after_the_temp_file_is_made_leaves_none(tmp_path, monkeypatch):
    """A second Ctrl-C can land the moment the temp file exists, before its name is returned
    to the writer (the open has happened, nothing after it has)."""
    path = tmp_path / "last.pt"
    checkpoint.save(path, {"step": 1})
    real_open = os.open

    def open_then_interrupt(file, flags, *args, **kwargs):
        fd = real_open(file, flags, *args, **kwargs)
        if str(file).endswith(".tmp"):
            os.close(fd)
            raise KeyboardInterrupt
        return fd

    monkeypatch.setattr(os, "open", open_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save(path, {"step": 2})
    monkeypatch.undo()
    assert checkpoint.load(path)["step"] == 1
    assert os.listdir(tmp_path) == ["last.pt"]


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="checkpoint not found"):
        checkpoint.load(tmp_path / "nope.pt")


def test_not_a_checkpoint(tmp_path):
    path = tmp_path / "x.pt"
    path.write_text("hello")
    with pytest.raises(UserError, match="cannot read checkpoint|refusing"):
        checkpoint.load(path)
    torch.save({"some": torch.zeros(1)}, path)
    with pytest.raises(UserError, match="is not a ddpg checkpoint"):
        checkpoint.load(path)


def test_truncated_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    checkpoint.save(path, {"step": 1, "w": torch.zeros(1000)})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError):
        checkpoint.load(path)


class _Exploit:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_malicious_pickle_is_never_executed(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": checkpoint.FORMAT, "version": 1, "x": _Exploit(str(marker))}, path)
    with pytest.raises(UserError, match="refusing to load"):
        checkpoint.load(path)
    assert not marker.exists()
    # a raw pickle (not torch's zip format) is refused as well
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps(_Exploit(str(marker))))
    with pytest.raises(UserError):
        checkpoint.load(raw)
    assert not marker.exists()


def test_other_version_is_refused(tmp_path):
    path = tmp_path / "old.pt"
    torch.save({"format": checkpoint.FORMAT, "version": 0}, path)
    with pytest.raises(UserError, match="version 0 checkpoint"):
        checkpoint.load(path)


def test_bit_flips_are_detected(tmp_path):
    """A flipped bit is refused, unless it lands where it changes nothing that loads."""
    path = tmp_path / "last.pt"
    w = torch.linspace(0, 1, 5000)
    checkpoint.save(path, {"step": 1, "w": w})
    data = bytearray(path.read_bytes())
    start = bytes(data).find(w.numpy().tobytes()[:64])
    assert start > 0
    in_tensor = range(start, start + w.numel() * 4, 997)
    for pos in [*range(0, len(data), len(data) // 40), *in_tensor]:
        flipped = bytearray(data)
        flipped[pos] ^= 0x10
        bad = tmp_path / "flipped.pt"
        bad.write_bytes(bytes(flipped))
        try:
            loaded = checkpoint.load(bad)
        except UserError:
            continue
        assert pos not in in_tensor, f"a flip in the tensor data at byte {pos} went unnoticed"
        assert loaded["step"] == 1 and torch.equal(loaded["w"], w)


def test_checksum_covers_tensor_values(tmp_path):
    path = tmp_path / "c.pt"
    checkpoint.save(path, {"w": torch.zeros(10)})
    raw = torch.load(path, weights_only=True)
    raw["w"][3] = 1.0  # a tampered value with the old checksum
    torch.save(raw, path)
    with pytest.raises(UserError, match="corrupt"):
        checkpoint.load(path)


def test_buffer_arrays_round_trip_and_detect_corruption(tmp_path):
    arrays = {"obs": np.arange(12, dtype=np.float32).reshape(4, 3), "rng": np.array("{}")}
    sha = checkpoint.save_arrays(tmp_path / "b.npz", arrays)
    back = checkpoint.load_arrays(tmp_path / "b.npz", sha)
    np.testing.assert_array_equal(back["obs"], arrays["obs"])
    with pytest.raises(UserError, match="corrupt"):
        checkpoint.load_arrays(tmp_path / "b.npz", "0" * 64)
