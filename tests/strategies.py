"""Hypothesis strategies for protocol messages, in one place."""

from __future__ import annotations

from hypothesis import strategies as st

from protocol import bodies as tm
from protocol import messages as m

names = st.from_regex(r"[A-Za-z0-9_\-]{1,16}", fullmatch=True)
sim_times = st.floats(min_value=0.0, max_value=1e9, allow_nan=False, allow_infinity=False)
wall_times = st.floats(min_value=0.0, max_value=1e11, allow_nan=False, allow_infinity=False)
counts = st.integers(min_value=0, max_value=2**62)
tiers = st.sampled_from(["grandmother", "mother", "daughter", "base", "world", "operator"])
short_text = st.text(max_size=40)
terms = st.integers(min_value=1, max_value=2**62)

STRATEGIES: dict[type, st.SearchStrategy[object]] = {
    m.Pulse: st.builds(m.Pulse, sender=names, tier=tiers, seq=counts, sim_time=sim_times),
    m.Status: st.builds(
        m.Status,
        sender=names,
        tier=tiers,
        state=st.sampled_from(["idle", "working", "stopped"]),
        sim_time=sim_times,
        tasks=st.lists(names, max_size=3).map(tuple),
        rejected=counts,
    ),
    m.Command: st.builds(
        m.Command,
        sender=names,
        target=names,
        action=st.sampled_from(["stop", "resume", "shutdown", "stall"]),
        seconds=st.floats(min_value=0.0, max_value=60.0),
    ),
    m.HandoverAck: st.builds(m.HandoverAck, sender=names, seq=counts),
    m.Clock: st.builds(
        m.Clock,
        sender=names,
        sim_time=sim_times,
        speed=st.floats(min_value=0.0, max_value=1e6, allow_nan=False, allow_infinity=False),
    ),
    m.Event: st.builds(
        m.Event,
        sender=names,
        event=st.text(min_size=1, max_size=20),
        robot=names,
        cause=st.text(max_size=20),
        wall_time=wall_times,
        sim_time=sim_times,
        detail=short_text,
    ),
    m.HealthTable: st.builds(
        m.HealthTable,
        sender=names,
        sim_time=sim_times,
        entries=st.lists(
            st.builds(
                m.HealthEntry,
                robot=names,
                tier=tiers,
                health=st.sampled_from(["unknown", "alive", "suspect", "failed"]),
                role=st.text(max_size=10),
                last_pulse_age_s=st.floats(min_value=-1.0, max_value=1e6),
                rejected=counts,
            ),
            max_size=4,
        ).map(tuple),
        rejected=st.dictionaries(st.text(max_size=20), counts, max_size=3),
    ),
}


reals = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
nonneg = st.floats(min_value=0.0, max_value=1e9, allow_nan=False, allow_infinity=False)
blobs = st.binary(max_size=64)
waypoints = st.builds(m.Waypoint, x=reals, y=reals)
points = st.builds(tm.Point, x=reals, y=reals)
obs = st.builds(
    m.RobotObs,
    x=reals,
    y=reals,
    heading=reals,
    moving=st.booleans(),
    path_done=st.booleans(),
    blocked=st.booleans(),
    distance=nonneg,
    free_cells=blobs,
    hit_cells=blobs,
    scans=counts,
)
commands = st.one_of(
    st.builds(m.FollowPath, waypoints=st.lists(waypoints, max_size=3).map(tuple)), st.builds(m.Halt)
)
bodies = st.one_of(
    st.builds(
        tm.Assign,
        epoch=counts,
        tasks=st.lists(names, max_size=2).map(tuple),
        utilisation=st.dictionaries(
            names, st.dictionaries(st.sampled_from(["plan", "act"]), nonneg), max_size=2
        ),
        planner=st.just(""),
        explorers=st.lists(names, max_size=2).map(tuple),
        task_score_feedback=st.booleans(),
        reason=st.text(max_size=20),
    ),
    st.builds(tm.TaskScores, epoch=counts, scores=st.dictionaries(names, nonneg, max_size=3)),
    st.builds(
        tm.Achievement,
        interval=counts,
        t0=nonneg,
        t1=nonneg,
        entries=st.lists(
            st.builds(
                tm.AchievementEntry,
                task=names,
                category=st.sampled_from(["plan", "comm", "sense", "act"]),
                sub=names,
                value=nonneg,
                expected=nonneg,
            ),
            max_size=3,
        ).map(tuple),
    ),
    st.builds(tm.Patch, seq=counts, cells=blobs, states=blobs),
    st.builds(tm.PatchAck, seq=counts),
    st.builds(
        tm.AreaAssign,
        epoch=counts,
        local_world=st.integers(-1, 1000),
        route=st.lists(points, max_size=3).map(tuple),
    ),
    st.builds(
        tm.ExplorerState, local_world=st.integers(-1, 1000), done=st.booleans(), x=reals, y=reals
    ),
    st.builds(
        tm.Progress,
        unexplored_local_worlds=counts,
        bog_local_worlds=counts,
        idle_explorers=st.lists(names, max_size=2).map(tuple),
        finished=st.booleans(),
    ),
)
group_tasks = st.builds(
    tm.GroupTask,
    rows=st.integers(1, 1000),
    cols=st.integers(1, 1000),
    cell_size=st.floats(min_value=0.01, max_value=1.0),
    start_x=reals,
    start_y=reals,
    bog_bits=blobs,
    tr_feedback=st.booleans(),
    task_score_feedback=st.booleans(),
    period_s=st.floats(min_value=0.1, max_value=100.0),
    tes_threshold=st.none() | st.floats(min_value=0.0, max_value=1.0),
    otes_threshold=st.none() | st.floats(min_value=0.0, max_value=1.0),
    policy=st.sampled_from(["paper", "frontier-nearest", "frontier-coordinated"]),
)
replica_entries = st.builds(
    m.ReplicaEntry, index=counts, term=terms, step=counts, now=sim_times,
    mails=st.lists(st.tuples(names, bodies), max_size=2).map(tuple),
    failed=st.lists(names, max_size=2).map(tuple),
    readmitted=st.lists(names, max_size=2).map(tuple),
)  # fmt: skip


STRATEGIES.update(
    {
        m.Handover: st.builds(
            m.Handover,
            sender=names,
            manager=names,
            group_task=st.just("explore"),
            team_toml=short_text,
            seq=counts,
            task=st.none() | group_tasks,
        ),
        m.Tick: st.builds(
            m.Tick,
            sender=names,
            step=counts,
            sim_time=sim_times,
            expect=st.dictionaries(names, counts, max_size=3),
            obs=st.none() | obs,
        ),
        m.Done: st.builds(
            m.Done,
            sender=names,
            step=st.integers(-1, 2**40),
            sent=st.dictionaries(names, counts, max_size=3),
            commands=st.lists(commands, max_size=2).map(tuple),
            wake_at=st.none() | nonneg,
        ),
        m.WorldControl: st.builds(
            m.WorldControl,
            sender=names,
            action=st.sampled_from(["faults", "resume", "finish"]),
            faults=st.lists(
                st.builds(
                    m.Fault,
                    robot=names,
                    fault=st.sampled_from(["degrade", "sensor", "drive", "kill", "clear"]),
                    factor=st.floats(min_value=0.0, max_value=10.0),
                ),
                max_size=2,
            ).map(tuple),
            breakpoint=sim_times,
            killed=st.lists(names, max_size=2).map(tuple),
        ),
        m.WorldStatus: st.builds(
            m.WorldStatus,
            sender=names,
            state=st.sampled_from(["running", "paused", "finished"]),
            step=counts,
            sim_time=sim_times,
            breakpoint=st.none() | sim_times,
            outcome=st.sampled_from(["", "complete", "timeout"]),
            coverage=st.none() | st.floats(0.0, 1.0),
            live=st.none() | counts,
        ),
        m.Rejected: st.builds(m.Rejected, sender=names, to=names, what=st.text(max_size=10),
                          reason=short_text),
    m.Mail: st.builds(m.Mail, sender=names, to=names, step=counts, seq=counts, body=bodies,
                      term=st.none() | terms),
    m.MailRequest: st.builds(m.MailRequest, sender=names,
                             seqs=st.lists(counts, max_size=5).map(tuple), floor=counts),
    m.MailBatch: st.builds(m.MailBatch, sender=names, mails=st.lists(
        st.builds(m.Mail, sender=names, to=names, step=counts, seq=counts, body=bodies),
        max_size=2).map(tuple)),
    m.Replicate: st.builds(m.Replicate, sender=names, term=terms, manager=names,
                           entries=st.lists(replica_entries, max_size=2).map(tuple),
                           standbys=st.lists(names, max_size=2).map(tuple),
                           team_toml=short_text),
    m.ReplicaAck: st.builds(m.ReplicaAck, sender=names, term=counts, upto=counts,
                            refused=st.booleans()),
    m.MapSnapshot: st.builds(m.MapSnapshot, sender=names, sim_time=sim_times, term=counts,
                             seq=counts, rows=st.integers(1, 50), cols=st.integers(1, 50),
                             resolution=st.floats(0.01, 1.0), cells=st.binary(max_size=64),
                             bog=st.binary(max_size=16), final=st.booleans()),
    m.WorldPlan: st.builds(m.WorldPlan, sender=names, sim_time=sim_times, seq=counts,
                           resolution=st.floats(0.01, 1.0), tiles=st.lists(st.builds(
                               m.WorldTile, world=st.integers(0, 99), row0=st.integers(0, 50),
                               col0=st.integers(0, 50), row1=st.integers(1, 50),
                               col1=st.integers(1, 50), state=st.sampled_from(["open", "done"]),
                               bog=st.booleans(), explorer=st.none() | names,
                               unexplored_m2=st.floats(0.0, 1e4)), max_size=3).map(tuple)),
    }
)




def message_strategy(cls: type) -> st.SearchStrategy[object]:
    try:
        return STRATEGIES[cls]
    except KeyError:
        raise AssertionError(f"no Hypothesis strategy for {cls.__name__}: add one") from None
