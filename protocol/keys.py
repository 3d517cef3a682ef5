"""The key-expression layout, in one place.

Every key starts with ``fcoord/<team>/``.  What a robot publishes sits under a prefix
that names it, ``fcoord/<team>/<robot>/…``, and what only the manager or the operator may
publish sits apart, ``fcoord/<team>/manager/…`` and ``fcoord/<team>/operator/…``, so one
access-control rule per robot suffices (DESIGN.md, "Security and partitions").  The world
simulator publishes under ``fcoord/<team>/world/…``; the base station under
``fcoord/<team>/base/…``.

=================================  =========================================  ==========
key                                payload                                    publisher
=================================  =========================================  ==========
``<robot>/pulse``                  :class:`~protocol.messages.Pulse`           the robot
``<robot>/alive``                  liveliness token (no payload)               the robot
``<robot>/report``                 status / achievement reports               the robot
``<robot>/ack``                    acknowledgements the robot sends           the robot
``<robot>/act``                    superstep ``Done`` + commands to the world  the robot
``<robot>/mail/<peer>``            mail to a peer, delivered next superstep   the robot
``<robot>/outbox/<peer>``          queryable: mail to a peer, resent on ask   the robot
``<robot>/replica``                queryable: a standby manager's replica     the standby
``manager/cmd/<robot>``            commands to one robot                      the manager
``manager/events``                 health and coordination events             the manager
``manager/status``                 queryable: the manager's health table      the manager
``operator/cmd/<robot>``           operator commands (fault injection)        fcoord CLI
``base/handover``                  the group task and team, to the manager    base station
``world/clock``                    simulated time                             world-sim
``world/obs/<robot>``              ``Tick``: a release with observations      world-sim
``world/control``                  ``WorldControl``: faults, resume, finish   fcoord CLI
``world/status``                   ``WorldStatus``: paused, finished          world-sim
=================================  =========================================  ==========

Reserved names (``manager``, ``operator``, ``base``, ``world``, ``host``: the identity of a
process hosting agents as tasks) cannot be robot names.
"""

from __future__ import annotations

import re

ROOT = "fcoord"
RESERVED_NAMES = frozenset({"manager", "operator", "base", "world", "host"})
_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


def check_name(what: str, name: str) -> str:
    """Return ``name`` if it is a valid key chunk, else raise ``ValueError`` naming ``what``."""
    if not _NAME_RE.match(name):
        raise ValueError(f"{what} {name!r} must be 1-64 characters of A-Z a-z 0-9 _ -")
    return name


def check_robot_name(name: str) -> str:
    check_name("robot name", name)
    if name in RESERVED_NAMES:
        raise ValueError(f"robot name {name!r} is reserved ({', '.join(sorted(RESERVED_NAMES))})")
    return name


class Keys:
    """Key expressions of one team.  ``Keys("alpha").pulse("d1") == "fcoord/alpha/d1/pulse"``."""

    __slots__ = ("prefix", "team")

    def __init__(self, team: str) -> None:
        self.team = check_name("team id", team)
        self.prefix = f"{ROOT}/{team}"

    # --- published by robots -------------------------------------------------------------
    def pulse(self, robot: str) -> str:
        return f"{self.prefix}/{robot}/pulse"

    def alive(self, robot: str) -> str:
        return f"{self.prefix}/{robot}/alive"

    def report(self, robot: str) -> str:
        return f"{self.prefix}/{robot}/report"

    def ack(self, robot: str) -> str:
        return f"{self.prefix}/{robot}/ack"

    def act(self, robot: str) -> str:
        return f"{self.prefix}/{robot}/act"

    def mail(self, sender: str, recipient: str) -> str:
        return f"{self.prefix}/{sender}/mail/{recipient}"

    def outbox(self, sender: str, recipient: str) -> str:
        return f"{self.prefix}/{sender}/outbox/{recipient}"

    def replica(self, standby: str) -> str:
        return f"{self.prefix}/{standby}/replica"

    def worlds(self, planner: str) -> str:
        """A planner's local worlds and assignments (:class:`protocol.messages.WorldPlan`)."""
        return f"{self.prefix}/{planner}/worlds"

    def mail_to(self, recipient: str) -> str:
        return f"{self.prefix}/*/mail/{recipient}"

    # --- published by the manager, operator, base station and world ----------------------
    def cmd(self, robot: str) -> str:
        return f"{self.prefix}/manager/cmd/{robot}"

    def operator_cmd(self, robot: str) -> str:
        return f"{self.prefix}/operator/cmd/{robot}"

    @property
    def events(self) -> str:
        return f"{self.prefix}/manager/events"

    @property
    def map(self) -> str:
        """The active manager's global map (:class:`protocol.messages.MapSnapshot`)."""
        return f"{self.prefix}/manager/map"

    @property
    def status(self) -> str:
        return f"{self.prefix}/manager/status"

    @property
    def handover(self) -> str:
        return f"{self.prefix}/base/handover"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/world/clock"

    def obs(self, robot: str) -> str:
        return f"{self.prefix}/world/obs/{robot}"

    @property
    def world_control(self) -> str:
        return f"{self.prefix}/world/control"

    @property
    def world_status(self) -> str:
        return f"{self.prefix}/world/status"

    # --- wildcards -------------------------------------------------------------------------
    @property
    def all_pulses(self) -> str:
        return f"{self.prefix}/*/pulse"

    @property
    def all_alive(self) -> str:
        return f"{self.prefix}/*/alive"

    @property
    def all_worlds(self) -> str:
        return f"{self.prefix}/*/worlds"

    @property
    def all_reports(self) -> str:
        return f"{self.prefix}/*/report"

    @property
    def all_acks(self) -> str:
        return f"{self.prefix}/*/ack"

    @property
    def all_acts(self) -> str:
        return f"{self.prefix}/*/act"

    def sender_of(self, key: str) -> str:
        """The publisher a key names: the robot segment, or manager/operator/base/world."""
        head = self.prefix + "/"
        if not key.startswith(head):
            return "?"
        rest = key[len(head) :].split("/")
        return rest[0] if rest and rest[0] else "?"

    def robot_of(self, key: str) -> str:
        """For ``…/alive`` / ``…/pulse`` keys: the robot; for ``…/cmd/<robot>`` the target."""
        parts = key.split("/")
        return parts[-1] if parts[-2] in ("cmd", "obs") else parts[2] if len(parts) > 2 else "?"
