"""Gameplay video in and out (§4.4 learns from videos), and the Mario expert behind the
reproduction's videos."""

from __future__ import annotations

import numpy as np
import pytest

from rse.errors import RseInputError
from rse.video import demos_from_videos, read_video, write_video


def _frames(n=24):
    out = []
    for i in range(n):
        f = np.zeros((240, 256, 3), np.uint8)
        f[:, : 10 * (i + 1)] = 200  # a bar that grows frame by frame
        out.append(f)
    return out


def test_write_then_read_round_trip(tmp_path):
    frames = _frames()
    assert write_video(frames, tmp_path / "v.mp4") == len(frames)
    back = list(read_video(tmp_path / "v.mp4"))
    assert len(back) == len(frames) and back[0].shape == (240, 256, 3)
    assert max(np.abs(b.astype(int) - f).mean() for b, f in zip(back, frames)) < 2
    assert not list(tmp_path.glob(".*tmp*"))  # nothing half-written left


def test_two_writers_of_one_path_do_not_share_a_temporary_file(tmp_path):
    """Two runs started together on a fresh clone both re-record the expert's videos;
    one writer finishing inside the other must leave both whole (a shared temporary
    name made the outer writer's rename fail)."""
    path = tmp_path / "v.mp4"

    def frames_with_a_second_writer():
        frames = _frames(24) * 4
        yield from frames[:-1]
        assert list(tmp_path.glob(".*tmp*"))  # the first writer's file is on disk
        assert write_video(_frames(12), path) == 12  # the second writer, done mid-way
        yield frames[-1]

    assert write_video(frames_with_a_second_writer(), path) == 96
    assert len(list(read_video(path))) == 96  # the last rename wins, whole
    assert not list(tmp_path.glob(".*tmp*"))


def test_demos_from_video_subsample_and_stack(tmp_path):
    write_video(_frames(24), tmp_path / "v.mp4")
    demos = demos_from_videos([tmp_path / "v.mp4"], frame_skip=6)
    assert demos.state_shape == (4, 42, 42) and demos.states[0].dtype == np.uint8
    states = demos.states[0]
    assert len(states) == 4  # frames 0, 6, 12, 18
    np.testing.assert_array_equal(states[0][0], states[0][3])  # s_0 padded with itself
    np.testing.assert_array_equal(states[1][:3], states[0][1:])  # a sliding window
    assert (states[-1][-1] > 100).mean() > (states[0][-1] > 100).mean()  # the bar grew


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "not found"), (b"", "not a readable video"), (b"garbage" * 100, "not a readable")],
)
def test_reader_rejects_missing_empty_and_garbage_files(tmp_path, content, message):
    path = tmp_path / "bad.mp4"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(RseInputError, match=message) as e:
        list(read_video(path))
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_too_short_after_subsampling_is_an_error(tmp_path):
    write_video(_frames(3), tmp_path / "v.mp4")
    with pytest.raises(RseInputError, match="at least 2"):
        demos_from_videos([tmp_path / "v.mp4"], frame_skip=36)
    with pytest.raises(RseInputError, match="frame_skip"):
        demos_from_videos([tmp_path / "v.mp4"], frame_skip=0)


@pytest.mark.slow
def test_mario_runner_clears_1_1_on_video(tmp_path):
    from rse.scripted_experts import MarioRunner, play_mario

    info = play_mario(MarioRunner(seed=0), str(tmp_path / "run.mp4"))
    assert info["flag_get"] and info["x_pos"] > 3100
    demos = demos_from_videos([tmp_path / "run.mp4"], frame_skip=36)
    assert demos.n_transitions == info["frames"] // 36  # every 36th of frames + 1
