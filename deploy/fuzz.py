"""Garbage on the wire: invalid payloads for the keys agents and the world listen to, and
what each agent must then have counted as rejected.

:func:`payloads` draws, from a seeded generator, payloads of these classes (each must be
refused, never acted on): random bytes, a valid message cut short, a map of the right kind
with fields of the wrong types, another schema version, another team, a message of a kind
the key does not carry, a sender that is not the robot the key names, an oversize
payload, and a captured real pulse sent again (a replay; a replayed *mail* is byte for
byte a republished one, which the superstep protocol sends by design: it is dropped as a
duplicate, harmlessly, and not counted as rejected).
Nothing here sends a *valid* message of the key's kind: that would be obeyed, not refused.

:class:`Target` names a key and the agents that listen to it; :func:`expected` turns what
was sent into the rejections each agent must have counted (every payload once per
listener).  ``fcoord bench fuzz`` and the fuzz integration test run a real team and
compare with the counters each agent writes when it leaves
(``RUN/history/<agent>.rejected.json``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import msgpack
import numpy as np

from protocol.bodies import PatchAck
from protocol.codec import MAX_PAYLOAD_BYTES, encode
from protocol.keys import Keys
from protocol.messages import (
    SCHEMA_VERSION,
    Clock,
    Command,
    Mail,
    Message,
    Pulse,
    WorldControl,
)

CLASSES = ("random", "truncated", "wrong_types", "schema", "team", "kind", "sender",
           "oversize")  # fmt: skip


@dataclass(frozen=True, slots=True)
class Target:
    """A key, the agents that listen to it, and a message of the kind it carries (cut short
    or bent, never sent whole).  ``key_sender``: the robot the key names (or "")."""

    key: str
    listeners: tuple[str, ...]
    sample: Message
    key_sender: str = ""


def targets(keys: Keys, managers: Sequence[str]) -> tuple[Target, ...]:
    """Keys of the default team (d1, d2, d4, d5, the world, the grandmothers), one per kind of
    listener: a robot's mail, the world's control key, a robot's manager commands, a
    robot's pulse (every grandmother listens), a robot's observations from the world."""
    return (
        Target(keys.mail("d2", "d1"), ("d1",),
               Mail(sender="d2", to="d1", step=0, seq=0, body=PatchAck(seq=0)), "d2"),
        Target(keys.world_control, ("world",),
               WorldControl(sender="operator", action="resume", breakpoint=0.0)),
        # (d2, not d3: the default scenario kills d3 at 600 s, and a killed robot writes
        # no rejection counts — the 10^5 bench then found 20 000 payloads "uncounted")
        Target(keys.cmd("d2"), ("d2",), Command(sender="gm", target="d2", action="stop")),
        Target(keys.pulse("d4"), tuple(managers),
               Pulse(sender="d4", tier="daughter", seq=0, sim_time=0.0), "d4"),
        Target(keys.obs("d5"), ("d5",), Clock(sender="world", sim_time=0.0, speed=1.0)),
    )  # fmt: skip


def _pack(doc: object, use_bin_type: bool = True) -> bytes:
    out = msgpack.packb(doc, use_bin_type=use_bin_type)
    assert isinstance(out, bytes)
    return out


def _garbage(cls: str, t: Target, team: str, rng: np.random.Generator) -> bytes:
    good = encode(t.sample, team)
    body = msgpack.unpackb(good, raw=False)
    if cls == "random":
        return rng.bytes(int(rng.integers(1, 200)))
    if cls == "truncated":
        return good[: int(rng.integers(1, len(good)))]
    if cls == "wrong_types":
        field = next(k for k in body if k not in ("v", "team", "kind", "sender"))
        return _pack({**body, field: [1, "x", None]})
    if cls == "schema":
        return _pack({**body, "v": SCHEMA_VERSION + 1 + int(rng.integers(0, 9))})
    if cls == "team":
        return _pack({**body, "team": f"not-{team}"})
    if cls == "kind":  # a valid message, of a kind this key does not carry
        other: Message = (Clock(sender=t.sample.sender, sim_time=1.0, speed=1.0)
                          if not isinstance(t.sample, Clock)
                          else Pulse(sender="world", tier="world", seq=0, sim_time=0.0))
        return encode(other, team)
    if cls == "sender":
        if t.key_sender:  # the right kind, but not from the robot the key names
            return _pack({**body, "sender": "d6"})
        return _pack({**body, "kind": "no-such-kind"})
    if cls == "oversize":
        return b"\x00" * (MAX_PAYLOAD_BYTES + 1)
    raise ValueError(f"unknown payload class {cls!r}")


def payloads(
    ts: Sequence[Target], team: str, n: int, seed: int, oversize_every: int = 500
) -> Iterator[tuple[Target, str, bytes]]:
    """``n`` (target, class, payload) triples, round-robin over the targets, classes drawn
    from ``numpy.random.default_rng(seed)``; one oversize payload every ``oversize_every``
    (4 MB each: they are few so that a bench of 10^5 stays short)."""
    rng = np.random.default_rng(seed)
    small = [c for c in CLASSES if c != "oversize"]
    for i in range(n):
        t = ts[i % len(ts)]
        cls = "oversize" if oversize_every and i % oversize_every == oversize_every - 1 \
            else small[int(rng.integers(0, len(small)))]  # fmt: skip
        yield t, cls, _garbage(cls, t, team, rng)


def expected(sent: Sequence[tuple[Target, str]]) -> Counter[str]:
    """Per agent, how many rejections the payloads sent must have made."""
    out: Counter[str] = Counter()
    for t, _cls in sent:
        for agent in t.listeners:
            out[agent] += 1
    return out
