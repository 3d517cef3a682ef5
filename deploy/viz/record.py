"""``RUN/run.mcap``: a run recorded on the channels of :mod:`deploy.viz.publish`, and read back.

The recording is an MCAP file (the log format of ROS 2 bags and Foxglove) written by
``foxglove-sdk`` with zstd chunks; every message is protobuf of a Foxglove well-known schema
(the ``/team`` status is JSON), and its log time is the sim time it describes, in
nanoseconds.  A metadata record named ``fcoord`` holds the world's geometry and start
(``rows``, ``cols``, ``resolution``, ``start_x``, ``start_y``, ``start_radius`` in metres,
worldsim's frame) and the run's ``scenario``, ``seed`` and ``team``.  Open it in Foxglove
(File → Open local file) or read it with :func:`read_summary`, :func:`iter_messages`,
:func:`maps`, :func:`final_map` and :func:`recorded_world` (a world made of the final map:
its known free cells are free, unknown and occupied cells blocked).

A run that ends abruptly (SIGKILL) leaves a file without its summary; the readers then scan
it from the start and stop at the last whole chunk (the session flushes one every
``deploy.viz.session.FLUSH_S`` wall seconds, so at most that much is lost).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
import numpy.typing as npt
from foxglove import Context
from mcap.exceptions import McapError
from mcap.reader import SeekingReader, make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from deploy.viz.publish import TOPIC_MAP, TeamChannels
from deploy.viz.scene import grid_values
from worldsim.world import World, make_world

METADATA = "fcoord"


class RecordingError(ValueError):
    """A recording is missing, unreadable or lacks what was asked of it; the message says
    which file and what."""


class Recorder:
    """An MCAP sink: ``rec = Recorder(path, metadata)``; log on ``rec.channels``; ``close()``."""

    def __init__(self, path: Path, metadata: dict[str, str]) -> None:
        self.path = path
        self.context = Context()
        self.writer: foxglove.MCAPWriter | None
        try:
            self.writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.context)
        except Exception as exc:  # the SDK raises its own error types for I/O
            raise RecordingError(f"cannot write {path}: {exc}") from exc
        self.writer.write_metadata(METADATA, metadata)
        self.channels = TeamChannels(self.context)

    def flush(self) -> None:
        """End the current chunk and write it out: a hard exit keeps what came before."""
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        """Finish the file (summary and index); idempotent."""
        if self.writer is not None:
            writer, self.writer = self.writer, None
            writer.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- reading -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Summary:
    """What a recording holds: topic → schema name, topic → message count, the sim-time
    span (seconds) and the ``fcoord`` metadata; ``complete`` is False for a file cut short
    (counted by a scan instead of its summary)."""

    path: Path
    schemas: dict[str, str]
    counts: dict[str, int]
    start_s: float
    end_s: float
    metadata: dict[str, str]
    complete: bool

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


def _open(path: Path) -> Any:
    if not path.is_file():
        raise RecordingError(f"no such recording: {path}")
    return path.open("rb")


def read_summary(path: Path) -> Summary:
    """The channels, schemas, counts, span and metadata of ``path`` (see :class:`Summary`)."""
    with _open(path) as f:
        summary, meta = None, {}
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except McapError:  # no summary at the end (cut short): scanned below
            summary = None
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            schemas = {c.topic: summary.schemas[c.schema_id].name if c.schema_id else ""
                       for c in summary.channels.values()}  # fmt: skip
            counts = {summary.channels[cid].topic: n
                      for cid, n in stats.channel_message_counts.items()}  # fmt: skip
            for topic in schemas:
                counts.setdefault(topic, 0)
            return Summary(path, schemas, counts, stats.message_start_time / 1e9,
                           stats.message_end_time / 1e9, meta.get(METADATA, {}), True)  # fmt: skip
    # Cut short: count what a scan finds.
    if not _is_mcap(path):
        raise RecordingError(f"{path}: not an MCAP file")
    schemas, counts, times = {}, {}, []
    for schema, channel, message in _scan(path):
        schemas[channel.topic] = schema.name if schema is not None else ""
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        times.append(message.log_time)
    meta = _scan_metadata(path)
    return Summary(path, schemas, counts, min(times, default=0) / 1e9,
                   max(times, default=0) / 1e9, meta.get(METADATA, {}), False)  # fmt: skip


def _is_mcap(path: Path) -> bool:
    with _open(path) as f:
        return bool(f.read(8) == b"\x89MCAP0\r\n")


def _records(path: Path) -> Iterator[Any]:
    """The records of a file without a usable summary (chunks opened), up to its cut."""
    with _open(path) as f:
        it = iter(StreamReader(f).records)
        while True:
            try:
                yield next(it)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError):  # the cut: an unfinished record
                return


def _scan(path: Path) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """(schema, channel, message) of a file without a usable summary, in file order."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for r in _records(path):
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, Message) and r.channel_id in channels:
            ch = channels[r.channel_id]
            yield schemas.get(ch.schema_id), ch, r


def _scan_metadata(path: Path) -> dict[str, dict[str, str]]:
    return {r.name: dict(r.metadata) for r in _records(path) if isinstance(r, Metadata)}


def iter_messages(
    path: Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log time ns, decoded message)`` in log-time order (protobuf messages as
    protobuf objects, JSON as bytes)."""
    wanted = None if topics is None else set(topics)
    factory = DecoderFactory()
    decoders: dict[int, Callable[[bytes], Any]] = {}

    def decode(schema: Any, channel: Any, data: bytes) -> Any:
        # The protobuf factory has no decoder for JSON channels; those stay bytes (mcap's
        # own iter_decoded_messages raises DecoderNotFoundError for them instead).
        fn = decoders.get(channel.id)
        if fn is None:
            fn = factory.decoder_for(channel.message_encoding, schema) or bytes
            decoders[channel.id] = fn
        return fn(data)

    with _open(path) as f:
        reader = SeekingReader(f, decoder_factories=[factory])
        try:
            summary = reader.get_summary()
        except McapError:  # no summary at the end (cut short): scanned below
            summary = None
        if summary is not None:
            try:
                for schema, channel, message in reader.iter_messages(
                    topics=list(wanted) if wanted is not None else None, log_time_order=True
                ):
                    yield channel.topic, message.log_time, decode(schema, channel, message.data)
            except McapError as exc:
                raise RecordingError(f"{path}: {exc}") from exc
            return
    if not _is_mcap(path):
        raise RecordingError(f"{path}: not an MCAP file")
    found = [(m.log_time, i, s, c, m) for i, (s, c, m) in enumerate(_scan(path))
             if wanted is None or c.topic in wanted]  # fmt: skip
    for _, _, schema, channel, message in sorted(found, key=lambda x: x[:2]):
        yield channel.topic, message.log_time, decode(schema, channel, message.data)


@dataclass(frozen=True, slots=True)
class RecordedMap:
    """One ``/map`` message back in worldsim's layout: ``states[row, col]`` (-1/0/100),
    ``bog[row, col]``, ``resolution`` metres per cell, at ``sim_time`` seconds."""

    sim_time: float
    states: npt.NDArray[np.int8]
    bog: npt.NDArray[np.bool_]
    resolution: float


def decode_map(log_time: int, grid: Any) -> RecordedMap:
    """A decoded ``foxglove.Grid`` of :func:`deploy.viz.scene.grid_message` → RecordedMap."""
    offsets = {f.name: f.offset for f in grid.fields}
    if "occupancy" not in offsets:
        raise RecordingError("the map grid has no 'occupancy' field")
    args = (bytes(grid.data), grid.column_count, grid.row_stride, grid.cell_stride)
    states = grid_values(*args, offsets["occupancy"])
    bog = (grid_values(*args, offsets["bog"]) != 0 if "bog" in offsets
           else np.zeros(states.shape, dtype=np.bool_))  # fmt: skip
    return RecordedMap(log_time / 1e9, states, bog, float(grid.cell_size.x))


def maps(path: Path) -> Iterator[RecordedMap]:
    """Every map of the recording, in sim-time order."""
    for _, t, grid in iter_messages(path, [TOPIC_MAP]):
        yield decode_map(t, grid)


def final_map(path: Path) -> RecordedMap:
    """The last map of the recording (the manager's final one when the run finished)."""
    last = None
    for m in maps(path):
        last = m
    if last is None:
        raise RecordingError(f"{path}: the recording holds no map ({TOPIC_MAP})")
    return last


def recorded_world(path: Path) -> World:
    """A world of the recording's final map: known free cells free (bog where the map's bog
    field says so), unknown and occupied cells blocked; the start from the metadata."""
    m = final_map(path)
    meta = read_summary(path).metadata
    start: tuple[float, float] | None = None
    radius = 1.0
    try:
        if "start_x" in meta and "start_y" in meta:
            start = (float(meta["start_x"]), float(meta["start_y"]))
        radius = float(meta.get("start_radius", 1.0))
    except ValueError as exc:
        raise RecordingError(f"{path}: bad start in its metadata: {exc}") from exc
    if start is not None and not all(math.isfinite(v) for v in start):
        start = None
    if not (m.states == 0).any():
        raise RecordingError(f"{path}: the final map has no known free cell")
    return make_world(m.states != 0, m.bog, m.resolution, start=start, start_radius_m=radius)
