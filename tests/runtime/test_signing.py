"""Ed25519 signatures on what others obey (protocol.signing), worked by hand."""

from __future__ import annotations

import pytest

from protocol.bodies import PatchAck
from protocol.messages import Command, Handover, Mail, Pulse
from protocol.signing import Signing, new_key

GM_PRIV, GM_PUB = new_key()
OP_PRIV, OP_PUB = new_key()
PUBLIC = {"gm": GM_PUB, "operator": OP_PUB}


def test_signed_mail_and_commands_verify_and_tampering_does_not() -> None:
    gm = Signing("gm", GM_PRIV, PUBLIC)
    worker = Signing("d1", None, PUBLIC)
    mail = Mail(sender="gm", to="d1", step=3, seq=7, body=PatchAck(seq=1), term=2)
    signed = gm.sign(mail)
    assert len(signed.sig) == 64 and worker.check(signed) == ""
    assert gm.sign(mail) == signed  # deterministic: a republished mail is the same bytes
    # the epoch and the sequence number are covered, as is the body
    for change in ({"term": 3}, {"seq": 8}, {"body": PatchAck(seq=2)}):
        assert "bad signature" in worker.check(signed.model_copy(update=change))
    assert "without a signature" in worker.check(mail)
    op = Signing("operator", OP_PRIV, PUBLIC)
    cmd = op.sign(Command(sender="operator", target="d1", action="stop", seq=5))
    assert worker.check(cmd) == ""
    # a command signed with another signer's key, or from someone who may not sign
    forged = gm.sign(Command(sender="operator", target="d1", action="stop", seq=6))
    assert "bad signature" in worker.check(forged)
    assert "may not sign" in worker.check(Command(sender="d2", target="d1", action="stop"))
    assert "may not sign" in worker.check(
        Handover(sender="d2", manager="d2", group_task="explore", team_toml="", seq=0))


def test_unsigned_kinds_and_workers_mail_pass_and_no_keys_checks_nothing() -> None:
    worker = Signing("d1", None, PUBLIC)
    assert worker.check(Pulse(sender="d2", tier="daughter", seq=0, sim_time=0.0)) == ""
    assert worker.check(Mail(sender="d2", to="d1", step=0, seq=0, body=PatchAck(seq=0))) == ""
    assert Signing("d1").check(Command(sender="x", target="d1", action="stop")) == ""
    assert Signing("d1").sign(Command(sender="d1", target="d1", action="stop")).sig == b""


def test_keys_and_signatures_are_rfc_8032_ed25519() -> None:
    """Test 1 of RFC 8032 (section 7.1): the same raw keys and the same signature as any
    Ed25519, so keys made before the move to libsodium still verify."""
    from nacl.signing import SigningKey

    seed = bytes.fromhex("9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60")
    public = bytes.fromhex("d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a")
    signature = bytes.fromhex(
        "e5564300c360ac729086e2cc806e828a84877f1eb8e5d974d873e06522490155"
        "5fb8821590a33bacc61e39701cf9b46bd25bf5f0595bbe24655141438e7a100b"
    )
    key = SigningKey(seed)
    assert bytes(key.verify_key) == public
    assert key.sign(b"").signature == signature
    priv, pub = new_key()
    assert len(priv) == 32 and len(pub) == 32 and bytes(SigningKey(priv).verify_key) == pub


def test_a_signature_of_the_wrong_length_or_a_short_key_is_refused_clearly() -> None:
    priv, pub = new_key()
    gm = Signing("gm", priv, {"gm": pub})
    mail = gm.sign(Mail(sender="gm", to="d1", step=0, seq=0, body=PatchAck(seq=1)))
    assert isinstance(mail, Mail) and len(mail.sig) == 64
    for sig in (mail.sig[:63], b"\x00" * 64, mail.sig[:1]):
        assert "bad signature" in gm.check(mail.model_copy(update={"sig": sig}))
    with pytest.raises(ValueError, match="32 bytes"):
        Signing("gm", priv[:31])
    with pytest.raises(ValueError, match="public key of 'd1'"):
        Signing("gm", None, {"d1": pub + b"\x00"})
