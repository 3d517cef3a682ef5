"""Message models: frozen pydantic models in one tagged union on ``kind``.

The wire rules are in :mod:`protocol.codec`.  Field names are short but whole words;
units are SI and named in each field's description.  Later issues add message kinds
here; a kind is never renamed or re-used with other fields (bump ``SCHEMA_VERSION``).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from protocol.bodies import GroupTask, TeamBody

SCHEMA_VERSION = 14
"""Version of the wire schema.  A message with another ``v`` is rejected."""

Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]
SimTime = Annotated[float, Field(ge=0.0, le=1e9, allow_inf_nan=False)]
WallTime = Annotated[float, Field(ge=0.0, le=1e11, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=0, le=2**62)]
Tier = Literal["grandmother", "mother", "daughter", "base", "world", "operator"]


class _Message(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    sender: Name


Term = Annotated[int, Field(ge=1, le=2**62)]
"""A manager epoch: 1 for the manager the base station named, +1 at every takeover."""


class Pulse(_Message):
    """Heartbeat, every ``pulse_period`` of wall time.  ``sim_time``: the sender's latest.
    ``term``: set by the active manager only (its epoch), so every robot that watches the
    managers' pulses learns of a takeover within a pulse period."""

    kind: Literal["pulse"] = "pulse"
    tier: Tier
    seq: Count
    sim_time: SimTime
    term: Term | None = None
    incarnation: Count = 0  # the sender process's start (ns); (incarnation, seq) only grows
    standbys: tuple[Name, ...] = Field(default=(), max_length=16)  # the active manager's


class Status(_Message):
    """A worker's status report (the runtime foundation's stand-in for achievement data)."""

    kind: Literal["status"] = "status"
    tier: Tier
    state: Literal["idle", "working", "stopped"]
    sim_time: SimTime
    tasks: tuple[Name, ...] = ()
    rejected: Count = 0
    rejected_by: dict[Annotated[str, Field(max_length=32)], Count] = Field(
        default_factory=dict, max_length=32)  # by reason (protocol.errors.REJECT_CODES)
    seq: Count = 0  # per sender, as a pulse's: (incarnation, seq) only grows
    incarnation: Count = 0


class Command(_Message):
    """A command to one robot, from the manager or the operator.

    ``stop``: halt activity and report ``stopped``; ``resume``: back to ``idle``;
    ``shutdown``: exit cleanly; ``stall``: block the agent's event loop for ``seconds``
    of wall time (fault injection: a hang inside Python that keeps the Zenoh token).
    """

    kind: Literal["command"] = "command"
    target: Name
    action: Literal["stop", "resume", "shutdown", "stall"]
    seconds: Annotated[float, Field(ge=0.0, le=60.0)] = 0.0
    seq: Count = 0  # per sender, only grows (nanoseconds since the epoch): a replay is older
    sig: Annotated[bytes, Field(max_length=64)] = b""  # Ed25519 (protocol.signing)


class Handover(_Message):
    """Level A → level B: the group task and the team file (TOML text), resent until acked."""

    kind: Literal["handover"] = "handover"
    manager: Name
    group_task: Literal["explore"]
    team_toml: Annotated[str, Field(max_length=1_000_000)]
    seq: Count
    task: GroupTask | None = None
    sig: Annotated[bytes, Field(max_length=64)] = b""  # Ed25519 (protocol.signing)


class HandoverAck(_Message):
    kind: Literal["handover_ack"] = "handover_ack"
    seq: Count


class Clock(_Message):
    """The world's simulated time (sim seconds since the world started)."""

    kind: Literal["clock"] = "clock"
    sim_time: SimTime
    speed: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]  # 0 means "as fast as possible"


#: ``Event.cause`` of the manager's ``exploration_stalled`` when no live robot can plan: the
#: world puts it, with the event's detail (``"m1: failed; m2: partial failure in planner"``:
#: each robot that could plan, and why it cannot), in the run's ``ended_because``.
NO_PLANNER = "no planner-capable robot alive"


class Event(_Message):
    """A manager event: ``complete_failure``, ``readmitted``, ``alive``, ``handover``, …"""

    kind: Literal["event"] = "event"
    event: Annotated[str, Field(min_length=1, max_length=64)]
    robot: Name
    cause: Annotated[str, Field(max_length=64)] = ""
    wall_time: WallTime
    sim_time: SimTime
    detail: Annotated[str, Field(max_length=4096)] = ""
    term: Annotated[int, Field(ge=0, le=2**62)] = 0  # the recording manager's epoch


class HealthEntry(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    robot: Name
    tier: Tier
    health: Literal["unknown", "alive", "suspect", "failed"]
    role: Annotated[str, Field(max_length=64)] = ""
    last_pulse_age_s: Annotated[float, Field(ge=-1.0)] = -1.0
    rejected: Count = 0
    rejected_by: dict[str, Count] = Field(default_factory=dict)  # by reason
    # The manager's last monitoring figures for the robot's first task (eq 11-12, 15):
    # TES_tm, OTES_tm and TS; None before the first assessment or for an unassigned robot.
    task: Annotated[str, Field(max_length=64)] = ""
    tes: Annotated[float, Field(ge=-1e9, le=1e9, allow_inf_nan=False)] | None = None
    otes: Annotated[float, Field(ge=-1e9, le=1e9, allow_inf_nan=False)] | None = None
    ts: Annotated[float, Field(ge=-1e9, le=1e9, allow_inf_nan=False)] | None = None


class HealthTable(_Message):
    """The manager's view of every robot (reply to the ``manager/status`` query)."""

    kind: Literal["health_table"] = "health_table"
    sim_time: SimTime
    entries: tuple[HealthEntry, ...]
    rejected: dict[str, Count] = Field(default_factory=dict)
    term: Annotated[int, Field(ge=0, le=2**62)] = 0  # the answering manager's epoch
    role: Literal["active", "standby", "candidate", "fenced"] = "active"
    standbys: tuple[Name, ...] = ()


# --- the superstep protocol (world <-> agents), see worldsim/server.py -------------------
Cells = Annotated[bytes, Field(max_length=4 * 1024 * 1024)]
"""Flat cell indices (row * width + col) as little-endian int32 bytes."""


class Waypoint(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    x: Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
    y: Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]


class RobotObs(BaseModel):
    """What one robot sensed since its last release (metres, radians, sim seconds)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    x: float
    y: float
    heading: float
    moving: bool
    path_done: bool = False
    blocked: bool = False
    distance: Annotated[float, Field(ge=0.0)] = 0.0  # metres travelled since last release
    free_cells: Cells = b""  # cells the line scanner saw free
    hit_cells: Cells = b""  # cells where a ray ended on an obstacle (never also in free_cells)
    scans: Count = 0


class Tick(_Message):
    """World → agent: superstep ``step`` at ``sim_time``.  ``expect``: per sender, the seq
    after the last mail it had numbered for this agent when the release was made — take
    every mail of that sender up to it first (:class:`protocol.superstep.StepBook`).
    ``term``: the manager epoch in force as the world knows it (the handover's, or its
    latest takeover's; 0 before the handover), so that fencing at a release does not hang
    on when a new manager's pulse happened to arrive."""

    kind: Literal["tick"] = "tick"
    step: Count
    sim_time: SimTime
    expect: dict[Name, Count] = Field(default_factory=dict)
    obs: RobotObs | None = None
    term: Annotated[int, Field(ge=0, le=2**62)] = 0


class FollowPath(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    op: Literal["follow"] = "follow"
    waypoints: tuple[Waypoint, ...] = Field(max_length=100_000)


class Halt(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    op: Literal["halt"] = "halt"


WorldCommand = Annotated[FollowPath | Halt, Field(discriminator="op")]


class Watch(BaseModel):
    """Agent → world, with its ``Done``: release me early — as for a body event, on the
    next ``align`` point of sim time — when one of my body's line scans sees any of the
    ``seen`` cells (free or hit), ends on an obstacle in any of the ``hit`` cells, or is
    taken from inside ``box`` (``x0, y0, x1, y1`` metres).  Holds until my next release.

    This is how a moving explorer learns that its goal was seen, that its path is blocked
    or that it has reached its local world without waking to poll for it.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    seen: Cells = b""
    hit: Cells = b""
    box: (
        tuple[
            Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)],
            Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)],
            Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)],
            Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)],
        ]
        | None
    ) = None

    @property
    def empty(self) -> bool:
        return not self.seen and not self.hit and self.box is None


class Done(_Message):
    """Agent → world: finished ``step`` (``-1``: ready to start), mails sent per peer (and
    how many of those need not wake the peer: ``lazy``, see :func:`protocol.bodies.wakes`),
    commands for its body, and when it wants to be released again (``None``: only when
    something happens — a mail that wakes, a body event, a watch)."""

    kind: Literal["done"] = "done"
    step: Annotated[int, Field(ge=-1, le=2**62)]
    sent: dict[Name, Count] = Field(default_factory=dict)
    lazy: dict[Name, Count] = Field(default_factory=dict)
    upto: dict[Name, Count] = Field(default_factory=dict)  # per peer mailed: its next seq
    commands: tuple[WorldCommand, ...] = ()
    wake_at: Annotated[float, Field(ge=0.0, le=1e9, allow_inf_nan=False)] | None = None
    watch: Watch | None = None


class Fault(BaseModel):
    """A fault the world applies to a robot's body (poor performance / partial failure)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    robot: Name
    fault: Literal["degrade", "sensor", "drive", "kill", "clear"]
    factor: Annotated[float, Field(ge=0.0, le=10.0)] = 1.0


class WorldControl(_Message):
    """Operator/driver → world: apply faults, resume after a breakpoint, or stop.

    ``killed`` (with ``resume``): the robots whose processes the driver SIGKILLed at that
    breakpoint.  The world drops them there — out of its barrier, a body stopped for good
    where it stands — and not at whatever later superstep its own judgement of their
    tokens' loss lands (wall time, so not the same in every run)."""

    kind: Literal["world_control"] = "world_control"
    action: Literal["faults", "resume", "finish"]
    faults: tuple[Fault, ...] = ()
    breakpoint: SimTime = 0.0
    killed: tuple[Name, ...] = ()


class WorldStatus(_Message):
    """World → driver: running (with progress), paused at ``breakpoint``, or finished
    (``outcome`` says how: ``complete``, ``stalled``, ``timeout`` or ``no_manager``).
    ``coverage`` is the ground-truth fraction of the explorable area seen (0–1), ``live``
    the robots the world waits for.  ``term`` and ``manager``: the newest manager epoch the
    world knows, and its manager.  A grandmother that missed a takeover learns it from
    them and steps down.  That happens to one stopped while its standby took over, when the
    standby has died by the time it is resumed: nobody else would tell it, and the team
    would have no manager."""

    kind: Literal["world_status"] = "world_status"
    state: Literal["running", "paused", "finished"]
    step: Count
    sim_time: SimTime
    breakpoint: SimTime | None = None
    outcome: Literal["", "complete", "stalled", "timeout", "no_manager"] = ""
    coverage: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    live: Count | None = None
    term: Term | None = None
    manager: Name | None = None


class Rejected(_Message):
    """World → agent: a command or fault it refused, and why (also counted by the world)."""

    kind: Literal["rejected"] = "rejected"
    to: Name
    what: Annotated[str, Field(max_length=64)]
    reason: Annotated[str, Field(max_length=1024)]


class Mail(_Message):
    """Agent → agent mail, delivered at the next superstep (``step`` is the sender's).
    ``term``: the sender's manager epoch when the sender is the active manager (a receiver
    drops manager mail of an epoch older than the highest it has seen)."""

    kind: Literal["mail"] = "mail"
    to: Name
    step: Count
    seq: Count
    body: TeamBody
    term: Term | None = None
    sig: Annotated[bytes, Field(max_length=64)] = b""  # Ed25519 when the sender signs


class MailRequest(_Message):
    """Receiver → sender (a query on ``<sender>/outbox/<receiver>``): resend these mails;
    every seq below ``floor`` has been taken and may be forgotten."""

    kind: Literal["mail_request"] = "mail_request"
    seqs: tuple[Count, ...] = Field(max_length=4096)
    floor: Count = 0


class MailBatch(_Message):
    """Sender → receiver: the reply to a :class:`MailRequest` (those it still holds)."""

    kind: Literal["mail_batch"] = "mail_batch"
    mails: tuple[Mail, ...] = ()


class ReplicaEntry(BaseModel):
    """One release of the active manager: exactly what its brain was handed, so a standby
    stepping its own copy of the brain on the same entries holds the same state."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    index: Count
    term: Term
    step: Count
    now: SimTime
    mails: tuple[tuple[Name, TeamBody], ...] = ()
    failed: tuple[Name, ...] = ()
    readmitted: tuple[Name, ...] = ()


class Replicate(_Message):
    """Active manager → standby (a query on ``<standby>/replica``): append these entries
    (``entries[0].index`` follows what the standby holds; 0 starts a new replica from the
    handover ``team_toml`` and ``task``)."""

    kind: Literal["replicate"] = "replicate"
    term: Term
    manager: Name  # whose brain the entries are for
    entries: tuple[ReplicaEntry, ...] = Field(max_length=4096)
    standbys: tuple[Name, ...] = ()  # every standby the manager replicates to, in order
    log_length: Count = 0  # how many entries the manager holds (the standby is caught up
    # once it holds as many: only then may it take over)
    team_toml: Annotated[str, Field(max_length=1_000_000)] = ""
    task: GroupTask | None = None


class ReplicaAck(_Message):
    """Standby → active manager: it holds every entry below ``upto`` of epoch ``term``;
    ``refused`` when it knows a newer epoch (the asker is stale and must step down)."""

    kind: Literal["replica_ack"] = "replica_ack"
    term: Annotated[int, Field(ge=0, le=2**62)]
    upto: Count
    refused: bool = False


class MapSnapshot(_Message):
    """Active manager → anyone watching (``manager/map``): its global map, for views and
    recordings (``fcoord watch``, Foxglove, ``run.mcap``); no robot decides on it.

    ``cells`` is the zlib-compressed int8 row-major ``rows × cols`` grid of ROS
    OccupancyGrid values (−1 unknown, 0 free, 100 occupied); ``bog`` the task's prior bog
    layer as ``numpy.packbits`` of the row-major mask (empty: no bog).  Decode both with
    :mod:`protocol.mapgrid`.  ``final`` marks the snapshot sent when the run finished (equal
    to ``RUN/global_map.npy``)."""

    kind: Literal["map_snapshot"] = "map_snapshot"
    sim_time: SimTime
    term: Annotated[int, Field(ge=0, le=2**62)] = 0
    seq: Count
    rows: Annotated[int, Field(ge=1, le=100_000)]
    cols: Annotated[int, Field(ge=1, le=100_000)]
    resolution: Annotated[float, Field(gt=0.0, le=100.0)]
    cells: Annotated[bytes, Field(max_length=8 * 1024 * 1024)]
    bog: Annotated[bytes, Field(max_length=8 * 1024 * 1024)] = b""
    final: bool = False


class WorldTile(BaseModel):
    """One local world of a planner's plan: cells ``[row0, row1) × [col0, col1)``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    world: Annotated[int, Field(ge=0, le=1_000_000)]
    row0: Annotated[int, Field(ge=0, le=100_000)]
    col0: Annotated[int, Field(ge=0, le=100_000)]
    row1: Annotated[int, Field(ge=1, le=100_000)]
    col1: Annotated[int, Field(ge=1, le=100_000)]
    state: Literal["open", "done"]  # done: explored, reported done, or nothing reachable left
    bog: bool = False  # more than the planner's bog share: for tracked explorers
    explorer: Name | None = None  # who holds it now
    unexplored_m2: Annotated[float, Field(ge=0.0, le=1e12, allow_inf_nan=False)] = 0.0


class WorldPlan(_Message):
    """A planner → anyone watching (``<planner>/worlds``): its local worlds and who explores
    which, for views and recordings (``fcoord watch``, Foxglove, ``run.mcap``); no robot
    decides on it.  Sent when the plan changes and every few sim seconds; an empty
    ``tiles`` says the sender no longer plans."""

    kind: Literal["world_plan"] = "world_plan"
    sim_time: SimTime
    seq: Count
    resolution: Annotated[float, Field(gt=0.0, le=100.0)]
    tiles: tuple[WorldTile, ...] = Field(default=(), max_length=4096)


Message = Annotated[
    Pulse
    | Status
    | Command
    | Handover
    | HandoverAck
    | Clock
    | Event
    | HealthTable
    | Tick
    | Done
    | WorldControl
    | WorldStatus
    | Rejected
    | Mail
    | MailRequest
    | MailBatch
    | Replicate
    | ReplicaAck
    | MapSnapshot
    | WorldPlan,
    Field(discriminator="kind"),
]
MESSAGE_TYPES: tuple[type[_Message], ...] = (
    Pulse,
    Status,
    Command,
    Handover,
    HandoverAck,
    Clock,
    Event,
    HealthTable,
    Tick,
    Done,
    WorldControl,
    WorldStatus,
    Rejected,
    Mail,
    MailRequest,
    MailBatch,
    Replicate,
    ReplicaAck,
    MapSnapshot,
    WorldPlan,
)
MESSAGE_ADAPTER: TypeAdapter[Message] = TypeAdapter(Message)
