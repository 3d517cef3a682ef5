"""Scenario files: the world, the team, the switches of the paper's Table 1, the failure
schedule — and the resolved form the world and base station read.

Shape (TOML, validated by pydantic; an error names the file and the field path)::

    name = "demo"
    seed = 1                        # default seed (``fcoord run --seed`` overrides)

    [world]                         # a generated world ...
    size_m = 38.4
    cell_size = 0.1
    obstacles = 0.10                # fraction of cells
    bog = 0.05
    # file = "arena.map"            # ... or a file (.map / ROS .yaml), relative to this file

    [team]
    file = ""                       # "" = the embedded default team

    [run]
    timeout_s = 15000               # sim seconds
    speed = "max"                   # or sim seconds per wall second

    [feedback]
    tr_feedback = true              # Table 1 column D
    task_score_feedback = true      # Table 1 column E
    period_s = 10.0                 # T_m
    # tes_threshold = 0.15          # override the team file's thresholds
    # otes_threshold = 0.4
    policy = "paper"                # or "frontier-nearest", "frontier-coordinated"
    task_scores = "absolute"        # TS of eq 6 as eq 15 writes it; "relative": ÷ team mean

    [[failures]]
    kind = "poor_performance"       # factor × speed from at_s on
    robot = "d2"
    at_s = 300
    factor = 0.3

    [[failures]]
    kind = "partial_failure"        # mode = "sensor" (scans return nothing) or "drive" (stalls)
    robot = "d1"
    mode = "sensor"
    at_s = 600

    [[failures]]
    kind = "complete_failure"       # a real SIGKILL (or a task abort) at at_s
    robot = "d3"
    at_s = 900
    # kind = "hang" is a real SIGSTOP (--hosting processes): pulses stop, the token goes
    # after the lease; kind = "resume" a SIGCONT of a hung robot.  kind = "cut" puts the
    # robot on a host of its own (a network namespace with its own router; root and `ip`)
    # and takes that host's link down; kind = "heal" brings it up again.  Any of them may
    # name a grandmother: its standby takes over (and the old manager, back, steps down).

    [random_failures]               # drawn from the seed among the first explorers
    poor_performance = 0
    partial_failure = 0
    complete_failure = 0
    window_s = [100.0, 1000.0]
    factor = 0.3
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agents.coordination.team import (
    TeamConfig,
    default_team_path,
    describe_validation,
    load_team,
)
from deploy.toml_out import to_toml

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0, le=0.9)]


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file and the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class WorldSection(_Strict):
    size_m: Positive = 38.4
    cell_size: Positive = 0.1
    obstacles: Fraction = 0.10
    bog: Fraction = 0.05
    file: str = ""


class TeamSection(_Strict):
    file: str = ""
    # Override task quantities of the team file, e.g. { explorer = 1 } (Table 1 column C).
    quantities: dict[str, Annotated[int, Field(ge=0, le=1000)]] = Field(default_factory=dict)


class RunSection(_Strict):
    timeout_s: Positive = 15_000.0
    speed: float | Literal["max"] = "max"


class FeedbackSection(_Strict):
    tr_feedback: bool = True
    task_score_feedback: bool = True
    period_s: Positive = 10.0
    tes_threshold: Annotated[float, Field(ge=0, le=1)] | None = None
    otes_threshold: Annotated[float, Field(ge=0, le=1)] | None = None
    policy: Literal["paper", "frontier-nearest", "frontier-coordinated"] = "paper"
    task_scores: Literal["absolute", "relative"] = "absolute"


class FailureSpec(_Strict):
    kind: Literal["poor_performance", "partial_failure", "complete_failure", "hang", "resume",
                  "cut", "heal"]
    robot: str
    at_s: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    factor: Annotated[float, Field(gt=0, le=1)] = 0.3
    mode: Literal["sensor", "drive"] = "sensor"


class RandomFailures(_Strict):
    poor_performance: Annotated[int, Field(ge=0, le=20)] = 0
    partial_failure: Annotated[int, Field(ge=0, le=20)] = 0
    complete_failure: Annotated[int, Field(ge=0, le=20)] = 0
    window_s: tuple[float, float] = (100.0, 1000.0)
    factor: Annotated[float, Field(gt=0, le=1)] = 0.3
    mode: Literal["sensor", "drive", "either"] = "either"

    @model_validator(mode="after")
    def _window(self) -> RandomFailures:
        lo, hi = self.window_s
        if not 0 <= lo <= hi:
            raise ValueError(f"window_s must be [lo, hi] with 0 <= lo <= hi, got {self.window_s}")
        return self


class Scenario(_Strict):
    name: str = "scenario"
    seed: int = 1
    world: WorldSection = WorldSection()
    team: TeamSection = TeamSection()
    run: RunSection = RunSection()
    feedback: FeedbackSection = FeedbackSection()
    failures: tuple[FailureSpec, ...] = ()
    random_failures: RandomFailures = RandomFailures()


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(describe_validation(exc, source)) from None


def load_scenario(path: Path | str) -> Scenario:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    return parse_scenario(text, source=str(p))


def default_scenario_text() -> str:
    return resources.files("deploy").joinpath("default_scenario.toml").read_text(encoding="utf-8")


def default_scenario() -> Scenario:
    return parse_scenario(default_scenario_text(), source="<embedded default scenario>")


# --- resolution ------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Failure:
    """One scheduled failure at sim time ``at_s``."""

    kind: str  # poor_performance | partial_failure | complete_failure | hang | resume | cut | heal
    robot: str
    at_s: float
    factor: float = 1.0
    mode: str = ""

    @property
    def short(self) -> str:
        return {"poor_performance": "PP", "partial_failure": "PF", "complete_failure": "CF",
                "hang": "CF", "resume": "resume", "cut": "CF",
                "heal": "heal"}[self.kind]  # fmt: skip


def resolve_team(
    scenario: Scenario, base: Path | None, out: Path | None = None
) -> tuple[Path, TeamConfig]:
    """The team file and config; with ``quantities`` overrides, a patched copy in ``out``."""
    if not scenario.team.file:
        path = default_team_path()
    else:
        path = Path(scenario.team.file)
        if not path.is_absolute() and base is not None:
            path = base / path
    team = load_team(path)
    q = scenario.team.quantities
    if not q:
        return path, team
    known = {t.name for t in team.tasks}
    for name in q:
        if name not in known:
            raise ScenarioError(
                f"team.quantities: no task {name!r} in {path} (tasks: {sorted(known)})"
            )
    if out is None:
        raise ScenarioError("team.quantities needs an output directory for the patched team file")
    text = path.read_text(encoding="utf-8")
    doc = tomllib.loads(text)
    for task in doc.get("tasks", []):
        if task.get("name") in q:
            task["quantity"] = q[task["name"]]
    patched = out / "team.toml"
    patched.write_text(to_toml(doc, header=f"{path.name} with quantities {q}"), encoding="utf-8")
    return patched, load_team(patched)


def draw_failures(scenario: Scenario, team: TeamConfig, seed: int) -> tuple[Failure, ...]:
    """The explicit failures plus the random ones, drawn from ``seed``.

    Random failures strike distinct robots among those devolution first makes explorers
    (then other workers), at uniform times in ``window_s`` rounded to 0.1 s.
    """
    from agents.coordination.devolution import devolve
    from agents.coordination.team import select_manager

    out = [
        Failure(
            f.kind, f.robot, float(f.at_s), f.factor, f.mode if f.kind == "partial_failure" else ""
        )
        for f in scenario.failures
    ]
    names = {r.name for r in team.robots}
    for f in out:
        if f.robot not in names:
            raise ScenarioError(f"failures: robot {f.robot!r} is not in the team")
    rf = scenario.random_failures
    n = rf.poor_performance + rf.partial_failure + rf.complete_failure
    if n:
        manager = select_manager(team)
        alloc = devolve(team, exclude=[manager])
        explorers = list(alloc.assignment.get("explorer", ()))
        others = sorted(
            r.name for r in team.workers if r.name not in explorers and r.name != manager
        )
        pool = explorers + others
        if n > len(pool):
            raise ScenarioError(f"random_failures: {n} failures but only {len(pool)} workers")
        rng = np.random.default_rng([seed, 0xFA17])
        victims = [pool[i] for i in rng.permutation(len(explorers))] + others if explorers else pool
        victims = victims[:n]
        lo, hi = rf.window_s
        times = np.round(rng.uniform(lo, hi, size=n), 1)
        kinds = (
            ["poor_performance"] * rf.poor_performance
            + ["partial_failure"] * rf.partial_failure
            + ["complete_failure"] * rf.complete_failure
        )
        for kind, robot, t in zip(kinds, victims, times, strict=True):
            mode = ""
            if kind == "partial_failure":
                mode = (
                    rf.mode
                    if rf.mode != "either"
                    else ("sensor" if rng.random() < 0.5 else "drive")
                )
            out.append(
                Failure(
                    kind, robot, float(t), rf.factor if kind == "poor_performance" else 1.0, mode
                )
            )
    return tuple(sorted(out, key=lambda f: (f.at_s, f.robot)))


@dataclass(frozen=True, slots=True)
class Resolved:
    """Everything the world process and the base station need, as one JSON file."""

    world_file: str
    team_file: str
    seed: int
    timeout_s: float
    speed: float | str
    breakpoints: tuple[float, ...]
    tr_feedback: bool
    task_score_feedback: bool
    period_s: float
    tes_threshold: float | None
    otes_threshold: float | None
    policy: str
    failures: tuple[Failure, ...]
    name: str = "scenario"
    task_scores: str = "absolute"

    def to_json(self) -> str:
        doc = {k: getattr(self, k) for k in self.__dataclass_fields__}
        doc["failures"] = [_failure_dict(f) for f in self.failures]
        return json.dumps(doc, indent=2)

    @staticmethod
    def from_json(text: str) -> Resolved:
        doc = json.loads(text)
        doc["failures"] = tuple(Failure(**f) for f in doc["failures"])
        doc["breakpoints"] = tuple(doc["breakpoints"])
        return Resolved(**doc)


def _failure_dict(f: Failure) -> dict[str, object]:
    return {"kind": f.kind, "robot": f.robot, "at_s": f.at_s, "factor": f.factor, "mode": f.mode}


def load_resolved(path: Path | str) -> Resolved:
    try:
        return Resolved.from_json(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(f"{path}: not a resolved scenario: {exc}") from None
