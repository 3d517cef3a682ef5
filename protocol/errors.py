"""Protocol errors, translated at the edge (h11 style).

``RemoteProtocolError``: a peer sent something we cannot accept (not msgpack, wrong
schema version, unknown kind, a field out of range, another team's message, a sender
that does not match the key).  The runtime counts it per key, logs key and sender, drops
the message and goes on.

``LocalProtocolError``: *we* tried to send something invalid; a bug on our side.
"""

from __future__ import annotations


class RemoteProtocolError(ValueError):
    """What a peer sent is invalid.  ``sender`` is who the key or payload names, if known."""

    def __init__(self, reason: str, *, key: str = "", sender: str = "?") -> None:
        super().__init__(reason)
        self.reason = reason
        self.key = key
        self.sender = sender

    def __str__(self) -> str:
        return f"{self.reason} (key={self.key or '?'}, sender={self.sender})"


class LocalProtocolError(RuntimeError):
    """We tried to publish something the protocol forbids."""
