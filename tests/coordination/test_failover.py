"""Manager failover as a pure machine (agents.coordination.failover): handover, appointment,
takeover, fencing — one machine by hand, then several through an in-memory network that
kills, hangs and resumes them in any order (Hypothesis), checked afterwards: never two
managers in one epoch, epochs only grow, a takeover without the log only when no standby
holding it is alive."""

from __future__ import annotations

from dataclasses import dataclass, field

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.coordination.failover import (
    Appoint,
    Dismiss,
    Failover,
    ReplicaProgress,
    Role,
    StepDown,
    TakeOver,
)
from protocol.health import HealthTracker

G = ("gm", "gm2", "gm3")


def test_the_named_manager_is_active_and_appoints_the_first_live_candidate() -> None:
    f = Failover("gm", G, standbys=1)
    assert f.handover("gm") == [] and f.active and f.term == 1  # nobody seen alive yet
    assert f.health("gm3", True) == []  # the first sightings are still coming in
    assert f.health("gm2", True) == []
    assert f.settle() == [Appoint("gm2")]  # devolution order, not the first one seen
    assert f.appointed == ["gm2"]  # one standby is enough
    assert f.health("gm2", False) == [Dismiss("gm2"), Appoint("gm3")]
    assert f.health("gm2", True) == []  # back, but one standby is enough
    assert f.health("gm3", False) == [Dismiss("gm3"), Appoint("gm2")]  # back: appointable


def test_a_standby_takes_over_only_when_it_holds_the_whole_log() -> None:
    f = Failover("gm2", G)
    f.handover("gm")
    f.health("gm", True)
    f.health("gm3", True)
    assert f.replica_offered(1, "gm", ("gm2",)) and f.role is Role.STANDBY
    f.caught(False)  # still catching up
    assert f.health("gm", False) == []  # it would lose what gm acknowledged before
    assert f.role is Role.STANDBY
    g = Failover("gm2", G)
    g.handover("gm")
    g.settle()
    g.health("gm3", True)
    g.replica_offered(1, "gm", ("gm2",))
    g.caught(True)
    assert g.health("gm", False) == [TakeOver(2, "gm"), Appoint("gm3")]
    assert g.active and g.term == 2 and g.manager == "gm2"


def test_of_two_standbys_only_the_first_live_one_takes_over() -> None:
    first, second = Failover("gm2", G, standbys=2), Failover("gm3", G, standbys=2)
    for f in (first, second):
        f.handover("gm")
        for r in G:
            f.health(r, True)
        assert f.replica_offered(1, "gm", ("gm2", "gm3"))
        f.caught(True)
    assert second.health("gm", False) == []  # gm2 is alive and before it
    assert first.health("gm", False)[0] == TakeOver(2, "gm")
    # had gm2 died too, gm3 would take over
    assert isinstance(second.health("gm2", False)[0], TakeOver)


def test_a_slow_standby_is_appointed_again_until_it_has_missed_three_times() -> None:
    f = Failover("gm", G)
    f.handover("gm")
    f.health("gm2", True)
    f.health("gm3", True)
    f.settle()
    assert f.appointed == ["gm2"]
    assert f.unresponsive("gm2") == [Dismiss("gm2"), Appoint("gm2")]  # only slow, maybe
    f.unresponsive("gm2")
    assert f.unresponsive("gm2") == [Dismiss("gm2"), Appoint("gm3")]  # three strikes


def test_a_manager_that_sees_a_newer_epoch_steps_down_and_stands_by_for_it() -> None:
    f = Failover("gm", G)
    f.handover("gm")
    assert f.saw_term(1, "gm2") == []  # not newer
    assert f.saw_term(2, "gm2") == [StepDown(2, "gm2")]
    assert f.role is Role.FENCED and not f.active
    assert not f.replica_offered(2, "gm3", ("gm",))  # not the manager that fenced it
    assert f.replica_offered(2, "gm2", ("gm",))  # ... but stands by for the new one
    assert f.role is Role.STANDBY and f.term == 2


def test_a_fenced_manager_whose_successor_dies_takes_over_as_a_candidate() -> None:
    # gm hung, gm2 took over (epoch 2) and died before gm was resumed: gm, fenced, holds
    # none of epoch 2's log and is nobody's standby; a team with it left is not headless
    f = Failover("gm", G, team=("gm", "gm2", "gm3", "d1", "d2"))
    f.handover("gm")
    for r in ("gm", "gm2", "d1", "d2"):
        f.health(r, True)
    assert f.saw_term(2, "gm2") == [StepDown(2, "gm2")]
    f.health("gm3", True)  # gm3 ranks after gm: it leaves the takeover to gm
    took = f.health("gm2", False)
    assert took[0] == TakeOver(3, "gm2", complete=False) and Appoint("gm3") in took
    assert f.active and f.term == 3 and f.manager == "gm"
    # ... but only as the first live candidate, and heard by most of the team
    g = Failover("gm3", G, team=("gm", "gm2", "gm3", "d1", "d2"))
    g.handover("gm")
    g.replica_offered(1, "gm", ("gm3",))
    for r in ("gm", "gm2", "gm3", "d1", "d2"):
        g.health(r, True)
    g.saw_term(2, "gm2")
    assert g.health("gm2", False) == []  # gm, ahead of it, is alive
    h = Failover("gm", G, team=("gm", "gm2", "gm3", "d1", "d2"))
    h.handover("gm")
    h.health("gm2", True)
    h.saw_term(2, "gm2")
    assert h.health("gm2", False) == []  # it hears 1 robot of 5: cut off, it must not


def test_a_standby_its_manager_no_longer_names_is_a_candidate_again() -> None:
    f = Failover("gm2", G)
    f.handover("gm")
    for r in G:
        f.health(r, True)
    assert f.replica_offered(1, "gm", ("gm2",))
    f.caught(True)
    f.manager_pulse(1, "gm", ("gm2",))
    assert f.role is Role.STANDBY
    f.manager_pulse(1, "gm", ("gm3",))  # dismissed while it could not hear
    assert f.role is Role.CANDIDATE and not f.caught_up
    # gm dies: gm3, its standby, is alive and takes over; gm2 must not (no log).
    assert f.health("gm", False) == []


def test_a_standby_that_was_deaf_does_not_take_over_with_its_old_log() -> None:
    f = Failover("gm2", ("gm", "gm2"))
    f.handover("gm")
    f.health("gm", True)
    f.replica_offered(1, "gm", ("gm2",))
    f.caught(True)
    f.deaf()  # SIGSTOP: gm may have acknowledged much without us
    assert f.role is Role.CANDIDATE
    assert f.health("gm", False) == [TakeOver(2, "gm", complete=False)]  # resync, then


def test_with_no_live_standby_the_first_live_candidate_takes_over_without_the_log() -> None:
    f = Failover("gm2", G)
    f.handover("gm")
    for r in G:
        f.health(r, True)
    f.manager_pulse(1, "gm", ("gm3",))
    assert f.health("gm3", False) == []  # the standby died: the manager appoints another
    assert f.health("gm", False) == [TakeOver(2, "gm", complete=False)]
    assert f.active and f.term == 2
    g = Failover("gm3", G)  # gm3, behind gm2 in devolution order, leaves it to gm2
    g.handover("gm")
    for r in G:
        g.health(r, True)
    assert g.health("gm", False) == []


def test_a_stale_offer_is_refused() -> None:
    f = Failover("gm3", G)
    f.handover("gm")
    assert f.replica_offered(2, "gm2", ("gm3",))
    assert not f.replica_offered(1, "gm", ("gm3",))  # the old manager, back: refused
    active = Failover("gm2", G)
    active.handover("gm2")
    assert not active.replica_offered(1, "gm", ())  # never two managers of one epoch


def _caught_up_standby() -> Failover:
    """gm2, gm's caught-up standby in a team of five, everyone alive."""
    team = ("gm", "gm2", "d1", "d2", "d3")
    f = Failover("gm2", ("gm", "gm2"), team=team)
    f.handover("gm")
    for r in team:
        f.health(r, True)
    f.replica_offered(1, "gm", ("gm2",))
    f.caught(True)
    return f


def test_a_takeover_needs_a_majority_of_the_team_alive() -> None:
    f = _caught_up_standby()
    for r in ("d1", "d2", "d3"):  # cut off: everyone fails at once, the manager too
        f.health(r, False)
    assert f.health("gm", False) == []  # a partition of one
    # ... and the replica has stopped growing: gm dismissed us and acknowledges without us
    assert f.role is Role.CANDIDATE and not f.caught_up
    f.health("d1", True)
    f.health("d2", True)  # back: gm2, d1, d2 are 3 of 5
    f.health("gm", True)
    # gm fails before it replicated to us again: we take over, but without the log (every
    # worker sends its whole map again), never with the one that stopped at the cut
    assert f.health("gm", False) == [TakeOver(2, "gm", complete=False)]


def test_a_cut_standby_counts_only_the_robots_it_hears_for_its_majority() -> None:
    """Chaos seed 16: gm2, cut off, timed gm out alone (its last pulse came first, too few
    at once for a burst) and gave the rest a burst's grace; not yet judged failed, they
    made a majority, and gm2 took over inside its partition.  Heard now, they do not."""
    workers = ("d1", "d2", "d3", "d4", "d5", "d6", "d7")
    team = ("gm", "gm2", *workers)
    f = Failover("gm2", ("gm", "gm2"), team=team)
    f.handover("gm")
    t = HealthTracker(("gm", *workers), pulse_period=0.1, miss_limit=3, burst=3)
    for r in ("gm", *workers):
        f.health(r, True)
        t.on_pulse(r, 0.95 if r == "gm" else 1.0, 0.0)
    assert f.has_majority(t.hearing(1.2))  # everyone heard
    # The cut: gm's silence passes the miss window first, alone, and fails it outright...
    assert [(e.robot, e.event) for e in t.check(1.26, 0.0) if e.event != "suspect"] == [
        ("gm", "complete_failure")]  # fmt: skip
    # ... the other seven time out together: a burst, graced (suspects, not failures)
    assert all(e.event == "suspect" for e in t.check(1.31, 0.0)) and t.bursts == 1
    assert "gm" in t.gone(1.9, 0.5) and not t.gone(1.9, 0.5) - {"gm"}
    assert f.has_majority()  # in the failover's view nobody but gm has failed...
    assert not f.has_majority(t.hearing(1.9))  # ... but gm2 hears none of them
    for r in workers[:4]:  # healed: gm2, d1..d4 heard are 5 of 9
        t.on_pulse(r, 2.0, 0.0)
    assert f.has_majority(t.hearing(2.1))


def test_a_standby_back_from_a_minority_stands_by_again_once_the_manager_replicates() -> None:
    f = _caught_up_standby()
    for r in ("d1", "d2", "d3", "gm"):
        f.health(r, False)
    assert f.role is Role.CANDIDATE
    for r in ("d1", "d2", "gm"):
        f.health(r, True)
    assert f.replica_offered(1, "gm", ("gm2",))  # gm appoints us again: its whole log
    f.caught(True)
    assert f.role is Role.STANDBY and f.caught_up
    assert f.health("gm", False) == [TakeOver(2, "gm")]  # now with the log


def test_replica_progress_names_who_lacks_what() -> None:
    p = ReplicaProgress()
    p.appoint("gm2")
    assert p.behind(0) == [("gm2", -1)]  # told of its appointment even with an empty log
    p.appoint("gm3")
    p.acked("gm2", 5)
    assert p.behind(5) == [("gm3", -1)]
    p.acked("gm3", 0)
    assert p.behind(5) == [("gm3", 0)]
    p.dismiss("gm3")
    p.acked("gm3", 9)  # a late answer from a dismissed standby changes nothing
    assert p.behind(6) == [("gm2", 5)]


# --- several machines through an in-memory network -----------------------------------------
@dataclass
class Net:
    """Every fact reaches every live machine at once; a hung one hears nothing and acts on
    nothing until resumed; a killed one is gone."""

    machines: dict[str, Failover]
    up: set[str] = field(default_factory=set)
    hung: set[str] = field(default_factory=set)
    history: list[tuple[int, str]] = field(default_factory=list)  # (epoch, manager) taken

    def listeners(self) -> list[Failover]:
        return [m for n, m in sorted(self.machines.items()) if n in self.up - self.hung]

    def apply(self, who: str, actions: list[object]) -> None:
        for a in actions:
            if isinstance(a, TakeOver):
                if not a.complete:
                    holders = [m.me for m in self.listeners() if m.me != who
                               and m.role is Role.STANDBY and m.caught_up]
                    assert not holders, (who, holders)
                self.history.append((a.term, who))
                for m in self.listeners():
                    if m.me != who:
                        self.apply(m.me, m.saw_term(a.term, who))
            if isinstance(a, Appoint):
                self.replicate()

    def replicate(self) -> None:
        for active in self.listeners():
            if not active.active:
                continue
            for s in list(active.appointed):
                m = self.machines[s]
                if s in self.up - self.hung and m.replica_offered(
                    active.term, active.me, tuple(active.appointed)
                ):
                    m.caught(True)
                else:
                    self.apply(active.me, active.unresponsive(s))

    def fact(self, robot: str, alive: bool) -> None:
        for m in self.in_shell_order():
            if m.me != robot:
                self.apply(m.me, m.health(robot, alive))
        self.replicate()

    def in_shell_order(self) -> list[Failover]:
        """Standbys first: the shell gives a candidate (or a fenced manager) longer than a
        standby before it acts on the manager's failure, so a standby's takeover reaches
        it first."""
        return sorted(self.listeners(), key=lambda m: m.role is not Role.STANDBY)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["kill", "hang", "resume", "look"]), st.integers(0, 3)),
        max_size=8,
    ),
    st.integers(1, 2),
)
def test_never_two_managers_in_one_epoch(ops: list[tuple[str, int]], standbys: int) -> None:
    names = ("gm", "gm2", "gm3", "gm4")
    net = Net({n: Failover(n, names, standbys=standbys) for n in names}, up=set(names))
    for m in net.machines.values():
        net.apply(m.me, m.handover("gm"))
    net.history.append((1, "gm"))
    for n in names:
        net.fact(n, True)
    for m in net.machines.values():
        net.apply(m.me, m.settle())
    net.replicate()
    for op, i in ops:
        robot = names[i]
        if op == "kill" and robot in net.up:
            net.up.discard(robot)
            net.hung.discard(robot)
            net.fact(robot, False)
        elif op == "hang" and robot in net.up - net.hung:
            net.hung.add(robot)
            net.fact(robot, False)  # its pulses stop: the others see it fail
        elif op == "resume" and robot in net.hung:
            net.hung.discard(robot)
            m = net.machines[robot]
            newest = max(t for t, _ in net.history)
            holder = next(w for t, w in net.history if t == newest)
            net.apply(robot, m.saw_term(newest, holder))  # it hears the newest epoch
            net.fact(robot, True)
        elif op == "look":  # the shells' check loops: a manager not heard from has failed
            for m in net.in_shell_order():
                if m.term >= 1 and not m.active and m.manager not in net.up - net.hung:
                    net.apply(m.me, m.health(m.manager, False))
    epochs: dict[int, set[str]] = {}
    for term, who in net.history:
        epochs.setdefault(term, set()).add(who)
    assert all(len(w) == 1 for w in epochs.values()), net.history
    terms = [t for t, _ in net.history]
    assert terms == sorted(terms) and len(set(terms)) == len(terms)
    # whoever acts now holds the newest epoch; an older active one is fenced by now
    live_active = [m for m in net.listeners() if m.active]
    assert len(live_active) <= 1
    if live_active:
        assert live_active[0].term == max(terms)
