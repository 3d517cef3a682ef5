"""The agent runtime every tier uses: session, liveliness, pulse, inbox, shutdown.

One :class:`Runtime` per robot.  It opens a Zenoh session from :class:`AgentConfig`
(client to a router on 127.0.0.1 by default, multicast scouting off, the lease
configurable), declares the liveliness token ``fcoord/<team>/<robot>/alive`` and keeps
a reference to it, publishes a :class:`~protocol.messages.Pulse` every ``pulse_period``
of wall time, and routes every received sample through one inbox into handlers on the
event loop.  Invalid messages are counted per key, logged with key and sender, and
dropped (:class:`~protocol.errors.RemoteProtocolError`).

:func:`serve` runs one role under one root ``asyncio.TaskGroup`` and shuts down on
SIGTERM/SIGINT (token withdrawn, session closed); SIGKILL needs nothing from us.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import zenoh

from protocol.codec import decode, encode
from protocol.errors import RemoteProtocolError
from protocol.keys import Keys
from protocol.messages import Clock, Command, Message, Pulse, Status, Tier
from protocol.runtime.bridge import Inbox, Received
from protocol.signing import Signing

log = logging.getLogger("fcoord.runtime")

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

MessageHandler = Callable[[str, Message], Awaitable[None] | None]
TokenHandler = Callable[[str, bool], Awaitable[None] | None]
QueryHandler = Callable[[str, bytes], Awaitable[Message] | Message]


@dataclass(frozen=True, slots=True)
class AgentConfig:
    """How one agent joins the team.  Times in wall seconds."""

    robot: str
    tier: Tier
    team_id: str = "default"
    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ()
    pulse_period: float = 0.1
    lease_ms: int | None = 1000
    zenoh_cfg: tuple[tuple[str, str], ...] = ()  # extra (KEY, JSON5 VALUE) pairs
    exit_with_parent: int | None = None  # stop if this parent pid goes away
    # False for an observer (the launcher, operator tools): no liveliness token and no
    # pulses, so nobody counts it as a member of the team.
    announce: bool = True
    # Where to write the rejection counters (by reason and by key) when the agent leaves.
    rejections_file: Path | None = None
    # Our signing key and the signers' public keys (protocol.signing); None: nothing is
    # signed or checked (an insecure run).
    signing: Signing | None = None

    def __post_init__(self) -> None:
        if self.pulse_period <= 0:
            raise ValueError(f"pulse_period must be > 0 s, got {self.pulse_period}")
        if self.lease_ms is not None and self.lease_ms < 100:
            raise ValueError(f"lease_ms must be >= 100, got {self.lease_ms}")
        if self.mode not in ("client", "peer", "router"):
            raise ValueError(f"mode must be client, peer or router, got {self.mode!r}")

    def zenoh_config(self) -> zenoh.Config:
        return zenoh_config(self.mode, self.connect, self.listen, self.lease_ms, self.zenoh_cfg)


SHARED_MEMORY = "false"
"""Zenoh's shared-memory transport, off everywhere.  Each SHM transport leases 8 counters of
one per-process metadata segment (about 2 800), so one process held at most ~350 sessions:
500 robots hosted as tasks failed to start at the 352nd (the router closed its OpenSyn).
Nothing here sends buffers large enough for SHM to pay, and across machines it is unused."""


def zenoh_config(
    mode: str,
    connect: tuple[str, ...] = (),
    listen: tuple[str, ...] = (),
    lease_ms: int | None = None,
    extra: tuple[tuple[str, str], ...] = (),
) -> zenoh.Config:
    """A Zenoh config with explicit endpoints and multicast scouting off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", SHARED_MEMORY)
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        # Reconnect fast after a router restart or a partition (DESIGN.md, measured).
        conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 500}')
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if mode == "router" and not connect:
        no_scouting_wait(conf)
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    for key, value in extra:
        try:
            conf.insert_json5(key, value)
        except Exception as exc:
            raise ValueError(f"zenoh config {key}={value!r}: {exc}") from exc
    return conf


def no_scouting_wait(conf: zenoh.Config) -> None:
    """A router with nobody to connect to returns from ``zenoh.open`` at once.

    Zenoh 1.x spends ``scouting/delay`` (500 ms by default: "the period dedicated to
    scouting remote peers before attempting other operations") inside a router's
    ``open``; with multicast off and no endpoint to connect to there is nothing to find,
    so that was half a second of every run's set-up (measured: 0.50 s → 0.001 s).  A router
    that connects to another keeps the delay, which covers its first link."""
    conf.insert_json5("scouting/delay", "0")


class Role(Protocol):
    """What a tier plugs into the runtime."""

    async def run(self, rt: Runtime) -> None: ...


@dataclass(slots=True)
class _Route:
    kind: str  # "message" | "token" | "query"
    handler: Any
    entity: Any = None  # the zenoh Subscriber / Queryable, kept referenced
    kinds: tuple[type, ...] = ()  # the message kinds this key carries (empty: any)


class ShutdownRequested(Exception):
    """Raised inside the root task group to end it in order."""


PULSE_STREAMS_KEPT = 4096  # (sender, incarnation) streams remembered, the oldest forgotten
def _advance(seen: dict[str, tuple[int, int]], sender: str, mark: tuple[int, int]) -> bool:
    """Record ``mark`` (incarnation, seq) for ``sender`` if it is past the last seen one."""
    last = seen.get(sender)
    if last is not None and mark <= last:
        return False
    seen[sender] = mark
    return True


LOG_FIRST_REJECTS = 20  # per reason; after that every 1000th is logged, all are counted
DISPATCH_SLICE = 32  # messages dispatched before the other tasks get a turn


@dataclass(slots=True)
class Runtime:
    """A robot's live connection to its team (use via :func:`serve` or ``async with``)."""

    config: AgentConfig
    keys: Keys = field(init=False)
    sim_time: float = 0.0
    term: int | None = None  # our manager epoch while we are the active manager (pulses say it)
    standbys: tuple[str, ...] = ()  # ... and our standbys (pulses name them)
    rejected: Counter[str] = field(default_factory=Counter)  # by key
    rejected_by: Counter[str] = field(default_factory=Counter)  # by reason (REJECT_CODES)
    sent: int = 0
    # This process's start (ns since the epoch): a restarted robot pulses with a higher one,
    # so (incarnation, seq) only grows and a replayed pulse is told apart from a new one.
    incarnation: int = field(default_factory=time.time_ns)
    _pulse_seen: dict[str, tuple[int, int]] = field(default_factory=dict)
    _pulse_streams: dict[tuple[str, int], int] = field(default_factory=dict)  # last seq each
    _report_seen: dict[str, tuple[int, int]] = field(default_factory=dict)
    doubled: Counter[str] = field(default_factory=Counter)  # pulses of a second live stream
    on_doubled: Callable[[str], None] | None = None  # ... called with the robot's name
    _command_seq: dict[str, int] = field(default_factory=dict)
    # A session shared by every agent hosted in this process (``--hosting tasks``): one
    # link to the router instead of one per agent; never closed here.  Local delivery is
    # synchronous in the publishing thread.  With a session each, 500 agents in one
    # process lost their tokens by the hundred during start-up (see the launcher).
    shared: Any = None
    _session: Any = None
    _token: Any = None
    _pulse_pub: Any = None
    _publishers: dict[str, zenoh.Publisher] = field(default_factory=dict)
    _routes: list[_Route] = field(default_factory=list)
    _inbox: Inbox | None = None
    _stop: asyncio.Event = field(default_factory=asyncio.Event)
    _pulse_seq: int = 0

    def __post_init__(self) -> None:
        self.keys = Keys(self.config.team_id)

    @property
    def name(self) -> str:
        return self.config.robot

    @property
    def inbox(self) -> Inbox:
        assert self._inbox is not None, "runtime not started"
        return self._inbox

    # --- lifecycle ---------------------------------------------------------------------
    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._inbox = Inbox(loop)
        self._session = self.shared if self.shared is not None else await asyncio.to_thread(
            zenoh.open, self.config.zenoh_config())
        if self.config.announce:
            self._token = self._session.liveliness().declare_token(self.keys.alive(self.name))
            self._pulse_pub = self._session.declare_publisher(self.keys.pulse(self.name))
        self.subscribe(self.keys.clock, self._on_clock, (Clock,))

    async def close(self) -> None:
        for route in self._routes:
            if route.entity is not None:
                with contextlib.suppress(Exception):
                    route.entity.undeclare()
        self._routes.clear()
        if self._token is not None:
            with contextlib.suppress(Exception):
                self._token.undeclare()
            self._token = None
        publishers = [*self._publishers.values(), self._pulse_pub]
        self._publishers.clear()
        self._pulse_pub = None
        if self._session is not None:
            session, self._session = self._session, None
            if session is self.shared:  # others still use it: withdraw only what is ours
                for pub in publishers:
                    if pub is not None:
                        with contextlib.suppress(Exception):
                            pub.undeclare()
                return
            with contextlib.suppress(Exception):
                session.close()

    async def __aenter__(self) -> Runtime:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def request_stop(self) -> None:
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # --- subscriptions -------------------------------------------------------------------
    def subscribe(
        self, key_expr: str, handler: MessageHandler, kinds: tuple[type, ...] = ()
    ) -> None:
        """Deliver every valid message published on ``key_expr`` to ``handler(key, msg)``;
        with ``kinds``, a valid message of another kind is rejected (``wrong_kind``)."""
        route = len(self._routes)
        sub = self._session.declare_subscriber(key_expr, self.inbox.sample_callback(route))
        self._routes.append(_Route("message", handler, sub, kinds))

    def watch_liveliness(self, key_expr: str, handler: TokenHandler) -> None:
        """Call ``handler(key, present)`` for tokens now present and on every PUT/DELETE."""
        route = len(self._routes)
        sub = self._session.liveliness().declare_subscriber(
            key_expr, self.inbox.sample_callback(route), history=True
        )
        self._routes.append(_Route("token", handler, sub))

    def serve_queries(self, key_expr: str, handler: QueryHandler) -> None:
        """Answer queries on ``key_expr`` with the message ``handler(key, payload)`` returns."""
        route = len(self._routes)
        q = self._session.declare_queryable(key_expr, self.inbox.query_callback(route))
        self._routes.append(_Route("query", handler, q))

    # --- publishing ------------------------------------------------------------------------
    def publish(self, key: str, message: Message) -> None:
        if self.config.signing is not None:
            message = self.config.signing.sign(message)
        self.declare(key).put(encode(message, self.config.team_id))
        self.sent += 1

    def listened(self, key: str) -> bool:
        """Whether a subscriber (in this session, or elsewhere through the router) matches
        ``key`` now.  For messages only watchers read (the map, the local worlds): nobody
        watching, they need not be built — on a Table 1 run the manager's map snapshot
        alone was 3 % of the run.  Zenoh keeps the answer current as subscribers come and
        go; one that has just come may miss a message, as it would have missed the ones
        before it came."""
        # (zenoh's stub types the property as bool; it is a MatchingStatus, as in Rust)
        status: Any = self.declare(key).matching_status
        return bool(status.matching)

    def declare(self, key: str) -> zenoh.Publisher:
        """The publisher for ``key``, declared now if it is not yet.  Declaring ahead of the
        first put matters: a put on a freshly declared publisher can be dropped before
        Zenoh has matched it with the subscribers already there."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._session.declare_publisher(key)
            self._publishers[key] = pub
        return pub

    async def query(
        self, key: str, within: float, payload: Message | None = None
    ) -> list[Message]:
        """Ask every queryable on ``key`` (with ``payload``, if any); the valid replies
        (invalid ones are rejected and counted).

        Every queryable, every reply: Zenoh's defaults (target ``BEST_MATCHING``, and
        ``LATEST`` consolidation of replies on one key) hand a query to one of the
        grandmothers answering ``manager/status`` and keep one reply, so a status query
        often heard only the standby, which knows no health.  Who speaks is the caller's
        choice (:func:`deploy.operator.speaking_table`)."""
        data = encode(payload, self.config.team_id) if payload is not None else None
        every = {"target": zenoh.QueryTarget.ALL, "consolidation": zenoh.ConsolidationMode.NONE}
        # Replies are collected on Zenoh's thread and handed over once, when Zenoh drops
        # the handler (every reply in, or ``within`` passed): a thread of ours blocking on
        # the replies cost two more thread hops per query (206 µs against 57-68 µs for a
        # 55 kB replication answered in the same process; 278 a Table 1 run, each on the
        # manager's release).
        loop = asyncio.get_running_loop()
        done: asyncio.Future[list[bytes]] = loop.create_future()
        got: list[bytes] = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                got.append(reply.ok.payload.to_bytes())

        def finish() -> None:
            if not done.done():
                done.set_result(got)

        def on_drop() -> None:
            with contextlib.suppress(RuntimeError):  # the loop is closed: we are stopping
                loop.call_soon_threadsafe(finish)

        self._session.get(key, zenoh.handlers.Callback(on_reply, on_drop, indirect=False),
                          payload=data, timeout=within, **every)  # fmt: skip
        try:
            # (Zenoh drops the handler at ``within``; the margin is for a drop never seen.)
            # Not ``asyncio.wait_for``: on Python 3.11 it returns the result, swallowing a
            # cancellation, when the future completes as the caller is cancelled (CPython
            # gh-86296), and a cancelled health poll then went on polling: ``fcoord watch``
            # hung at Ctrl-C.  ``asyncio.timeout`` turns only its own expiry into TimeoutError.
            async with asyncio.timeout(within + 1.0):
                replies = await done
        except TimeoutError:
            replies = list(got)
        out: list[Message] = []
        for reply in replies:
            try:
                out.append(decode(reply, team=self.config.team_id, key=key))
            except RemoteProtocolError as exc:
                self.reject(exc)
        return out

    def decode(self, key: str, payload: bytes) -> Message:
        """A query's payload as a message (``RemoteProtocolError`` if it is not one)."""
        return decode(payload, team=self.config.team_id, key=key)

    def put_raw(self, key: str, payload: bytes, *, block: bool = False) -> None:
        """Publish raw bytes (fault-injection tools and tests only).  ``block``: blocking
        congestion control, for a burst that must not be dropped on our side."""
        if block:
            self._session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        else:
            self._session.put(key, payload)

    # --- loops -------------------------------------------------------------------------------
    async def pulse_loop(self) -> None:
        if not self.config.announce:
            raise RuntimeError(f"{self.name}: an observer does not pulse")
        loop = asyncio.get_running_loop()
        period = self.config.pulse_period
        next_at = loop.time()
        parent = self.config.exit_with_parent
        while True:
            self._pulse_pub.put(
                encode(
                    Pulse(
                        sender=self.name,
                        tier=self.config.tier,
                        seq=self._pulse_seq,
                        sim_time=self.sim_time,
                        term=self.term,
                        incarnation=self.incarnation,
                        standbys=self.standbys if self.term is not None else (),
                    ),
                    self.config.team_id,
                )
            )
            self._pulse_seq += 1
            if parent is not None and os.getppid() != parent:
                log.warning("%s: parent %d is gone; stopping", self.name, parent)
                self.request_stop()
            next_at += period
            now = loop.time()
            if next_at < now:  # we were blocked: do not burst, restart the schedule
                next_at = now + period
            await asyncio.sleep(next_at - now)

    async def dispatch_loop(self) -> None:
        n = 0
        while True:
            item = await self.inbox.get()
            await self.dispatch(item)
            n += 1
            if n % DISPATCH_SLICE == 0:
                # A full inbox never suspends ``get``: without this, a flood of messages
                # would starve the pulse task (and every other) until it ends.
                await asyncio.sleep(0)

    async def dispatch(self, item: Received) -> None:
        route = self._routes[item.route]
        if route.kind == "token":
            result = route.handler(item.key, item.present)
        elif route.kind == "query":
            result = None
            await self._answer(route, item)
        else:
            if not item.present:
                return  # a DELETE on a data key carries no message
            try:
                message = decode(
                    item.payload,
                    team=self.config.team_id,
                    key=item.key,
                    key_sender=self.keys.sender_of(item.key),
                )
            except RemoteProtocolError as exc:
                self.reject(exc)
                return
            if route.kinds and not isinstance(message, route.kinds):
                self.reject(RemoteProtocolError(
                    f"a {message.kind} on a key for {'/'.join(k.__name__ for k in route.kinds)}",
                    key=item.key, sender=message.sender, code="wrong_kind"))  # fmt: skip
                return
            if not self._authentic(item.key, message):
                return
            if isinstance(message, Pulse) and not self._fresh_pulse(message):
                self.reject(RemoteProtocolError(
                    f"pulse {message.incarnation}/{message.seq} not newer than the last seen",
                    key=item.key, sender=message.sender, code="replayed"))  # fmt: skip
                return
            if isinstance(message, Status) and not self._fresh_report(message):
                self.reject(RemoteProtocolError(
                    f"report {message.incarnation}/{message.seq} not newer than the last seen",
                    key=item.key, sender=message.sender, code="replayed"))  # fmt: skip
                return
            try:
                result = route.handler(item.key, message)
            except RemoteProtocolError as exc:
                self.reject(exc)
                return
        try:
            if result is not None:
                await result
        except RemoteProtocolError as exc:  # a handler refused what a peer sent
            self.reject(exc)

    async def _answer(self, route: _Route, item: Received) -> None:
        query = item.query
        try:
            reply = route.handler(item.key, item.payload)
            if asyncio.iscoroutine(reply):
                reply = await reply
            query.reply(item.key, encode(reply, self.config.team_id))
        except RemoteProtocolError as exc:
            self.reject(exc)
            with contextlib.suppress(Exception):
                query.reply_err(str(exc).encode())
        finally:
            with contextlib.suppress(Exception):
                query.drop()

    def _authentic(self, key: str, message: Message) -> bool:
        """Signed where it must be, and (a command) not a replay; rejected otherwise."""
        signing = self.config.signing
        if signing is None:
            return True
        why = signing.check(message)
        if why:
            self.reject(RemoteProtocolError(why, key=key, sender=message.sender,
                                            code="bad_signature"))  # fmt: skip
            return False
        if isinstance(message, Command):
            last = self._command_seq.get(message.sender, -1)
            if message.seq <= last:
                self.reject(RemoteProtocolError(
                    f"command seq {message.seq} not past {last}", key=key,
                    sender=message.sender, code="replayed"))  # fmt: skip
                return False
            self._command_seq[message.sender] = message.seq
        return True

    def verify(self, message: Message, key: str = "") -> bool:
        """For messages that arrive other than by a subscription (recovered mail)."""
        return self._authentic(key, message)

    def _fresh_pulse(self, pulse: Pulse) -> bool:
        """A pulse counts only if its (incarnation, seq) is past the last one of its sender
        (the same pulse heard twice, or a captured one replayed, does not)."""
        mark = (pulse.incarnation, pulse.seq)
        last = self._pulse_seen.get(pulse.sender)
        fresh = _advance(self._pulse_seen, pulse.sender, mark)
        stream = (pulse.sender, pulse.incarnation)
        before = self._pulse_streams.pop(stream, None)
        self._pulse_streams[stream] = max(pulse.seq, before if before is not None else -1)
        while len(self._pulse_streams) > PULSE_STREAMS_KEPT:
            del self._pulse_streams[next(iter(self._pulse_streams))]
        if not fresh:
            assert last is not None
            if pulse.incarnation != last[0] and before is not None and pulse.seq > before:
                # Not a replay: an older incarnation that goes on pulsing beside the newer
                # one.  Two live processes speak as this robot — its credentials are used
                # from two places (with access control, nobody else may pulse as it).
                self.doubled[pulse.sender] += 1
                if self.on_doubled is not None:
                    self.on_doubled(pulse.sender)
        return fresh

    def _fresh_report(self, report: Status) -> bool:
        """A status report counts only if its (incarnation, seq) is past its sender's last."""
        return _advance(self._report_seen, report.sender, (report.incarnation, report.seq))

    def write_rejections(self) -> None:
        """The counters, as JSON, to ``config.rejections_file`` (if set)."""
        path = self.config.rejections_file
        if path is None:
            return
        doc = {"agent": self.name, "total": self.rejected_total,
               "by_reason": dict(sorted(self.rejected_by.items())),
               "by_key": dict(sorted(self.rejected.items())),
               # dropped unread by the full inbox (the oldest go first), whatever they were
               "inbox_dropped": self._inbox.dropped if self._inbox is not None else 0}  # fmt: skip
        with contextlib.suppress(OSError):
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")

    def reject(self, exc: RemoteProtocolError) -> None:
        self.rejected[exc.key] += 1
        self.rejected_by[exc.code] += 1
        n = self.rejected_by[exc.code]
        if n <= LOG_FIRST_REJECTS or n % 1000 == 0:  # a flood must not flood the log too
            log.warning("%s: dropped message on %s from %s: %s%s", self.name, exc.key,
                        exc.sender, exc.reason,
                        f" ({n} {exc.code} so far)" if n > LOG_FIRST_REJECTS else "")

    def _on_clock(self, key: str, message: Message) -> None:
        if isinstance(message, Clock) and message.sim_time >= self.sim_time:
            self.sim_time = message.sim_time

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    async def wait_stop(self) -> None:
        await self._stop.wait()
        raise ShutdownRequested


async def serve(config: AgentConfig, role: Role, *, handle_signals: bool = True,
                session: Any = None) -> None:  # fmt: skip
    """Run ``role`` until SIGTERM/SIGINT, the role returns, or ``request_stop``.

    One root task group holds the pulse, the inbox dispatcher, the role and the stop
    watcher.  On the way out the token is withdrawn and the session closed (``session``:
    a Zenoh session shared with other agents of this process, used and left open).
    """
    loop = asyncio.get_running_loop()
    rt = Runtime(config, shared=session)
    installed: list[signal.Signals] = []
    if handle_signals:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, rt.request_stop)
            installed.append(sig)
    started = time.monotonic()
    try:
        await rt.open()
        log.info("%s (%s) joined team %s", config.robot, config.tier, config.team_id)

        async def run_role() -> None:
            await role.run(rt)
            rt.request_stop()

        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(rt.pulse_loop(), name=f"{config.robot}-pulse")
                tg.create_task(rt.dispatch_loop(), name=f"{config.robot}-inbox")
                tg.create_task(run_role(), name=f"{config.robot}-role")
                tg.create_task(rt.wait_stop(), name=f"{config.robot}-stop")
        except* ShutdownRequested:
            pass
    finally:
        rt.write_rejections()
        await rt.close()
        for sig in installed:
            loop.remove_signal_handler(sig)
        log.info("%s left after %.1f s", config.robot, time.monotonic() - started)
