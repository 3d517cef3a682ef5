"""The brain interface (see :mod:`agents.brains`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from protocol.bodies import TeamBody
from protocol.messages import RobotObs, Watch, WorldCommand


@dataclass(frozen=True, slots=True)
class StepInput:
    step: int
    now: float  # sim seconds
    mails: tuple[tuple[str, TeamBody], ...] = ()  # (sender, body), ordered by (sender, seq)
    obs: RobotObs | None = None
    failed: frozenset[str] = frozenset()  # robots the runtime saw fail completely (manager)
    readmitted: frozenset[str] = frozenset()  # failed robots whose pulse came back


@dataclass(frozen=True, slots=True)
class Record:
    """Something the brain wants in the run's event log (reallocations, PF/PP, …)."""

    event: str
    robot: str
    cause: str = ""
    detail: str = ""


@dataclass(frozen=True, slots=True)
class StepOutput:
    mails: tuple[tuple[str, TeamBody], ...] = ()  # (recipient, body)
    commands: tuple[WorldCommand, ...] = ()
    wake_at: float | None = None  # sim s; None: release me only when something happens
    records: tuple[Record, ...] = field(default=())
    watch: Watch | None = None  # wake me early on what my body senses (see Watch)


class Brain(Protocol):
    def step(self, inp: StepInput) -> StepOutput: ...


@dataclass(slots=True)
class IdleBrain:
    """A brain that does nothing: a spare, or a worker before its first assignment."""

    def step(self, inp: StepInput) -> StepOutput:
        return StepOutput()
