"""``fcoord replay RUN --out run.gif|run.mp4``: a recording (``RUN/run.mcap``) as a video.

Frame ``k`` of ``N`` shows the run at sim time ``t_k = t_0 + k (t_end - t_0) / (N - 1)``
(``t_0``, ``t_end``: the first and last log times of the recording): the manager's last map
at or before ``t_k`` (unknown grey, free white, occupied black, bog brown), each robot's trail
up to ``t_k`` in its colour with a dot where it is, and each failure the manager has detected
by ``t_k`` as a red cross where the robot was at the detection, labelled with the robot, the
kind (CF, PF, PP) and the sim time.  Drawn with matplotlib, in worldsim's frame (``y`` down,
as ``RUN/map.png``).  A GIF is written with Pillow; an MP4 needs ``ffmpeg`` on the PATH.
"""

from __future__ import annotations

import shutil
from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from deploy.viz.publish import TOPIC_EVENTS, TOPIC_MAP
from deploy.viz.record import RecordedMap, RecordingError, decode_map, iter_messages, read_summary
from deploy.viz.scene import PALETTE

SUFFIXES = (".gif", ".mp4")
FAILURES = ("failure_detected", "manager_failed")


class ReplayError(ValueError):
    """The replay cannot be made; the message says why and what to do."""


@dataclass(frozen=True, slots=True)
class ReplayOptions:
    """``frames`` (>= 1) evenly spaced in sim time, played at ``fps`` frames per wall second;
    ``size_px``: the side of the square picture."""

    out: Path
    fps: int = 12
    frames: int = 120
    size_px: int = 640

    def __post_init__(self) -> None:
        if self.out.suffix.lower() not in SUFFIXES:
            raise ReplayError(f"--out must end in .gif or .mp4, got {self.out}")
        if not 1 <= self.fps <= 120:
            raise ReplayError(f"--fps must be 1..120 frames per second, got {self.fps}")
        if self.frames < 1:
            raise ReplayError(f"--frames must be >= 1, got {self.frames}")
        if not 64 <= self.size_px <= 4096:
            raise ReplayError(f"--size must be 64..4096 pixels, got {self.size_px}")


@dataclass(frozen=True, slots=True)
class Failure:
    sim_time: float
    robot: str
    kind: str  # CF, PF, PP (or "manager")


@dataclass(slots=True)
class Timeline:
    """What a replay draws, read once from the recording (worldsim's frame, sim seconds)."""

    start_s: float
    end_s: float
    height_m: float
    width_m: float
    maps: list[RecordedMap] = field(default_factory=list)
    poses: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)  # rows (t, x, y)
    failures: list[Failure] = field(default_factory=list)
    scenario: str = ""

    def map_at(self, t: float) -> RecordedMap | None:
        i = bisect_right([m.sim_time for m in self.maps], t) - 1
        return self.maps[i] if i >= 0 else None


def parse_failure(robot: str, text: str, sim_time: float) -> Failure | None:
    """A failure from an ``/events`` Log line (``"<event> <cause>[: detail]"``), else None."""
    head = text.split(":", 1)[0].split()
    if not head or head[0] not in FAILURES:
        return None
    kind = head[1] if len(head) > 1 and head[0] == "failure_detected" else "manager"
    return Failure(sim_time, robot, kind)


def load_timeline(path: Path) -> Timeline:
    """Read maps, poses and failures of a recording; raises :class:`RecordingError`."""
    summary = read_summary(path)
    meta = summary.metadata
    poses: dict[str, list[tuple[float, float, float]]] = {}
    maps: list[RecordedMap] = []
    failures: list[Failure] = []
    topics = [TOPIC_MAP, TOPIC_EVENTS, *(t for t in summary.schemas if t.endswith("/pose"))]
    height = _float(meta.get("rows"), 0.0) * _float(meta.get("resolution"), 0.0)
    width = _float(meta.get("cols"), 0.0) * _float(meta.get("resolution"), 0.0)
    raw: list[tuple[str, float, float, float]] = []
    for topic, ns, msg in iter_messages(path, topics):
        t = ns / 1e9
        if topic == TOPIC_MAP:
            maps.append(decode_map(ns, msg))
        elif topic == TOPIC_EVENTS:
            f = parse_failure(msg.name, msg.message, t)
            if f is not None:
                failures.append(f)
        else:
            robot = topic.split("/")[2]
            raw.append((robot, t, msg.pose.position.x, msg.pose.position.y))
    if maps:
        rows, cols = maps[-1].states.shape
        height, width = rows * maps[-1].resolution, cols * maps[-1].resolution
    if not height > 0:
        raise RecordingError(f"{path}: neither a map nor the world's size in its metadata")
    for robot, t, x, y in raw:  # map frame (y up) → worldsim (y down)
        poses.setdefault(robot, []).append((t, x, height - y))
    return Timeline(
        start_s=summary.start_s,
        end_s=summary.end_s,
        height_m=height,
        width_m=width,
        maps=maps,
        poses={r: np.array(sorted(p)) for r, p in sorted(poses.items())},
        failures=sorted(failures, key=lambda f: f.sim_time),
        scenario=meta.get("scenario", ""),
    )


def _float(text: str | None, default: float) -> float:
    try:
        return float(text) if text is not None else default
    except ValueError:
        return default


def frame_times(tl: Timeline, frames: int) -> list[float]:
    if frames == 1:
        return [tl.end_s]
    span = tl.end_s - tl.start_s
    return [tl.start_s + span * k / (frames - 1) for k in range(frames)]


def map_rgb(m: RecordedMap | None, shape: tuple[int, int]) -> npt.NDArray[np.float64]:
    rgb = np.full((*shape, 3), 0.78)  # unknown: grey (as RUN/map.png)
    if m is None or m.states.shape != shape:
        return rgb
    rgb[m.states == 0] = 1.0
    rgb[m.states == 100] = 0.1
    rgb[m.bog & (m.states == 0)] = (0.85, 0.75, 0.55)
    return rgb


def ffmpeg_path() -> str | None:
    """The ffmpeg to write MP4 with: the one on the PATH, else the static build that the
    ``imageio-ffmpeg`` dependency ships (so ``--out run.mp4`` works with no system ffmpeg)."""
    found = shutil.which("ffmpeg")
    if found is not None:
        return found
    try:
        import imageio_ffmpeg

        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError):  # not installed, or its binary is missing
        return None


def writer_for(out: Path, fps: int) -> Any:
    """The matplotlib movie writer for ``out``'s suffix (ffmpeg for .mp4, Pillow for .gif)."""
    import matplotlib
    from matplotlib import animation

    if out.suffix.lower() == ".mp4":
        ffmpeg = ffmpeg_path()
        if ffmpeg is None:
            raise ReplayError(
                f"writing {out.name} needs ffmpeg: there is none on the PATH and the "
                f"imageio-ffmpeg package is not installed; install either, or write a GIF "
                f"instead: --out {out.with_suffix('.gif')}"
            )
        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
        return animation.FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    return animation.PillowWriter(fps=fps)


def render(tl: Timeline, options: ReplayOptions) -> int:
    """Write the video; return the number of frames written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    writer = writer_for(options.out, options.fps)
    times = frame_times(tl, options.frames)
    shape = tl.maps[-1].states.shape if tl.maps else (1, 1)
    dpi = 100
    fig, ax = plt.subplots(figsize=(options.size_px / dpi, options.size_px / dpi), dpi=dpi)
    ext = (0.0, tl.width_m, tl.height_m, 0.0)
    image = ax.imshow(map_rgb(None, shape), extent=ext, interpolation="nearest")
    ax.set_xlim(0, tl.width_m)
    ax.set_ylim(tl.height_m, 0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    trails, dots = {}, {}
    for i, robot in enumerate(tl.poses):
        c = PALETTE[i % len(PALETTE)]
        (trails[robot],) = ax.plot([], [], lw=0.9, color=c, label=robot)
        (dots[robot],) = ax.plot([], [], "o", ms=4, color=c)
    if tl.poses:
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    crosses: list[Any] = []
    fig.tight_layout()
    options.out.parent.mkdir(parents=True, exist_ok=True)
    written = 0
    with writer.saving(fig, str(options.out), dpi):
        for t in times:
            m = tl.map_at(t)
            image.set_data(map_rgb(m, shape))
            for robot, p in tl.poses.items():
                n = int(np.searchsorted(p[:, 0], t, side="right"))
                trails[robot].set_data(p[:n, 1], p[:n, 2])
                dots[robot].set_data(p[n - 1 : n, 1], p[n - 1 : n, 2])
            for artist in crosses:
                artist.remove()
            crosses = []
            for f in (f for f in tl.failures if f.sim_time <= t):
                at = _where(tl, f.robot, f.sim_time)
                if at is None:
                    continue
                crosses += ax.plot(*at, "x", ms=10, mew=2, color="red")
                crosses.append(ax.annotate(f"{f.robot} {f.kind} {f.sim_time:.0f} s", at,
                                           color="red", fontsize=8, xytext=(4, 4),
                                           textcoords="offset points"))  # fmt: skip
            known = "" if m is None else f", map {100 * float(np.mean(m.states != -1)):.1f} % known"
            ax.set_title(f"{tl.scenario} sim {t:7.1f} s{known}", fontsize=10)
            writer.grab_frame()
            written += 1
    plt.close(fig)
    return written


def _where(tl: Timeline, robot: str, t: float) -> tuple[float, float] | None:
    p = tl.poses.get(robot)
    if p is None or not len(p):
        return None
    k = int(np.clip(np.searchsorted(p[:, 0], t, side="right") - 1, 0, len(p) - 1))
    return float(p[k, 1]), float(p[k, 2])


def replay(recording: Path, options: ReplayOptions) -> int:
    """Render ``recording`` to ``options.out``; return the frames written."""
    writer_for(options.out, options.fps)  # fail before reading when ffmpeg is missing
    return render(load_timeline(recording), options)
