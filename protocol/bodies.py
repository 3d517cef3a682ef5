"""Mail bodies between robots (carried in :class:`protocol.messages.Mail`).

Tagged on ``type``.  Units as in :mod:`protocol.codec`: metres, sim seconds, m².
Cell arrays travel as little-endian int32 bytes of flat indices (``row * width + col``),
cell states as int8 bytes (−1 unknown, 0 free, 100 occupied: ROS OccupancyGrid).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]
Count = Annotated[int, Field(ge=0, le=2**62)]
Real = Annotated[float, Field(ge=-1e9, le=1e9, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, le=1e12, allow_inf_nan=False)]
Blob = Annotated[bytes, Field(max_length=4 * 1024 * 1024)]


def _whole_areas(blob: bytes) -> bytes:
    if len(blob) % 16:
        raise ValueError(f"{len(blob)} bytes: not whole int32 quadruples (row0, row1, col0, col1)")
    return blob


Areas = Annotated[bytes, Field(max_length=1024 * 1024), AfterValidator(_whole_areas)]
"""Grid rectangles as little-endian int32 quadruples ``(row0, row1, col0, col1)``."""


class _Body(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class GroupTask(BaseModel):
    """The group task the base station hands to the manager (level A → B), and the manager
    passes on to planners: the area, prior terrain knowledge and the scenario's switches.

    The bog layer is prior knowledge (terrain types from e.g. aerial imagery), as
    ``numpy.packbits`` of the row-major ``rows × cols`` boolean mask; obstacles are not
    known in advance.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    rows: Annotated[int, Field(ge=1, le=100_000)]
    cols: Annotated[int, Field(ge=1, le=100_000)]
    cell_size: Annotated[float, Field(gt=0.0, le=100.0)]
    start_x: Real
    start_y: Real
    bog_bits: Blob = b""
    tr_feedback: bool = True
    task_score_feedback: bool = True
    period_s: Annotated[float, Field(gt=0.0, le=1e6)] = 10.0  # T_m, sim seconds
    tes_threshold: Annotated[float, Field(ge=0.0, le=1.0)] | None = None  # None: team file's
    otes_threshold: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    policy: Literal["paper", "frontier-nearest", "frontier-coordinated"] = "paper"
    # TS in eq 6: "absolute" = OTES_tm as eq 15 writes it; "relative" = TS / team mean
    task_scores: Literal["absolute", "relative"] = "absolute"


class Point(_Body):
    x: Real
    y: Real


class Assign(_Body):
    """Manager → worker: the tasks it now holds, with resource-utilisation targets (eq 5).

    ``epoch`` grows with every (re)allocation; a worker ignores older epochs.
    ``planner`` names an explorer's supervising planner; ``explorers`` a planner's team.
    """

    type: Literal["assign"] = "assign"
    epoch: Count
    tasks: tuple[Name, ...]
    utilisation: dict[Name, dict[str, NonNeg]] = Field(default_factory=dict)
    planner: str = ""
    explorers: tuple[Name, ...] = ()
    task_score_feedback: bool = False
    reason: Annotated[str, Field(max_length=512)] = ""
    task: GroupTask | None = None  # the area, bog mask and switches (planners, explorers)
    # A manager that took over without its predecessor's log: send me your whole map again
    # (agents.coordination.failover, "When the manager fails and none of the standbys…").
    resync: bool = False
    # To a worker that becomes a planner: the areas earlier planners' explorers closed
    # (Progress.done_areas, merged), so it does not send its explorers to them again.
    done_areas: Areas = b""


class TaskScores(_Body):
    """Manager → planner: explorer task scores TS_ej (eq 15) and exploration rates for ECT."""

    type: Literal["task_scores"] = "task_scores"
    epoch: Count
    scores: dict[Name, NonNeg]
    rates: dict[Name, NonNeg] = Field(default_factory=dict)  # m² per sim second
    explored: dict[Name, NonNeg] = Field(default_factory=dict)  # m² so far (A_0)
    active_time: dict[Name, NonNeg] = Field(default_factory=dict)  # sim seconds (t_e)


class AchievementEntry(_Body):
    task: Name
    category: Literal["plan", "comm", "sense", "act"]
    sub: Name
    value: NonNeg
    expected: NonNeg


class Achievement(_Body):
    """Worker → manager: achievement RA and expected RA′ over one interval (eq 7).

    ``work_s``: per task, sim seconds of the interval the robot had work for it (an
    explorer: a local world to reach or cover) — the manager's t_e for ECT (eq 16).
    """

    type: Literal["achievement"] = "achievement"
    interval: Count
    t0: NonNeg
    t1: NonNeg
    entries: tuple[AchievementEntry, ...]
    work_s: dict[Name, NonNeg] = Field(default_factory=dict)


class Patch(_Body):
    """Explorer → manager and planner: map cells that changed.  Resent until acknowledged.

    ``cells``: int32 flat indices; ``states``: the sender's int8 cell states after the
    change; ``deltas``: int8 integer log-odds increments of those cells (see
    :mod:`agents.exploration.occupancy`; empty: derive from ``states``).  A receiver merges a
    ``(sender, seq)`` once, so resending is safe.
    """

    type: Literal["patch"] = "patch"
    seq: Count
    cells: Blob
    states: Blob
    deltas: Blob = b""


class PatchAck(_Body):
    type: Literal["patch_ack"] = "patch_ack"
    seq: Count


class AreaAssign(_Body):
    """Planner → explorer: explore local world ``local_world`` (−1: none left), reach it by
    ``route`` (two-tier A* waypoints, metres)."""

    type: Literal["area"] = "area"
    epoch: Count
    local_world: Annotated[int, Field(ge=-1, le=10**6)]
    route: tuple[Point, ...] = Field(default=(), max_length=100_000)
    side_cells: Annotated[int, Field(ge=0, le=100_000)] = 0  # local-world tiling (0: unknown)
    cells: Blob = b""  # int32 flat indices the planner already knows in and around the world
    states: Blob = b""  # their int8 states (0 free, 100 occupied)


class ExplorerState(_Body):
    """Explorer → planner: where it is and whether its local world is finished.

    ``periodic``: sent only because a T_m boundary came, nothing changed since the last
    one.  ``sent_at`` is the sim time it was sent: a report that asks nothing (see
    :func:`wakes`) may be read a whole T_m later, and the planner's "not heard from" clock
    must not run late by that much.  ``None`` (tests) means "when read"."""

    type: Literal["explorer_state"] = "explorer_state"
    local_world: Annotated[int, Field(ge=-1, le=10**6)]
    done: bool
    x: Real
    y: Real
    periodic: bool = False
    sent_at: Real | None = None
    # The tiling ``local_world`` is of (AreaAssign.side_cells of the planner that gave it;
    # 0: none yet): another planner's tiling may differ, and its numbers mean other tiles.
    side_cells: Annotated[int, Field(ge=0, le=100_000)] = 0


class Progress(_Body):
    """Planner → manager: the group task's progress (for reallocation rules 5 and 6)."""

    type: Literal["progress"] = "progress"
    unexplored_local_worlds: Count
    bog_local_worlds: Count
    idle_explorers: tuple[Name, ...] = ()
    finished: bool = False
    stalled: bool = False  # open worlds remain, nobody explores them (the planner's docstring)
    # The cells the planner counts as explored although some are unknown: the local worlds
    # its explorers reported done (no unknown cell they can reach), and those it inherited,
    # as int32 quadruples (row0, row1, col0, col1), end exclusive.  The manager hands them to
    # the next planner, whose own tiling may differ.
    done_areas: Areas = b""


TeamBody = Annotated[
    Assign | TaskScores | Achievement | Patch | PatchAck | AreaAssign | ExplorerState | Progress,
    Field(discriminator="type"),
]


def wakes(body: _Body) -> bool:
    """Whether a mail with this body must wake its receiver (at the next superstep), or may
    wait for the receiver's next release for any other reason (its wake time, a body event,
    another mail that wakes it).  Deferred mail is still delivered in (sender, seq) order
    with the rest, so what a brain sees stays a function of the step order alone.

    Deferred: acknowledgements (the sender resends after ``RESEND_PERIODS`` · T_m, far
    longer than any receiver sleeps), map patches and achievement reports (read at the
    receiver's next decision: the manager's T_m boundary, the planner's next assignment)
    and progress that is not the end.  Everything that asks for a decision wakes.
    Without this, an explorer's patch woke the manager, whose acknowledgement woke the
    explorer, whose next patch woke the manager: a superstep every quantum for ever.

    Also deferred: task scores (the planner reads them only when it assigns, and whatever
    wakes it to assign delivers them first) and an explorer's state that asks for nothing:
    its answer to an assignment, and every periodic report (an explorer left without a
    world is looked at again at the planner's own boundary anyway).  Both came after
    every T_m boundary and woke the planner to decide nothing: a release per T_m, and a
    superstep of its own where the task scores came (they arrive a quantum after the
    manager's step).  Table 1 runs take 15–20 % fewer supersteps without them.
    """
    if isinstance(body, PatchAck | Patch | Achievement | TaskScores):
        return False
    if isinstance(body, Progress):
        return body.finished
    if isinstance(body, ExplorerState):
        return not body.periodic and (body.done or body.local_world < 0)
    return True


BODY_TYPES: tuple[type[_Body], ...] = (
    Assign,
    TaskScores,
    Achievement,
    Patch,
    PatchAck,
    AreaAssign,
    ExplorerState,
    Progress,
)
