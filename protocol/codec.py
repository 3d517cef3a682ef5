"""The msgpack codec and the wire rules.

Wire rules
----------
* A payload is one msgpack map: ``{"v": SCHEMA_VERSION, "team": <team id>, "kind": …,
  "sender": …, <fields>}``.  Maps have string keys; no msgpack extension types.
* Units are SI: metres, seconds, metres per second, radians.  Grid cells are
  ``(row, col)`` integers, row 0 at the top of the map.
* Time: ``sim_time`` is simulated seconds since the world started (a float, owned by the
  world simulator); ``wall_time`` is UNIX seconds and appears only where wall time is the
  point (pulses are wall-clock heartbeats; events record both).
* Enums travel as lower-case strings (``"alive"``, ``"pulse-timeout"``).
* Tuples travel as msgpack arrays.
* A payload larger than :data:`MAX_PAYLOAD_BYTES` is rejected before it is unpacked.
* The ``sender`` field must be the publisher its key names (``fcoord/<team>/<sender>/…``);
  keys under ``manager/``, ``operator/``, ``base/`` and ``world/`` carry senders of
  those roles.

Decoding anything else raises :class:`~protocol.errors.RemoteProtocolError`.
"""

from __future__ import annotations

from typing import Any

import msgpack
from pydantic import ValidationError

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.messages import MESSAGE_ADAPTER, SCHEMA_VERSION, Message

MAX_PAYLOAD_BYTES = 4 * 1024 * 1024


def encode(message: Message, team: str) -> bytes:
    """Serialise ``message`` for ``team``; raises :class:`LocalProtocolError` if it can't."""
    body: dict[str, Any] = message.model_dump(mode="python")
    body["v"] = SCHEMA_VERSION
    body["team"] = team
    try:
        data: bytes = msgpack.packb(body, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise LocalProtocolError(f"cannot encode {message.kind}: {exc}") from exc
    if len(data) > MAX_PAYLOAD_BYTES:
        raise LocalProtocolError(f"{message.kind} is {len(data)} bytes > {MAX_PAYLOAD_BYTES}")
    return data


def decode(payload: bytes, *, team: str, key: str = "", key_sender: str | None = None) -> Message:
    """Parse and validate one payload received on ``key``.

    ``key_sender`` is the publisher the key names (see :meth:`protocol.keys.Keys.sender_of`);
    when given, the payload's ``sender`` must match it, except on role keys
    (``manager``/``operator``/``base``/``world``) where the sender is the role's robot.
    """
    sender = key_sender or "?"
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise RemoteProtocolError(
            f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}", key=key, sender=sender,
            code="oversize",
        )
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise RemoteProtocolError(
            f"not msgpack: {type(exc).__name__}", key=key, sender=sender, code="not_msgpack"
        ) from None
    if not isinstance(body, dict):
        raise RemoteProtocolError("payload is not a map", key=key, sender=sender, code="not_map")
    claimed = body.get("sender")
    if isinstance(claimed, str):
        sender = claimed if key_sender in (None, claimed) else f"{key_sender}(claims {claimed})"
    version = body.pop("v", None)
    if version != SCHEMA_VERSION:
        raise RemoteProtocolError(
            f"schema version {version!r}, expected {SCHEMA_VERSION}", key=key, sender=sender,
            code="schema_version",
        )
    their_team = body.pop("team", None)
    if their_team != team:
        raise RemoteProtocolError(f"team {their_team!r}, expected {team!r}", key=key, sender=sender,
                                  code="other_team")
    try:
        message = MESSAGE_ADAPTER.validate_python(body)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ())) or "message"
        raise RemoteProtocolError(
            f"invalid {body.get('kind', '?')!s:.32}: {where}: {first.get('msg', '')}",
            key=key,
            sender=sender,
            code="invalid",
        ) from None
    if key_sender is not None and key_sender not in _ROLE_SENDERS and message.sender != key_sender:
        raise RemoteProtocolError(
            f"sender {message.sender!r} does not match key", key=key, sender=sender,
            code="sender_mismatch",
        )
    return message


_ROLE_SENDERS = frozenset({"manager", "operator", "base", "world"})
