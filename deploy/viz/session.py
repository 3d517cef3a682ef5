"""Seeing a run while it runs: an :class:`deploy.observe.Observer` feeding a
:class:`deploy.viz.publish.Publisher` that logs on ``RUN/run.mcap`` (unless ``record`` is
off) and on a live Foxglove server (when a port is given).

``viz = RunViz(run_dir, options, geometry, metadata)``; ``viz.open_sinks()`` opens the
recording and the server (before the team starts, so that a busy port fails at once and a
viewer may connect early); ``await viz.attach()`` attaches to the deployment in ``run_dir``
(its ``agents.json`` and operator credentials) once it is up; ``await viz.finish()`` waits,
boundedly, for the manager's final map; ``await viz.close()`` closes the observer,
finishes the recording and stops the server.  ``async with RunViz(...)`` does all but
``finish``.  The observer only
listens (and asks for the health table), so the run is the same with or without it.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from deploy.observe import Observer
from deploy.viz.foxglove_live import LiveServer
from deploy.viz.publish import Geometry, Publisher
from deploy.viz.record import Recorder
from protocol.messages import Event

RECORDING = "run.mcap"
FLUSH_S = 10.0  # wall seconds between two flushes of the recording (what a SIGKILL may lose)


@dataclass(frozen=True, slots=True)
class VizOptions:
    """``record``: write ``RUN/run.mcap``; ``foxglove``: serve live on this port (0: any free
    port; ``None``: no server) at ``host``."""

    record: bool = True
    foxglove: int | None = None
    host: str = "127.0.0.1"

    @property
    def active(self) -> bool:
        return self.record or self.foxglove is not None


class RunViz:
    def __init__(
        self,
        run_dir: Path,
        options: VizOptions,
        geometry: Geometry | None = None,
        metadata: dict[str, str] | None = None,
        bog: npt.NDArray[np.bool_] | None = None,
        announce: bool = True,
    ) -> None:
        self.run_dir = run_dir
        self.options = options
        self.publisher = Publisher(geometry, bog=bog)
        self.metadata = dict(metadata or {})
        self.recorder: Recorder | None = None
        self.recording = run_dir / RECORDING if options.record else None
        self.live: LiveServer | None = None
        self.observer: Observer | None = None
        self._flusher: asyncio.Task[None] | None = None
        self.announce = announce

    async def __aenter__(self) -> RunViz:
        try:
            await self.start()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def start(self) -> None:
        self.open_sinks()
        await self.attach()

    def open_sinks(self) -> None:
        opts = self.options
        if self.recorder is not None or self.live is not None:
            return
        if opts.foxglove is not None:  # (first: a busy port fails before anything is written)
            self.live = LiveServer(self.publisher, opts.foxglove, opts.host,
                                   name=f"fcoord {self.metadata.get('scenario', '')}".strip())
            if self.announce:
                print(f"Foxglove: {self.live.url}  (Foxglove → Open connection → Foxglove "
                      "WebSocket)", flush=True)  # fmt: skip
        if self.recording is not None:
            self.recorder = Recorder(self.recording, self.metadata)
            self.publisher.sinks.append(self.recorder.channels)

    async def attach(self) -> None:
        period = 0.5 if self.live is not None else 1.0
        self.observer = Observer.for_run(self.run_dir, health_period_s=period)
        self.observer.listeners.append(self.publisher)
        await self.observer.open()
        if self.recorder is not None:
            self._flusher = asyncio.create_task(self._flush_every(FLUSH_S), name="mcap-flush")

    async def _flush_every(self, period: float) -> None:
        while self.recorder is not None:
            await asyncio.sleep(period)
            if self.recorder is not None:
                self.recorder.flush()

    def seen_before(self, events: Iterable[Event]) -> None:
        """Publish events that came before the observer listened (the handover, the first
        roles), unless it has them."""
        if self.observer is None:
            return
        view = self.observer.view
        for e in events:
            if e not in view.events:
                view.events.append(e)
                self.publisher("event", view, e)

    async def finish(self, within: float = 3.0) -> bool:
        """Wait up to ``within`` wall seconds for the manager's final map; True if it came."""
        deadline = time.monotonic() + within
        while not self.publisher.final_map_seen and time.monotonic() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.05)
        return self.publisher.final_map_seen

    async def close(self) -> None:
        if self._flusher is not None:
            flusher, self._flusher = self._flusher, None
            flusher.cancel()
            await asyncio.gather(flusher, return_exceptions=True)
        if self.observer is not None:
            observer, self.observer = self.observer, None
            await observer.close()
        if self.live is not None:
            live, self.live = self.live, None
            live.stop()
        if self.recorder is not None:
            recorder, self.recorder = self.recorder, None
            recorder.close()
