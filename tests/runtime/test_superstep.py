"""The agent's side of the superstep protocol (protocol.superstep.StepBook), without I/O."""

from __future__ import annotations

from protocol.bodies import PatchAck, Progress
from protocol.brain import StepOutput
from protocol.messages import Mail, Tick
from protocol.superstep import StepBook, TickVerdict


def mail(sender: str, seq: int, step: int = 1) -> Mail:
    return Mail(sender=sender, to="me", step=step, seq=seq, body=PatchAck(seq=seq))


def tick(step: int, expect: dict[str, int] | None = None) -> Tick:
    return Tick(sender="world", step=step, sim_time=float(step), expect=expect or {})


def test_release_repeat_and_stale_ticks() -> None:
    book = StepBook("me")
    assert book.on_tick(tick(1)) is TickVerdict.RELEASE
    assert book.on_tick(tick(1)) is TickVerdict.STALE  # no answer yet: nothing to repeat
    book.answer(tick(1), StepOutput())
    assert book.on_tick(tick(1)) is TickVerdict.REPEAT
    assert book.on_tick(tick(0)) is TickVerdict.STALE
    assert book.on_tick(tick(3)) is TickVerdict.RELEASE and book.step == 3


def test_mails_are_taken_up_to_the_marks_in_sender_seq_order_and_duplicates_dropped() -> None:
    book = StepBook("me")
    for m in (mail("b", 1), mail("a", 0), mail("b", 0), mail("b", 2)):
        assert book.on_mail(m)
    assert not book.on_mail(mail("b", 1))  # a duplicate (a resent release)
    assert book.missing({"a": 2, "b": 2}) == {"a": 1}
    taken = book.take({"a": 1, "b": 2})
    assert [(m.sender, m.seq) for m in taken] == [("a", 0), ("b", 0), ("b", 1)]
    # b's third mail came early (sent in the same superstep): it waits for the next release
    assert [(m.sender, m.seq) for m in book.take({"a": 1, "b": 3})] == [("b", 2)]


def test_a_release_never_answered_is_made_up_at_the_next() -> None:
    """Marks, not counts: the world released us with a's mails 0-1 while we were stopped
    (that release is gone); the next release's mark, 3, hands us all three."""
    book = StepBook("me")
    for q in (0, 1, 2):
        book.on_mail(mail("a", q))
    assert [m.seq for m in book.take({"a": 3})] == [0, 1, 2]
    assert book.take({"a": 3}) == []  # a mark already reached takes nothing


def test_a_lost_mail_is_named_by_seq_and_never_replaced_by_a_later_one() -> None:
    book = StepBook("me")
    book.on_mail(mail("a", 1))  # seq 0 was lost; seq 1 belongs to the next release
    assert book.missing_seqs({"a": 1}) == {"a": [0]}
    assert book.take({"a": 1}) == []  # given up (the shell waited): not a's later mail
    assert [m.seq for m in book.take({"a": 2})] == [1]
    assert not book.on_mail(mail("a", 0))  # too late: its release is past


def test_the_answer_stamps_seqs_per_recipient_and_counts_lazy_mail() -> None:
    book = StepBook("me")
    t = tick(4)
    book.on_tick(t)
    progress = Progress(unexplored_local_worlds=3, bog_local_worlds=0)
    out = StepOutput(mails=(("x", PatchAck(seq=9)), ("x", progress), ("y", progress)),
                     wake_at=12.5)  # fmt: skip
    mails, done = book.answer(t, out)
    assert [(m.to, m.seq, m.step) for m in mails] == [("x", 0, 4), ("x", 1, 4), ("y", 0, 4)]
    assert done.sent == {"x": 2, "y": 1}
    assert done.lazy == {"x": 2, "y": 1}  # acknowledgements and progress never wake
    assert done.upto == {"x": 2, "y": 1}  # the seq after each recipient's last mail
    assert done.wake_at == 12.5 and done.step == 4
    mails2, _ = book.answer(tick(5), StepOutput(mails=(("x", progress),)))
    assert mails2[0].seq == 2
    assert book.last == (mails2, _)


def manager_mail(sender: str, seq: int, term: int) -> Mail:
    return Mail(sender=sender, to="me", step=1, seq=seq, body=PatchAck(seq=seq), term=term)


def test_manager_mail_of_an_older_epoch_is_fenced_and_the_acceptances_recorded() -> None:
    book = StepBook("me")
    book.on_mail(manager_mail("gm", 0, term=1))
    assert [m.sender for m in book.take({"gm": 1})] == ["gm"]
    book.see_term(2)  # gm2's pulse says it took over
    book.on_mail(manager_mail("gm", 1, term=1))  # the old manager, resumed
    book.on_mail(manager_mail("gm2", 0, term=2))
    taken = book.take({"gm": 2, "gm2": 1})
    assert [(m.sender, m.term) for m in taken] == [("gm2", 2)]
    assert book.fenced == 1
    assert book.accepted == [(1, "gm"), (2, "gm2")]
    # a worker's own mail carries no epoch and is never fenced
    book.on_mail(mail("d1", 0))
    assert [m.sender for m in book.take({"d1": 1})] == ["d1"]


def test_a_release_naming_a_newer_epoch_fences_without_any_pulse() -> None:
    """The old manager's last mails, sent before it died and taken at the first release
    after the takeover, are fenced whether or not the new manager's pulse came first: the
    world's tick names the epoch it knows, so every run fences the same mails."""
    book = StepBook("me")
    assert book.on_tick(Tick(sender="world", step=1, sim_time=1.0, term=1)) is TickVerdict.RELEASE
    book.on_mail(manager_mail("gm", 0, term=1))  # sent at step 1, before gm was killed
    assert book.term_seen == 1  # no pulse of gm2 has come
    assert book.on_tick(Tick(sender="world", step=2, sim_time=2.0, expect={"gm": 1},
                             term=2)) is TickVerdict.RELEASE  # fmt: skip
    assert book.take({"gm": 1}) == [] and book.fenced == 1 and book.term_seen == 2
    # an older epoch on a later tick lowers nothing (a world that has not heard yet)
    book.on_tick(Tick(sender="world", step=3, sim_time=3.0, term=1))
    assert book.term_seen == 2


def test_the_active_manager_stamps_its_epoch() -> None:
    book = StepBook("gm2", term=2)
    t = tick(3)
    book.on_tick(t)
    mails, _ = book.answer(t, StepOutput(mails=(("d1", PatchAck(seq=0)),)))
    assert mails[0].term == 2
