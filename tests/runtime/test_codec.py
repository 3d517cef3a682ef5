"""Codec: round trip for every message type, and every way a payload can be wrong."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.bodies import Progress
from protocol.codec import MAX_PAYLOAD_BYTES, decode, encode
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.keys import Keys
from protocol.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Clock,
    Mail,
    Pulse,
)
from tests.strategies import message_strategy

KEYS = Keys("alpha")


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip_every_message_type(cls: type, data: st.DataObject) -> None:
    message = data.draw(message_strategy(cls))
    assert decode(encode(message, "alpha"), team="alpha") == message  # type: ignore[arg-type]


def _pulse() -> Pulse:
    return Pulse(sender="d1", tier="daughter", seq=7, sim_time=12.5)


def _raw(**changes: object) -> bytes:
    body = {"v": SCHEMA_VERSION, "team": "alpha", **_pulse().model_dump(), **changes}
    return msgpack.packb(body)  # type: ignore[no-any-return]


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xc1garbage", "not msgpack"),
        (msgpack.packb([1, 2, 3]), "not a map"),
        (_raw(v=99), "schema version"),
        (_raw(team="beta"), "team 'beta'"),
        (_raw(kind="teleport"), "invalid teleport"),
        (_raw(seq=-1), "seq"),
        (_raw(sim_time=float("nan")), "sim_time"),
        (_raw(tier="admiral"), "tier"),
        (_raw(extra_field=1), "extra_field"),
        (b"\x00" * (MAX_PAYLOAD_BYTES + 1), "exceeds"),
    ],
    ids=["garbage", "not-map", "version", "team", "kind", "range", "nan", "enum", "extra", "huge"],
)
def test_invalid_payloads_raise_remote_protocol_error(payload: bytes, reason: str) -> None:
    key = KEYS.pulse("d1")
    with pytest.raises(RemoteProtocolError) as info:
        decode(payload, team="alpha", key=key, key_sender="d1")
    assert reason in str(info.value)
    assert info.value.key == key


def test_sender_must_match_key() -> None:
    payload = encode(_pulse(), "alpha")
    with pytest.raises(RemoteProtocolError, match="does not match key"):
        decode(payload, team="alpha", key=KEYS.pulse("d2"), key_sender="d2")


def test_role_keys_accept_the_role_sender() -> None:
    clock = Clock(sender="world", sim_time=3.0, speed=1.0)
    assert decode(encode(clock, "alpha"), team="alpha", key=KEYS.clock, key_sender="world") == clock


def test_encode_refuses_oversized_messages() -> None:
    from protocol.messages import Handover

    big = Handover(
        sender="base", manager="gm", group_task="explore", team_toml="x" * 999_999, seq=0
    )
    encode(big, "alpha")  # just under the field limit: fine
    with pytest.raises(LocalProtocolError):
        import protocol.codec as codec

        old = codec.MAX_PAYLOAD_BYTES
        codec.MAX_PAYLOAD_BYTES = 1000
        try:
            encode(big, "alpha")
        finally:
            codec.MAX_PAYLOAD_BYTES = old


def test_keys_layout_names_the_publisher() -> None:
    assert KEYS.pulse("d1") == "fcoord/alpha/d1/pulse"
    assert KEYS.sender_of(KEYS.report("m1")) == "m1"
    assert KEYS.sender_of(KEYS.cmd("d1")) == "manager"
    assert KEYS.sender_of("elsewhere/x") == "?"
    with pytest.raises(ValueError, match="team id"):
        Keys("bad team")


_MSGPACK_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=5)
    | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=20,
)  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(payload=st.binary(max_size=300) | _MSGPACK_VALUES.map(lambda v: msgpack.packb(v)),
       cut=st.integers(0, 400))  # fmt: skip
def test_decode_refuses_any_garbage_with_a_reason_code(payload: bytes, cut: int) -> None:
    """Random bytes, random msgpack documents and valid messages cut short: decode either
    returns a valid message or raises RemoteProtocolError with a known code — never
    anything else (a crash in a subscriber)."""
    from protocol.errors import REJECT_CODES

    for data in (payload, encode(_pulse(), "alpha")[:cut]):
        try:
            decode(data, team="alpha", key=KEYS.pulse("d1"), key_sender="d1")
        except RemoteProtocolError as exc:
            assert exc.code in REJECT_CODES


def test_done_areas_that_are_no_whole_quadruples_are_refused_on_decode() -> None:
    """A planner's done areas travel as int32 quadruples: 15 bytes is a malformed mail,
    refused with the field named (the receiver counts and drops it), 16 bytes decodes."""
    good = Mail(sender="m1", to="gm", step=3, seq=1,
                body=Progress(unexplored_local_worlds=1, bog_local_worlds=0,
                              done_areas=bytes(16)))
    assert decode(encode(good, "alpha"), team="alpha") == good
    raw = msgpack.unpackb(encode(good, "alpha"))
    raw["body"]["done_areas"] = bytes(15)
    with pytest.raises(RemoteProtocolError, match="done_areas"):
        decode(msgpack.packb(raw), team="alpha")
