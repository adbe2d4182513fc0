"""Replay command: `replay` — an HTML viewer and/or animation from a saved episode trace."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import check_out_file, number
from vlmsearch.cli.lazy import command_app
from vlmsearch.errors import VlmsearchError

commands = command_app()


#: Frame thinning options shared with `vlmsearch episode`.
STRIDE_HELP = "Draw every N-th step in the animation (default: fit --max-frames)."
MAX_FRAMES_HELP = "Most frames in the animation; long episodes are thinned to fit."
FPS_HELP = "Animation frames per second."


def check_outputs(html: Path | None, gif: Path | None, mp4: Path | None) -> None:
    """One-line errors for output paths with the wrong suffix, a folder or an unwritable
    place, and for --mp4 without PyAV (before any work is done)."""
    from vlmsearch.replay import HTML_SUFFIXES

    for path, suffixes, flag in (
        (html, HTML_SUFFIXES, "--html/--replay"),
        (gif, (".gif",), "--gif"),
        (mp4, (".mp4",), "--mp4"),
    ):
        check_out_file(path, flag, suffixes)
    if mp4 is not None:
        try:
            import av  # noqa: F401
        except ImportError:
            fail(
                "--mp4 needs the optional video extra: pip install 'vlmsearch[video]' "
                "(--gif works without it)"
            )


def write_outputs(
    replay: Any,
    *,
    html: Path | None,
    gif: Path | None,
    mp4: Path | None,
    stride: int | None,
    max_frames: int,
    fps: float,
    images: bool = True,
) -> list[Path]:
    """Write the requested replay files (query images re-rendered once); return their paths."""
    from vlmsearch.replay import query_images, write_animation, write_html

    rendered = query_images(replay) if images else None
    written = []
    if html is not None:
        written.append(write_html(replay, html, images=images, rendered=rendered))
    for path in (gif, mp4):
        if path is not None:
            written.append(
                write_animation(
                    replay, path, stride=stride, max_frames=max_frames, fps=fps, images=rendered
                )
            )
    return written


@commands.command("replay")
def replay(
    trace: Path = typer.Argument(..., help="Trace file (.jsonl) from --trace or --save-traces."),
    html: Path | None = typer.Option(None, help="Write the interactive replay page (.html)."),
    gif: Path | None = typer.Option(None, help="Write an animated GIF (.gif)."),
    mp4: Path | None = typer.Option(None, help="Write an MP4 video (.mp4; needs PyAV)."),
    frame_stride: int | None = typer.Option(None, "--frame-stride", min=1, help=STRIDE_HELP),
    stride: int | None = typer.Option(None, "--stride", min=1, hidden=True),  # the old spelling
    max_frames: int = typer.Option(150, min=2, max=2000, help=MAX_FRAMES_HELP),
    fps: float = typer.Option(5.0, callback=number(0.1, 60.0), help=FPS_HELP),
    images: bool = typer.Option(
        True, "--images/--no-images", help="Embed the re-rendered VLM images."
    ),
) -> None:
    """Replay a saved episode: an HTML page to step through, or an animation for slides."""
    from vlmsearch.replay import load_trace

    if html is None and gif is None and mp4 is None:
        fail("nothing to write: give --html FILE, --gif FILE and/or --mp4 FILE")
    if frame_stride is not None and stride is not None and frame_stride != stride:
        fail("give the stride once, with --frame-stride")
    check_outputs(html, gif, mp4)
    from vlmsearch.replay.team_checks import is_team_trace

    if is_team_trace(trace):  # a team episode (docs/team.md)
        from vlmsearch.cli.team import replay_team

        replay_team(trace, html, gif, mp4, fps)
        return
    try:
        rep = load_trace(trace)
    except (ValueError, RecursionError) as exc:  # a hostile file: huge integers, deep nesting
        if isinstance(exc, VlmsearchError):
            raise
        fail(f"{trace}: not a readable trace ({type(exc).__name__})")
    for path in write_outputs(
        rep,
        html=html,
        gif=gif,
        mp4=mp4,
        stride=frame_stride if frame_stride is not None else stride,
        max_frames=max_frames,
        fps=fps,
        images=images,
    ):
        typer.echo(f"wrote {path}")
