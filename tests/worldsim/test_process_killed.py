"""The world drops a robot whose process the driver killed at the breakpoint itself.

The driver resumes a breakpoint once the *manager* has seen a SIGKILLed robot's token go;
the world's own judgement of that loss runs on its own wall-clock timer and can land a
superstep or more after the resume, and until then the dead robot's body drove and scanned
on (a Table 1 run saw 27 cells more than its reruns).  The resume therefore names the
robots killed there (``WorldControl.killed``), and the world drops each at the
breakpoint's sim time whatever its token's state.  These tests drive the world's control
handling directly; the real-process run is ``tests/integration/test_team.py``.
"""

from __future__ import annotations

from protocol.messages import WorldControl
from worldsim.generate import generate_world
from worldsim.server import SteppedWorld, body_spec


def _world() -> SteppedWorld:
    world = generate_world(size_m=4.0, obstacle_density=0.0, bog_fraction=0.0, seed=1)
    bodies = [body_spec(n, 0.5, 2.0, "differential", 0.2) for n in ("d1", "d2")]
    w = SteppedWorld(world=world, bodies=bodies, participants=["gm", "gm2", "d1", "d2"],
                     managers=["gm", "gm2"], breakpoints=[20.0])  # fmt: skip
    w.sim.now = 20.0  # paused at the breakpoint
    return w


def _resume(*killed: str) -> WorldControl:
    return WorldControl(sender="operator", action="resume", breakpoint=20.0, killed=killed)


def test_a_killed_robot_leaves_the_barrier_and_its_body_stops_at_the_breakpoint() -> None:
    w = _world()
    w._controls.append(_resume("d1"))
    assert w._apply_controls(resume_only=True, breakpoint=20.0)
    assert not w.sched.slots["d1"].live and w.sched.slots["d2"].live
    assert "d1" not in w.sim.agents and "d2" in w.sim.agents
    assert w.dropped == {"d1": 20.0}
    assert w.rejected_commands == 0
    # A dead process's body is not revived if a token of that name comes back.
    w._rejoin("d1")
    assert "d1" not in w.sim.agents


def test_its_token_judged_later_changes_nothing() -> None:
    w = _world()
    w.process_killed("d1")
    w.sim.now = 23.0  # the world's own judgement of the token's loss, some supersteps on
    w._vanish("d1")
    assert w.dropped == {"d1": 20.0}


def test_a_killed_manager_without_a_body_leaves_the_barrier_and_holds_sim_time() -> None:
    w = _world()
    w.process_killed("gm")
    assert not w.sched.slots["gm"].live
    assert w._headless_since is not None  # no manager until a standby takes over
    assert w.dropped == {"gm": 20.0}
    assert w.rejected_commands == 0


def test_a_name_outside_the_world_is_refused_and_counted() -> None:
    w = _world()
    w.process_killed("d9")
    assert w.rejected_commands == 1 and w.dropped == {}
