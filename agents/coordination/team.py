"""The team file: robots (VOM), worker tasks (VOTR, KC, KA, w_cat) and the tuning the paper
leaves open, in TOML, validated by pydantic.

Shape (paper §4 eq 1–2, §6.1 eq 10–14)::

    [devolution]
    w_lh = 1.0
    w_td = -0.1
    type_weights = { proc = 1.0, comm = 1.0, sense = 1.0, act = 1.0 }
    max_tasks_per_robot = 2
    zero_requirement = "team_max"          # or "unit"
    worker_tiers = ["mother", "daughter"]

    [monitoring]
    period = 10.0                          # T_m, sim seconds
    tes_threshold = 0.15                   # TES_T (eq 13), near zero
    otes_threshold = 0.4                   # OTES_T (eq 14)

    [manager]
    requires.proc = { benchmark = 50, memory = 2048 }
    weights.proc = { benchmark = 0.5, memory = 0.5 }

    [[tasks]]
    name = "explorer"
    quantity = 3
    requires.sense = { laser = 3.0 }
    weights.sense = { laser = 1.0 }
    achievement_weights.sense = { area = 1.0 }        # KA (eq 10)
    category_weights = { sense = 0.9, act = 0.1 }   # w_cat (eq 11)

    [[robots]]
    name = "d1"
    tier = "daughter"
    drive = "wheeled"
    capabilities.act = { base_performance = 0.3 }

Physical meaning of the sub-resources (a contract other modules rely on):

* ``proc.benchmark`` — a unitless processing score (higher is faster).
* ``proc.memory`` — memory available for map cells, in KiB (one byte per cell, so
  ``memory × 1024`` cells).
* ``comm.bandwidth`` — a unitless link score; ``comm.range`` — radio range in metres.
* ``sense.<sensor>`` — one score per sensor type, an open set.  ``sense.laser`` is the
  line scanner's maximum range in metres (absent or 0: no laser).
* ``act.battery`` — battery capacity (a unitless score, 100 = full day);
  ``act.base_size`` — footprint radius in metres; ``act.base_performance`` — nominal speed
  in m/s; ``act.manipulator`` — manipulator score (0: none).
* ``drive`` — ``"wheeled"`` or ``"tracked"``; only a tracked drive is rated for bog
  (reallocation rule 5 takes "task needs drive X now" as an input).

Open points decided here (see DESIGN.md, "The paper leaves these open"):

* The capability test is the paper's: every sub-resource the task names must satisfy
  ``robot ≥ requirement`` (a sub-resource a robot does not declare counts as 0).
* ``w_td`` defaults to **−0.1**: a robot that can also do many *other* tasks is slightly less
  valuable for this one, so specialists are used first and versatile robots stay free for
  the tasks few robots can do (with the default team, mothers are kept for planning and the
  daughters explore).  It is small against LH (a just-capable robot has LH ≈ the sum of its
  weights, ≈ 1 per weighted type), so it only reorders near-ties.
* ``type_weights`` (LH as a weighted sum of the per-type VOTS) default to 1.0 each.
* ``zero_requirement`` — see :mod:`agents.coordination.devolution`.
* ``worker_tiers`` — grandmothers are managers, never workers, by default.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = [
    "ACHIEVEMENT_CATEGORIES",
    "RESOURCE_TYPES",
    "SUB_RESOURCES",
    "Category",
    "DevolutionConfig",
    "Drive",
    "ManagerConfig",
    "MonitoringConfig",
    "ResourceType",
    "Resources",
    "RobotConfig",
    "TaskConfig",
    "TeamConfig",
    "TeamConfigError",
    "Tier",
    "default_team_path",
    "load_default_team",
    "load_team",
    "manager_candidates",
    "managing_robots",
    "parse_team",
    "select_manager",
    "standby_candidates",
]

Tier = Literal["grandmother", "mother", "daughter"]
Drive = Literal["wheeled", "tracked"]
ResourceType = Literal["proc", "comm", "sense", "act"]
Category = Literal["plan", "comm", "sense", "act"]

#: Resource types of eq 1, in the paper's order.
RESOURCE_TYPES: tuple[ResourceType, ...] = ("proc", "comm", "sense", "act")
#: Resource-utilisation / achievement categories of eq 5 and eq 7, in the paper's order.
ACHIEVEMENT_CATEGORIES: tuple[Category, ...] = ("plan", "comm", "sense", "act")
#: Fixed sub-resources per type (sense is an open set: one score per sensor type).
SUB_RESOURCES: Mapping[str, tuple[str, ...]] = {
    "proc": ("benchmark", "memory"),
    "comm": ("bandwidth", "range"),
    "act": ("battery", "base_size", "base_performance", "manipulator"),
}

_TIER_ORDER: Mapping[str, int] = {"grandmother": 0, "mother": 1, "daughter": 2}

NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]


EARLY_PEERS_UPTO = 64
"""Teams of up to this many robots declare every peer's mail key ahead (``early_peers_of``)."""


class TeamConfigError(ValueError):
    """A team file is invalid; the message names the file, the field path and the fault."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class _Proc(_Frozen):
    benchmark: NonNeg = 0.0
    memory: NonNeg = 0.0  # KiB for map cells


class _Comm(_Frozen):
    bandwidth: NonNeg = 0.0
    range: NonNeg = 0.0  # metres


class _Act(_Frozen):
    battery: NonNeg = 0.0
    base_size: NonNeg = 0.0  # metres
    base_performance: NonNeg = 0.0  # nominal speed, m/s
    manipulator: NonNeg = 0.0


class Resources(_Frozen):
    """One number per sub-resource, grouped by resource type (eq 1; also KC, eq 2).

    Used for robot capabilities (VOM), task requirements (VOTR) and sub-resource weights (KC).
    An undeclared sub-resource is 0.
    """

    proc: _Proc = _Proc()
    comm: _Comm = _Comm()
    sense: dict[Name, NonNeg] = Field(default_factory=dict)
    act: _Act = _Act()

    def get(self, rtype: str, sub: str) -> float:
        """The value of ``rtype.sub`` (0.0 when undeclared)."""
        if rtype == "sense":
            return float(self.sense.get(sub, 0.0))
        group = getattr(self, rtype)
        return float(getattr(group, sub, 0.0))

    def items(self) -> list[tuple[str, str, float]]:
        """Every ``(type, sub, value)`` with a non-zero value, in type then sub order."""
        out: list[tuple[str, str, float]] = []
        for rtype in RESOURCE_TYPES:
            subs = sorted(self.sense) if rtype == "sense" else SUB_RESOURCES[rtype]
            for sub in subs:
                value = self.get(rtype, sub)
                if value != 0.0:
                    out.append((rtype, sub, value))
        return out


def _unit_type_weights() -> dict[ResourceType, float]:
    return {"proc": 1.0, "comm": 1.0, "sense": 1.0, "act": 1.0}


class DevolutionConfig(_Frozen):
    """Tuning of eq 3–4 and steps 1–9 (paper §4)."""

    w_lh: float = 1.0
    w_td: float = -0.1
    type_weights: dict[ResourceType, NonNeg] = Field(default_factory=_unit_type_weights)
    max_tasks_per_robot: Annotated[int, Field(ge=1)] = 2
    zero_requirement: Literal["team_max", "unit"] = "team_max"
    worker_tiers: tuple[Tier, ...] = ("mother", "daughter")

    def type_weight(self, rtype: str) -> float:
        """The LH weight of one resource type (1.0 when not given)."""
        return float(self.type_weights.get(rtype, 1.0))  # type: ignore[call-overload]


class MonitoringConfig(_Frozen):
    """Tuning of §6.1: the monitoring period T_m and the failure thresholds of eq 13–14."""

    period: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 10.0  # T_m, sim seconds
    tes_threshold: Annotated[float, Field(ge=0.0, le=1.0)] = 0.15  # TES_T, eq 13
    otes_threshold: Annotated[float, Field(ge=0.0, le=1.0)] = 0.4  # OTES_T, eq 14

    @model_validator(mode="after")
    def _thresholds_ordered(self) -> MonitoringConfig:
        if self.tes_threshold > self.otes_threshold:
            raise ValueError(
                f"tes_threshold ({self.tes_threshold}) must not exceed "
                f"otes_threshold ({self.otes_threshold})"
            )
        return self


class ManagerConfig(_Frozen):
    """Requirements and weights for the level-B manager role (paper §3), and how many of
    the next manager-capable robots stand by to take over (``standbys``; see
    :mod:`agents.coordination.failover`)."""

    requires: Resources = Resources()
    weights: Resources = Resources()
    standbys: Annotated[int, Field(ge=0, le=16)] = 1
    # Sim seconds the manager waits, with no live robot holding the planner task and none
    # able to take it, before it ends the run stalled ("no planner-capable robot alive"):
    # longer than a hung or cut robot usually stays away, since one back in time is given
    # the task again (the manager's vacancy trigger).
    planner_vacancy_s: Annotated[float, Field(gt=0)] = 300.0


AchievementWeights = dict[Category, dict[Name, NonNeg]]


class TaskConfig(_Frozen):
    """One worker task: VOTR (``requires``), KC (``weights``), quantity, and its monitoring
    weights KA (``achievement_weights``, eq 10), w_cat (``category_weights``, eq 11) and the
    RLS sub-category weights (``load_weights``; RLS reuses ``category_weights``)."""

    name: Name
    quantity: Annotated[int, Field(ge=0)] = 1
    requires: Resources = Resources()
    weights: Resources = Resources()
    achievement_weights: AchievementWeights = Field(default_factory=dict)
    category_weights: dict[Category, NonNeg] = Field(default_factory=dict)
    load_weights: AchievementWeights = Field(default_factory=dict)


class RobotConfig(_Frozen):
    """One robot: tier in the hierarchy, drive type and capabilities (VOM)."""

    name: Name
    tier: Tier
    drive: Drive = "wheeled"
    capabilities: Resources = Resources()

    @property
    def speed(self) -> float:
        """Nominal speed, m/s (``act.base_performance``)."""
        return self.capabilities.act.base_performance

    @property
    def laser_range(self) -> float:
        """Line-scanner maximum range, metres (``sense.laser``; 0 = no laser)."""
        return float(self.capabilities.sense.get("laser", 0.0))

    @property
    def map_cells(self) -> int:
        """Map cells the robot can hold (``proc.memory`` KiB, one byte per cell)."""
        return int(self.capabilities.proc.memory * 1024)


class TeamConfig(_Frozen):
    """A whole team file."""

    devolution: DevolutionConfig = DevolutionConfig()
    monitoring: MonitoringConfig = MonitoringConfig()
    manager: ManagerConfig = ManagerConfig()
    tasks: tuple[TaskConfig, ...] = ()
    robots: tuple[RobotConfig, ...] = ()

    @model_validator(mode="after")
    def _unique_names(self) -> TeamConfig:
        for field, items in (("tasks", self.tasks), ("robots", self.robots)):
            seen: set[str] = set()
            for item in items:
                if item.name in seen:
                    raise ValueError(f"duplicate {field[:-1]} name {item.name!r}")
                seen.add(item.name)
        return self

    def robot(self, name: str) -> RobotConfig:
        """The robot called ``name`` (KeyError if none)."""
        for robot in self.robots:
            if robot.name == name:
                return robot
        raise KeyError(name)

    def peers_of(self, name: str) -> tuple[str, ...]:
        """Every other robot of the team: whom ``name`` may mail."""
        return tuple(r.name for r in self.robots if r.name != name)

    def early_peers_of(self, name: str) -> tuple[str, ...]:
        """Whom ``name`` declares its mail keys to before its first mail: every peer in a
        team of up to :data:`EARLY_PEERS_UPTO` robots, else only the manager-capable ones
        (its first mails go to the manager).  Declaring for everyone is n² publishers: 500
        robots hosted in one process spent minutes declaring 250 000 before the first
        step.  A mail to an undeclared peer may be dropped the first time; the superstep
        asks the sender again for it."""
        if len(self.robots) <= EARLY_PEERS_UPTO:
            return self.peers_of(name)
        return tuple(r for r in managing_robots(self) if r != name)

    def task(self, name: str) -> TaskConfig:
        """The task called ``name`` (KeyError if none)."""
        for task in self.tasks:
            if task.name == name:
                return task
        raise KeyError(name)

    @property
    def workers(self) -> tuple[RobotConfig, ...]:
        """Robots whose tier is in ``devolution.worker_tiers``, sorted by name."""
        tiers = set(self.devolution.worker_tiers)
        return tuple(sorted((r for r in self.robots if r.tier in tiers), key=lambda r: r.name))


def _format_loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part.startswith(("function-", "model-")) or "[" in part:
            continue  # pydantic validator tags, not fields
        else:
            out += f".{part}" if out else part
    return out or "<top level>"


def parse_team(text: str, source: str = "<string>") -> TeamConfig:
    """Parse and validate team-file TOML ``text``; ``source`` names it in errors.

    Raises :class:`TeamConfigError` with ``source: field.path: what was wrong`` lines.

    A text is parsed once per process: the same ``(text, source)`` again returns the same
    (frozen) model — the agents of a run hosted in one process each read the run's team
    file, 18 parses and ~40 ms of a Table 1 run.  A faulty text is not remembered: it
    raises every time.
    """
    return _parse_team(text, source)


@functools.lru_cache(maxsize=32)
def _parse_team(text: str, source: str) -> TeamConfig:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TeamConfigError(f"{source}: invalid TOML: {exc}") from None
    try:
        return TeamConfig.model_validate(raw)
    except ValidationError as exc:
        raise TeamConfigError(describe_validation(exc, source)) from None


def describe_validation(exc: ValidationError, source: str) -> str:
    """One ``source: field.path: what was wrong (got …)`` line per fault (config files)."""
    lines = []
    for err in exc.errors(include_url=False):
        loc = _format_loc(tuple(err["loc"]))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        elif err["type"] == "missing":
            msg = "required field is missing"
        got = "" if err["type"] == "missing" else f" (got {err.get('input')!r})"
        lines.append(f"{source}: {loc}: {msg}{got}")
    return "\n".join(lines)


def load_team(path: str | Path) -> TeamConfig:
    """Read and validate the team file at ``path`` (TeamConfigError on any fault)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise TeamConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise TeamConfigError(f"{p}: not UTF-8 text: {exc}") from None
    return parse_team(text, source=str(p))


def default_team_path() -> Path:
    """Path of the packaged example team for the paper's exploration task."""
    return Path(str(resources.files(__package__).joinpath("default_team.toml")))


def load_default_team() -> TeamConfig:
    """The packaged example team (``default_team.toml``)."""
    return load_team(default_team_path())


def _meets(robot: Resources, required: Resources) -> bool:
    return all(robot.get(t, s) >= v for t, s, v in required.items())


def _manager_value(team: TeamConfig, robot: Resources) -> float:
    """LH of eq 3–4 against the ``[manager]`` requirements (zero requirement: ratio 1)."""
    req, kc = team.manager.requires, team.manager.weights
    total = 0.0
    for rtype, sub, weight in kc.items():
        need = req.get(rtype, sub)
        have = robot.get(rtype, sub)
        ratio = have / need if need > 0 else 1.0
        total += team.devolution.type_weight(rtype) * weight * ratio
    return total


def manager_candidates(team: TeamConfig) -> tuple[str, ...]:
    """Every robot that passes the capability test on ``[manager].requires``, in manager
    devolution order: highest tier first (grandmother), then highest value (LH of eq 3–4
    with ``[manager].weights``), then by name.  The first manages; see
    :func:`standby_candidates` for who may stand by."""
    capable = [r for r in team.robots if _meets(r.capabilities, team.manager.requires)]
    ranked = sorted(
        capable,
        key=lambda r: (_TIER_ORDER[r.tier], -_manager_value(team, r.capabilities), r.name),
    )
    return tuple(r.name for r in ranked)


def standby_candidates(team: TeamConfig) -> tuple[str, ...]:
    """The manager-capable robots of the manager tier (grandmothers), in devolution order:
    those that may stand by and take over (a mother is a worker with a brain of its own)."""
    tiers = {r.name: r.tier for r in team.robots}
    return tuple(n for n in manager_candidates(team) if tiers[n] == "grandmother")


def managing_robots(team: TeamConfig) -> tuple[str, ...]:
    """The robots that may ever manage: the first manager, then those that may stand by."""
    return tuple(dict.fromkeys((*manager_candidates(team)[:1], *standby_candidates(team))))


def select_manager(team: TeamConfig) -> str:
    """The level-B manager (paper §3): among the robots that pass the capability test on
    ``[manager].requires``, the one of highest tier (grandmother first), then highest value
    (LH of eq 3–4 with ``[manager].weights``), then first by name.

    Raises :class:`TeamConfigError` if no robot is capable.
    """
    capable = [r for r in team.robots if _meets(r.capabilities, team.manager.requires)]
    if not capable:
        needs = ", ".join(f"{t}.{s} ≥ {v:g}" for t, s, v in team.manager.requires.items())
        raise TeamConfigError(f"no robot can be the manager: none has {needs or 'anything'}")
    best = min(
        capable,
        key=lambda r: (_TIER_ORDER[r.tier], -_manager_value(team, r.capabilities), r.name),
    )
    return best.name
