"""Signed messages (Ed25519): what a manager, the base station or the operator sends that
others obey — mail, commands, handovers — carries a signature over the whole message
(payload, epoch, sequence number: every field but ``sig``), and a receiver that knows the
signers' public keys refuses a message from a signer without a valid one
(``bad_signature``).  The keys are made per run with the credentials (deploy.secrets).

Pure: no Zenoh, no asyncio (the runtime calls it on the way in and out).

The keys and signatures are libsodium's (PyNaCl): the same Ed25519 (RFC 8032, so the same
signature for the same key and bytes as any other implementation, and the same raw 32-byte
keys), but a check took 63 µs here against OpenSSL's 124–184 µs through ``cryptography``,
and a signature 25 against 59 µs — on a Table 1 run, about 700 of each.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import msgpack
from nacl.exceptions import CryptoError
from nacl.signing import SigningKey, VerifyKey

from protocol.messages import Command, Handover, Mail, Message

SIGNED = (Mail, Command, Handover)
"""The kinds a signer signs; Command and Handover are accepted only signed (when keys are
known), Mail only when its sender is a signer."""


def signed_bytes(message: Message) -> bytes:
    """What the signature covers: the message's fields but ``sig``, as msgpack."""
    doc = message.model_dump(mode="python", exclude={"sig"})
    out = msgpack.packb(doc, use_bin_type=True)
    assert isinstance(out, bytes)
    return out


@dataclass(slots=True)
class Signing:
    """One agent's signing key (if it signs) and every signer's public key (raw 32 bytes)."""

    name: str
    private: bytes | None = None
    public: Mapping[str, bytes] = field(default_factory=dict)
    _key: SigningKey | None = None
    _pub: dict[str, VerifyKey] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.private is not None:
            if len(self.private) != 32:
                raise ValueError(f"{self.name}: a private key is 32 bytes, got {len(self.private)}")
            self._key = SigningKey(self.private)
        for n, k in self.public.items():
            if len(k) != 32:
                raise ValueError(f"public key of {n!r}: 32 bytes expected, got {len(k)}")
        self._pub = {n: VerifyKey(k) for n, k in self.public.items()}

    def sign(self, message: Message) -> Message:
        """``message`` with its signature, if we sign and it is of a signed kind (one
        signed already, e.g. a mail the outbox keeps, is returned as it is)."""
        if self._key is None or not isinstance(message, SIGNED) or message.sig:
            return message
        sig = self._key.sign(signed_bytes(message)).signature
        return message.model_copy(update={"sig": sig})

    def check(self, message: Message) -> str:
        """"" if ``message`` may be accepted, else why not."""
        if not isinstance(message, SIGNED) or not self._pub:
            return ""
        key = self._pub.get(message.sender)
        if key is None:
            if isinstance(message, Mail):
                return ""  # mail from a robot that does not sign (a worker's)
            return f"a {message.kind} from {message.sender!r}, who may not sign one"
        if not message.sig:
            return f"a {message.kind} from signer {message.sender!r} without a signature"
        try:
            key.verify(signed_bytes(message), message.sig)
        except CryptoError:  # forged, corrupt, or not 64 bytes long
            return f"a {message.kind} from {message.sender!r} with a bad signature"
        return ""


def new_key() -> tuple[bytes, bytes]:
    """A fresh Ed25519 key pair as raw (private seed, public) bytes, 32 each."""
    k = SigningKey.generate()
    return bytes(k), bytes(k.verify_key)
