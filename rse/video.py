"""Gameplay video in and out: write frames to an mp4, read an ordinary video back, and
make state-only demonstrations of it (paper §4.4 learns Mario's reward from videos).

Video goes through PyAV (FFmpeg's libraries; installed by ``environment-mario.lock``).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from rse.demos import Demos, history_windows
from rse.errors import RseInputError


def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: int = 60) -> int:
    """Encode RGB frames ``(H, W, 3)`` uint8 as H.264 in an mp4, atomically (a
    temporary file of its own renamed into place, so writers of the same path, in one
    process or several, never share a temporary file). Returns the number of frames
    written."""
    import av

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp.mp4")
    os.close(fd)
    tmp = Path(name)
    n = 0
    try:
        with av.open(str(tmp), mode="w") as container:
            stream = None
            for frame in frames:
                frame = np.ascontiguousarray(frame, dtype=np.uint8)
                if stream is None:
                    stream = container.add_stream("libx264", rate=fps)
                    stream.height, stream.width = frame.shape[:2]
                    stream.pix_fmt = "yuv444p"  # no chroma subsampling of the game's pixels
                    stream.options = {"crf": "10"}
                for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                    container.mux(packet)
                n += 1
            if stream is not None:
                for packet in stream.encode():
                    container.mux(packet)
        if n == 0:
            raise ValueError("no frames to write")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return n


def read_video(path: str | os.PathLike) -> Iterator[np.ndarray]:
    """The frames of a video file as RGB ``(H, W, 3)`` uint8 arrays.

    Raises:
        RseInputError: the file is missing or is not a readable video (at once), or it
            has no frames or is cut short (when the frames are read); one line naming
            the file.
    """
    import av

    path = Path(path)
    if not path.is_file():
        raise RseInputError(f"{path}: video file not found")
    try:
        container = av.open(str(path))
    except av.FFmpegError as e:
        raise RseInputError(f"{path}: not a readable video ({type(e).__name__})") from e
    if not container.streams.video:
        container.close()
        raise RseInputError(f"{path}: has no video stream")
    return _frames(container, path)


def _frames(container, path: Path) -> Iterator[np.ndarray]:
    import av

    with container:
        n = 0
        try:
            for frame in container.decode(video=0):
                n += 1
                yield frame.to_ndarray(format="rgb24")
        except av.FFmpegError as e:
            raise RseInputError(f"{path}: video truncated or corrupt after {n} frames") from e
        if n == 0:
            raise RseInputError(f"{path}: the video has no frames")


def demos_from_videos(
    paths: Sequence[str | os.PathLike],
    frame_skip: int,
    stack: int = 4,
    preprocess=None,
) -> Demos:
    """State-only demonstrations from gameplay videos, one episode per video.

    Every ``frame_skip``-th frame (the first included) is preprocessed (default: Mario's
    gray 42×42, :func:`rse.envs.mario.preprocess`); the states are the stacks of
    ``stack`` consecutive kept frames, oldest first, the first frame repeated at the
    start as the env does at reset, so state ``t`` shapes ``(stack, 42, 42)`` like the
    env's observation.
    """
    if frame_skip < 1:
        raise RseInputError(f"frame_skip must be at least 1, got {frame_skip}")
    if preprocess is None:
        from rse.envs.mario import preprocess
    episodes = []
    for path in paths:
        kept = [preprocess(f) for i, f in enumerate(read_video(path)) if i % frame_skip == 0]
        if len(kept) < 2:
            raise RseInputError(
                f"{path}: {len(kept)} frame(s) left after keeping every {frame_skip}th; "
                "at least 2 are needed"
            )
        episodes.append(history_windows(np.stack(kept), stack))
    source = str(paths[0]) if len(paths) == 1 else f"{len(paths)} videos"
    return Demos.from_trajectories(episodes, source=source)
