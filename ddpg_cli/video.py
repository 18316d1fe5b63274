"""Episode videos: frames rendered as an episode runs, written as mp4 (and as a GIF for
TensorBoard, which shows animated images but has no video player)."""

from __future__ import annotations

import io
from pathlib import Path

import gymnasium as gym
import numpy as np

from ddpg_cli.errors import UserError


class VideoRecorder:
    """A `frame_hook` for `run_episodes`: renders the env after each reset and step."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.frames: list[np.ndarray] = []

    def __call__(self, env) -> None:
        base = env.unwrapped
        if hasattr(base, "render_frame"):
            self.frames.append(base.render_frame(self.size, self.size))
            return
        try:
            frame = env.render()
        except gym.error.Error as err:
            raise UserError(f"cannot record a video of this env: {err}") from None
        self.frames.append(resized(np.asarray(frame), self.size))

    def save(self, path: Path, fps: int = 30) -> Path:
        import imageio.v2 as imageio

        path.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(path, self.frames, fps=fps, macro_block_size=1)  # type: ignore[arg-type]
        return path


def resized(frame: np.ndarray, size: int) -> np.ndarray:
    """A gymnasium render (its own size: 500 x 500 for the classic-control envs) as size x size,
    nearest pixel, as dm_control renders at eval.video_size directly."""
    h, w = frame.shape[:2]
    if (h, w) == (size, size):
        return frame
    rows = (np.arange(size) * h) // size
    cols = (np.arange(size) * w) // size
    return frame[rows[:, None], cols[None, :]]


def gif_bytes(frames: list[np.ndarray], fps: int = 30, every: int = 2) -> bytes:
    """Every `every`-th frame at half the size as a looping GIF, played at the video's speed
    (a preview: the mp4 is the video)."""
    import imageio.v3 as iio

    buf = io.BytesIO()
    small = np.stack(frames[::every])[:, ::2, ::2]
    iio.imwrite(buf, small, extension=".gif", duration=1000 * every / fps, loop=0)
    return buf.getvalue()
