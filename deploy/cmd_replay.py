"""``fcoord replay RUN [--out run.gif|run.mp4] [--fps N] [--frames N] [--size PX]``: a
recorded run (``RUN/run.mcap``) rendered as a video (see :mod:`deploy.viz.replay`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deploy.argtypes import CliError, positive


def register(sub: Any, bench_sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="render a recorded run (RUN/run.mcap) as a GIF or MP4 video",
        description="Render the recording of a run (RUN/run.mcap, written by every run unless "
        "--no-record) with matplotlib: the manager's map as it grew, each robot's trail and "
        "position, and a red cross for every failure the manager detected, at the robot's "
        "place and from the moment it was detected.  FRAMES frames evenly spaced in sim time "
        "from the recording's first to its last message.  .gif is written with Pillow; .mp4 "
        "with ffmpeg (the one on the PATH, else the static build of imageio-ffmpeg).",
    )
    p.add_argument("run", type=Path, metavar="RUN", help="a run directory or a .mcap file")
    p.add_argument("--out", type=Path, metavar="FILE",
                   help="the video: .gif or .mp4 (default: RUN/run.gif)")  # fmt: skip
    p.add_argument("--fps", type=positive(int), default=12,
                   help="frames per second of the video (default 12)")  # fmt: skip
    p.add_argument("--frames", type=positive(int), default=120,
                   help="frames in all, evenly spaced in sim time (default 120)")  # fmt: skip
    p.add_argument("--size", type=positive(int), default=640, metavar="PX",
                   help="side of the square picture in pixels (default 640)")  # fmt: skip
    p.set_defaults(func=cmd_replay)


def recording_of(run: Path) -> Path:
    """``run`` itself if it is a file, else ``run/run.mcap``; a :class:`CliError` if absent."""
    if run.is_file():
        return run
    path = run / "run.mcap"
    if not run.is_dir():
        raise CliError(f"no such run directory or recording: {run}")
    if not path.is_file():
        raise CliError(f"{run} has no recording (run.mcap): was it run with --no-record?")
    return path


def cmd_replay(args: argparse.Namespace) -> int:
    from deploy.viz.record import RecordingError
    from deploy.viz.replay import ReplayError, ReplayOptions, replay

    recording = recording_of(args.run)
    out = args.out or (recording.parent / "run.gif")
    try:
        options = ReplayOptions(out=out, fps=args.fps, frames=args.frames, size_px=args.size)
        n = replay(recording, options)
    except (ReplayError, RecordingError) as exc:
        raise CliError(str(exc)) from None
    print(f"wrote {out}: {n} frames, {n / args.fps:.1f} s at {args.fps} fps, "
          f"{args.size}×{args.size} px, {out.stat().st_size / 1024:.0f} KiB")  # fmt: skip
    return 0
