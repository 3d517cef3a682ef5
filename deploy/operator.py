"""The operator's side of a running team: watch its events and tokens, send it commands
and world faults, ask the manager for its health table.

Every call goes through the protocol's own runtime (:class:`~protocol.runtime.session.
Runtime`) in observer mode — no liveliness token, no pulses — so there is one Zenoh bridge
in the whole tree.  :class:`Operator` is the long-lived async link the launcher and the
scenario driver hold; :func:`send` and :func:`ask_health` are the one-shot forms the CLI
uses (``fcoord inject``, ``fcoord status``).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from typing import Any

from protocol.codec import encode
from protocol.keys import Keys
from protocol.messages import Event, HealthTable, Message
from protocol.runtime.session import AgentConfig, Runtime
from protocol.signing import Signing

LINGER_S = 0.2  # a one-shot put must leave before its session closes


class OperatorError(RuntimeError):
    """The team did not answer; the message says what was asked."""


def complete_failure_of(robot: str) -> Callable[[Event], bool]:
    """An event predicate: the manager recorded ``robot``'s complete failure."""
    return lambda e: e.event == "complete_failure" and e.robot == robot


def gone_of(robot: str) -> Callable[[Event], bool]:
    """An event predicate: the manager's coordination now treats ``robot`` as completely
    failed (its ``gone`` event; see ``Manager._tell_gone``)."""
    return lambda e: e.event == "gone" and e.robot == robot


def takeover_from(manager: str, after: int = 0) -> Callable[[Event], bool]:
    """An event predicate: a standby took over from ``manager`` with an epoch past
    ``after`` (the epoch in force when the fault was made: a robot that stood by again and
    managed once more must not match its earlier takeover)."""

    def pred(e: Event) -> bool:
        if e.event != "takeover" or e.term <= after:
            return False
        try:
            return bool(json.loads(e.detail or "{}").get("from") == manager)
        except ValueError:
            return False

    return pred


def _config(endpoint: str, team_id: str, auth: tuple[tuple[str, str], ...] = (),
            signing: Signing | None = None) -> AgentConfig:  # fmt: skip
    return AgentConfig(
        signing=signing,
        robot="operator",
        tier="base",
        team_id=team_id,
        connect=(endpoint,),
        lease_ms=None,
        announce=False,
        zenoh_cfg=auth,
    )


class Operator:
    """A live link to a team: ``async with Operator(endpoint, team_id) as op: …``.

    ``events`` holds every manager event seen; ``live`` the agents whose liveliness token
    is present; ``on_event`` is called on the event loop for each new event.
    """

    def __init__(
        self, endpoint: str, team_id: str = "default", auth: tuple[tuple[str, str], ...] = (),
        signing: Signing | None = None,
    ) -> None:  # fmt: skip
        """``auth``: the operator's credentials (``deploy.secrets.credentials``), and
        ``signing`` its signing key (``deploy.secrets.load_signing``), if the run has any."""
        self.rt = Runtime(_config(endpoint, team_id, auth, signing))
        self.keys: Keys = self.rt.keys
        self.events: list[Event] = []
        self.live: set[str] = set()
        self.manager = ""  # the active manager, as the events say (handover, takeovers)
        self.term = 0  # its epoch: events of older epochs are a stale manager's
        self.on_event: Callable[[Event], None] | None = None
        self._waiters: list[tuple[Callable[[Event], bool], asyncio.Future[Event]]] = []
        self._dispatch: asyncio.Task[None] | None = None

    async def open(self) -> None:
        await self.rt.open()
        self.rt.subscribe(self.keys.events, self._on_event)
        self.rt.watch_liveliness(self.keys.all_alive, self._on_token)
        self._dispatch = asyncio.create_task(self.rt.dispatch_loop(), name="operator-inbox")

    async def close(self) -> None:
        if self._dispatch is not None:
            self._dispatch.cancel()
            await asyncio.gather(self._dispatch, return_exceptions=True)
            self._dispatch = None
        await self.rt.close()

    async def __aenter__(self) -> Operator:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # --- watching ------------------------------------------------------------------------
    def _on_token(self, key: str, present: bool) -> None:
        name = self.keys.sender_of(key)
        if present:
            self.live.add(name)
        else:
            self.live.discard(name)

    def _on_event(self, key: str, message: Message) -> None:
        if not isinstance(message, Event):
            return
        if message.event == "manager" and message.cause == "handover" and not self.manager:
            self.manager, self.term = message.robot, max(self.term, message.term)
        elif message.event == "takeover" and message.term > self.term:
            self.manager, self.term = message.robot, message.term
        self.events.append(message)
        if self.on_event is not None:
            self.on_event(message)
        for pred, fut in list(self._waiters):
            if not fut.done() and pred(message):
                fut.set_result(message)

    def watch(self, key: str, handler: Callable[[Message], None]) -> None:
        """Call ``handler`` on the event loop for every valid message on ``key``."""
        self.rt.subscribe(key, lambda _key, message: handler(message))

    async def wait_event(
        self, pred: Callable[[Event], bool], within: float, since: int = 0
    ) -> Event:
        """The first event (already seen from ``events[since]`` on, or coming) that
        satisfies ``pred``."""
        for ev in self.events[since:]:
            if pred(ev):
                return ev
        fut: asyncio.Future[Event] = asyncio.get_running_loop().create_future()
        entry = (pred, fut)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(within):
                return await fut
        finally:
            self._waiters.remove(entry)

    # --- acting ----------------------------------------------------------------------------
    def publish(self, key: str, message: Message) -> None:
        self.rt.publish(key, message)

    def put_once(self, key: str, message: Message) -> None:
        """A put without a declared publisher (a one-shot: nothing to match first)."""
        if self.rt.config.signing is not None:
            message = self.rt.config.signing.sign(message)
        self.rt.put_raw(key, encode(message, self.rt.config.team_id))

    async def health(self, within: float = 2.0) -> HealthTable:
        """The active manager's health table (``manager/status``)."""
        tables = [
            r for r in await self.rt.query(self.keys.status, within) if isinstance(r, HealthTable)
        ]
        table = speaking_table(tables)
        if table is not None:
            return table
        raise OperatorError(f"the manager did not answer on {self.keys.status} within {within} s")


def speaking_table(tables: list[HealthTable]) -> HealthTable | None:
    """Every grandmother answers a status query; the active one of the newest epoch speaks
    for the team (a stale manager that has not yet heard of the takeover is outranked)."""
    active = [t for t in tables if t.role == "active"]
    pool = active or tables
    return max(pool, key=lambda t: t.term) if pool else None


# --- one-shot forms for the CLI ---------------------------------------------------------------
def send(
    endpoint: str, team_id: str, key: Callable[[Keys], str], message: Message,
    auth: tuple[tuple[str, str], ...] = (), signing: Signing | None = None,
) -> None:  # fmt: skip
    """Put one message on ``key(keys)`` and let it leave before closing."""

    async def go() -> None:
        async with Operator(endpoint, team_id, auth, signing) as op:
            op.put_once(key(op.keys), message)
            await asyncio.sleep(LINGER_S)

    asyncio.run(go())


def ask_health(endpoint: str, team_id: str, timeout: float,
               auth: tuple[tuple[str, str], ...] = ()) -> HealthTable | None:  # fmt: skip
    """The manager's health table, or ``None`` if it did not answer within ``timeout``."""

    async def go() -> HealthTable | None:
        async with Operator(endpoint, team_id, auth) as op:
            try:
                return await op.health(timeout)
            except OperatorError:
                return None

    result: Any = asyncio.run(go())
    return result  # type: ignore[no-any-return]
