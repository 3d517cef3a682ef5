"""The run, live, over the Foxglove WebSocket protocol (``foxglove-sdk``'s server).

Open Foxglove (app.foxglove.dev or the desktop app) → *Open connection* → *Foxglove
WebSocket* → ``ws://127.0.0.1:PORT``.  The server speaks subprotocol ``foxglove.sdk.v1``,
advertises the channels of :mod:`deploy.viz.publish` as they appear and sends each client
only what is logged after it subscribed — except the map and the local worlds: a client
subscribing to ``/map`` or ``/local_worlds`` gets the last one at once (they change only every
few sim seconds).  Log times are sim time.
"""

from __future__ import annotations

import foxglove
from foxglove import Context
from foxglove.websocket import ChannelView, Client, ServerListener

from deploy.viz.publish import TOPIC_MAP, TOPIC_WORLDS, Publisher, TeamChannels


class LiveError(ValueError):
    """The live server could not start; the message says where and why."""


class _Listener(ServerListener):
    def __init__(self, live: LiveServer) -> None:
        self.live = live

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        if channel.topic == TOPIC_MAP:  # (called on the SDK's thread; logging is thread-safe)
            self.live.publisher.resend_map(self.live.channels)
        elif channel.topic == TOPIC_WORLDS:
            self.live.publisher.resend_worlds(self.live.channels)


class LiveServer:
    """A Foxglove WebSocket server fed by ``publisher`` (added to its sinks)."""

    def __init__(self, publisher: Publisher, port: int = 8765, host: str = "127.0.0.1",
                 name: str = "fcoord") -> None:  # fmt: skip
        if not 0 <= port <= 65535:
            raise LiveError(f"--foxglove port must be 0..65535, got {port}")
        self.publisher = publisher
        self.context = Context()
        self.channels = TeamChannels(self.context)
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self.context,
                server_listener=_Listener(self),
            )  # fmt: skip
        except Exception as exc:  # the SDK raises its own error type for a busy port
            raise LiveError(f"cannot serve Foxglove on {host}:{port}: {exc}") from exc
        self.host = host
        publisher.sinks.append(self.channels)

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def stop(self) -> None:
        """Stop serving (idempotent)."""
        if self.channels in self.publisher.sinks:
            self.publisher.sinks.remove(self.channels)
        self.server.stop()
