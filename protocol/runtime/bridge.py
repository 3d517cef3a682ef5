"""The one place where Zenoh's threads meet asyncio.

A Zenoh callback runs on a Zenoh thread.  It does only this: copy what it needs out of
the sample (key, payload bytes, PUT/DELETE) and hand it to the event loop with
``loop.call_soon_threadsafe``.  It never blocks and never calls back into Zenoh.
Callbacks are ``Callback(f, indirect=False)`` so Zenoh starts no Python thread per
subscriber (DESIGN.md, measured facts).

The inbox is bounded.  Policy when full: drop the *oldest* item and count it — newer
pulses and reports supersede older ones, and nothing that must not be lost travels
without an acknowledgement in the protocol anyway.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from dataclasses import dataclass
from typing import Any

import zenoh


@dataclass(frozen=True, slots=True)
class Received:
    """One delivery: ``route`` names the subscription that got it."""

    route: int
    key: str
    payload: bytes
    present: bool = True  # False for a liveliness DELETE
    query: Any = None  # a zenoh.Query for queryable routes


class Inbox:
    """A bounded FIFO fed from Zenoh threads and read by one asyncio task."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int = 8192) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self._loop = loop
        self._items: deque[Received] = deque()
        self._maxsize = maxsize
        self._ready = asyncio.Event()
        self.dropped = 0

    def _offer(self, item: Received) -> None:  # runs on the event loop
        if len(self._items) >= self._maxsize:
            self._items.popleft()
            self.dropped += 1
        self._items.append(item)
        self._ready.set()

    def offer_threadsafe(self, item: Received) -> None:
        """Called from a Zenoh thread."""
        with contextlib.suppress(RuntimeError):  # the loop is closed: we are shutting down
            self._loop.call_soon_threadsafe(self._offer, item)

    def offer(self, item: Received) -> None:
        """Called on the loop (tests, in-process deliveries)."""
        self._offer(item)

    async def get(self) -> Received:
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        return self._items.popleft()

    def __len__(self) -> int:
        return len(self._items)

    # --- Zenoh callbacks ---------------------------------------------------------------
    def sample_callback(self, route: int) -> zenoh.handlers.Callback[Any]:
        def on_sample(sample: zenoh.Sample) -> None:
            self.offer_threadsafe(
                Received(
                    route=route,
                    key=str(sample.key_expr),
                    payload=sample.payload.to_bytes(),
                    present=sample.kind == zenoh.SampleKind.PUT,
                )
            )

        return zenoh.handlers.Callback(on_sample, indirect=False)

    def query_callback(self, route: int) -> zenoh.handlers.Callback[Any]:
        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            self.offer_threadsafe(
                Received(route=route, key=str(query.key_expr), payload=payload, query=query)
            )

        return zenoh.handlers.Callback(on_query, indirect=False)
