"""Each brain on its own, fed by hand: the manager's devolution, acknowledgements, CF and
readmission; the planner's assignments; the worker's task changes; the explorer's patches."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.brains.common import (
    decode_areas,
    decode_cells,
    encode_areas,
    encode_cells,
    map_patch,
    pack_bog,
    patch_body,
)
from agents.brains.explorer import RESEND_PERIODS, ExplorerBrain
from agents.brains.manager import ManagerBrain
from agents.brains.planner import PlannerBrain
from agents.brains.worker import WorkerBrain
from agents.coordination import load_default_team
from agents.exploration import OccupancyMap
from protocol.bodies import (
    Achievement,
    AchievementEntry,
    AreaAssign,
    Assign,
    ExplorerState,
    GroupTask,
    Patch,
    PatchAck,
    Point,
    Progress,
    TeamBody,
)
from protocol.brain import StepInput, StepOutput
from protocol.messages import NO_PLANNER, FollowPath, Halt, RobotObs
from tests.brains.harness import finished, team_harness

TEAM = load_default_team()


def task(n: int = 80, bog: np.ndarray | None = None, **kw: object) -> GroupTask:
    bits = pack_bog(bog) if bog is not None else b""
    return GroupTask(rows=n, cols=n, cell_size=0.1, start_x=n * 0.05, start_y=n * 0.05,
                     bog_bits=bits, **kw)  # type: ignore[arg-type]


def mails_to(out: StepOutput, kind: type) -> dict[str, TeamBody]:
    return {to: b for to, b in out.mails if isinstance(b, kind)}


def counting(monkeypatch: pytest.MonkeyPatch, owner: object, name: str) -> list[int]:
    """Count calls of ``owner.name`` (a function or method), still calling it."""
    calls: list[int] = []
    real = getattr(owner, name)

    def counted(*a: object, **k: object) -> object:
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(owner, name, counted)
    return calls


# -- manager ---------------------------------------------------------------------------------


def test_manager_devolves_to_every_worker() -> None:
    mgr = ManagerBrain("gm", TEAM, task())
    out = mgr.step(StepInput(0, 0.0))
    assigns = mails_to(out, Assign)
    assert sorted(assigns) == ["d1", "d2", "d3", "d4", "d5", "d6", "m1", "m2"]
    assert assigns["m1"].tasks == ("planner",)
    assert assigns["m1"].explorers == ("d1", "d2", "d3")
    assert assigns["d1"].tasks == ("explorer",) and assigns["d1"].planner == "m1"
    assert assigns["d4"].tasks == ()  # a spare
    assert {a.epoch for a in assigns.values()} == {1}
    assert all(a.task is not None for a in assigns.values())
    assert "explorer" in assigns["d1"].utilisation
    (rec,) = [r for r in out.records if r.event == "devolved"]
    assert json.loads(rec.detail)["planner"] == ["m1"]
    assert out.wake_at == pytest.approx(10.0 + mgr.grace)


def test_manager_acknowledges_and_merges_patches_once() -> None:
    t = task()
    mgr = ManagerBrain("gm", TEAM, t)
    mgr.step(StepInput(0, 0.0))
    own = OccupancyMap((80, 80), 0.1, source="d1")
    own.update_scan([1, 1], [1, 2], [2], [2])
    body = patch_body(own.take_patch(), own.states())
    out = mgr.step(StepInput(1, 1.0, mails=(("d1", body),)))
    assert out.mails == (("d1", PatchAck(seq=body.seq)),)
    before = mgr.map.logodds()
    out = mgr.step(StepInput(2, 2.0, mails=(("d1", body),)))  # resent: acked, not re-merged
    assert out.mails == (("d1", PatchAck(seq=body.seq)),)
    assert np.array_equal(mgr.map.logodds(), before)
    assert mgr.map.states()[2, 2] == 100 and mgr.map.states()[1, 1] == 0


def test_manager_complete_failure_then_readmission() -> None:
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    out = mgr.step(StepInput(1, 10.5, failed=frozenset({"d1"})))
    cf = [r for r in out.records if r.event == "failure_detected"]
    # Nobody reported in this bare test: only d1 has no pulse, so only d1 is CF.
    assert [(r.robot, r.cause) for r in cf] == [("d1", "CF")]
    assigns = mails_to(out, Assign)
    assert assigns["d1"].tasks == ()
    assert any("explorer" in a.tasks for r, a in assigns.items() if r != "d1")
    assert "d1" not in mgr.allocation.assignment["explorer"]  # type: ignore[union-attr]
    # Handled once: the next interval records nothing new for d1.
    out = mgr.step(StepInput(2, 20.5, failed=frozenset({"d1"})))
    assert not [r for r in out.records if r.robot == "d1"]
    # Its pulse comes back: a spare again, and a capable one.
    out = mgr.step(StepInput(3, 21.0, readmitted=frozenset({"d1"})))
    assert mails_to(out, Assign)["d1"].tasks == ()
    assert [r.event for r in out.records if r.robot == "d1"] == ["readmitted"]
    i = mgr.allocation.tasks.index("explorer")  # type: ignore[union-attr]
    assert mgr.allocation.capable[i, mgr.allocation.robots.index("d1")]  # type: ignore[union-attr]
    # The runtime keeps reporting d1 as readmitted while it stays back: handled only once,
    # so a task it is given later is not taken away again.
    epoch = mgr.epoch
    out = mgr.step(StepInput(4, 21.5, readmitted=frozenset({"d1"})))
    assert not [r for r in out.records if r.robot == "d1"] and "d1" not in mails_to(out, Assign)
    assert mgr.epoch == epoch
    # Fails again and comes back again: readmitted anew.
    mgr.step(StepInput(5, 22.0, failed=frozenset({"d1"})))
    out = mgr.step(StepInput(6, 22.5, readmitted=frozenset({"d1"})))
    assert [r.event for r in out.records if r.robot == "d1"] == ["readmitted"]


def test_the_run_ends_stalled_once_nobody_can_plan_for_the_vacancy_wait() -> None:
    """Both mothers killed: no live robot can plan, so no local world is given out and no
    planner will ever declare exploration over (chaos seed 19 run 2 ran on to its timeout).
    The manager waits ``planner_vacancy_s`` (300 s) for one to come back, then ends the run
    stalled, saying why; one back within the wait is given the task instead."""
    wait = TEAM.manager.planner_vacancy_s
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    both = frozenset({"m1", "m2"})
    t, seq, stalls = 10.5, 1, []
    while t < 10.5 + wait + 25:
        out = mgr.step(StepInput(seq, t, failed=both))
        stalls += [(t, r.cause, r.detail) for r in out.records
                   if r.event == "exploration_stalled"]  # fmt: skip
        t, seq = t + 10.0, seq + 1
    assert stalls == [(10.5 + wait, NO_PLANNER, "m1: failed; m2: failed")] and mgr.complete
    # One of them back after 200 s: a planner again, and no stall after the wait
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    t, seq, events = 10.5, 1, []
    while t < 10.5 + wait + 25:
        back = t >= 210.0
        out = mgr.step(StepInput(seq, t, failed=frozenset({"m2"}) if back else both,
                                 readmitted=frozenset({"m1"}) if back else frozenset()))
        events += [r.event for r in out.records]
        t, seq = t + 10.0, seq + 1
    assert "exploration_stalled" not in events and not mgr.complete
    assert mgr.allocation is not None and mgr.allocation.assignment["planner"] == ("m1",)


def test_a_planner_partially_failed_then_failed_is_named_for_the_partial_failure() -> None:
    """Rule 2 keeps a robot judged PF as planner out of that task for good, so when it then
    fails too, what keeps the team from planning is the PF: the stall names that, not
    "failed" (chaos seed 32 run 5: m2, judged PF as planner, was later cut; the stall
    called it failed, and the chaos judge, seeing it was not killed, called the run wrong)."""
    wait = TEAM.manager.planner_vacancy_s
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    nothing = Achievement(interval=1, t0=0.0, t1=10.0, entries=(
        AchievementEntry(task="planner", category="plan", sub="plans", value=0.0, expected=5.0),
        AchievementEntry(task="planner", category="comm", sub="acked", value=0.0, expected=5.0),
    ))  # fmt: skip
    out = mgr.step(StepInput(1, 10.5, mails=(("m1", nothing),), failed=frozenset({"m2"})))
    assert ("m1", "PF", "planner") in [(r.robot, r.cause, r.detail) for r in out.records
                                       if r.event == "failure_detected"]  # fmt: skip
    t, seq, stalls = 20.5, 2, []
    while t < 10.5 + wait + 25:  # m1 fails as well
        out = mgr.step(StepInput(seq, t, failed=frozenset({"m1", "m2"})))
        stalls += [(t, r.detail) for r in out.records if r.event == "exploration_stalled"]
        t, seq = t + 10.0, seq + 1
    # (the vacancy counts from 20.5 s: at 10.5 s m1 still held the task as it was judged)
    assert stalls == [(20.5 + wait, "m1: partial failure in planner; m2: failed")]


def test_a_task_left_without_anyone_is_filled_when_a_capable_spare_is_back() -> None:
    """Both mothers fail at once: rule 1 finds nobody for the planner task.  When they are
    readmitted as spares, the next feedback step gives the task to one of them (before, the
    team sat without a planner, and so without local worlds, until its timeout)."""
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    assert mgr.allocation is not None and mgr.allocation.assignment["planner"] == ("m1",)
    both = frozenset({"m1", "m2"})
    mgr.step(StepInput(1, 10.5, failed=both))
    assert mgr.allocation.assignment.get("planner", ()) == ()  # nobody left to plan
    mgr.step(StepInput(2, 20.5, failed=both))
    assert mgr.allocation.assignment.get("planner", ()) == ()
    out = mgr.step(StepInput(3, 21.0, readmitted=both))  # back: spares
    assert mails_to(out, Assign)["m1"].tasks == () and mails_to(out, Assign)["m2"].tasks == ()
    out = mgr.step(StepInput(4, 30.5))  # the next feedback step
    [planner] = mgr.allocation.assignment["planner"]
    assert "planner" in mails_to(out, Assign)[planner].tasks
    assert [(r.robot, r.cause) for r in out.records if r.event == "reallocation"
            and r.robot == planner] == [(planner, "vacant")]  # fmt: skip
    # Filled: the steps after change nothing.
    epoch = mgr.epoch
    mgr.step(StepInput(5, 40.5))
    assert mgr.allocation.assignment["planner"] == (planner,) and mgr.epoch == epoch


def test_manager_ignores_a_readmission_it_never_saw_fail() -> None:
    """A pulse gap shorter than the grace makes the runtime record a CF and a readmission,
    but the brain was never told the robot failed: it keeps its task."""
    mgr = ManagerBrain("gm", TEAM, task())
    out = mgr.step(StepInput(0, 0.0))
    explorers = set(mgr.allocation.assignment["explorer"])  # type: ignore[union-attr]
    robot = sorted(explorers)[0]
    out = mgr.step(StepInput(1, 1.5, readmitted=frozenset({robot})))
    assert not [r for r in out.records if r.robot == robot]
    assert robot not in mails_to(out, Assign)
    assert robot in mgr.allocation.assignment["explorer"]  # type: ignore[union-attr]


def test_manager_records_completion_once() -> None:
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    done = Progress(unexplored_local_worlds=0, bog_local_worlds=0, finished=True)
    out = mgr.step(StepInput(1, 5.0, mails=(("m1", done),)))
    assert [r.event for r in out.records] == ["exploration_complete"]
    assert mgr.complete
    out = mgr.step(StepInput(2, 6.0, mails=(("m1", done),)))
    assert not out.records


def test_a_new_planner_is_handed_the_areas_its_predecessors_closed() -> None:
    """m1's Progress names the areas its explorers reported done; when m1 fails, m2's Assign
    as planner carries them (with m1's, any it had inherited), and nobody else's does."""
    mgr = ManagerBrain("gm", TEAM, task())
    mgr.step(StepInput(0, 0.0))
    closed = [(0, 40, 0, 40), (40, 80, 0, 40)]
    progress = Progress(unexplored_local_worlds=2, bog_local_worlds=0,
                        done_areas=encode_areas(closed))
    mgr.step(StepInput(1, 5.0, mails=(("m1", progress),)))
    out = mgr.step(StepInput(2, 10.5, failed=frozenset({"m1"})))
    assigns = mails_to(out, Assign)
    [heir] = [r for r, a in assigns.items() if "planner" in a.tasks]
    assert heir == "m2"
    assert decode_areas(assigns["m2"].done_areas) == sorted(closed)
    assert all(a.done_areas == b"" for r, a in assigns.items() if r != "m2")


# -- planner ---------------------------------------------------------------------------------


def planner(t: GroupTask, explorers: tuple[str, ...]) -> PlannerBrain:
    return PlannerBrain("m1", TEAM, t, "gm", explorers)


def ask(names: tuple[str, ...], x: float = 4.0, y: float = 4.0) -> tuple[tuple[str, TeamBody], ...]:
    return tuple((n, ExplorerState(local_world=-1, done=False, x=x, y=y)) for n in names)


def test_planner_gives_each_explorer_its_own_local_world_with_a_route() -> None:
    t = task(120)
    p = planner(t, ("d1", "d2", "d3"))
    assert len(p.worlds) == 9  # 12 m / 4 m tiles (3.5 m laser: side ≤ 49 cells → 40)
    out = p.step(StepInput(0, 0.5, mails=ask(("d1", "d2", "d3"), 6.0, 6.0)))
    areas = mails_to(out, AreaAssign)
    worlds = [a.local_world for a in areas.values()]
    assert sorted(areas) == ["d1", "d2", "d3"]
    assert len(set(worlds)) == 3 and min(worlds) >= 0
    for a in areas.values():
        assert a.side_cells == p.worlds.side_cells
        assert all(0 <= q.x <= 12 and 0 <= q.y <= 12 for q in a.route)
        # The route ends in the assigned local world.
        end = a.route[-1]
        assert p.worlds.world_at((int(end.y / 0.1), int(end.x / 0.1))) == a.local_world
    assert p.tally.requested == 3 and p.tally.made == 3
    # They answer: the planner counts its assignments sent and acknowledged (in the interval
    # the answers come in).
    answers = tuple((n, ExplorerState(local_world=areas[n].local_world, done=False,
                                      x=6.0, y=6.0)) for n in areas)
    p.step(StepInput(1, 1.0, mails=answers))
    assert p.tally.sent == 3 and p.tally.answered == 3


def test_an_assignment_to_an_explorer_taken_away_is_withdrawn_not_lost() -> None:
    """The manager takes d2 from this planner (it died) before d2 answered its assignment:
    that assignment is neither sent nor answered in the planner's comm achievement, which
    stays 1 of 1 (counted as lost, it was 1 of 2, and with a lone explorer 0 of 1: a PF
    of the planner for its explorer's death)."""
    t = task(120)
    p = planner(t, ("d1", "d2"))
    out = p.step(StepInput(0, 0.5, mails=ask(("d1", "d2"), 6.0, 6.0)))
    areas = mails_to(out, AreaAssign)
    assert sorted(areas) == ["d1", "d2"]
    answer = (("d1", ExplorerState(local_world=areas["d1"].local_world, done=False,
                                   x=6.0, y=6.0)),)  # fmt: skip
    p.step(StepInput(1, 1.0, mails=answer))
    p.set_explorers(("d1",), now=2.0)  # d2 taken away, never having answered
    p.step(StepInput(2, 0.5 + t.period_s + 1.0))  # past a whole T_m since d2's assignment
    assert (p.tally.sent, p.tally.answered) == (1, 1)
    # one that simply never answers, still ours, is counted as lost after a whole T_m
    q = planner(t, ("d1",))
    q.step(StepInput(0, 0.5, mails=ask(("d1",), 6.0, 6.0)))
    q.step(StepInput(1, 0.5 + t.period_s + 1.0))
    assert (q.tally.sent, q.tally.answered) == (1, 0)


def test_done_at_once_with_the_world_just_given_is_an_answer() -> None:
    """An explorer that finds nothing it can reach in the world it was given says "done"
    with it straight away: that acknowledges the assignment (sent 1, answered 1), and the
    explorer asks for the next.  Counted as unanswered after a whole T_m, it made the
    planner's comm achievement 0 of 1 and the planner was judged PF (chaos seed 32 run 5)."""
    t = task(120)
    p = planner(t, ("d1",))
    out = p.step(StepInput(0, 0.5, mails=ask(("d1",), 6.0, 6.0)))
    w = mails_to(out, AreaAssign)["d1"].local_world
    done = (("d1", ExplorerState(local_world=w, done=True, x=6.0, y=6.0)),)
    out = p.step(StepInput(1, 1.0, mails=done))
    assert (p.tally.sent, p.tally.answered) == (1, 1)
    again = mails_to(out, AreaAssign)["d1"].local_world  # it asked again, and was given one
    assert again >= 0 and again != w
    # a whole T_m on: the second, never answered, is counted as lost; the first not again
    p.step(StepInput(2, 1.0 + t.period_s + 1.0))
    assert (p.tally.sent, p.tally.answered) == (2, 1)


def test_planner_reassigns_when_done_and_reports_progress() -> None:
    t = task(80)
    p = planner(t, ("d1",))
    out = p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    first = mails_to(out, AreaAssign)["d1"].local_world
    assert mails_to(out, Progress)["gm"].unexplored_local_worlds == 4
    out = p.step(StepInput(1, 3.0, mails=(("d1", ExplorerState(local_world=first, done=True,
                                                                x=4.0, y=4.0)),)))
    second = mails_to(out, AreaAssign)["d1"].local_world
    assert second not in (first, -1)
    prog = mails_to(out, Progress)["gm"]
    assert prog.unexplored_local_worlds == 3 and not prog.finished


def test_planner_plan_shows_tiles_holders_and_done_worlds() -> None:
    """What a watcher is shown (``WorldPlan``): the tiles cover the grid, each explorer
    holds the world it was assigned, and a world reported done reads done and unheld."""
    t = task(80)
    p = planner(t, ("d1",))
    out = p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    first = mails_to(out, AreaAssign)["d1"].local_world
    tiles = p.plan()
    assert [x.world for x in tiles] == list(range(len(p.worlds)))
    assert sum((x.row1 - x.row0) * (x.col1 - x.col0) for x in tiles) == 80 * 80
    assert {x.world: x.explorer for x in tiles if x.explorer} == {first: "d1"}
    assert all(x.state == "open" and x.unexplored_m2 > 0 for x in tiles)
    out = p.step(StepInput(1, 3.0, mails=(("d1", ExplorerState(local_world=first, done=True,
                                                                x=4.0, y=4.0)),)))
    second = mails_to(out, AreaAssign)["d1"].local_world
    tiles = p.plan()
    assert tiles[first].state == "done" and tiles[first].explorer is None
    assert tiles[second].explorer == "d1" and tiles[second].state == "open"


def test_a_world_just_given_out_is_not_a_stall() -> None:
    """The last explorer, still for a while, is sent on a long route: it reports its way
    there only every T_m, so for a stall window it counts as on the move (chaos declared a
    stall 10 s after such an assignment)."""
    t = task(80)
    p = planner(t, ("d1",))
    p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    e = p._info["d1"]
    now = 100.0
    e.world, e.last_heard, e.moved_at, p._grew_at = 0, now, 0.0, 0.0
    window = 3 * t.period_s  # STALL_PERIODS · T_m
    e.assigned_at = now - 10.0
    assert not p._stalled([0], now)
    e.assigned_at = now - window - 1.0
    assert p._stalled([0], now)


def test_a_holder_s_reports_must_span_the_stall_window() -> None:
    """The last holder reports every T_m: at a boundary the planner knows its moves only up
    to its report before.  Reports covering 20 s of standing still are no stall of 30 s
    (chaos declared one so, as the holder moved on 1.5 m); reports covering 30 s are."""
    t = task(80)
    p = planner(t, ("d6",))
    p.step(StepInput(0, 0.0, mails=ask(("d6",))))
    e = p._info["d6"]
    e.world, e.assigned_at, e.moved_at, p._grew_at = 0, 900.0, 900.0, 0.0
    e.last_heard = 920.0
    assert not p._stalled([0], 930.0)
    e.last_heard = 930.0
    assert p._stalled([0], 930.0)


def test_an_explorer_that_rejoins_is_not_judged_silent_by_its_old_report() -> None:
    """An explorer that left (rule 6) reported while it was not ours; when it rejoins, that
    old report must not make it silent (chaos declared a stall 0.5 s after the only
    explorer rejoined, by its report of 80 s before): it is heard from as of joining."""
    t = task(80)
    p = planner(t, ("d1",))
    p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    p.set_explorers((), now=5.0)  # it leaves
    old = ExplorerState(local_world=-1, done=False, x=4.0, y=4.0, sent_at=10.0)
    p.step(StepInput(1, 10.0, mails=(("d1", old),)))  # kept until it is ours again
    p.set_explorers(("d1",), now=90.0)  # it rejoins
    e = p._info["d1"]
    assert e.last_heard == 90.0 and not p._silent(e, 91.0)
    p._grew_at = 0.0
    assert not p._stalled(p.open_worlds(), 91.0)
    assert p._silent(e, 111.0)  # and unheard for 2 T_m after joining, it is silent


def test_a_done_for_a_world_another_planner_gave_closes_nothing_here() -> None:
    """An explorer's "done" names a world of the tiling of the planner that gave it; a new
    planner with another tiling must not close its own world of that number, nor crash on
    a number past its last world (chaos seed 30: both mothers died of the IndexError)."""
    t = task(80)
    p = planner(t, ("d1", "d2"))
    out = p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    given = mails_to(out, AreaAssign)["d1"].local_world
    n = len(p.worlds.worlds)
    other = next(w for w in range(n) if w != given)
    for k, w in enumerate((n + 5, other)):  # d2 was given these by another planner
        p.step(StepInput(1 + k, 1.0 + k, mails=(("d2", ExplorerState(
            local_world=w, done=True, x=4.0, y=4.0)),)))  # fmt: skip
    assert other not in p._closed and other in p.open_worlds()
    prog = p.step(StepInput(3, 10.0))
    assert mails_to(prog, Progress)["gm"].unexplored_local_worlds == n
    # d1's own world, when it reports it done, is closed
    p.step(StepInput(4, 11.0, mails=(("d1", ExplorerState(local_world=given, done=True,
                                                            x=4.0, y=4.0)),)))  # fmt: skip
    assert given in p._closed


def test_planner_keeps_bog_worlds_for_tracked_explorers() -> None:
    bog = np.zeros((80, 80), dtype=np.bool_)
    bog[40:, 40:] = True  # local world 3 is all bog
    t = task(80, bog)
    p = planner(t, ("d1", "d2", "d6"))
    out = p.step(StepInput(0, 0.0, mails=ask(("d1", "d2", "d6"))))
    areas = {n: a.local_world for n, a in mails_to(out, AreaAssign).items()}
    assert p._special == (False, False, False, True)
    assert areas["d1"] != 3 and areas["d2"] != 3
    prog = mails_to(out, Progress)["gm"]
    assert prog.bog_local_worlds == 1


def test_planner_sends_wheeled_explorers_into_bog_only_after_waiting() -> None:
    bog = np.zeros((80, 80), dtype=np.bool_)
    bog[:, :] = True
    p = planner(task(80, bog), ("d1",))
    out = p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    # Only bog left and no tracked explorer: idle, so the manager may promote one (rule 5).
    assert mails_to(out, AreaAssign)["d1"].local_world == -1
    assert mails_to(out, Progress)["gm"].idle_explorers == ("d1",)
    out = p.step(StepInput(1, 10.0))
    assert "d1" not in mails_to(out, AreaAssign)
    out = p.step(StepInput(2, 20.0))  # waited 2 T_m: into the bog after all
    assert mails_to(out, AreaAssign)["d1"].local_world >= 0


def test_a_planner_does_not_count_the_unknown_cells_of_areas_it_inherited() -> None:
    """Inherited done areas (Assign.done_areas) are explored for this planner, whatever its
    tiling, and its Progress passes them on after the worlds its own explorers close."""
    t = task(80)
    fresh = planner(t, ("d1",))
    assert fresh.open_worlds() == list(range(len(fresh.worlds)))  # all unknown: all open
    w0 = fresh.worlds.worlds[0]
    inherited = encode_areas([(w0.row0, w0.row1, w0.col0, w0.col1 + 3)])
    p = PlannerBrain("m2", TEAM, t, "gm", ("d1",), inherited)
    assert 0 not in p.open_worlds() and len(p.open_worlds()) == len(p.worlds) - 1
    # the 3 columns beyond world 0 are not counted in its neighbour either
    assert p.unexplored()[1] == pytest.approx(fresh.unexplored()[1] - 3 * w0.n_cells / (
        w0.col1 - w0.col0) * 0.01)
    out = p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    world = mails_to(out, AreaAssign)["d1"].local_world
    assert world != 0
    done = ExplorerState(local_world=world, done=True, x=4.0, y=4.0)
    out = p.step(StepInput(1, 3.0, mails=(("d1", done),)))
    w = p.worlds.worlds[world]
    assert decode_areas(mails_to(out, Progress)["gm"].done_areas) == [
        (w.row0, w.row1, w.col0, w.col1), *decode_areas(inherited)]
    # A planner that keeps its brain across a new Assign (hung while another held the task)
    # adds what it is handed to its own; what it already holds is not added twice.
    w2 = p.worlds.worlds[2]
    p.inherit(encode_areas([(w2.row0, w2.row1, w2.col0, w2.col1), *decode_areas(inherited)]))
    assert 2 not in p.open_worlds()
    assert decode_areas(p._progress(3.0).done_areas) == [
        (w.row0, w.row1, w.col0, w.col1), *decode_areas(inherited),
        (w2.row0, w2.row1, w2.col0, w2.col1)]


def test_a_bog_world_a_wheeled_explorer_waits_for_is_not_a_stall() -> None:
    """Only a bog world is left and the last explorer is wheeled: it is told −1 and sent in
    after its bog wait, so until it has been offered the bog the planner has not stalled
    (chaos once declared a stall at 99.6 % with one bog world left, 0 s into the wait).
    Where no such fallback exists (Burgard's policy keeps wheeled explorers out of bog), it
    has."""
    bog = np.ones((80, 80), dtype=np.bool_)
    for policy, stalls in (("paper", False), ("frontier-coordinated", True)):
        p = planner(task(80, bog, policy=policy), ("d1",))
        out = p.step(StepInput(0, 0.0, mails=ask(("d1",))))
        assert mails_to(out, AreaAssign)["d1"].local_world == -1
        now = 35.0  # past the stall window, and the map has not grown
        p._info["d1"].last_heard = now
        p._grew_at = 0.0
        assert p._stalled(p.open_worlds(), now) is stalls, policy
        if policy == "paper":  # and the wait does end in the bog (at the next boundary)
            out = p.step(StepInput(1, 40.0))
            assert mails_to(out, AreaAssign)["d1"].local_world >= 0


@pytest.mark.parametrize("policy", ["frontier-nearest", "frontier-coordinated"])
def test_planner_policies(policy: str) -> None:
    p = planner(task(120, policy=policy), ("d1", "d2"))
    out = p.step(StepInput(0, 0.0, mails=ask(("d1", "d2"), 1.0, 1.0)))
    worlds = [a.local_world for a in mails_to(out, AreaAssign).values()]
    if policy == "frontier-nearest":
        assert worlds == [0, 0]  # both take the nearest: no coordination
    else:
        assert len(set(worlds)) == 2 and 0 in worlds  # the second avoids the first's area


def test_planner_adopts_the_worlds_explorers_hold_when_it_takes_over() -> None:
    p = planner(task(80), ("d1", "d2"))
    side = p.worlds.side_cells
    held = (("d1", ExplorerState(local_world=2, done=False, x=2.0, y=6.0, side_cells=side)),
            ("d2", ExplorerState(local_world=-1, done=False, x=4.0, y=4.0)))
    out = p.step(StepInput(0, 0.0, mails=held))
    areas = mails_to(out, AreaAssign)
    assert "d1" not in areas  # keeps exploring its world
    assert areas["d2"].local_world not in (2, -1)


def test_planner_adopts_no_world_of_another_tiling() -> None:
    """A world number of a planner with another tile side names another tile (or none: one
    past the last crashed both mothers of chaos seed 30 run 0): not adopted, not closed,
    and the explorer, done with it, is given one of this planner's worlds."""
    p = planner(task(80), ("d1",))
    n, side = len(p.worlds.worlds), p.worlds.side_cells

    def state(w: int, s: int, done: bool = False) -> tuple[tuple[str, ExplorerState], ...]:
        return (("d1", ExplorerState(local_world=w, done=done, x=2.0, y=6.0, side_cells=s)),)

    # (the same report with this planner's side is adopted: no AreaAssign, see above)
    out = p.step(StepInput(0, 0.0, mails=state(2, side // 2)))
    assert mails_to(out, AreaAssign)["d1"].local_world in range(n)  # given one of ours
    q = planner(task(80), ("d1",))
    out = q.step(StepInput(0, 0.0, mails=state(n + 3, side)))  # past our last world
    assert mails_to(out, AreaAssign)["d1"].local_world in range(n)
    q.step(StepInput(1, 1.0, mails=state(n + 3, side // 2, done=True)))
    assert not q._closed
    q.step(StepInput(2, 10.0))  # its Progress, done areas and all


def test_a_world_adopted_from_a_predecessor_is_closed_by_its_done() -> None:
    """A planner that takes over keeps the world an explorer was exploring (same tiling);
    it is this planner's now, so the explorer's "done" with it closes it.  Before, only
    worlds the planner had given out closed, so an adopted world stayed open, and a new
    planner whose only explorer finished it judged the team stalled (chaos seed 38 run 1)."""
    p = planner(task(80), ("d1",))
    side = p.worlds.side_cells
    here = (("d1", ExplorerState(local_world=2, done=False, x=2.0, y=6.0, side_cells=side)),)
    out = p.step(StepInput(0, 0.0, mails=here))
    assert "d1" not in mails_to(out, AreaAssign)  # adopted: nothing given
    done = (("d1", ExplorerState(local_world=2, done=True, x=2.0, y=6.0, side_cells=side)),)
    p.step(StepInput(1, 1.0, mails=done))
    assert 2 in p._closed


def test_a_hemmed_in_explorer_gives_up_after_a_spell_that_maps_nothing() -> None:
    """Forgetting the spots it avoids, again and again, to reach what is left of its world
    through a robot that never moves (one parked without a task): after
    ``HEMMED_GIVE_UP_S`` with no fewer unknown cells than at any time in the spell, the
    explorer gives up and takes the rest as out of reach (chaos seed 38 run 1: 240 sim s
    of it, d6 swaying 0.15 m into a parked d2).  A cell mapped starts the spell again."""
    from agents.brains.explorer import HEMMED_GIVE_UP_S, _Avoid

    e = ExplorerBrain("d6", TEAM.robot("d6"), task(80), "gm", "m1")
    spot = np.zeros((80, 80), np.bool_)
    e._avoid = [_Avoid(spot, 1e9) for _ in range(20)]
    g = HEMMED_GIVE_UP_S
    assert e._hemmed_in(0.0, 100) is False  # the spell begins
    assert e._hemmed_in(0.5 * g, 100) is False
    assert e._hemmed_in(0.6 * g, 99) is False  # a cell mapped: it begins again here
    assert e._hemmed_in(1.5 * g, 100) is False  # swaying back: not fewer, the spell runs on
    assert e._hemmed_in(0.6 * g + g, 99) is True  # a whole spell with nothing mapped
    assert e._hemmed_in(3.0 * g, 99) is False  # and a new spell after giving up
    # without a count (travelling to its world) it never gives up
    assert e._hemmed_in(10.0 * g) is False


def test_planner_dates_a_late_read_report_by_when_it_was_sent() -> None:
    """A periodic report does not wake the planner, so it may be read a T_m late; the
    explorer counts as heard from when it sent it, not when the planner read it."""
    p = planner(task(80), ("d1",))
    p.step(StepInput(0, 0.0, mails=ask(("d1",))))
    late = ExplorerState(local_world=-1, done=False, x=4.0, y=4.0, periodic=True, sent_at=10.0)
    p.step(StepInput(1, 20.0, mails=(("d1", late),)))
    assert p._info["d1"].last_heard == 10.0
    assert p._silent(p._info["d1"], 30.5)  # 2 T_m after it was sent
    undated = ExplorerState(local_world=-1, done=False, x=4.0, y=4.0)
    p.step(StepInput(2, 30.0, mails=(("d1", undated),)))
    assert p._info["d1"].last_heard == 30.0 and not p._silent(p._info["d1"], 30.5)


# -- worker and explorer ----------------------------------------------------------------------


def test_worker_idles_until_assigned_then_follows_reassignment() -> None:
    t = task(80)
    w = WorkerBrain("d1", TEAM)
    obs = RobotObs(x=4.0, y=4.0, heading=0.0, moving=False)
    assert w.step(StepInput(0, 0.0, obs=obs)).mails == ()
    out = w.step(StepInput(1, 0.0, mails=(("gm", Assign(epoch=1, tasks=("explorer",),
                                                         planner="m1", task=t)),), obs=obs))
    assert w.explorer is not None
    assert mails_to(out, ExplorerState)["m1"].local_world == -1  # asks its planner for work
    # An old epoch is ignored; a newer one that drops the task halts the body.
    out = w.step(StepInput(2, 1.0, mails=(("gm", Assign(epoch=0, tasks=(), task=t)),), obs=obs))
    assert w.explorer is not None
    out = w.step(StepInput(3, 2.0, mails=(("gm", Assign(epoch=2, tasks=(), task=t)),), obs=obs))
    assert w.explorer is None and Halt() in out.commands
    # The boundary report covers the interval in which it held the task.
    out = w.step(StepInput(4, 10.0, obs=obs))
    assert not mails_to(out, Achievement)  # holds no task now: nothing to report


def test_a_spare_sleeps_through_boundaries_and_reports_once_it_works() -> None:
    t = task(80, period_s=10.0)
    w = WorkerBrain("d4", TEAM)
    out = w.step(StepInput(0, 0.0, mails=(("gm", Assign(epoch=1, tasks=(), task=t)),)))
    assert out.wake_at is None  # nothing to report, nothing to do: mail only
    # Woken by an assignment mid-interval (at 37 s): its first report covers 30..40 s.
    obs = RobotObs(x=4.0, y=4.0, heading=0.0, moving=False)
    out = w.step(StepInput(1, 37.0, mails=(("gm", Assign(epoch=2, tasks=("explorer",),
                                                         planner="m1", task=t)),), obs=obs))
    assert out.wake_at == 40.0
    out = w.step(StepInput(2, 40.0, obs=obs))
    (rep,) = mails_to(out, Achievement).values()
    assert isinstance(rep, Achievement)
    assert (rep.interval, rep.t0, rep.t1) == (4, 30.0, 40.0)


def test_an_explorer_marks_a_report_with_nothing_new_as_periodic() -> None:
    t = task(80, period_s=10.0)
    w = WorkerBrain("d1", TEAM)
    obs = RobotObs(x=4.0, y=4.0, heading=0.0, moving=False)
    out = w.step(StepInput(0, 0.0, mails=(("gm", Assign(epoch=1, tasks=("explorer",),
                                                         planner="m1", task=t)),), obs=obs))
    first = mails_to(out, ExplorerState)["m1"]
    assert isinstance(first, ExplorerState)
    assert not first.periodic and first.sent_at == 0.0  # asks for a world: wakes
    none = AreaAssign(epoch=1, local_world=-1)
    w.step(StepInput(1, 1.0, mails=(("m1", none),), obs=obs))
    out = w.step(StepInput(2, 10.0, obs=obs))
    again = mails_to(out, ExplorerState)["m1"]
    assert isinstance(again, ExplorerState)
    assert again.periodic and again.local_world == -1 and again.sent_at == 10.0


def test_worker_reports_achievement_every_interval() -> None:
    t = task(80)
    w = WorkerBrain("m1", TEAM)
    w.step(StepInput(0, 0.0, mails=(("gm", Assign(epoch=1, tasks=("planner",),
                                                  explorers=("d1",), task=t)),)))
    out = w.step(StepInput(1, 10.0))
    (rep,) = mails_to(out, Achievement).values()
    assert isinstance(rep, Achievement) and rep.interval == 1 and rep.t1 == 10.0
    assert {(e.task, e.category, e.sub) for e in rep.entries} == {
        ("planner", "plan", "plans"), ("planner", "comm", "acked")}
    assert out.wake_at == 20.0


def test_explorer_patches_until_acknowledged() -> None:
    t = task(80, period_s=10.0)
    e = ExplorerBrain("d1", TEAM.robot("d1"), t, "gm", "m1")
    free = np.array([4 * 80 + 4, 4 * 80 + 5], dtype=np.int64)
    hit = np.array([4 * 80 + 6], dtype=np.int64)
    obs = RobotObs(x=0.45, y=0.45, heading=0.0, moving=False, free_cells=encode_cells(free),
                   hit_cells=encode_cells(hit), scans=1)
    out = e.step(StepInput(0, 0.0, obs=obs))
    patches = [(to, b) for to, b in out.mails if isinstance(b, Patch)]
    assert [to for to, _ in patches] == ["gm", "m1"]
    body = patches[0][1]
    assert isinstance(body, Patch)
    assert sorted(decode_cells(body.cells).tolist()) == sorted([*free.tolist(), *hit.tolist()])
    still = RobotObs(x=0.45, y=0.45, heading=0.0, moving=False)
    # Not acknowledged: resent after 2 T_m, to both.
    out = e.step(StepInput(1, 19.0, obs=still))
    assert not [b for _, b in out.mails if isinstance(b, Patch)]
    out = e.step(StepInput(2, 20.0, obs=still))
    assert [b.seq for _, b in out.mails if isinstance(b, Patch)] == [body.seq, body.seq]
    # Acknowledged: never again.
    e.step(StepInput(3, 21.0, mails=(("gm", PatchAck(seq=body.seq)),), obs=still))
    out = e.step(StepInput(4, 60.0, obs=still))
    assert not [b for _, b in out.mails if isinstance(b, Patch)]


def test_a_task_dropped_and_given_back_loses_no_patch_and_reuses_no_seq() -> None:
    """The bug chaos found: an explorer dropped and given back restarted its patch count, so
    the manager took its new patches for duplicates of old ones (acknowledged, not merged)
    and the unacknowledged ones of the dropped explorer were never sent again."""
    t = task(80, period_s=10.0)
    w = WorkerBrain("d1", TEAM)

    def seen(cells: list[int]) -> RobotObs:
        return RobotObs(x=0.45, y=0.45, heading=0.0, moving=False, scans=1,
                        free_cells=encode_cells(np.array(cells, dtype=np.int64)))

    def patches(out: StepOutput) -> list[tuple[str, Patch]]:
        return [(to, b) for to, b in out.mails if isinstance(b, Patch)]

    def assign(epoch: int, tasks: tuple[str, ...]) -> tuple[tuple[str, Assign], ...]:
        return (("gm", Assign(epoch=epoch, tasks=tasks, planner="m1", task=t)),)

    w.step(StepInput(0, 0.0, mails=assign(1, ("explorer",)), obs=seen([])))
    first = [b for to, b in patches(w.step(StepInput(1, 1.0, obs=seen([10, 11])))) if to == "gm"]
    second = [b for to, b in patches(w.step(StepInput(2, 2.0, obs=seen([12])))) if to == "gm"]
    assert len(first) == len(second) == 1 and second[0].seq > first[0].seq
    w.step(StepInput(3, 3.0, mails=(("gm", PatchAck(seq=first[0].seq)),)))
    # Dropped before the second patch was acknowledged: the worker, a spare now, re-sends it.
    out = w.step(StepInput(4, 4.0, mails=assign(2, ())))
    assert w.explorer is None
    assert [b.seq for to, b in patches(out) if to == "gm"] == [second[0].seq]
    assert out.wake_at == 4.0 + RESEND_PERIODS * 10.0  # ... and wakes to re-send it again
    # Given back: the orphan goes to the new explorer, numbering goes on after it.
    out = w.step(StepInput(5, 5.0, mails=assign(3, ("explorer",)), obs=seen([13])))
    sent = [b for to, b in patches(out) if to == "gm"]
    assert sent[0].seq == second[0].seq and all(b.seq > second[0].seq for b in sent[1:])
    assert len(sent) == 2 and decode_cells(sent[1].cells).tolist() == [13]


def test_a_resync_sends_the_whole_map_to_a_manager_that_took_over_without_the_log() -> None:
    t = task(80, period_s=10.0)
    w = WorkerBrain("d1", TEAM)
    obs = RobotObs(x=0.45, y=0.45, heading=0.0, moving=False, scans=1,
                   free_cells=encode_cells(np.array([10, 11, 12], dtype=np.int64)),
                   hit_cells=encode_cells(np.array([13], dtype=np.int64)))
    w.step(StepInput(0, 0.0, mails=(("gm", Assign(epoch=1, tasks=("explorer",), planner="m1",
                                                  task=t)),), obs=obs))
    w.step(StepInput(1, 1.0, mails=(("gm", PatchAck(seq=1)),)))  # gm had it all
    # gm is gone; gm2 took over without its log and asks for everything.
    out = w.step(StepInput(2, 2.0, mails=(("gm2", Assign(epoch=2, tasks=("explorer",),
                                                         planner="m1", task=t,
                                                         resync=True)),)))
    [(to, body)] = [(to, b) for to, b in out.mails if isinstance(b, Patch)]
    assert to == "gm2" and not body.deltas
    cells, got = decode_cells(body.cells).tolist(), np.frombuffer(body.states, np.int8).tolist()
    states = dict(zip(cells, got, strict=True))
    assert states == {10: 0, 11: 0, 12: 0, 13: 100}
    assert [r.event for r in out.records if r.event == "resync"] == ["resync"]
    # Re-sent until acknowledged, never after; the explorer's numbering goes on after it.
    out = w.step(StepInput(3, 22.0))
    assert [b.seq for _, b in out.mails if isinstance(b, Patch)] == [body.seq]
    w.step(StepInput(4, 23.0, mails=(("gm2", PatchAck(seq=body.seq)),)))
    out = w.step(StepInput(5, 60.0, obs=RobotObs(
        x=0.45, y=0.45, heading=0.0, moving=False, scans=1,
        free_cells=encode_cells(np.array([20], dtype=np.int64)))))
    after = [(to, b.seq) for to, b in out.mails if isinstance(b, Patch)]
    assert [to for to, _ in after] == ["gm2", "m1"] and all(q > body.seq for _, q in after)


def test_a_resync_that_takes_the_task_away_still_sends_that_task_s_map() -> None:
    """The new manager's first Assign both asks for the map and, from a fresh devolution,
    may move the worker off its task: the map of the brain it drops goes first (chaos seed
    22 run 5 lost 106 945 acknowledged cells with a planner's map so dropped)."""
    t = task(80, period_s=10.0)
    w = WorkerBrain("d1", TEAM)
    obs = RobotObs(x=0.45, y=0.45, heading=0.0, moving=False, scans=1,
                   free_cells=encode_cells(np.array([10, 11], dtype=np.int64)),
                   hit_cells=encode_cells(np.array([12], dtype=np.int64)))
    w.step(StepInput(0, 0.0, mails=(("gm", Assign(epoch=1, tasks=("explorer",), planner="m1",
                                                  task=t)),), obs=obs))
    w.step(StepInput(1, 1.0, mails=(("gm", PatchAck(seq=1)),)))
    out = w.step(StepInput(2, 2.0, mails=(("gm2", Assign(epoch=2, tasks=(), task=t,
                                                         resync=True)),)))
    assert w.explorer is None
    [(to, body)] = [(to, b) for to, b in out.mails if isinstance(b, Patch)]
    states = dict(zip(decode_cells(body.cells).tolist(),
                      np.frombuffer(body.states, np.int8).tolist(), strict=True))
    assert to == "gm2" and states == {10: 0, 11: 0, 12: 100}
    # A spare now: the worker re-sends it until gm2 acknowledges it
    out = w.step(StepInput(3, 2.0 + RESEND_PERIODS * 10.0))
    assert [b.seq for _, b in out.mails if isinstance(b, Patch)] == [body.seq]


def test_explorer_hands_the_world_what_would_change_its_mind() -> None:
    from agents.brains.explorer import CHECK_PERIOD

    t = task(80, period_s=10.0)
    e = ExplorerBrain("d1", TEAM.robot("d1"), t, "gm", "m1")
    e.step(StepInput(0, 0.0, obs=RobotObs(x=4.0, y=4.0, heading=0.0, moving=False)))
    # On a route: wake me when I am inside my local world (tile 0 of side 40: 0..4 m).
    out = e.step(StepInput(1, 0.5, mails=(("m1", AreaAssign(
        epoch=1, local_world=3, side_cells=40,
        route=(Point(x=6.0, y=6.0),))),), obs=RobotObs(x=1.0, y=1.0, heading=0.0,
                                                        moving=False)))
    assert e.mode == "route" and out.watch is not None
    tile = e._worlds.worlds[3]  # type: ignore[union-attr]
    cs = t.cell_size
    assert out.watch.box == (tile.col0 * cs, tile.row0 * cs, tile.col1 * cs, tile.row1 * cs)
    assert out.wake_at == 10.0  # no polling: the next report is the next wake
    # Covering: the goal cell, and every cell whose obstacle would block the rest of the path.
    out = e.step(StepInput(2, 1.0, obs=RobotObs(x=6.05, y=6.05, heading=0.0, moving=False,
                                                path_done=True)))
    assert e.mode == "cover" and e._path is not None and e._goal is not None
    assert out.watch is not None
    assert decode_cells(out.watch.seen).tolist() == [e._goal[0] * 80 + e._goal[1]]
    hit = set(decode_cells(out.watch.hit).tolist())
    for r, c in e._path.cells[1:]:
        for dr, dc in e._offsets:
            if 0 <= r + dr < 80 and 0 <= c + dc < 80:
                assert (r + dr) * 80 + c + dc in hit
    assert out.wake_at == 10.0
    # Moving on a path it cannot watch (an escape or a probe): it polls.
    e._path = None
    assert e._watch() is None
    assert e._wake(2.0, watched=False) == 2.0 + CHECK_PERIOD


def test_a_watch_wakes_the_explorer_before_its_path_ends() -> None:
    """In the harness (the world server's rules) a watched explorer is released while its
    body is still on its path: no mail, no body event, no report boundary, no poll."""
    h, _mgr = team_harness(TEAM, size_m=8.0, seed=2)
    inner = h.brains["d1"]
    assert isinstance(inner, WorkerBrain)
    woken: list[float] = []
    asked = [0.0]  # the wake time of its last release

    class Spy:
        def step(self, inp: StepInput) -> StepOutput:
            ex = inner.explorer
            obs = inp.obs
            if (ex is not None and obs is not None and ex._moving and obs.moving
                    and not (obs.path_done or obs.blocked or inp.mails)
                    and inp.now < asked[0] - 1e-6):
                woken.append(inp.now)
            out = inner.step(inp)
            asked[0] = out.wake_at
            return out

    h.brains["d1"] = Spy()
    h.run(300.0, stop=finished)
    assert finished(h)
    assert len(woken) >= 5, woken


def stalled_after_assignment(
    obs: RobotObs, world: int, side: int, stall_at: float, calls: list[int]
) -> tuple[ExplorerBrain, int]:
    """An explorer assigned local world ``world`` at 0.5 s that is released again at
    ``stall_at`` standing where it was: the second release re-issues the first one's path.
    Returns the explorer and how many ``calls`` the assignment's release made."""
    e = ExplorerBrain("d1", TEAM.robot("d1"), task(80), "gm", "m1")
    e.step(StepInput(0, 0.0, obs=obs))
    assign = AreaAssign(epoch=1, local_world=world, side_cells=side)
    out1 = e.step(StepInput(1, 0.5, mails=(("m1", assign),), obs=obs))
    after_assign = len(calls)
    paths = [c for c in out1.commands if isinstance(c, FollowPath)]
    assert paths
    out2 = e.step(StepInput(2, stall_at, obs=obs))
    assert [c for c in out2.commands if isinstance(c, FollowPath)] == paths
    return e, after_assign


def test_a_stalled_explorer_reuses_its_decision_while_nothing_changes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import agents.brains.explorer as explorer_module

    calls = counting(monkeypatch, explorer_module, "next_goal")
    here = RobotObs(x=2.05, y=2.05, heading=0.0, moving=False)
    # The drive is stalled: it stands where it was and sees nothing new.
    e, after_assign = stalled_after_assignment(here, 0, 40, 2.5, calls)
    assert after_assign == 1 and len(calls) == 1
    # News on the map: it decides again.
    seen = encode_cells(np.array([21 * 80 + 25], dtype=np.int64))
    e.step(StepInput(3, 4.5, obs=RobotObs(x=2.05, y=2.05, heading=0.0, moving=False,
                                          free_cells=seen, scans=1)))
    assert len(calls) == 2


def test_a_stalled_explorer_far_from_its_world_plans_its_way_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls = counting(monkeypatch, ExplorerBrain, "_travel_plan")
    far = RobotObs(x=0.55, y=0.55, heading=0.0, moving=False)
    # stalled: woken by its report boundary
    _, after_assign = stalled_after_assignment(far, 3, 20, 10.0, calls)
    assert after_assign == 1 and len(calls) == 1


def test_explorer_with_a_dead_laser_holds_still() -> None:
    t = task(80)
    e = ExplorerBrain("d1", TEAM.robot("d1"), t, "gm", "m1")
    e.step(StepInput(0, 0.0, obs=RobotObs(x=4.0, y=4.0, heading=0.0, moving=False)))
    out = e.step(StepInput(1, 0.5, mails=(("m1", AreaAssign(epoch=1, local_world=0,
                                                            side_cells=40)),),
                           obs=RobotObs(x=4.0, y=4.0, heading=0.0, moving=False)))
    assert any(isinstance(c, FollowPath) for c in out.commands)
    out = e.step(StepInput(2, 1.5, obs=RobotObs(x=3.8, y=3.8, heading=0.0, moving=True,
                                                distance=0.3, scans=2)))
    assert e.mode == "blind" and Halt() in out.commands
    assert [r.event for r in out.records] == ["sensor_silent"]


# -- the team on other policies and on bog -----------------------------------------------------


@pytest.mark.parametrize("policy", ["frontier-nearest", "frontier-coordinated"])
def test_team_explores_with_other_policies(policy: str) -> None:
    h, mgr = team_harness(TEAM, size_m=8.0, seed=2, policy=policy)
    h.run(600.0, stop=finished)
    assert finished(h)
    assert h.coverage(mgr.map.states()) > 0.97


def test_bog_world_promotes_the_tracked_robot() -> None:
    # seed 2: bog local worlds are still unexplored when the first feedback rounds run (on
    # other seeds the wheeled explorers may have covered them by then: nothing to promote)
    h, mgr = team_harness(TEAM, size_m=16.0, seed=2, bog=0.05)
    h.run(600.0, stop=finished)
    promoted = [r for r in h.events("reallocation")
                if r.record.robot == "d6" and "rule 5" in r.record.detail]
    assert promoted
    assert "d6" in mgr.workers_employed["explorer"]
    assert finished(h)


def test_map_patch_keeps_each_cell_once_with_its_first_delta() -> None:
    deltas = np.array([-1, 2, -1, 2], dtype=np.int8).tobytes()
    mixed = Patch(seq=1, cells=encode_cells([7, 3, 7, 5]), states=b"", deltas=deltas)
    p = map_patch("d1", mixed, (3, 3))
    assert p.indices.tolist() == [3, 5, 7] and p.deltas.tolist() == [2, 2, -1]
    ordered = Patch(seq=2, cells=encode_cells([1, 4, 8]), states=b"", deltas=deltas[:3])
    q = map_patch("d1", ordered, (3, 3))
    assert q.indices.tolist() == [1, 4, 8] and q.deltas.tolist() == [-1, 2, -1]


def test_a_wedged_explorer_keeps_a_refused_first_step_out_of_its_plans() -> None:
    """Chaos seed 16: d6 (its plans grow obstacles by 0.3 m, the world's body is 0.25 m)
    stood in a pocket where every cell around it was grown.  Its own footprint is never
    blocked in its plans, so it planned a first step the world refused (a corner 0.16 m
    away), avoided the spot ahead, found itself hemmed in, forgot the spot and planned the
    same step again, for good.  Refused after its escapes, that step stays out."""
    from agents.brains.common import cell_of, inflate
    from agents.brains.explorer import MAX_ESCAPES, STUCK_AFTER

    occ = np.zeros((80, 80), np.bool_)
    occ[34:38, 35:41] = True  # above the robot; it stands at (40, 40), 0.25 m below
    occ[44:46, 40:44] = True
    e = ExplorerBrain("d6", TEAM.robot("d6"), task(80), "gm", "m1")
    x, y = 4.055, 4.05
    e.step(StepInput(0, 0.0, obs=RobotObs(
        x=x, y=y, heading=0.0, moving=False, free_cells=encode_cells(np.flatnonzero(~occ)),
        hit_cells=encode_cells(np.flatnonzero(occ)), scans=1)))
    e._escapes = MAX_ESCAPES  # its escapes did not help (they moved it 0.08 m, twice)
    out = e.step(StepInput(1, 0.5, mails=(("m1", AreaAssign(epoch=1, local_world=3,
                                                            side_cells=20)),),
                           obs=RobotObs(x=x, y=y, heading=0.0, moving=False)))
    assert e._path is not None and any(isinstance(c, FollowPath) for c in out.commands)
    here = cell_of(x, y, 0.1, (80, 80))
    first = next(c for c in e._path.cells if c != here)
    grown = inflate(occ, e._offsets)
    assert grown[here] and grown[first]  # wedged: planned only through its own footprint
    e._stuck = STUCK_AFTER - 1  # and it was stopped once already
    e.step(StepInput(2, 0.5, obs=RobotObs(x=x, y=y, heading=0.0, moving=False, blocked=True)))
    assert first in e._refused and e._refused[first] > 0.5
    assert e._blocked_for_planning(e._states())[first]
    e._hemmed_in(1.0)  # the avoided spot forgotten: the refused step is not
    assert first in e._refused
    for k in range(3, 12):  # whatever it plans next starts elsewhere
        e.step(StepInput(k, 0.5 * k, obs=RobotObs(x=x, y=y, heading=0.0, moving=False)))
        if e._path is not None:
            assert next(c for c in e._path.cells if c != here) != first
    # moved on: what was refused from there no longer applies
    e.step(StepInput(20, 10.0, obs=RobotObs(x=x + 0.1, y=y, heading=0.0, moving=True,
                                            distance=0.1)))
    assert not e._refused
