"""Checkpoints: tensors and plain metadata only, written atomically, loaded weights-only."""

from __future__ import annotations

import hashlib
import os
import pickle
import secrets
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ddpg_cli.errors import DdpgError, UserError, first_line

FORMAT = "ddpg-checkpoint"
VERSION = 1


def package_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("ddpg", "torch", "numpy", "gymnasium", "dm-control", "mujoco", "hydra-core"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "missing"
    return out


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def digest(obj: Any) -> str:
    """sha256 over a payload's tensors and plain values, in a fixed order."""
    h = hashlib.sha256()

    def walk(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous()
            h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=str):
                h.update(repr(k).encode())
                walk(x[k])
            h.update(b"}")
        elif isinstance(x, list | tuple):
            h.update(b"[")
            for v in x:
                walk(v)
            h.update(b"]")
        else:
            h.update(repr(x).encode())

    walk(obj)
    return h.hexdigest()


def _temp_path(path: Path) -> Path:
    """Where `_atomic_write` writes `path` first: a hidden name beside it, unique per write."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def remove_partial_writes(directory: Path) -> int:
    """Remove the temp files of writes that never finished in `directory` (a killed process
    leaves them); only for a directory no other process is writing. Returns how many."""
    partial = sorted(Path(directory).glob(".*.tmp"))
    for tmp in partial:
        tmp.unlink(missing_ok=True)
    return len(partial)


def _atomic_write(path: Path, write) -> None:
    """`write(file)` into a temp file beside `path`, fsync, then rename over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Named before it is made, so that an interrupt landing just after the open (a second
    # Ctrl-C while the first one's checkpoint is written) still finds the file to remove.
    tmp = _temp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            delay = float(os.environ.get("DDPG_SAVE_DELAY_S", "0"))  # fault-injection tests
            if delay:
                time.sleep(delay)
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise DdpgError(
            f"cannot write checkpoint file {path}: {err.strerror or err}; "
            "the checkpoint files already there are left as they were"
        ) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def save(path: Path, payload: dict[str, Any]) -> None:
    """Write `payload` to `path` atomically, with a checksum of its contents."""
    payload = {"format": FORMAT, "version": VERSION, **payload}
    payload["checksum"] = digest(payload)
    _atomic_write(path, lambda f: torch.save(payload, f))


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Plain arrays as an uncompressed .npz (no pickles), atomically; returns its sha256."""
    _atomic_write(path, lambda f: np.savez(f, **arrays))  # type: ignore[arg-type]
    return file_sha256(path)


def load_arrays(path: Path, sha256: str) -> dict[str, np.ndarray]:
    if not Path(path).is_file():
        raise UserError(f"replay buffer file missing: {path}")
    if file_sha256(path) != sha256:
        raise UserError(f"replay buffer file {path} is corrupt (checksum mismatch)")
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with `weights_only=True`; anything else is refused with one line."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"checkpoint not found: {path}")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        reason = first_line(err)
        raise UserError(f"refusing to load {path}: not a plain-tensor checkpoint ({reason})") from None
    except Exception as err:  # a damaged file can fail anywhere inside the unpickler
        raise UserError(f"cannot read checkpoint {path}: {first_line(err)}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UserError(f"{path} is not a ddpg checkpoint")
    if data.get("version") != VERSION:
        raise UserError(
            f"{path} is a version {data.get('version')} checkpoint; this ddpg reads version {VERSION}"
        )
    stored = data.pop("checksum", None)
    if stored is None or digest(data) != stored:
        raise UserError(f"{path} is corrupt (checksum mismatch)")
    return data
