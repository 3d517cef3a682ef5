"""fcoord: agents/coordination — the paper's coordination core (§4 devolution, §6.1
monitoring and failure detection, §6.2 reallocation), pure: no I/O, no clock.

Typical manager loop (every T_m sim seconds)::

    team = load_team(path)                      # or load_default_team()
    allocation = devolve(team)                  # §4, steps 1-9
    monitor = Monitor.from_team(team)
    state = monitor.start()
    ...
    state = monitor.record_interval(state, reports)          # eq 7-9
    assessment = monitor.assess(state, allocation.assignment, pulse_lost)  # eq 11-15
    if assessment.failures():
        result = reallocate(allocation, assessment, needs_drive=..., remaining=...)
        allocation = result.allocation
"""

from agents.coordination.devolution import Allocation, RankedRobot, Utilisation, devolve
from agents.coordination.monitoring import (
    Assessment,
    Judgement,
    Monitor,
    MonitorState,
    PairAssessment,
    Report,
    TaskBatch,
    Verdict,
    expected_achievement,
)
from agents.coordination.reallocation import Outcome, Reallocation, RobotChange, reallocate
from agents.coordination.team import (
    TeamConfig,
    TeamConfigError,
    default_team_path,
    load_default_team,
    load_team,
    parse_team,
    select_manager,
)

__all__ = [
    "Allocation",
    "Assessment",
    "Judgement",
    "Monitor",
    "MonitorState",
    "Outcome",
    "PairAssessment",
    "RankedRobot",
    "Reallocation",
    "Report",
    "RobotChange",
    "TaskBatch",
    "TeamConfig",
    "TeamConfigError",
    "Utilisation",
    "Verdict",
    "default_team_path",
    "devolve",
    "expected_achievement",
    "load_default_team",
    "load_team",
    "parse_team",
    "reallocate",
    "select_manager",
]
