"""Protocol errors, translated at the edge (h11 style).

``RemoteProtocolError``: a peer sent something we cannot accept (not msgpack, wrong
schema version, unknown kind, a field out of range, another team's message, a sender
that does not match the key).  The runtime counts it per key, logs key and sender, drops
the message and goes on.

``LocalProtocolError``: *we* tried to send something invalid; a bug on our side.
"""

from __future__ import annotations

#: Why a message was refused, as counted per agent (``fcoord status --json``).
REJECT_CODES = (
    "oversize",  # more than MAX_PAYLOAD_BYTES
    "not_msgpack",  # not a msgpack document
    "not_map",  # msgpack, but not a map
    "schema_version",  # another wire schema version
    "other_team",  # another team's message
    "invalid",  # unknown kind or a field of the wrong type or out of range
    "sender_mismatch",  # the payload's sender is not the robot the key names
    "wrong_kind",  # a valid message of a kind this key does not carry
    "replayed",  # a sequence number already seen (a replay or a stale copy)
    "not_participant",  # from a robot the world does not run
    "bad_signature",  # from a signer, but unsigned or with a signature that does not verify
    "refused",  # a handler refused it for another reason (its message says which)
)


class RemoteProtocolError(ValueError):
    """What a peer sent is invalid.  ``sender`` is who the key or payload names, if known;
    ``code`` one of :data:`REJECT_CODES`."""

    def __init__(
        self, reason: str, *, key: str = "", sender: str = "?", code: str = "refused"
    ) -> None:
        super().__init__(reason)
        if code not in REJECT_CODES:
            raise ValueError(f"unknown reject code {code!r}")
        self.reason = reason
        self.key = key
        self.sender = sender
        self.code = code

    def __str__(self) -> str:
        return f"{self.reason} (key={self.key or '?'}, sender={self.sender})"


class LocalProtocolError(RuntimeError):
    """We tried to publish something the protocol forbids."""
