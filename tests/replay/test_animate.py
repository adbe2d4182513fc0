"""GIF (and optional MP4) animation: frame selection, frame count, bad paths."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from PIL import Image

from vlmsearch.episode import EpisodeResult
from vlmsearch.replay import ReplayError, frame_steps, replay_from_result, write_animation

HAS_AV = importlib.util.find_spec("av") is not None


@pytest.mark.parametrize(
    ("n", "stride", "max_frames", "expected"),
    [
        (1, None, 150, [0]),
        (5, None, 150, [0, 1, 2, 3, 4]),
        (10, 4, 150, [0, 4, 8, 9]),
        (10, 3, 150, [0, 3, 6, 9]),
        (401, None, 150, [*range(0, 401, 3), 400]),
        (100, 1, 10, list(range(0, 100, 11))),
        (101, 1, 10, [*range(0, 101, 12), 100]),
    ],
)
def test_frame_steps(n: int, stride: int | None, max_frames: int, expected: list[int]) -> None:
    steps = frame_steps(n, stride=stride, max_frames=max_frames)
    assert steps == expected
    assert len(steps) <= max_frames and steps[-1] == n - 1


def test_frame_steps_errors() -> None:
    for kwargs in ({"stride": 0}, {"max_frames": 1}):
        with pytest.raises(ReplayError):
            frame_steps(10, **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ReplayError):
        frame_steps(0)


def test_gif_has_the_selected_frames(episode: EpisodeResult, tmp_path: Path) -> None:
    rep = replay_from_result(episode)
    out = write_animation(rep, tmp_path / "a.gif", stride=10, fps=4)
    expected = frame_steps(len(rep.steps), stride=10)
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == (960, 540)
        assert gif.n_frames == len(expected)
        durations = []
        for i in range(gif.n_frames):
            gif.seek(i)
            durations.append(gif.info["duration"])
    assert durations[0] == 250 and durations[-1] == 2000  # the last frame is held
    assert not list(tmp_path.glob("*.tmp*"))


def test_bad_animation_arguments(episode: EpisodeResult, tmp_path: Path) -> None:
    rep = replay_from_result(episode)
    with pytest.raises(ReplayError, match=r"\.gif or \.mp4"):
        write_animation(rep, tmp_path / "a.avi")
    with pytest.raises(ReplayError, match="fps"):
        write_animation(rep, tmp_path / "a.gif", fps=0)


def test_mp4_without_pyav_is_a_clear_error(
    episode: EpisodeResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "av", None)  # makes `import av` raise ImportError
    with pytest.raises(ReplayError, match=r"PyAV.*vlmsearch\[video\]"):
        write_animation(replay_from_result(episode), tmp_path / "a.mp4", stride=20)
    assert not (tmp_path / "a.mp4").exists()


@pytest.mark.skipif(not HAS_AV, reason="MP4 needs the optional PyAV package (the video extra)")
def test_mp4_with_pyav(episode: EpisodeResult, tmp_path: Path) -> None:
    out = write_animation(replay_from_result(episode), tmp_path / "a.mp4", stride=10)
    assert out.stat().st_size > 1000
